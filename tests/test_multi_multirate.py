"""The lifted multirate loop against a brute-force fine-step simulation, the exact figures
against the time simulation, and the example controller against the benchmark's figures."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as ss

from dobgen.lti import StateSpace
from dobgen.multi import benchmark as bm
from dobgen.multi.figures import loop_figures
from dobgen.multi.multirate import lift_loop
from dobgen.multi.simulate import simulate

pytestmark = pytest.mark.skipif(not bm.DATA_DIR.exists(), reason="benchmark data not present")


@pytest.fixture(scope="module")
def prob():
    return bm.hdd_dual_stage()


def _zoh(A, B, h):
    """ZOH by the augmented matrix exponential (independent of dobgen.lti.c2d)."""
    n, m = B.shape
    M = sla.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * h)
    return M[:n, :n], M[:n, n:]


def _brute_force(p, case, W, rro, inj):
    """The benchmark's loop stepped at Ts/20 with companion-form modes (tf2ss per mode)."""
    h = p.ts / p.n_fine
    modes = []  # (actuator, Ad, Bd, C) per mode
    for a, (act, (fq, zt, g)) in enumerate(zip(p.actuators, case.factors)):
        f = np.asarray(act.modes.f_hz) * fq
        z = np.asarray(act.modes.zeta) * zt
        k = np.asarray(act.modes.kappa, float) * act.gain
        if act.normalize_dc:
            k = k / abs(np.sum(k / (2 * np.pi * f) ** 2))
        for fi, zi, ki in zip(f, z, k * g):
            wi = 2 * np.pi * fi
            A, B, C, _ = ss.tf2ss([ki], [1.0, 2 * zi * wi, wi**2])
            modes.append((a, *_zoh(A, B, h), C))
    filt = []
    for s in p.noises:
        Ad, Bd, Cd, Dd, _ = ss.cont2discrete((s.filt.A, s.filt.B, s.filt.C, s.filt.D), h)
        filt.append([Ad, Bd, Cd, Dd, np.zeros(s.filt.n), s.entry])
    xm = [np.zeros(m[1].shape[0]) for m in modes]
    xc = [np.zeros(c.n) for c in p.controllers]
    xf = [np.zeros(f.n) for f in p.filters]
    out = []
    per = p.n_fine // p.m
    for k in range(len(rro)):
        for j in range(p.n_fine):
            dn = [(F[2] @ F[4] + F[3][:, 0] * W[k, j, i]).item() for i, F in enumerate(filt)]
            y = sum((m[3] @ x).item() for m, x in zip(modes, xm))
            y += sum(d for d, F in zip(dn, filt) if F[5] == "output")
            e_j = -y + rro[k]
            if j == 0:
                v = []
                for a, c in enumerate(p.controllers):
                    v.append((c.C @ xc[a] + c.D[:, 0] * e_j).item() + inj[k, a])
                    xc[a] = c.A @ xc[a] + c.B[:, 0] * e_j
            if j % per == 0:
                u = []
                for a, f in enumerate(p.filters):
                    u.append((f.C @ xf[a] + f.D[:, 0] * v[a]).item())
                    xf[a] = f.A @ xf[a] + f.B[:, 0] * v[a]
            out.append(e_j)
            for i, F in enumerate(filt):
                F[4] = F[0] @ F[4] + F[1][:, 0] * W[k, j, i]
            ua = list(u)
            for d, F in zip(dn, filt):
                if F[5] != "output":
                    ua[p.names.index(F[5])] += d
            xm = [m[1] @ x + m[2][:, 0] * ua[m[0]] for m, x in zip(modes, xm)]
    return np.array(out)


def test_lifted_loop_equals_a_fine_step_simulation(prob):
    case = prob.cases[8]
    L = lift_loop(prob, case)
    K, ns = 60, len(prob.noises)
    rng = np.random.default_rng(7)
    W = rng.uniform(-0.5, 0.5, (K, prob.n_fine, ns))
    rro = prob.rro[:K]
    inj = rng.normal(0, 1e-8, (K, prob.n))
    ref = _brute_force(prob, case, W, rro, inj)
    g, o = L.sys, L.outputs
    x = np.zeros(g.n)
    got = []
    for k in range(K):
        xi = np.concatenate([W[k].ravel(), [rro[k]], inj[k]])
        got.append(g.C[o["e_fine"]] @ x + g.D[o["e_fine"]] @ xi)
        x = g.A @ x + g.B @ xi
    got = np.concatenate(got)
    assert np.max(np.abs(got - ref)) <= 1e-7 * np.max(np.abs(ref))


def test_example_controller_reproduces_the_benchmark_figures(prob):
    """README: 3 sigma 12.80-14.55 % Tp (best ~12.80 case 5, worst ~14.55 case 9), Ms about
    +5 to +6 dB.  Tolerances: 5 % on the 3 sigma figures (the target of the reproduction),
    4.5-7 dB on the peak ("about"); Ms by Hamiltonian level sets (exact)."""
    figs = {
        i: loop_figures(
            lift_loop(prob, prob.cases[i]), prob.rro, prob.track_pitch, prob.names, grid=False
        )
        for i in (4, 8)
    }
    assert abs(figs[8].three_sigma_pct - 14.55) <= 0.05 * 14.55
    assert abs(figs[4].three_sigma_pct - 12.80) <= 0.05 * 12.80
    assert figs[8].three_sigma_pct > figs[4].three_sigma_pct
    for f in figs.values():
        assert f.stable and 4.5 <= f.ms_db <= 7.0
        # stroke: the 5-sigma bound holds the benchmark's reported 13.6-14.6 nm peak, < 50 nm
        assert 14.6e-9 <= f.act_peak_bound["pzt"] < 50e-9


def test_exact_variance_agrees_with_the_time_simulation(prob):
    """One 1 s run: the seed-to-seed scatter of the 3 sigma estimate is about 1.7 % (ten seed
    sets of the fan noise); 6 % is 3.5 times that."""
    case = prob.cases[8]
    f = loop_figures(lift_loop(prob, case), prob.rro, prob.track_pitch, prob.names, grid=False)
    r = simulate(prob, case)
    assert abs(r.three_sigma_pct - f.three_sigma_pct) <= 0.06 * f.three_sigma_pct
    assert r.max_abs["pzt"] <= f.act_peak_bound["pzt"]


def test_rro_periodic_state_agrees_with_the_simulation(prob):
    """No noise: the simulation's steady state is the exact periodic response (deterministic;
    the 0.1 s dropped leave a transient far below the tolerance)."""
    quiet = dataclasses.replace(
        prob, noises=tuple(dataclasses.replace(s, amp=0.0) for s in prob.noises)
    )
    case = quiet.cases[2]
    f = loop_figures(lift_loop(quiet, case), quiet.rro, quiet.track_pitch, quiet.names, grid=False)
    r = simulate(quiet, case, seconds=0.4)
    assert abs(r.three_sigma_pct - f.three_sigma_pct) <= 1e-3 * f.three_sigma_pct


def test_single_stage_n1_runs(prob):
    """n = 1: the VCM alone with 0.3 x Cd_vcm (Cd_vcm alone does not stabilize it)."""
    c = prob.controllers[0]
    p1 = dataclasses.replace(
        prob,
        actuators=prob.actuators[:1],
        controllers=(StateSpace(c.A, c.B, 0.3 * c.C, 0.3 * c.D, c.dt),),
        filters=prob.filters[:1],
        cases=tuple(dataclasses.replace(k, factors=k.factors[:1]) for k in prob.cases),
    )
    L = lift_loop(p1, p1.cases[1])
    f = loop_figures(L, p1.rro, p1.track_pitch, p1.names, grid=False)
    assert f.stable
    r = simulate(p1, p1.cases[1], seconds=0.6)
    assert abs(r.three_sigma_pct - f.three_sigma_pct) <= 0.1 * f.three_sigma_pct


def test_triple_stage_without_outer_action_equals_the_dual_stage(prob):
    """n = 3 (examples/hdd_triple_stage.toml): the third actuator has Cd = 0, so without the DO
    every figure equals the dual-stage loop's (an independent check of the n-generic code)."""
    from pathlib import Path

    from dobgen.multi.spec import load

    p3 = load(Path(__file__).resolve().parents[1] / "examples" / "hdd_triple_stage.toml")
    case3, case2 = p3.cases[8], prob.cases[8]
    f3 = loop_figures(lift_loop(p3, case3), p3.rro, p3.track_pitch, p3.names, grid=False)
    f2 = loop_figures(lift_loop(prob, case2), prob.rro, prob.track_pitch, prob.names, grid=False)
    assert abs(f3.three_sigma_pct - f2.three_sigma_pct) <= 1e-6 * f2.three_sigma_pct
    assert abs(f3.ms - f2.ms) <= 1e-6 * f2.ms
    assert f3.act_sigma["ma"] == 0.0 or f3.act_sigma["ma"] < 1e-15


def test_noise_filters_equal_the_state_recursion(prob):
    """The simulation's noise (per-mode first-order recursions) against the plain state
    recursion x+ = A x + B w, y = C x + D w, for the d_f filter written two ways (the
    benchmark module's block form and the example's cascade of polynomial sections, whose
    polynomial form at the fine rate loses digits) and a fan term."""
    from dobgen.lti import c2d
    from dobgen.multi.simulate import filter_signal
    from dobgen.multi.spec import load

    ex = load(bm.DATA_DIR / "hdd_dual_stage.toml")
    fs = prob.n_fine / prob.ts
    w = np.random.default_rng(5).uniform(-0.5, 0.5, 4000)
    for s in (prob.noises[0], ex.noises[0], prob.noises[5]):
        g = c2d(s.filt, fs)
        x, ref = np.zeros(g.n), np.empty(w.size)
        for k, wk in enumerate(w):
            ref[k] = g.C[0] @ x + g.D[0, 0] * wk
            x = g.A @ x + g.B[:, 0] * wk
        assert np.max(np.abs(filter_signal(g, w) - ref)) <= 1e-9 * np.max(np.abs(ref))
