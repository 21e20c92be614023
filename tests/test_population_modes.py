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
