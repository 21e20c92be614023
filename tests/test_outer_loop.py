import numpy as np

from dobgen.loop.outer import design_outer_loop, loop_gain
from dobgen.lti import siso
from dobgen.plant.build import build_plant
from dobgen.spec.parse import OuterLoopSpec, PolePair


def test_hdd_plant_matches_eq18(hdd_spec):
    P = build_plant(hdd_spec).P
    Kt, Jm, Bd, Ks = 0.0046, 0.95e-7, 3.8679e-5, 0.0437
    wn, zn = 2 * np.pi * 13000, 0.1
    wz, zz, wp, zp = 2 * np.pi * 8600, 0.004, 2 * np.pi * 8500, 0.01
    for f in (10.0, 108.0, 914.0, 8550.0, 13000.0):
        s = 2j * np.pi * f
        ref = (
            Kt
            / Jm
            / (s**2 + Bd / Jm * s + Ks / Jm)
            * wn**2
            / (s**2 + 2 * zn * wn * s + wn**2)
            * (s**2 + 2 * zz * wz * s + wz**2)
            / (s**2 + 2 * zp * wp * s + wp**2)
            * wp**2
            / wz**2
        )
        got = siso(P, np.array([2 * np.pi * f]))[0]
        assert abs(got - ref) < 1e-8 * abs(ref)


def test_hdd_outer_loop_meets_targets(hdd_design):
    f = hdd_design.without.figures
    assert abs(f.fc_hz - 914.0) <= 0.01 * 914.0
    assert abs(f.gm_db - 12.4) <= 0.3
    assert abs(f.pm_deg - 52.6) <= 1.0
    assert abs(f.ms_db - 3.48) <= 0.1
    assert f.stable
    # the paper's sensitivity bandwidth follows from the first 0 dB up-crossing
    assert abs(f.fs_hz - 784.0) < 10.0


def test_margins_by_independent_dense_sweep(hdd_design):
    """PM and Ms from a brute-force sweep of the loop, independent of loop_metrics."""
    L = loop_gain(hdd_design.plant.P, hdd_design.outer.C)
    w = 2 * np.pi * np.geomspace(1, 5e4, 400000)
    Lw = siso(L, w)
    i = np.argmin(np.abs(np.abs(Lw) - 1.0))
    pm = 180 + np.degrees(np.angle(Lw[i]))
    ms = 20 * np.log10(np.max(1 / np.abs(1 + Lw)))
    assert abs(pm - hdd_design.without.figures.pm_deg) < 0.05
    assert abs(ms - hdd_design.without.figures.ms_db) < 0.01


def test_pole_method_places_the_poles(hdd_spec):
    pm = build_plant(hdd_spec)
    spec = OuterLoopSpec(
        "poles",
        controller_poles=(PolePair(2 * np.pi * 600, 0.8),),
        estimator_poles=(PolePair(2 * np.pi * 2500, 0.7),),
    )
    ol = design_outer_loop(pm.P, pm.Pn, spec)
    Pn = pm.Pn
    got = np.sort_complex(np.linalg.eigvals(Pn.A - Pn.B @ ol.K))
    w, z = 2 * np.pi * 600, 0.8
    want = np.sort_complex(np.roots([1, 2 * z * w, w * w]))
    assert np.allclose(got, want, rtol=1e-8)
    got = np.sort_complex(np.linalg.eigvals(Pn.A - ol.L @ Pn.C))
    w, z = 2 * np.pi * 2500, 0.7
    assert np.allclose(got, np.sort_complex(np.roots([1, 2 * z * w, w * w])), rtol=1e-8)


# --- any nominal order -----------------------------------------------------


def _dcmotor():
    from conftest import ROOT
    from dobgen.spec.parse import load_spec

    return load_spec(ROOT / "tests" / "specs" / "dcmotor_targets.toml")


def test_first_order_targets_search_meets_crossover_and_pm():
    from dobgen.app.progress import RecordingReporter, reporting
    from dobgen.spec.parse import RealPole

    sp = _dcmotor()
    pm = build_plant(sp)
    assert pm.Pn.n == 1
    rec = RecordingReporter()
    with reporting(rec):
        ol = design_outer_loop(pm.P, pm.Pn, sp.outer_loop)
    f = ol.figures
    assert abs(f.fc_hz - 100.0) <= 1.0 and abs(f.pm_deg - 75.0) <= 1.0 and f.stable
    assert all(isinstance(p, RealPole) for p in ol.controller_poles + ol.estimator_poles)
    # independent check: the loop from the placed real poles, by a dense sweep
    L = loop_gain(pm.P, ol.C)
    w = 2 * np.pi * np.geomspace(1, 5e3, 200000)
    Lw = siso(L, w)
    i = np.argmin(np.abs(np.abs(Lw) - 1.0))
    assert abs(w[i] / 2 / np.pi - f.fc_hz) < 0.01 * f.fc_hz
    assert abs(180 + np.degrees(np.angle(Lw[i])) - f.pm_deg) < 0.1
    # the search reports a bar to the installed reporter
    assert rec.events[0][0] == "bar" and rec.events[0][1] == "outer-loop target search"
    assert ("advance", 1) in rec.events and rec.events[-1] == ("bar_end",)


def test_one_state_state_space_nominal_with_real_poles():
    from dobgen.lti import StateSpace
    from dobgen.spec.parse import OuterLoopSpec, RealPole

    P = StateSpace(np.array([[-20.0]]), np.array([[1.0]]), np.array([[1000.0]]), np.zeros((1, 1)))
    spec = OuterLoopSpec(
        "poles",
        controller_poles=(RealPole(300.0),),
        estimator_poles=(RealPole(1500.0),),
        nominal_order=1,
    )
    ol = design_outer_loop(P, P, spec)
    assert np.allclose(np.linalg.eigvals(P.A - P.B @ ol.K), [-300.0])
    assert np.allclose(np.linalg.eigvals(P.A - ol.L @ P.C), [-1500.0])
    # C(s) = K L / (s + 20 + K + 1000 L) by hand: K = 280, L = 1.48
    s = 2j * np.pi * 50.0
    want = -280.0 * 1.48 / (s + 20 + 280.0 + 1000 * 1.48)
    assert abs(siso(ol.C, np.array([2 * np.pi * 50.0]))[0] - want) < 1e-9 * abs(want)


def test_third_order_nominal_targets_search_puts_the_rest_at_multiples():
    from dobgen.loop.outer import dominant_poles
    from dobgen.spec.parse import PolePair, RealPole

    ps = dominant_poles(100.0, 0.6, 5)
    assert ps == (PolePair(100.0, 0.6), PolePair(200.0, 0.7), RealPole(300.0))
    assert sum(p.order for p in ps) == 5
    # a rigid body with a first-order actuator lag (3rd-order nominal): the search meets the targets
    from dobgen.lti import tf2ss

    P = tf2ss([1e6], np.polymul([1.0, 0.0, 0.0], [1.0, 2000.0]))
    spec = OuterLoopSpec(
        "targets",
        crossover_rad_s=2 * np.pi * 30.0,
        gain_margin_db=None,
        phase_margin_deg=40.0,
        sensitivity_peak_db=None,
        nominal_order=3,
    )
    ol = design_outer_loop(P, P, spec)
    assert abs(ol.figures.fc_hz - 30.0) <= 0.3 and abs(ol.figures.pm_deg - 40.0) <= 1.0
    assert len(ol.controller_poles) == 2 and isinstance(ol.controller_poles[1], RealPole)
    assert np.allclose(
        np.sort_complex(np.linalg.eigvals(P.A - P.B @ ol.K)),
        np.sort_complex(np.array([r for p in ol.controller_poles for r in p.roots()])),
        rtol=1e-6,
    )


def test_crossover_above_half_the_sample_rate_is_refused_before_synthesis():
    """Poles that put the crossover above fs / 2: refused with the cause, no solve."""
    import tomllib

    import pytest

    from conftest import EXAMPLES
    from dobgen.errors import DesignError
    from dobgen.loop.running import build_loop
    from dobgen.spec.parse import parse_spec

    d = tomllib.loads((EXAMPLES / "hdd.toml").read_text())
    d["sample_rate_hz"] = 2000.0
    d["weight"]["base"]["bandwidth_hz"] = 50.0
    d["outer_loop"] = {
        "method": "poles",
        "controller_poles": [{"freq_hz": 3000.0}, {"freq_hz": 3100.0}],
        "estimator_poles": [{"freq_hz": 8000.0}, {"freq_hz": 9000.0}],
    }
    with pytest.raises(
        DesignError,
        match=r"crosses over at 3\d{3} Hz, at or above half the sample rate \(1000 Hz\)",
    ):
        build_loop(parse_spec(d))
