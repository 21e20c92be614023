"""Discrete-time DO: the loop that runs (issue: a DO that survives implementation)."""

import numpy as np
import pytest

from dobgen.errors import DesignError
from dobgen.hinf.genplant import close_loop
from dobgen.loop.baselines import conventional_do
from dobgen.loop.outer import discrete_outer_loop
from dobgen.loop.sampled import sampled_metrics
from dobgen.lti import StateSpace, c2d_bilinear, d2c_bilinear, freqresp, hinf_norm, siso


def test_current_estimator_sampled_margins_match_independent_check(hdd_design):
    """Continuous 12.4 dB / 52.6 deg become about 10.2 dB / 49.6 deg / Ms 4.1 dB (no delay)."""
    d = hdd_design
    C_d = discrete_outer_loop(d.outer, d.plant.Pn, d.spec.sample_rate_hz, "current", 0)
    m = sampled_metrics(d.sampled.P_d, C_d, None, 0)
    assert abs(m.gm_db - 10.2) < 0.1
    assert abs(m.pm_deg - 49.6) < 0.2
    assert abs(m.ms_db - 4.1) < 0.05


def test_delayed_generalized_plant_against_block_diagram(hdd_discrete):
    d = hdd_discrete
    rng = np.random.default_rng(0)
    K = StateSpace(
        np.diag([0.5, 0.3, -0.2]),
        rng.standard_normal((3, 1)),
        rng.standard_normal((1, 3)),
        np.array([[0.2]]),
        d.G.dt,
    )
    T = close_loop(d.G, K)
    w = 2 * np.pi * np.array([2.0, 80.0, 700.0, 3000.0])
    z1 = np.exp(-1j * w / d.spec.sample_rate_hz)  # z^-1
    P, C, Kw = siso(d.sampled.P_d, w), siso(d.sampled.C_d, w), siso(K, w)
    Wd = siso(c2d_weight(d), w)
    y_over_w = P / (1 - z1 * P * (C - Kw))
    ref = Wd * (1 - z1 * Kw * y_over_w)
    assert np.allclose(freqresp(T, w)[:, 0, 0], ref, rtol=1e-6)


def c2d_weight(d):
    from dobgen.lti import c2d

    return c2d(d.W, d.spec.sample_rate_hz, "tustin", prewarp_rad_s=d.spec.weight.bandwidth_rad_s)


def test_discrete_design_certificate_and_sampled_truth(hdd_discrete):
    d = hdd_discrete
    c = d.certificate
    assert d.G.dt > 0 and d.sampled.delay == 1
    assert c.closed_loop_stable and c.gamma_agrees
    assert max(abs(complex(*p)) for p in c.closed_loop_poles) < 1.0
    s = d.sampled.as_dict()
    assert s["with"]["stable"]
    assert s["pes_improvement_pct"] > 15.0  # the discrete DO helps the loop that runs
    assert abs(s["time_vs_frequency_ratio_error_pct"]) < 1.0
    assert s["time_domain"]["samples"] >= 2**17
    # |S_with/S_without| follows 1/W at low frequency (bound gamma/|W|)
    assert s["s_ratio_db"]["1"] < -12.0


def test_continuous_do_does_not_survive_zoh_but_discrete_does(hdd_discrete):
    from dobgen.pipeline.design import compare_baselines

    rows = {r["label"]: r for r in compare_baselines(hdd_discrete.spec, hdd_discrete)}
    assert rows["no DO"]["pes_change_pct"] == 0.0
    disc = rows["discrete optimal DO"]
    assert disc["stable"] and disc["pes_change_pct"] < -15.0
    zoh = rows["continuous optimal DO, ZOH"]
    assert (not zoh["stable"]) or zoh["pes_change_pct"] > disc["pes_change_pct"]
    assert rows["conventional DO (Fig. 1)"]["stable"] in (True, False)
    assert disc["pes_change_pct"] <= rows["continuous optimal DO, Tustin"]["pes_change_pct"]


def test_conventional_do_matches_fig1_algebra(hdd_design):
    """u = (C - Q Pn^-1) y / (1 - Q) from d_hat = Q Pn^-1 y - Q u, u = C y - d_hat."""
    from dobgen.loop.baselines import binomial_q, relative_degree
    from dobgen.lti import c2d, tf2ss

    d = hdd_design
    fs = d.spec.sample_rate_hz
    C_d = d.sampled.C_d
    wq = 2 * np.pi * 800.0
    whole = conventional_do(C_d, d.plant.Pn, wq, fs)
    r = relative_degree(d.plant.Pn)
    assert r == 2
    w = 2 * np.pi * np.array([5.0, 300.0, 2000.0])
    Q = siso(c2d(tf2ss(*binomial_q(wq, r + 1)), fs, "tustin"), w)
    Pn_d_tustin = siso(c2d(d.plant.Pn, fs, "tustin"), w)  # Tustin of Q/Pn = Tustin(Q)/Tustin(Pn)
    ref = (siso(C_d, w) - Q / Pn_d_tustin) / (1 - Q)
    assert np.allclose(siso(whole, w), ref, rtol=1e-6)


def test_pole_disk_smaller_than_weight_pole_is_reported(hdd_discrete):
    from dobgen.hinf.lmi import synthesize

    zw = max(abs(z) for z in hdd_discrete.G.fixed_modes)
    with pytest.raises(DesignError, match="fixed mode"):
        synthesize(hdd_discrete.G, pole_radius=zw * 0.99)


def test_bilinear_map_preserves_hinf_norm(hdd_discrete):
    T = close_loop(hdd_discrete.G, hdd_discrete.synthesis.K)
    Tc = d2c_bilinear(T)
    assert Tc.is_stable()
    assert abs(hinf_norm(Tc)[0] - hinf_norm(T)[0]) < 1e-3 * hinf_norm(T)[0]
    back = c2d_bilinear(Tc, T.dt)
    w = 2 * np.pi * np.array([1.0, 100.0, 3000.0])
    assert np.allclose(freqresp(back, w), freqresp(T, w), rtol=1e-5)


def test_ois_improves_the_sampled_loop(ois_design):
    d = ois_design
    assert "plausible" in d.spec.description and "Assumed model" in d.spec.notes
    s = d.sampled.as_dict()
    assert d.certificate.gamma_agrees
    assert s["with"]["stable"] and s["pes_improvement_pct"] > 30.0
    assert s["s_ratio_db"]["1"] < -13.0  # the weight asks -15 dB at low frequency
    assert abs(s["time_vs_frequency_ratio_error_pct"]) < 1.0


def test_narrowband_peak_attenuates_its_sinusoid(hdd_peak):
    nb = hdd_peak.sampled.narrowband
    assert len(nb) == 1 and nb[0]["freq_hz"] == pytest.approx(480.0)
    assert nb[0]["s_ratio_db"] < -10.0
    assert abs(nb[0]["time_domain_db"] - nb[0]["s_ratio_db"]) < 0.3


def test_ms_limit_bandwidth_search_keeps_ms(hdd_discrete):
    from dataclasses import replace

    from dobgen.hinf.bandwidth import bandwidth_search

    sp = hdd_discrete.spec
    limit = hdd_discrete.sampled.without.ms_db + 0.5
    sp = replace(sp, synthesis=replace(sp.synthesis, sensitivity_limit_db=limit))
    w, trace = bandwidth_search(hdd_discrete.loop, sp, steps=1)
    ok = [t for t in trace if "ms_db" in t and abs(t["bandwidth_hz"] - w / 2 / np.pi) < 1e-6]
    assert ok and ok[0]["ms_db"] <= limit
    # what was refused was over the limit or failed
    for t in trace:
        if t["bandwidth_hz"] > w / 2 / np.pi + 1e-6:
            assert "error" in t or t["ms_db"] > limit


def test_output_variance_ignores_unobservable_mode_near_one():
    """A mode at z = 0.999999 that the output never sees must not spoil the variance
    (a Kronecker Lyapunov solve returned negative variances on such loops)."""
    from dobgen.lti import output_variance

    g = StateSpace(
        np.diag([0.5, 0.999999]),
        np.array([[1.0], [1.0]]),
        np.array([[1.0, 0.0]]),
        np.zeros((1, 1)),
        1e-4,
    )
    assert output_variance(g) == pytest.approx(1 / (1 - 0.25), rel=1e-9)
    h = StateSpace(np.array([[0.9]]), np.array([[1.0]]), np.array([[2.0]]), np.array([[0.5]]), 1e-4)
    assert output_variance(h) == pytest.approx(4 / (1 - 0.81) + 0.25, rel=1e-9)
