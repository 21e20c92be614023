"""Convex (Youla) DO synthesis: the parametrization is exact, the optimum matches the issue's
independent computation, the realized DO is certified, and bad problems fail clearly."""

from dataclasses import replace

import numpy as np
import pytest

from conftest import EXAMPLES


@pytest.fixture(scope="module")
def hdd_loop():
    from dobgen.convex.youla import youla_loop
    from dobgen.loop.running import build_loop
    from dobgen.spec.parse import load_spec

    sp = load_spec(EXAMPLES / "hdd_convex.toml")
    return sp, youla_loop(build_loop(sp))


def test_youla_parameter_of_a_given_do_is_exact(hdd_discrete):
    """S with the H-inf DO equals S_0 (1 + G Q) with its Q, and Q -> C_DO returns the DO."""
    from dobgen.convex.youla import YM, N, do_from_q, q_from_do, youla_loop
    from dobgen.loop.outer import loop_gain
    from dobgen.loop.sampled import running_controller
    from dobgen.lti import siso

    s = hdd_discrete.sampled
    loop = youla_loop(hdd_discrete.loop)
    Q = q_from_do(s.K_d, loop.G)
    assert loop.spectral_radius() < 1 and Q.is_stable()
    w = 2 * np.pi * np.geomspace(1, 5300, 300)
    S1 = 1 / (1 + siso(loop_gain(s.P_d, running_controller(s.C_d, s.K_d, s.delay)), w))
    S0 = siso(loop.map(YM, N), w)
    assert np.max(np.abs(S0 * (1 + siso(loop.G, w) * siso(Q, w)) / S1 - 1)) < 1e-6
    K2 = do_from_q(Q, loop.G)
    assert np.max(np.abs(siso(K2, w) / siso(s.K_d, w) - 1)) < 1e-6


@pytest.mark.parametrize("kind", ["fir", "laguerre", "kautz"])
def test_basis_is_orthonormal(hdd_loop, kind):
    from dobgen.convex.maps import impulse
    from dobgen.convex.youla import fir_basis, kautz_basis, laguerre_basis

    _, loop = hdd_loop
    dt = loop.sys.dt
    b = {
        "fir": lambda: fir_basis(12, dt),
        "laguerre": lambda: laguerre_basis(12, 0.9, dt),
        "kautz": lambda: kautz_basis(loop, 16, 4, 2),
    }[kind]()
    h = impulse(b.functions(), rel=1e-14)
    assert np.allclose(h.T @ h, np.eye(b.size), atol=1e-9)
    if kind == "kautz":
        assert any(abs(p.imag) > 0 for p in b.poles)  # the loop's own complex poles


def _solve(sp, loop, **kw):
    from dobgen.convex.convex import bounds_from_spec, build_problem, solve

    cs = replace(sp.convex, margin_db=0.0, sensor_noise=0.0, variant_ms_delta_db=None, **kw)
    prob = build_problem(loop, cs)
    return prob, solve(prob, cs, bounds_from_spec(prob, cs))


def test_convex_optimum_matches_the_independent_computation(hdd_loop):
    """The independent computation's table (20-tap FIR Q, hdd_discrete loop): -70.8 % at Ms + 0.5
    dB, -36.7 % with the
    output noise capped at +10 % (Ms then 0.38 dB below the loop without DO), and the least
    output noise for PES <= -20.9 %."""
    from dobgen.convex.convex import db
    from dobgen.convex.youla import do_from_q
    from dobgen.loop.sampled import sampled_metrics

    sp, loop = hdd_loop
    prob, a = _solve(sp, loop, ms_delta_db=0.5, noise_cap_pct=None)
    assert a.status == "optimal" and 100 * (a.pes / prob.base.pes - 1) == pytest.approx(
        -70.8, abs=0.2
    )
    prob, b = _solve(sp, loop, ms_delta_db=0.5, noise_cap_pct=10.0)
    assert 100 * (b.pes / prob.base.pes - 1) == pytest.approx(-36.7, abs=0.2)
    assert 100 * (b.noise / prob.base.noise - 1) == pytest.approx(10.0, abs=0.01)
    # the exact C_DO(Q) in the loop that runs (independent path) gives the same figures
    K = do_from_q(prob.basis.q(b.theta), loop.G)
    m0 = sampled_metrics(loop.P_d, loop.C_d, None, loop.delay)
    m1 = sampled_metrics(loop.P_d, loop.C_d, K, loop.delay)
    assert m1.stable and m1.pes_var / m0.pes_var == pytest.approx(b.pes / prob.base.pes, rel=1e-6)
    assert m1.ms_db - m0.ms_db == pytest.approx(-0.38, abs=0.03)
    assert m1.ms_db <= float(db(prob.base.ms)) + 0.5 + 0.01
    # third row: minimum output noise subject to PES <= -20.9 %: +1.2 %, Ms -0.93 dB
    prob, c = _solve(
        sp,
        loop,
        ms_delta_db=0.5,
        noise_cap_pct=None,
        pes_cap_pct=-20.9,
        weight_pes=0.0,
        weight_noise=1.0,
    )
    assert 100 * (c.pes / prob.base.pes - 1) == pytest.approx(-20.9, abs=0.01)
    assert 100 * (c.noise / prob.base.noise - 1) == pytest.approx(1.2, abs=0.05)
    m2 = sampled_metrics(loop.P_d, loop.C_d, do_from_q(prob.basis.q(c.theta), loop.G), loop.delay)
    assert m2.ms_db - m0.ms_db == pytest.approx(-0.93, abs=0.03)


def test_enforced_do_stability_keeps_re_r_positive(hdd_loop):
    from dobgen.convex.convex import frequency_grid
    from dobgen.lti import siso

    sp, loop = hdd_loop
    prob, s = _solve(sp, loop, ms_delta_db=0.5, noise_cap_pct=None, do_stability="enforce")
    w = frequency_grid(loop.P_d, 3000)
    R = 1 + siso(loop.G, w) * siso(prob.basis.q(s.theta), w)
    assert np.min(R.real) > 0.0
    assert s.pes > 0


def test_infeasible_problem_names_the_bound_and_the_smallest_allowance(hdd_loop):
    from dobgen.convex.convex import Bounds, build_problem, solve, synthesize_convex
    from dobgen.errors import DesignError

    sp, loop = hdd_loop
    cs = replace(sp.convex, margin_db=0.0, variant_ms_delta_db=None, noise_cap_pct=None)
    # |S| <= 0.1 dB everywhere: no DO in the basis reaches it
    with pytest.raises(DesignError, match="Ms bound binds") as e:
        synthesize_convex(loop, replace(cs, ms_max_db=0.1, ms_delta_db=None))
    extra = float(str(e.value).split("allowance is ")[1].split(" dB")[0])
    assert 0.2 < extra < 6
    prob = build_problem(loop, cs)
    assert solve(prob, cs, Bounds(ms=10 ** ((0.1 + extra + 0.01) / 20))).theta is not None
    assert solve(prob, cs, Bounds(ms=10 ** ((0.1 + extra - 0.05) / 20))).theta is None


def test_an_optimum_that_needs_an_unstable_do_is_refused():
    """OIS with the output noise unconstrained: the optimal Q gives a DO with a pole outside the
    unit circle, which could not run switched off; the error says so and names the remedy."""
    from dobgen.convex.synthesis import synthesize_convex
    from dobgen.errors import DesignError
    from dobgen.loop.running import build_loop
    from dobgen.spec.parse import load_spec

    sp = load_spec(EXAMPLES / "ois.toml")
    loop = build_loop(sp)
    with pytest.raises(
        DesignError, match=r"needs an unstable DO \(pole at \|z\| = 1\.\d+.*do_stability"
    ):
        synthesize_convex(
            loop, replace(sp.convex, grid_points=400), (), loop.shaping, time_domain=False
        )


@pytest.fixture(scope="module")
def hdd_convex_design(hdd_convex):
    return hdd_convex  # conftest's session design (shared with the SIL test)


def test_hdd_convex_design_meets_the_issue_targets(hdd_convex_design):
    d = hdd_convex_design
    r, c = d.convex, d.convex.certificate
    assert c["all_met"] and c["do_stable"] and c["closed_loop_stable"]
    assert c["check_grid_points"] >= 10 * d.spec.convex.grid_points
    assert all(v <= 0.01 for v in c["violations_db"].values())
    assert d.sampled.pes_improvement_pct >= 35.0  # cap +10 %: PES <= -35 %
    assert c["noise_change_pct"] <= 10.0 + 1e-6
    assert d.sampled.with_do.ms_db <= d.sampled.without.ms_db + 0.01  # Ms <= baseline
    assert r.order <= 10 and r.order < r.K_full.n
    assert len(c["variants"]) == 4
    for v, m0 in zip(c["variants"], r.baseline["variant_ms_db"]):
        assert v["stable"] and v["ms_db"] <= m0 + 0.5 + 0.01
    # the reduction kept the certified figures of the full order
    acc = [s for s in r.reduction if s["accepted"]]
    assert len(acc) == 1 and acc[0]["ms_loss_db"] <= 0.05 and acc[0]["pes_loss_pct"] <= 1.0
    assert abs(c["time_vs_frequency_error_pct"]) < 1.0
    assert d.certificate.closed_loop_stable


def test_convex_design_goes_through_design_json_and_codegen(hdd_convex_design, tmp_path):
    from dobgen.codegen.generate import generate
    from dobgen.lti import StateSpace, siso
    from dobgen.pipeline.design_json import load_design_json, write_json
    from dobgen.report.design import render_report

    d = hdd_convex_design
    p = tmp_path / "design.json"
    write_json(d, p)
    data = load_design_json(p)
    K = StateSpace.from_dict(data["systems"]["C_DO_d"])
    w = 2 * np.pi * np.array([10.0, 300.0, 3000.0])
    assert np.allclose(siso(K, w), siso(d.sampled.K_d, w))
    assert data["convex"]["order"] == d.convex.order == K.n
    g = generate(p, "float32", tmp_path / "c")
    assert g.figures["order_DO"] == d.convex.order
    assert g.figures["sampled_float64"]["pes_improvement_pct"] == pytest.approx(
        d.sampled.pes_improvement_pct, abs=0.05
    )
    text = render_report(d)
    assert "From Q to C_DO" in text and "Limit of performance" in text


def test_limit_of_performance_of_the_hinf_design(hdd_discrete):
    from dobgen.convex.convex import limit_of_performance

    lp = limit_of_performance(hdd_discrete.sampled, hdd_discrete.spec)
    assert lp["status"] == "optimal"
    # the shipped DO is a candidate: the optimum is at least as good
    assert lp["optimum_pes_change_pct"] <= lp["shipped_pes_change_pct"] + 1e-6
    assert 0 < lp["fraction_pct"] <= 100 + 1e-6
    assert lp["shipped_pes_change_pct"] == pytest.approx(-hdd_discrete.sampled.pes_improvement_pct)


def test_tradeoff_command(tmp_path):
    """`dobgen tradeoff` prints and writes both curves; PES falls as either allowance grows."""
    from click.testing import CliRunner

    from dobgen.cli import main

    src = (EXAMPLES / "hdd_convex.toml").read_text()
    spec = tmp_path / "t.toml"
    # the nominal loop only, on a coarser grid: quicker
    spec.write_text(
        src.split("[population]")[0].replace(
            "n_params = 20\n", "n_params = 20\ngrid_points = 400\n"
        )
    )
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["tradeoff", str(spec), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "PES vs Ms allowance" in r.output and "PES vs output-noise cap" in r.output
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "tradeoff.json",
        "tradeoff.md",
        "tradeoff.png",
    ]
    import json

    t = json.loads((out / "tradeoff.json").read_text())
    free = [p["pes_change_pct"] for p in t["vs_ms"] if p["noise_cap_pct"] is None]
    assert free == sorted(free, reverse=True) and free[0] > free[-1]
    capped = [p for p in t["vs_noise"] if p["noise_cap_pct"] is not None]
    pes = [p["pes_change_pct"] for p in capped]
    assert pes == sorted(pes, reverse=True)
    assert all(p["noise_change_pct"] <= p["noise_cap_pct"] + 1e-3 for p in capped)


@pytest.mark.parametrize(
    "extra, match",
    [
        ("[convex]\nbogus = 1\n", "convex.bogus"),
        ("[convex]\nms_max_db = 6.0\nms_delta_db = 0.0\n", "convex.ms_max_db"),
        ('[convex]\nbasis = "wavelet"\n', "convex.basis"),
        ("[convex]\nweight_pes = 0.0\n", "objective is empty"),
        ("[convex]\nuncertainty_corner_hz = 100.0\n", "uncertainty_corner"),
    ],
)
def test_convex_spec_errors(extra, match):
    import tomllib

    from dobgen.errors import SpecError
    from dobgen.spec.parse import parse_spec

    src = (EXAMPLES / "hdd_convex.toml").read_text()
    head = src.split("[convex]")[0] + src[src.index("[population]") :]
    data = tomllib.loads(head + extra)
    with pytest.raises(SpecError, match=match):
        parse_spec(data)


def test_convex_needs_the_discrete_domain():
    import tomllib

    from dobgen.errors import SpecError
    from dobgen.spec.parse import parse_spec

    data = tomllib.loads((EXAMPLES / "hdd_convex.toml").read_text())
    data["synthesis"]["domain"] = "continuous"
    with pytest.raises(SpecError, match="synthesis.method"):
        parse_spec(data)


def test_every_bound_holds_on_the_exact_loop_and_binds(hdd_loop):
    """|T|, |K S|, low-frequency rejection, the robust-Ms condition and the variance of u: each one,
    imposed alone with the +10 % noise cap, holds for the exact C_DO(Q) in the loop that runs (on a
    12000-point grid; variances by impulse-response energy) and costs PES."""
    from dobgen.convex.convex import (
        bounds_from_spec,
        build_problem,
        do_figures,
        frequency_grid,
        solve,
    )
    from dobgen.convex.youla import do_from_q
    from dobgen.spec.parse import RejectionSpec

    sp, loop = hdd_loop
    cs = replace(sp.convex, margin_db=0.0, variant_ms_delta_db=None, sensor_noise=0.0)
    prob = build_problem(loop, cs)
    free = solve(prob, cs, bounds_from_spec(prob, cs)).pes
    w = frequency_grid(loop.P_d, 12000)
    for kw in (
        dict(mt_max_db=1.0),
        dict(effort_delta_db=0.0),
        dict(rejection=(RejectionSpec(2 * np.pi * 10, -8.0),)),
        dict(uncertainty=0.2),
        dict(effort_var_cap_pct=0.0),
        dict(uncertainty=0.05, uncertainty_hf=1.0, uncertainty_corner_rad_s=2 * np.pi * 1000),
    ):
        c = replace(cs, **kw)
        b = bounds_from_spec(prob, c)
        s = solve(prob, c, b)
        assert s.status == "optimal", kw
        assert s.pes > free * (1 + 1e-3), kw  # the bound binds
        K = do_from_q(prob.basis.q(s.theta), loop.G)
        f = do_figures(loop.P_d, loop.C_d, K, loop.delay, None, b, w, exact=False)
        assert f["stable"] and max(f["violations_db"].values()) <= 0.01, (kw, f["violations_db"])
        key = {
            "mt_max_db": "mt",
            "effort_delta_db": "effort",
            "rejection": "rejection",
            "uncertainty": "ms",
            "effort_var_cap_pct": "effort_var_cap",
        }
        assert {key[next(iter(kw))], "noise_cap"} <= set(f["violations_db"]), (
            kw
        )  # the bound was checked


def test_uncertainty_fitted_from_the_population_guarantees_ms_on_every_member(hdd_loop):
    """|delta(w)| = max_i |P_i / P - 1|: the robust condition |S| + Ms |delta| |T| <= Ms then
    bounds |S_i| <= Ms on every member (checked exactly, not through the affine maps)."""
    from dobgen.convex.convex import bounds_from_spec, build_problem, db, solve, spec_variants
    from dobgen.convex.youla import do_from_q
    from dobgen.loop.sampled import sampled_metrics

    sp, loop = hdd_loop
    vs, _ = spec_variants(sp)
    cs = replace(
        sp.convex, margin_db=0.0, uncertainty_from_population=True, variant_ms_delta_db=None
    )
    prob = build_problem(loop, cs, vs)
    assert prob.delta_w is not None and np.max(prob.delta_w[1]) > 0.1
    b = bounds_from_spec(prob, cs)
    s = solve(prob, cs, b)
    K = do_from_q(prob.basis.q(s.theta), loop.G)
    for P in vs:
        m = sampled_metrics(P, loop.C_d, K, loop.delay)
        assert m.stable and m.ms_db <= float(db(b.ms)) + 0.01


def test_narrowband_term_reduces_the_peak_frequency_response():
    """With the weight's 480 Hz peak as a narrowband disturbance in the objective, |y / w| at
    480 Hz drops well below the broadband optimum's."""
    from dobgen.convex.convex import bounds_from_spec, build_problem, solve
    from dobgen.convex.youla import youla_loop
    from dobgen.loop.running import build_loop
    from dobgen.spec.parse import load_spec

    sp = load_spec(EXAMPLES / "hdd_peak.toml")
    loop = youla_loop(build_loop(sp))
    wk = sp.weight.peaks[0].w_rad_s
    out = []
    for nbw in (0.0, 5.0):
        cs = replace(sp.convex, margin_db=0.0, noise_cap_pct=10.0, narrowband_weight=nbw)
        prob = build_problem(loop, cs, peaks_w=(wk,))
        s = solve(prob, cs, bounds_from_spec(prob, cs))
        fm = prob.narrow[0][1]
        out.append(abs(fm.value(s.theta)[0]) / abs(fm.a[0]))
    assert out[1] < 0.5 * out[0]


@pytest.mark.parametrize("delay", [0, 1])
def test_every_closed_loop_map_is_affine_in_q(delay):
    """For an arbitrary stable Q (random FIR), K = Q (1 + G Q)^-1 in the loop that runs gives
    S = S_0 (1 + G Q), y/w = T_yw (1 + G Q) and a stable loop, with and without the delay."""
    import tomllib

    from dobgen.convex.youla import YM, N, W, Y, do_from_q, fir_basis, youla_loop
    from dobgen.loop.analysis import disturbance_loop
    from dobgen.loop.outer import loop_gain
    from dobgen.loop.running import build_loop
    from dobgen.loop.sampled import running_controller
    from dobgen.lti import siso
    from dobgen.spec.parse import parse_spec

    data = tomllib.loads((EXAMPLES / "hdd_convex.toml").read_text())
    data["implementation"]["delay_samples"] = delay
    data.pop("population")
    loop = youla_loop(build_loop(parse_spec(data)))
    P_d, C_d, d = loop.P_d, loop.C_d, loop.delay
    G = loop.G
    rng = np.random.default_rng(3)
    Q = fir_basis(8, P_d.dt).q(
        rng.normal(size=8) * 0.3 / abs(siso(G, np.array([2 * np.pi * 100.0]))[0])
    )
    K = do_from_q(Q, G)
    Cu = running_controller(C_d, K, d)
    assert disturbance_loop(P_d, Cu).is_stable()
    w = 2 * np.pi * np.geomspace(1, 5300, 200)
    R = 1 + siso(G, w) * siso(Q, w)
    S = 1 / (1 + siso(loop_gain(P_d, Cu), w))
    assert np.max(np.abs(siso(loop.map(YM, N), w) * R / S - 1)) < 1e-8
    Tyw = siso(disturbance_loop(P_d, Cu), w)
    assert np.max(np.abs(siso(loop.map(Y, W), w) * R / Tyw - 1)) < 1e-8


def _ball_problem(a, order):
    """minimize ||x - a||^2 subject to ||x|| <= 1 and |x_i| <= 2 (each), the constraints in the
    given order: the optimum is a / ||a|| for ||a|| > 1 (projection on the unit ball)."""
    import cvxpy as cp

    x = cp.Variable(a.size)
    cons = [cp.norm(x) <= 1] + [cp.abs(x[i]) <= 2 for i in range(a.size)]
    cons = [cons[i] for i in order]
    return cp.Problem(cp.Minimize(cp.sum_squares(x - a)), cons), x


def test_central_point_is_the_optimum_and_does_not_depend_on_how_the_problem_is_written():
    from dobgen.convex.central import central_point

    a = np.array([3.0, -1.0, 0.5, 2.0])
    opt = a / np.linalg.norm(a)
    points = []
    for seed in range(3):
        order = np.random.default_rng(seed).permutation(a.size + 1)
        pr, x = _ball_problem(a, order)
        r = central_point(pr, x)
        assert r.converged
        # within the barrier's duality gap of the optimum: f - f* <= nu mu (here ~1e-6 f*)
        assert np.linalg.norm(r.x - opt) < 1e-5, (r.x, opt)
        points.append(r.x)
    # the same point however the constraints are ordered (the solver's own answer moves)
    assert max(np.max(np.abs(p - points[0])) for p in points) < 1e-12


def test_the_convex_problem_size_is_refused_before_work_above_its_limit(tmp_path):
    from dobgen.convex.size import MAX_COEFFICIENTS, check_size, problem_size
    from dobgen.errors import SpecError
    from dobgen.spec.parse import load_spec

    text = (EXAMPLES / "hdd_population.toml").read_text()
    shipped = load_spec(EXAMPLES / "hdd_population.toml")
    n, grid, members, coef = problem_size(shipped)
    # 20 FIR taps, the default 1200-point grid, 32 corners + 16 samples (1000 samples: 1032)
    assert (n, grid, members) == (20, 1200, 48) and coef == 20 * 1200 * (1 + 48 / 3)
    check_size(shipped)  # the largest example passes, 10x under the limit
    assert coef * 9 < MAX_COEFFICIENTS
    p = tmp_path / "big.toml"
    p.write_text(
        text.replace("n_params = 20", "n_params = 200").replace("samples = 16", "samples = 1000")
    )
    with pytest.raises(SpecError, match=r"size .*n_params 200 .* 1032 population members"):
        check_size(load_spec(p))


def test_noise_and_effort_variances_of_an_unstable_do_are_the_closed_loop_ones(hdd_loop):
    """An optimum whose DO is unstable (the loop stays stable): do_figures' output-noise and
    effort variances equal the affine maps' exact H2 values (no open-loop copy of the DO)."""
    from dobgen.convex.maps import frequency_grid
    from dobgen.convex.problem import Bounds
    from dobgen.convex.realize import do_figures
    from dobgen.convex.youla import do_from_q

    sp, loop = hdd_loop
    prob, s = _solve(sp, loop, ms_delta_db=1.0, noise_cap_pct=None)
    K = do_from_q(prob.basis.q(s.theta), loop.G)
    assert np.max(np.abs(K.poles())) > 1.0  # the case this is about
    b = Bounds(ms=10.0, effort_var=1e30)
    f = do_figures(loop.P_d, loop.C_d, K, loop.delay, prob.shaping, b,
                   frequency_grid(loop.P_d, 200), exact=False)  # fmt: skip
    assert f["stable"]
    assert f["noise_var"] == pytest.approx(prob.noise.value(s.theta), rel=1e-7)
    assert f["pes_var"] == pytest.approx(prob.pes.value(s.theta), rel=1e-7)
    assert f["u_var"] == pytest.approx(prob.u_var.value(s.theta), rel=1e-7)
