"""The time-domain reference simulation of the loop that runs (loop/sampled.simulate_loop).

Its block-lifted recursion is checked against two independent computations on random stable
loops: the same loop stepped sample by sample, and scipy.signal.dlsim on the closed loop
built by loop.analysis.disturbance_loop (the state-space loop the frequency-domain figures
use).  Tolerance 1e-9 relative to the trace's peak: both are exact recursions, so only
roundoff (about 1e-14 here) separates them.
"""

import numpy as np
import pytest
from scipy.signal import dlsim

from dobgen.loop.analysis import disturbance_loop
from dobgen.loop.sampled import running_controller, simulate_loop
from dobgen.lti import StateSpace

DT = 1e-4
TOL = 1e-9


def _stable(rng, n, radius):
    """A random discrete SISO system with its poles inside |z| <= radius."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    lam = radius * rng.uniform(0.2, 1.0, n) * rng.choice([-1, 1], n)
    A = Q @ np.diag(lam) @ Q.T
    return StateSpace(
        A,
        rng.standard_normal((n, 1)),
        rng.standard_normal((1, n)),
        rng.standard_normal((1, 1)) * 0.1,
        DT,
    )


def _loop(seed):
    """Plant, controller and DO whose closed loop (with and without the DO) is stable."""
    rng = np.random.default_rng(seed)
    for _ in range(200):
        P = _stable(rng, 4, 0.98)
        P = StateSpace(P.A, P.B, P.C, np.zeros((1, 1)), DT)  # strictly proper plant
        C = _stable(rng, 3, 0.9)
        K = _stable(rng, 2, 0.9)
        C = StateSpace(C.A, C.B * 0.05, C.C, C.D * 0.05, DT)
        K = StateSpace(K.A, K.B * 0.02, K.C, K.D * 0.02, DT)
        ok = all(
            disturbance_loop(P, running_controller(C, k, d)).is_stable()
            for k in (None, K)
            for d in (0, 1)
        )
        if ok:
            return P, C, K
    raise AssertionError("no stable random loop found")


def _peak_err(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("with_do", [False, True])
def test_block_simulation_equals_the_stepwise_loop_and_dlsim(seed, delay, with_do):
    P, C, K = _loop(seed)
    K = K if with_do else None
    w = np.random.default_rng(10 + seed).standard_normal(1000)  # not a multiple of the block
    fast = simulate_loop(P, C, K, delay, w)
    step = simulate_loop(P, C, K, delay, w, do_on=np.r_[np.ones(999, bool), [False]])
    T = disturbance_loop(P, running_controller(C, K, delay))
    _, y_ref, _ = dlsim((T.A, T.B, T.C, T.D, T.dt), w)
    assert _peak_err(fast["y"], y_ref[:, 0]) < TOL
    assert _peak_err(fast["y"][:-1], step["y"][:-1]) < TOL
    assert _peak_err(fast["u"][:-1], step["u"][:-1]) < TOL


def test_a_do_switched_during_the_run_changes_the_trace_from_the_switch_on():
    P, C, K = _loop(4)
    w = np.random.default_rng(5).standard_normal(600)
    on = np.arange(600) >= 300
    sw = simulate_loop(P, C, K, 1, w, do_on=on)
    off = simulate_loop(P, C, None, 1, w)
    full = simulate_loop(P, C, K, 1, w)
    assert _peak_err(sw["y"][:300], off["y"][:300]) < TOL  # identical before the switch
    assert np.max(np.abs(sw["u"][300:] - off["u"][300:])) > 1e-6  # the DO acts after it
    assert np.max(np.abs(sw["u"][300:] - full["u"][300:])) > 1e-6  # from another state
