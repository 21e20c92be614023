"""Figures that are right on plants nobody tuned for, and a
certificate that cannot say yes when a check failed.  Specs in tests/specs/."""

from pathlib import Path

import numpy as np
import pytest

from dobgen.lti import StateSpace, c2d, hinf_norm, hinf_norm_grid, siso, tf2ss
from dobgen.report.certificate import report_lines
from dobgen.spec.parse import PeakSpec, WeightSpec, load_spec

SPECS = Path(__file__).resolve().parent / "specs"


def _design(name):
    from dobgen.pipeline.design import design

    return design(load_spec(SPECS / f"{name}.toml"))


@pytest.fixture(scope="module")
def rhp():
    return _design("rhp_stage_discrete")


@pytest.fixture(scope="module")
def light():
    return _design("hdd_light")


@pytest.fixture(scope="module")
def galvo():
    return _design("galvo_discrete")


@pytest.fixture(scope="module")
def perturbed():
    return _design("hdd_perturbed")


def _direct(g: StateSpace, w: np.ndarray) -> np.ndarray:
    """Frequency response by a plain dense solve per frequency (no Hessenberg, no balancing):
    the independent evaluation the tests compare against."""
    s = np.exp(1j * w * g.dt) if g.dt else 1j * w
    if g.n == 0:
        return np.full(len(w), g.D[0, 0], complex)
    M = s[:, None, None] * np.eye(g.n)[None] - g.A[None]
    X = np.linalg.solve(M, np.broadcast_to(g.B.astype(complex), (len(w),) + g.B.shape))
    return (g.C[None] @ X)[:, 0, 0] + g.D[0, 0]


def _dense_ms_db(L_fn, w_hi, centres_hz) -> float:
    """Peak of 1 / |1 + L| on a 40 000-point log grid plus 1e-6-spaced grids around the given
    frequencies (independent of the library's peak finder)."""
    w = np.concatenate(
        [np.geomspace(2 * np.pi * 0.1, w_hi, 40000)]
        + [2 * np.pi * f * (1 + np.linspace(-2e-3, 2e-3, 4001)) for f in centres_hz]
    )
    w = w[w <= w_hi]
    return float(20 * np.log10(np.max(1 / np.abs(1 + L_fn(w)))))


# ---------------------------------------------------------------------------
# H-inf norm: a method that cannot miss a narrow peak


def test_hinf_norm_finds_a_zeta_1e4_peak_and_matches_slycot():
    import control

    z, w0 = 1e-4, 2 * np.pi * 3000
    g = tf2ss([w0 * w0], [1, 2 * z * w0, w0 * w0])
    exact = 1 / (2 * z * np.sqrt(1 - z * z))
    val, wp = hinf_norm(g)
    assert val == pytest.approx(exact, rel=1e-8)
    assert wp == pytest.approx(w0 * np.sqrt(1 - 2 * z * z), rel=1e-6)
    # a plain 4000-point log sweep misses it by far: the test can fail
    ws = np.geomspace(1.0, 1e6, 4000)
    assert np.max(np.abs(siso(g, ws))) < 0.5 * exact
    gd = c2d(g, 40000.0)
    ref = control.norm(control.ss(gd.A, gd.B, gd.C, gd.D, gd.dt), p="inf")
    assert hinf_norm(gd)[0] == pytest.approx(ref, rel=1e-6)
    assert hinf_norm_grid(gd)[0] == pytest.approx(ref, rel=1e-6)


def test_lightly_damped_mode_ms_with_and_without_do_against_dense_computation(light):
    """zeta = 0.001 mode at 2.2 kHz: Ms of the continuous and the sampled loop, with and without
    the DO, equals an independent 200k-point computation refined around the peak."""
    d = light
    P, C, K = d.plant.P, d.outer.C, d.synthesis.K
    for fig, Kx in ((d.without.figures, None), (d.with_do.figures, K)):

        def Lc(w, Kx=Kx):
            return -_direct(P, w) * (_direct(C, w) - (_direct(Kx, w) if Kx is not None else 0))

        ref = _dense_ms_db(Lc, 2 * np.pi * 1e5, [fig.ms_hz, 2200.0])
        assert fig.ms_check["verdict"] == "yes"
        assert fig.ms_db == pytest.approx(ref, abs=0.01)
    s = d.sampled
    fs = d.spec.sample_rate_hz
    for m, Kx in ((s.without, None), (s.with_do, s.K_d)):

        def Ld(w, Kx=Kx):
            return -_direct(s.loop.P_d, w) * (
                _direct(s.loop.C_d, w) - (_direct(Kx, w) if Kx is not None else 0)
            )

        ref = _dense_ms_db(Ld, np.pi * fs * (1 - 1e-9), [m.ms_hz, 2200.0])
        assert m.ms_db == pytest.approx(ref, abs=0.01)
    # the peak sits on the lightly damped mode
    assert abs(d.with_do.figures.ms_hz - 2200.0) < 100.0


# ---------------------------------------------------------------------------
# right-half-plane zero, discrete design: the sign of the Ms change


def test_rhp_zero_discrete_ms_change_against_independent_factors(rhp):
    d = rhp
    s = d.sampled
    fs = d.spec.sample_rate_hz
    refs = []
    for m, Kx in ((s.without, None), (s.with_do, s.K_d)):

        def Ld(w, Kx=Kx):
            return (
                -_direct(s.loop.P_d, w)
                * (_direct(s.loop.C_d, w) - (_direct(Kx, w) if Kx is not None else 0))
                * np.exp(-1j * w / fs * s.loop.delay)
            )

        refs.append(_dense_ms_db(Ld, np.pi * fs * (1 - 1e-9), [m.ms_hz]))
        assert m.ms_check["verdict"] == "yes"
    assert s.without.ms_db == pytest.approx(refs[0], abs=0.01)
    assert s.with_do.ms_db == pytest.approx(refs[1], abs=0.01)
    inc = d.sampled.as_dict()["ms_increase_db"]
    assert inc == pytest.approx(refs[1] - refs[0], abs=0.02)
    assert inc > 0  # the DO raises Ms here; the old report said it lowered it
    # the DO's realization is minimal balanced and its conditioning is recorded
    k = d.certificate.conditioning
    assert k["realization"].startswith("minimal balanced") and k["cond_I_minus_XY"] < 1e8
    # a stage is "optimal" exactly when its point meets its constraints to ACCEPT_RESIDUAL
    # (whatever the solver's stopping test said), and the verdict follows the words
    from dobgen.hinf.lmi import ACCEPT_RESIDUAL
    from dobgen.report.design import render_report

    stages = d.certificate.lmi_stages
    for st in stages:
        if st["status"].startswith("failed") or "rejected" in st["status"]:
            continue
        ok = st["max_constraint_violation"] <= ACCEPT_RESIDUAL
        assert st["status"].startswith("optimal") == ok, st
    used = [
        st
        for st in stages
        if not st["stage"].startswith("stage 2 attempt") and "rejected" not in st["status"]
    ]
    every = all(st["status"] == "optimal" for st in used)  # the rule of _solver_checks
    want = "yes" if every else "not established"
    assert d.certificate.verdict("LMI solver status") == want
    table = render_report(d)
    assert ("| LMI solver status optimal at every stage | **NOT ESTABLISHED** |" in table) == (
        want != "yes"
    )


# ---------------------------------------------------------------------------
# large-gain galvanometer: discrete synthesis works and its certificate is sound


def test_galvanometer_discrete_synthesis_and_certificate(galvo):
    d = galvo
    c = d.certificate
    assert d.G.dt and c.closed_loop_stable
    assert c.spectral_radius == pytest.approx(max(abs(complex(*p)) for p in c.closed_loop_poles))
    assert (
        0.999 < c.spectral_radius < 1.0
    )  # slow stable poles (integrator closed by the outer loop)
    assert c.brl_verdict == "yes" and abs(c.gamma_brl - c.hinf_norm) <= 0.01 * c.hinf_norm
    assert c.hinf_norm <= c.gamma * (1 + 1e-6)
    # ||T_zw|| against the block diagram evaluated factor by factor (plain dense solves)
    s = d.loop
    fs = d.spec.sample_rate_hz
    w = 2 * np.pi * np.concatenate([np.geomspace(1.0, fs / 2 * 0.999, 3000), [c.hinf_peak_hz]])
    z1 = np.exp(-1j * w / fs)
    P, C, K = _direct(s.P_d, w), _direct(s.C_d, w), _direct(d.synthesis.K, w)
    from dobgen.hinf.weights import discrete_weight

    Wd = _direct(discrete_weight(d.spec.weight, fs), w)
    ref = np.abs(Wd * (1 - z1 * K * P / (1 - z1 * P * (C - K))))
    assert np.max(ref) <= c.hinf_norm * (1 + 1e-6)
    assert np.max(ref) == pytest.approx(c.hinf_norm, rel=1e-4)
    assert {"cond_I_minus_XY", "cond_X", "cond_Y"} <= set(c.conditioning)
    assert all(
        {"status", "max_constraint_violation", "iterations"} <= set(st) for st in c.lmi_stages
    )
    assert c.controller_max_pole_radius < 1.0 and c.controller_pole_angle_hz <= fs / 2


def test_perturbed_hdd_continuous_is_not_rejected(perturbed):
    c = perturbed.certificate
    assert c.hinf_norm <= c.gamma * (1 + 1e-6)
    assert c.brl_verdict == "yes" and c.gamma_brl == pytest.approx(c.hinf_norm, rel=1e-3)
    assert c.spectral_radius is None and c.spectral_abscissa < 0


def test_brl_that_cannot_complete_is_not_established(hdd_discrete, monkeypatch):
    from dobgen.hinf import certificate as cert

    monkeypatch.setattr(
        cert, "_brl_feasible", lambda h, g, solver: (None, None, "solver error: forced")
    )
    c = cert.certify(hdd_discrete.G, hdd_discrete.synthesis, 1e-4)
    assert c.gamma_brl is None and c.brl_verdict == "not established" and not c.gamma_agrees
    d = c.as_dict()
    v = {x["check"].split(" (")[0]: x["verdict"] for x in d["verdicts"]}
    assert (
        v["bounded-real-lemma LMI bound of the returned DO vs recomputed norm"] == "not established"
    )
    lines = "\n".join(report_lines(c, hdd_discrete.synthesis, True))
    assert "verified bounded-real-lemma bound: not established" in lines
    assert "yes" not in [
        x["verdict"] for x in d["verdicts"] if x["check"].startswith("bounded-real")
    ]


def test_brl_rejects_an_unverified_solver_point():
    """A P returned by the solver counts only if numpy confirms the LMI."""
    from dobgen.hinf.certificate import _brl_form, _verified

    g = tf2ss([1.0], [1.0, 0.2, 1.0])
    h, _ = _brl_form(g)
    assert _verified(h, -np.eye(h.n), 10.0) is None  # P not positive definite
    assert _verified(h, 1e-12 * np.eye(h.n), 1e-3) is None  # level below the norm: LMI not negative


# ---------------------------------------------------------------------------
# narrowband weights and labels


def test_peak_section_discretized_at_its_own_frequency():
    from dobgen.hinf.weights import build_weight, discrete_weight

    fs = 10680.0
    ws = WeightSpec(0.0, -14.0, 2 * np.pi * 100, 1, (PeakSpec(2 * np.pi * 480, 0.05, -20.0),))
    w = np.array([2 * np.pi * 480])
    peak_only = discrete_weight(WeightSpec(0.0, -1e-9, 2 * np.pi * 100, 1, ws.peaks), fs)
    assert 20 * np.log10(1 / abs(siso(peak_only, w)[0])) == pytest.approx(-20.0, abs=0.01)
    whole = c2d(
        build_weight(WeightSpec(0.0, -1e-9, 2 * np.pi * 100, 1, ws.peaks)),
        fs,
        "tustin",
        prewarp_rad_s=2 * np.pi * 100,
    )
    assert (
        20 * np.log10(1 / abs(siso(whole, w)[0])) > -19.0
    )  # the old single prewarp misses the depth


def test_hdd_peak_narrowband_met_at_480_hz(hdd_peak):
    nb = hdd_peak.sampled.narrowband[0]
    assert nb["met"] and nb["s_ratio_db"] <= nb["target_db"] + 0.05
    assert nb["s_ratio_db"] < -19.5


def test_labels_of_the_loop_that_runs(hdd_design, hdd_discrete):
    from dobgen.loop.sampled import sensitivity_ratio_db

    s = hdd_discrete.sampled.loop
    r = sensitivity_ratio_db(
        s.P_d, s.C_d, hdd_discrete.sampled.K_d, s.delay, (1.0, 5339.0, 5340.0, 6000.0)
    )
    assert list(r) == ["1", "5339"]  # at and above Nyquist (5340 Hz) dropped
    c = hdd_discrete.certificate
    assert c.spectral_radius is not None and c.controller_pole_angle_hz is not None
    assert hdd_design.certificate.spectral_radius is None
    # outer-loop targets met on the continuous loop are checked on the loop that runs
    ot = hdd_design.sampled.checks["outer_targets"]
    assert ot["verdict"] == "not met" and ot["sampled"]["gm_db"] < ot["targets"]["gm_db"] - 1
    assert any("outer-loop targets" in w for w in hdd_design.sampled.warnings)
    m = hdd_design.metrics()
    assert (
        m["with"]["pes_var"] == hdd_discrete.sampled.with_do.pes_var
        or m["with"]["pes_var"] == hdd_design.sampled.with_do.pes_var
    )
    assert m["continuous"]["pes_improvement_pct"] == pytest.approx(
        hdd_design.continuous_pes_improvement_pct
    )


def test_figure_whose_two_ways_disagree_is_not_printed():
    from dobgen.loop.sampled import SampledMetrics, pes_two_ways
    from dobgen.report.design import _f

    m = SampledMetrics(True, 0.9, 1.0, 6.0, 40.0, 1.0, 5.0, 0.0, 1.0, 1.0)
    chk = pes_two_ways(m, m, {"var_without": 1.0, "var_with": 1.05})
    assert chk["verdict"] == "not established"
    assert _f("{:.4e}", float("nan")) == "not established"


def test_outer_loop_form_is_named_by_what_runs(hdd_discrete):
    from dobgen.loop.outer import discrete_outer_loop
    from dobgen.loop.sampled import running_outer_form

    d = hdd_discrete
    fs, Pn = d.spec.sample_rate_hz, d.plant.Pn
    pred = discrete_outer_loop(d.outer, Pn, fs, "prediction", 1)
    # a "current" controller that is the prediction estimator is labelled as such
    f = running_outer_form("current", d.outer, Pn, fs, 1, pred)
    assert f["running"] == "prediction" and "prediction estimator" in f["detail"]
    # the HDD's delayed current estimator differs from the prediction one: the label stays
    assert running_outer_form("current", d.outer, Pn, fs, 1, d.loop.C_d)["running"] == "current"
    assert running_outer_form("current", d.outer, Pn, fs, 0, pred)["running"] == "current"


def test_ms_limit_relative_to_the_exact_baseline():
    import tomllib

    from dobgen.errors import SpecError
    from dobgen.spec.parse import parse_spec

    root = Path(__file__).resolve().parents[1]
    data = tomllib.loads((root / "examples" / "hdd_mslimit.toml").read_text())
    sp = parse_spec(data)
    assert (
        sp.synthesis.sensitivity_limit_over_baseline_db == 0.5
        and sp.synthesis.sensitivity_limit_db is None
    )
    data["synthesis"]["sensitivity_limit_db"] = 6.48
    with pytest.raises(SpecError, match="not both"):
        parse_spec(data)


def test_ill_conditioned_do_realization_is_made_minimal_and_balanced():
    """A DO realization with a nearly cancelled pole/zero pair in badly scaled coordinates (the
    RHP-stage report evaluated its loop through a realization of condition number 1.8e21):
    well_conditioned keeps the transfer function and drops the state."""
    from dobgen.balance import well_conditioned
    from dobgen.hinf.lmi import minimal_plant
    from dobgen.lti import parallel, similarity

    dt = 1e-4
    g = StateSpace(
        np.array([[0.9, 0.1], [0.0, 0.5]]),
        np.array([[1.0], [1.0]]),
        np.array([[1.0, 0.3]]),
        np.array([[0.2]]),
        dt,
    )
    extra = StateSpace(
        np.array([[0.7]]), np.array([[1e-9]]), np.array([[1e-9]]), np.zeros((1, 1)), dt
    )
    K = similarity(parallel(g, extra), np.diag([1e8, 1.0, 1e-8]))  # cond 1e16 coordinates
    Kw, info = well_conditioned(K)
    assert Kw.n == 2 and info["states_removed"] == 1
    w = 2 * np.pi * np.array([1.0, 100.0, 1000.0, 4000.0])
    assert np.allclose(_direct(Kw, w), _direct(g, w), rtol=1e-9)
    # the generalized plant is reduced the same way before the LMIs (hdd_discrete: 12 -> 10 states)
    from dobgen.hinf.problem import generalized_plant_of, weights
    from dobgen.loop.running import build_loop

    sp = load_spec(Path(__file__).resolve().parents[1] / "examples" / "hdd_discrete.toml")
    G = generalized_plant_of(build_loop(sp), "discrete", *weights(sp))
    Gm = minimal_plant(G)
    assert Gm.n < G.n
    wz = 2 * np.pi * np.array([3.0, 300.0, 3000.0])
    assert np.allclose(
        _direct(StateSpace(Gm.A, Gm.B1, Gm.C1, Gm.D11, Gm.dt), wz),
        _direct(StateSpace(G.A, G.B1, G.C1, G.D11, G.dt), wz),
        rtol=1e-8,
    )
