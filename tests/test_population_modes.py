"""Sum-of-modes plants ([plant.modes]) and their populations ([[population.modes]]): the
realization against the mode table evaluated independently, the members' modes against
the factors drawn, and the errors of a bad table."""

import tomllib

import numpy as np
import pytest
import scipy.signal as sig

from conftest import EXAMPLES
from dobgen.errors import DesignError, SpecError
from dobgen.lti import StateSpace, siso
from dobgen.plant.build import build_plant
from dobgen.plant.modal import ModeSet, check_realization, modal_ss
from dobgen.plant.population import MODE_KEY, members
from dobgen.spec.parse import load_spec, parse_spec

SPEC = EXAMPLES / "hdd_modes_population.toml"


def _data():
    return tomllib.loads(SPEC.read_text())


def _sum(f_hz, zeta, res, gain, w):
    """The mode table's transfer function at w (rad/s), term by term."""
    s = 1j * np.asarray(w)[:, None]
    wn = 2 * np.pi * np.asarray(f_hz)[None, :]
    return gain * np.sum(np.asarray(res) / (s * s + 2 * np.asarray(zeta) * wn * s + wn**2), 1)


def _zoh_sum(f_hz, zeta, res, gain, fs, w):
    """ZOH of the mode sum, each mode discretized on its own by scipy (a second-order TF)."""
    out = np.zeros(len(w), complex)
    for f, z, r in zip(f_hz, zeta, res):
        wn = 2 * np.pi * f
        num, den, _ = sig.cont2discrete(([gain * r], [1.0, 2 * z * wn, wn * wn]), 1 / fs, "zoh")
        zz = np.exp(1j * np.asarray(w) / fs)
        out += np.polyval(np.ravel(num), zz) / np.polyval(den, zz)
    return out


def test_the_modal_plant_is_its_mode_table_continuous_and_sampled():
    sp = load_spec(SPEC)
    m = _data()["plant"]["modes"]
    P = build_plant(sp).P
    fs = sp.sample_rate_hz
    f0 = np.array([f for f in m["freq_hz"] if f > 0])
    w = 2 * np.pi * np.unique(np.r_[np.geomspace(10, fs / 2 * 0.999, 300), f0, f0 * 1.001])
    want = _sum(m["freq_hz"], m["zeta"], m["residue"], m["gain"], w)
    np.testing.assert_allclose(siso(P, w), want, rtol=1e-9)
    # the ZOH the loop runs on, against scipy's ZOH of each mode alone (well conditioned)
    mem = members(sp, limit=1)[0]
    wd = w[w < np.pi * fs * 0.999]
    want_d = _zoh_sum(m["freq_hz"], m["zeta"], m["residue"], m["gain"], fs, wd)
    scale = np.abs(want_d) + np.abs(_zoh_sum([0.0], [0.0], [1.0], m["gain"], fs, wd))
    assert np.max(np.abs(siso(mem.P_d, wd) - want_d) / scale) < 1e-7
    # the modal form is well scaled: every entry within a few decades of the mode frequencies
    assert np.max(np.abs(P.A)) < 10 * 2 * np.pi * max(m["freq_hz"])
    assert build_plant(sp).Pn.n == 2  # the rigid body


def test_members_carry_the_drawn_mode_factors():
    sp = load_spec(SPEC)
    m = _data()["plant"]["modes"]
    ms = members(sp)
    assert len(ms) == 1 + sp.population.samples
    assert [x.name for x in members(sp)] == [x.name for x in ms]  # deterministic
    for mem in ms[1:4]:
        p = dict(mem.params)
        want = []
        for i, (f, z) in enumerate(zip(m["freq_hz"], m["zeta"])):
            if f == 0:
                continue
            a = p[f"{MODE_KEY}mode{i + 1}.frequency"]
            d = p[f"{MODE_KEY}mode{i + 1}.damping"]
            assert 0.85 <= a <= 1.15 and 0.7 <= d <= 1.0
            wn, zn = 2 * np.pi * f * a, z * d
            want.append(complex(-zn * wn, wn * np.sqrt(1 - zn * zn)))
        got = [p_ for p_ in np.linalg.eigvals(mem.P.A) if p_.imag > 1.0]
        np.testing.assert_allclose(np.sort_complex(np.array(got)), np.sort_complex(np.array(want)),
                                   rtol=1e-9)  # fmt: skip
    d2 = _data()
    d2["population"]["seed"] = 8
    other = members(parse_spec(d2), limit=2)[1]
    assert dict(other.params) != dict(ms[1].params)


def test_a_realization_that_is_not_its_table_is_refused():
    ms = ModeSet(("rigid", "m1"), np.array([0.0, 5300.0]), np.array([0.0, 0.002]),
                 np.array([3.8e7, -3.8e6]))  # fmt: skip
    P = modal_ss(ms)
    check_realization(ms, P, None, 50400.0, "test")  # its own table: accepted
    bad = StateSpace(P.A, P.B, P.C * (1 + 1e-6), P.D)
    with pytest.raises(DesignError, match="differs from its mode table"):
        check_realization(ms, bad, None, 50400.0, "test")


@pytest.mark.parametrize(
    "edit, where",
    [
        (lambda d: d["plant"]["modes"].update(zeta=[0.0, 0.002]), "plant.modes.zeta"),
        (lambda d: d["plant"]["modes"]["zeta"].__setitem__(1, 0.0), "plant.modes.zeta[1]"),
        (lambda d: d["plant"]["modes"]["zeta"].__setitem__(0, 0.01), "plant.modes.zeta[0]"),
        (lambda d: d["plant"]["modes"]["freq_hz"].__setitem__(2, -1.0), "plant.modes.freq_hz[2]"),
        (lambda d: d["plant"]["modes"].update(residue=[0.0] * 9), "plant.modes.residue"),
        (lambda d: d["plant"].update(nominal=["mode42"]), "plant.nominal[0]"),
        (lambda d: d["plant"]["modes"].update(extra=1), "plant.modes.extra"),
        (lambda d: d["population"]["modes"][0].update(name="mode99"), "population.modes[0].name"),
        (
            lambda d: d["population"]["modes"].append({"name": "rigid", "frequency": 0.1}),
            "population.modes[1]",
        ),
        (lambda d: d["population"]["modes"].append({"name": "mode2"}), "population.modes[1]"),
        (lambda d: d["plant"].update(sections=[]), "plant"),
    ],
)
def test_bad_mode_tables_are_refused_naming_the_key(edit, where):
    d = _data()
    edit(d)
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert where in str(e.value), str(e.value)


def test_population_modes_need_a_modal_plant():
    d = tomllib.loads((EXAMPLES / "hdd_population.toml").read_text())
    d["population"]["modes"] = [{"name": "*", "frequency": 0.1}]
    with pytest.raises(SpecError, match="population.modes"):
        parse_spec(d)


# ---------------------------------------------------------------------------
# the robust convex DO on the whole population (design set and 100 fresh members) is a
# benchmark, not a test: bench/bench_modes_population.py (a design of many minutes)


def _closed_loop_radius(P_d, Cu) -> float:
    """Spectral radius of plant P_d in feedback with u = Cu y, built here from the matrices
    (independent of dobgen.loop.analysis): x+ = A x + B (Cc xc + Dc C x), xc+ = Ac xc + Bc C x."""
    A, B, C = P_d.A, P_d.B, P_d.C
    Ac, Bc, Cc, Dc = Cu.A, Cu.B, Cu.C, Cu.D
    top = np.hstack([A + B @ Dc @ C, B @ Cc])
    bot = np.hstack([Bc @ C, Ac])
    return float(np.max(np.abs(np.linalg.eigvals(np.vstack([top, bot])))))


def _pd_loop(fs=10000.0):
    """A discrete rigid body with a lead controller (u = C y convention), stable."""
    from dobgen.lti import c2d, tf2ss

    P = c2d(tf2ss([1.0], [1.0, 0.0, 0.0]), fs)
    wc = 2 * np.pi * 100
    C = c2d(tf2ss([-(wc**2) / 3 * 1.0, -(wc**3) / 3 * 1.0], [1.0, 3 * wc]), fs, "tustin")
    return P, C


def test_exact_check_names_the_unstable_member_and_the_unstable_do():
    from types import SimpleNamespace

    from dobgen.convex.robust import exact_violations
    from dobgen.loop.sampled import running_controller

    P, C = _pd_loop()
    rho = _closed_loop_radius(P, running_controller(C, None, 0))
    assert rho < 1.0
    P_big = StateSpace(P.A, P.B, -P.C, P.D, P.dt)  # the sign flipped: positive feedback
    assert _closed_loop_radius(P_big, running_controller(C, None, 0)) > 1.0
    prob = SimpleNamespace(loop=SimpleNamespace(C_d=C, delay=0), variants=(P, P_big))
    K0 = StateSpace(np.array([[0.5]]), np.ones((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), P.dt)
    bad = exact_violations(prob, K0, ("ok", "big"))
    assert [v.who for v in bad] == ["big"]
    assert bad[0].radius == pytest.approx(
        _closed_loop_radius(P_big, running_controller(C, K0, 0)), rel=1e-9
    )
    K1 = StateSpace(np.array([[1.01]]), np.ones((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), P.dt)
    bad = exact_violations(prob, K1, ("ok", "big"))
    assert bad[0].who == "the DO" and bad[0].radius == pytest.approx(1.01)


def test_member_grid_packs_every_members_modes():
    from types import SimpleNamespace

    from dobgen.convex.robust import _light_poles, member_grid

    sp = load_spec(SPEC)
    mem = members(sp, limit=5)
    prob = SimpleNamespace(loop=SimpleNamespace(P_d=mem[0].P_d), variants=[m.P_d for m in mem[1:]])
    w = member_grid(prob, 400)
    fs = sp.sample_rate_hz
    for m in mem[1:]:
        poles = _light_poles(m.P_d)
        # the discrete poles map back to the continuous modes: s = ln(z) fs
        cont = sorted(abs(p) / 2 / np.pi for p in np.linalg.eigvals(m.P.A) if p.imag > 0)
        got = sorted(f for f, _ in poles)
        np.testing.assert_allclose(got, [f for f in cont if f < fs / 2], rtol=1e-9)
        for f0, z in poles:  # a grid point within half a bandwidth of every member's mode
            assert np.min(np.abs(w / 2 / np.pi - f0)) <= 0.5 * z * f0 + 1e-9


def test_a_series_realization_that_is_not_its_sections_is_refused():
    from dobgen.lti import series, tf2ss
    from dobgen.plant.build import check_sections

    sp = load_spec(EXAMPLES / "hdd.toml")
    secs = list(sp.sections)
    g = series(*[tf2ss(s.num, s.den) for s in secs])
    check_sections(g, secs, "plant")  # the sections' own product: accepted
    bad = StateSpace(g.A, g.B, g.C * (1 + 1e-3), g.D)  # above SECTION_RTOL
    with pytest.raises(DesignError, match="series connection of the sections"):
        check_sections(bad, secs, "plant")
    inf = StateSpace(g.A * np.inf, g.B, g.C, g.D)
    with pytest.raises(DesignError, match="not finite"):
        check_sections(inf, secs, "plant")
