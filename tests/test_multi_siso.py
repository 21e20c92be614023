"""One actuator through the multi-actuator path against the single-actuator convex design.

The paper's HDD (examples/hdd_convex.toml: its plant, its outer loop C_d, one sample of
computation delay) with a white plant-input disturbance and a white measurement noise is
posed both ways: as the single-actuator convex problem (``dobgen.convex``: Youla parameter
on the measurement the loop would have without the DO, FIR basis) and as the n = 1
multi-actuator problem of :func:`dobgen.multi.siso.problem_from_loop` (Youla parameter on
the observer's innovation, FIR basis plus the disturbance poles: none here).  Both minimize
the same PES variance under ``Ms <= own + 1 dB``.

Tolerances, and why they are what they are:

* the loop without the DO and a given DO evaluated in either loop model: the same figures
  to 1e-8 relative (variances: two Lyapunov solves of the same loop in different
  coordinates) and 1e-3 dB (Ms: two Hamiltonian peak searches, each with its own tolerance);
* the two optima: the two parametrizations span different 20-dimensional sets of DOs (FIR
  taps on two different signals), so their optima differ by what the truncation leaves; the
  Ms bound each solve holds is the limit less its own grid margin (0.02 dB here for both).
  PES variances within 0.5 %, both Ms at most the limit, and the two DOs' frequency
  responses within 15 % of each other at every frequency (where the objective is flat the
  truncation decides) and within 3 % in median.

The single-actuator optimum here is an unstable DO (spectral radius about 1.1) in a stable
loop; its variances are computed on the closed loop's own realization (:func:`_closed`), not
on a series connection that would carry the DO's unstable poles as hidden modes.
"""

from pathlib import Path

import numpy as np
import pytest

from dobgen.convex.problem import bounds_from_spec, build_problem
from dobgen.convex.solve import solve
from dobgen.convex.youla import YM, N, V, W, Y, do_from_q
from dobgen.errors import DesignError, SpecError
from dobgen.loop.running import build_loop
from dobgen.loop.sampled import sampled_metrics
from dobgen.lti import StateSpace, freqresp, output_variance
from dobgen.multi.convex import Options
from dobgen.multi.design import baseline, design, figures_with_do
from dobgen.multi.siso import multi_do, problem_from_loop, siso_do
from dobgen.spec.parse import load_spec
from dobgen.spec.schema import ConvexSpec

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "hdd_convex.toml"
SENSOR = 5e-4  # std of the measurement noise (hdd_convex's convex.sensor_noise)
MARGIN_DB = 1.0
N_COEF = 20


@pytest.fixture(scope="module")
def both():
    loop = build_loop(load_spec(EXAMPLE))
    p = problem_from_loop(loop, 1.0, SENSOR, "hdd_convex through the multi path")
    loops, base = baseline(p)
    cs = ConvexSpec(
        n_params=N_COEF, ms_delta_db=MARGIN_DB, sensor_noise=SENSOR, variant_ms_delta_db=None
    )
    prob = build_problem(loop, cs)
    sol = solve(prob, cs, bounds_from_spec(prob, cs))
    assert sol.theta is not None
    K = do_from_q(prob.basis.q(sol.theta), prob.loop.G)
    opts = Options(
        n_fir=N_COEF - 1,
        effort_factor=None,
        ms_margin_db=MARGIN_DB,
        grid_margin_db=cs.margin_db,
        verbose=False,
    )
    d = design(p, opts, loops, base)
    return {"loop": loop, "p": p, "loops": loops, "base": base[0], "prob": prob, "K": K, "d": d}


def _closed(prob, K) -> StateSpace:
    """The single-actuator loop that runs (inputs [w, n, v], outputs [y, y_m, u]) with
    ``v = K y_m`` closed: inputs [w, n], outputs [y, y_m] (an independent realization: the
    closed loop's own states, stable when the loop is)."""
    g = prob.loop.sys
    e, v = [W, N], [V]
    Cm, Dm = g.C[[YM]], g.D[[YM]][:, e]
    Bv = g.B[:, v]
    A = np.block([[g.A + Bv @ K.D @ Cm, Bv @ K.C], [K.B @ Cm, K.A]])
    B = np.vstack([g.B[:, e] + Bv @ K.D @ Dm, K.B @ Dm])
    C = np.hstack([g.C[[Y, YM]], np.zeros((2, K.n))])
    return StateSpace(A, B, C, g.D[[Y, YM]][:, e], g.dt)


def _siso_var(both, K) -> tuple[float, float]:
    """(PES objective variance, Ms dB) of the single-actuator loop with the DO K:
    ||T_yw||^2 + SENSOR^2 ||T_ym n||^2 by Lyapunov on the closed loop, Ms by
    :func:`dobgen.loop.sampled.sampled_metrics`."""
    loop, cl = both["loop"], _closed(both["prob"], K)
    assert np.max(np.abs(cl.poles())) < 1.0
    sub = lambda o, i: StateSpace(cl.A, cl.B[:, [i]], cl.C[[o]], cl.D[[o]][:, [i]], cl.dt)
    var = output_variance(sub(0, 0)) + SENSOR**2 * output_variance(sub(1, 1))
    return var, sampled_metrics(loop.P_d, loop.C_d, K, loop.delay).ms_db


def test_same_loop_without_the_do(both):
    loop, prob, f0 = both["loop"], both["prob"], both["base"]
    siso_var = prob.pes.base + SENSOR**2 * prob.noise.base
    assert (f0.three_sigma / 3) ** 2 == pytest.approx(siso_var, rel=1e-8)
    m0 = sampled_metrics(loop.P_d, loop.C_d, None, loop.delay)
    assert f0.ms_db == pytest.approx(m0.ms_db, abs=1e-3)


def test_a_single_actuator_do_is_the_same_in_both_loop_models(both):
    p, K = both["p"], both["K"]
    var, ms = _siso_var(both, K)
    f = figures_with_do(p, both["loops"], multi_do(K))[0]
    assert f.stable
    assert (f.three_sigma / 3) ** 2 == pytest.approx(var, rel=1e-8)
    assert f.ms_db == pytest.approx(ms, abs=1e-3)


def test_a_multi_actuator_do_is_the_same_in_both_loop_models(both):
    p, d = both["p"], both["d"]
    var, ms = _siso_var(both, siso_do(p, d.do))
    f = d.figures[0]
    assert (f.three_sigma / 3) ** 2 == pytest.approx(var, rel=1e-8)
    assert f.ms_db == pytest.approx(ms, abs=1e-3)


def test_the_two_optima_agree(both):
    loop, p, K, d, f0 = both["loop"], both["p"], both["K"], both["d"], both["base"]
    var_s, ms_s = _siso_var(both, K)
    f = d.figures[0]
    var_m = (f.three_sigma / 3) ** 2
    assert var_m == pytest.approx(var_s, rel=5e-3)
    assert var_m < 0.6 * (f0.three_sigma / 3) ** 2  # the DO does something
    limit = f0.ms_db + MARGIN_DB
    assert ms_s <= limit + 1e-6 and f.ms_db <= limit + 1e-6
    w = np.geomspace(2 * np.pi * 10.0, np.pi / loop.dt * 0.999, 2000)
    a = freqresp(K, w)[:, 0, 0]
    b = freqresp(siso_do(p, d.do), w)[:, 0, 0]
    rel = np.abs(a - b) / np.abs(a)
    assert np.max(rel) < 0.15 and np.median(rel) < 0.03


def test_the_conversions_invert_each_other(both):
    p, K = both["p"], both["K"]
    w = 2 * np.pi * np.array([30.0, 500.0, 2000.0, 5000.0])
    back = siso_do(p, multi_do(K))
    assert np.allclose(freqresp(back, w), freqresp(K, w), rtol=1e-9, atol=0)


def test_a_shaped_disturbance_is_refused(both):
    import dataclasses

    loop = both["loop"]
    shaped = dataclasses.replace(loop, shaping=loop.P_d)
    with pytest.raises(DesignError, match="shaped plant-input disturbance"):
        problem_from_loop(shaped)


def test_the_same_problem_from_a_toml_spec(both, tmp_path):
    """The n = 1 problem written as a multi-actuator spec (the plant as a state space in a
    JSON file, the controller and the delay inline) lifts to the same loop."""
    import json

    from dobgen.multi.multirate import lift_loop
    from dobgen.multi.spec import data_files, load, read_doc

    loop, p = both["loop"], both["p"]
    P, c = loop.plant.P, p.controllers[0]
    mats = lambda g: {k: np.asarray(getattr(g, k)).tolist() for k in "ABCD"}
    (tmp_path / "plant.json").write_text(json.dumps({"P": mats(P)}))
    amp = float(np.sqrt(12.0))
    toml = f"""
[drive]
ts = {loop.dt!r}
n_fine = 1
track_pitch = 1.0
[plant.actuators.u]
state_space = {{ file = "plant.json", key = "P" }}
[controllers.u]
A = {c.A.tolist()}
B = {c.B.tolist()}
C = {c.C.tolist()}
D = {c.D.tolist()}
[multirate]
m = 1
[multirate.filters.u]
A = [[0.0]]
B = [[1.0]]
C = [[1.0]]
D = [[0.0]]
[population]
cases = [{{ name = "nominal" }}]
[[disturbances.noise]]
name = "w"
entry = "u"
amp = {amp!r}
sections = [{{ num = [1.0], den = [1.0] }}]
[[disturbances.noise]]
name = "n"
entry = "output"
amp = {amp!r}
sections = [{{ num = [{SENSOR!r}], den = [1.0] }}]
"""
    spec = tmp_path / "one.toml"
    spec.write_text(toml)
    q = load(spec)
    assert data_files(read_doc(spec)) == ["plant.json"]
    a, b = lift_loop(q, q.cases[0]).sys, lift_loop(p, p.cases[0]).sys
    w = 2 * np.pi * np.array([20.0, 900.0, 4000.0])
    assert np.allclose(freqresp(a, w), freqresp(b, w), rtol=1e-9, atol=1e-15)


def test_a_state_space_actuator_varies_by_its_gain_only(both):
    act = both["p"].actuators[0]
    g = act.realize(1.0, 1.0, 1.05)
    assert np.allclose(g.C, 1.05 * act.plant.C)
    with pytest.raises(SpecError, match="gain factor only"):
        act.realize(1.02, 1.0, 1.0)


def test_a_spec_actuator_needs_modes_or_a_state_space(tmp_path):
    from dobgen.multi.spec import parse

    doc = {"drive": {"ts": 1e-4, "track_pitch": 1.0}, "plant": {"actuators": {"u": {}}}}
    with pytest.raises(SpecError, match="one of 'modes'"):
        parse(doc, tmp_path)
