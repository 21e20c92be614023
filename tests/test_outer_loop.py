import numpy as np

from dobgen.lti import siso
from dobgen.outer_loop import design_outer_loop, loop_gain
from dobgen.plant import build_plant
from dobgen.spec import OuterLoopSpec, PolePair


def test_hdd_plant_matches_eq18(hdd_spec):
    P = build_plant(hdd_spec).P
    Kt, Jm, Bd, Ks = 0.0046, 0.95e-7, 3.8679e-5, 0.0437
    wn, zn = 2 * np.pi * 13000, 0.1
    wz, zz, wp, zp = 2 * np.pi * 8600, 0.004, 2 * np.pi * 8500, 0.01
    for f in (10.0, 108.0, 914.0, 8550.0, 13000.0):
        s = 2j * np.pi * f
        ref = (Kt / Jm / (s ** 2 + Bd / Jm * s + Ks / Jm) * wn ** 2 / (s ** 2 + 2 * zn * wn * s + wn ** 2)
               * (s ** 2 + 2 * zz * wz * s + wz ** 2) / (s ** 2 + 2 * zp * wp * s + wp ** 2) * wp ** 2 / wz ** 2)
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
    spec = OuterLoopSpec("poles", controller_poles=(PolePair(2 * np.pi * 600, 0.8),),
                         estimator_poles=(PolePair(2 * np.pi * 2500, 0.7),))
    ol = design_outer_loop(pm.P, pm.Pn, spec)
    Pn = pm.Pn
    got = np.sort_complex(np.linalg.eigvals(Pn.A - Pn.B @ ol.K))
    w, z = 2 * np.pi * 600, 0.8
    want = np.sort_complex(np.roots([1, 2 * z * w, w * w]))
    assert np.allclose(got, want, rtol=1e-8)
    got = np.sort_complex(np.linalg.eigvals(Pn.A - ol.L @ Pn.C))
    w, z = 2 * np.pi * 2500, 0.7
    assert np.allclose(got, np.sort_complex(np.roots([1, 2 * z * w, w * w])), rtol=1e-8)
