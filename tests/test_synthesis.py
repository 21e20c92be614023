import control
import numpy as np

from dobgen.canonical import near_boundary, round_up
from dobgen.hinf import lmi
from dobgen.hinf.genplant import close_loop
from dobgen.lti import StateSpace, freqresp, hinf_norm, siso


def test_generalized_plant_against_independent_interconnection(hdd_design):
    """T_zw of eq. 16 closed with an arbitrary stable K vs. the block-diagram algebra
    z = W (w - K y), y = P (C y - K y + w)."""
    d = hdd_design
    rng = np.random.default_rng(1)
    n = 3
    A = -np.diag([800.0, 3000.0, 9000.0]) + 50 * rng.standard_normal((n, n))
    K = StateSpace(
        A, 1e2 * rng.standard_normal((n, 1)), rng.standard_normal((1, n)), np.array([[0.3]])
    )
    T = close_loop(d.G, K)
    w = 2 * np.pi * np.array([3.0, 50.0, 400.0, 1500.0, 8000.0])
    P, C, W, Kw = (siso(g, w) for g in (d.plant.P, d.outer.C, d.W, K))
    y_over_w = P / (1 - P * C + P * Kw)
    ref = W * (1 - Kw * y_over_w)
    got = freqresp(T, w)[:, 0, 0]
    assert np.allclose(got, ref, rtol=1e-7)


def test_gamma_matches_recomputed_norm(hdd_design):
    c = hdd_design.certificate
    assert c.closed_loop_stable
    assert c.hinf_norm <= c.gamma * (1 + 1e-6)
    assert (c.gamma - c.hinf_norm) / c.gamma < 0.02
    assert (
        abs(c.gamma_brl - c.hinf_norm) / c.hinf_norm < 0.01
    )  # the BRL LMI solves for the HDD loop
    assert c.gamma_agrees
    assert c.min_eig_X > 0 and c.min_eig_Y > 0 and c.min_eig_XIY > 0


def test_norm_against_python_control(hdd_design):
    T = close_loop(hdd_design.G, hdd_design.synthesis.K)
    ours = hinf_norm(T)[0]
    theirs = control.norm(control.ss(T.A, T.B, T.C, T.D), p="inf")
    assert abs(ours - theirs) < 1e-3 * theirs


def test_gamma_near_infimum_one_and_riccati_agrees(hdd_design):
    c = hdd_design.certificate
    # D21 = 0, stable minimum-phase fictitious plant: infimum is 1 (D11 = D_W = 1/M = 1)
    assert 1.0 <= c.gamma_opt < 1.05
    assert c.gamma <= (1 + hdd_design.synthesis.gamma_relax) * c.gamma_opt * (1 + 1e-6)
    assert c.riccati_ran
    assert 1.0 <= c.riccati_gamma <= c.gamma_opt * 1.01


def test_do_improves_pes_and_shapes_low_frequency_sensitivity(hdd_design):
    d = hdd_design
    # the idealized continuous loop (the paper's Table 2 figure) ...
    assert d.continuous_pes_improvement_pct > 10.0
    # ... while the headline is the loop that runs
    # the headline against a time-domain run of the loop that runs (white plant-input noise,
    # 2^17 samples, the same noise with and without the DO): statistical error well below 1.5 points
    from dobgen.loop.sampled import simulate_loop

    loop = d.loop
    assert loop.shaping is None  # hdd.toml: plain white plant-input noise
    w = np.random.default_rng(7).standard_normal(2**17)
    K_d = d.sampled.K_d
    y_with = simulate_loop(loop.P_d, loop.C_d, K_d, loop.delay, w)["y"][4096:]
    y_without = simulate_loop(loop.P_d, loop.C_d, None, loop.delay, w)["y"][4096:]
    sim_pct = 100 * (1 - np.var(y_with) / np.var(y_without))
    assert abs(sim_pct - d.pes_improvement_pct) < 1.5, (sim_pct, d.pes_improvement_pct)
    assert 0.0 < d.pes_improvement_pct < d.continuous_pes_improvement_pct
    from dobgen.loop.analysis import controller_with_do
    from dobgen.loop.outer import loop_gain

    w = np.array([2 * np.pi * 1.0])
    for f in (1.0, 10.0, 100.0, 1000.0):
        w = np.array([2 * np.pi * f])
        S0 = 1 / (1 + siso(loop_gain(d.plant.P, controller_with_do(d.outer.C, None)), w)[0])
        S1 = 1 / (
            1 + siso(loop_gain(d.plant.P, controller_with_do(d.outer.C, d.synthesis.K)), w)[0]
        )
        # S1/S0 = (w - u_DO)/w, so |W S1/S0| <= gamma: the weight's shape is imposed on S
        bound = d.synthesis.gamma / abs(siso(d.W, w)[0])
        assert abs(S1 / S0) <= bound * (1 + 1e-6), f
        if f == 1.0:
            assert 20 * np.log10(abs(S1 / S0)) < -13.5  # at least the weight's -14 dB, less gamma


def test_lmi_stage_status_comes_from_the_point_not_the_stopping_test():
    # a solver's "inaccurate" stop whose point meets its constraints to ACCEPT_RESIDUAL is the
    # same stage as an "optimal" one (which of the two a BLAS kernel prints is roundoff's);
    # a point that violates them more keeps the solver's word, and a failure stays a failure
    from dobgen.hinf.lmi import ACCEPT_RESIDUAL, STATUS_WORDS, _status_word

    assert _status_word("optimal_inaccurate", 0.5 * ACCEPT_RESIDUAL) == "optimal"
    assert _status_word("optimal", 0.0) == "optimal"
    bad = _status_word("optimal_inaccurate", 2 * ACCEPT_RESIDUAL)
    assert bad == STATUS_WORDS["optimal_inaccurate"] and bad.startswith("inaccurate")
    assert _status_word("infeasible", 0.0) == "infeasible"


def test_rounding_boundaries_are_named_in_the_stage_labels(hdd_design):
    """The 4-digit roundings of gamma_opt and of the stage-2 bound: a value within the solver's
    accuracy of a boundary carries a note in its stage label (printed in report.md), any other
    none; the flags follow from the stage-1 optimum as the synthesis recorded it."""
    syn = hdd_design.synthesis
    s1, s3 = syn.stages[0], syn.stages[-1]
    g1 = s1["gamma"]
    near1 = near_boundary(g1, lmi.GAMMA_ACCURACY)
    assert s1["optimum_near_rounding_boundary"] is near1
    assert (lmi.OPTIMUM_NOTE in s1["stage"]) is near1
    assert s3["stage"].startswith("stage 3")
    near3 = near_boundary((1 + syn.gamma_relax) * g1, lmi.GAMMA_ACCURACY)
    assert s3["bound_near_rounding_boundary"] is near3
    assert (lmi.BOUND_NOTE in s3["stage"]) is near3
    assert syn.gamma == round_up((1 + syn.gamma_relax) * g1)
    # the criterion itself: a value 1e-5 from a boundary is named, one mid-way is not
    assert near_boundary(1.041 * (1 - 1e-5), lmi.GAMMA_ACCURACY)
    assert near_boundary(1.041 * (1 + 1e-5), lmi.GAMMA_ACCURACY)
    assert not near_boundary(1.0405, lmi.GAMMA_ACCURACY)
