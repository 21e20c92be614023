"""Plant populations: spec parsing, perturbations checked against independent formulas."""

import numpy as np
import pytest

from conftest import EXAMPLES
from dobgen.errors import SpecError
from dobgen.lti import siso
from dobgen.plant.population import flip_mode, members, scale_damping, scale_frequency
from dobgen.spec.parse import load_spec, parse_spec


def _resp(num, den, w):
    s = 1j * np.asarray(w)
    return np.polyval(num, s) / np.polyval(den, s)


def test_section_perturbations_match_their_definitions():
    wz, zz, wp, zp = 2 * np.pi * 8600, 0.004, 2 * np.pi * 8500, 0.01
    c = wp**2 / wz**2
    num, den = [c, c * 2 * zz * wz, c * wz**2], [1.0, 2 * zp * wp, wp**2]
    w = 2 * np.pi * np.array([10.0, 3000.0, 8000.0, 12000.0])
    n2, d2 = scale_frequency(num, den, 1.05)
    np.testing.assert_allclose(_resp(n2, d2, 1.05 * w), _resp(num, den, w), rtol=1e-10)
    n3, d3 = scale_damping(num, den, 1.3)
    np.testing.assert_allclose(d3, [1.0, 2 * 1.3 * zp * wp, wp**2], rtol=1e-9)
    np.testing.assert_allclose(n3 / n3[0], [1.0, 2 * 1.3 * zz * wz, wz**2], rtol=1e-9)
    n4, d4 = flip_mode(num, den)
    h, h4 = _resp(num, den, w), _resp(n4, d4, w)
    np.testing.assert_allclose(h4 - 1.0, -(h - 1.0), rtol=1e-9, atol=1e-12)


def test_hdd_population_members_and_order():
    sp = load_spec(EXAMPLES / "hdd_population.toml")
    ms = members(sp)
    assert len(ms) == 1 + 32 + 16
    assert ms[0].name == "nominal" and ms[1].name == "corner_01" and ms[-1].name == "sample_16"
    assert [m.name for m in members(sp)] == [m.name for m in ms]  # deterministic
    # corner_01: every range at its lower end; the resonance pole frequency moves by -5 %
    c1 = dict(ms[1].params)
    assert c1["loop_gain"] == pytest.approx(0.9) and c1["resonance_1.frequency"] == pytest.approx(
        0.95
    )
    poles = ms[1].P.poles()
    f = np.abs(poles) / 2 / np.pi
    assert np.min(np.abs(f - 0.95 * 8500.0)) < 1e-6 * 8500
    # loop gain scales the whole plant: low-frequency response ratio 0.9 against nominal
    w = 2 * np.pi * np.array([50.0])
    assert abs(siso(ms[1].P, w)[0] / siso(ms[0].P, w)[0]) == pytest.approx(0.9, rel=1e-3)
    # ZOH model at the spec's rate
    assert ms[5].P_d.dt == pytest.approx(1 / sp.sample_rate_hz)
    for m in ms:
        assert np.all(m.P.D == 0)
        assert m.P_d.n == m.P.n


def _spec(extra):
    import tomllib

    text = (EXAMPLES / "hdd_discrete.toml").read_text() + extra
    return parse_spec(tomllib.loads(text))


def test_population_errors_are_specific():
    with pytest.raises(SpecError, match=r"population.sections\[0\].name"):
        _spec('[population]\n[[population.sections]]\nname = "nope"\nfrequency = 0.1\n')
    with pytest.raises(SpecError, match="population.max_corners"):
        members(_spec("[population]\nloop_gain = 0.1\nmax_corners = 1\n"))
    with pytest.raises(SpecError, match="population.bogus"):
        _spec("[population]\nbogus = 1\n")
    with pytest.raises(SpecError, match="population.loop_gain"):
        _spec("[population]\nloop_gain = [0.2, 0.1]\n")


def test_variants_and_asymmetric_ranges():
    sp = _spec(
        "[population]\nloop_gain = [-0.2, 0.05]\ncorners = true\n"
        '[[population.variants]]\nname = "rigid"\n'
        '[[population.variants.sections]]\nname = "a"\nkind = "tf"\nnum = [4.8e4]\nden = [1.0, '
        "400.0, 0.0]\n"
    )
    ms = members(sp)
    assert [m.name for m in ms] == ["nominal", "corner_1", "corner_2", "variant:rigid"]
    assert dict(ms[1].params)["loop_gain"] == pytest.approx(0.8)
    assert dict(ms[2].params)["loop_gain"] == pytest.approx(1.05)
    w = 2 * np.pi * np.array([100.0])
    np.testing.assert_allclose(siso(ms[3].P, w), 4.8e4 / ((1j * w) ** 2 + 400 * 1j * w), rtol=1e-8)


def test_sample_overrides_for_verify_and_sweep():
    import tomllib

    from dobgen.plant.population import member_at, member_count
    from dobgen.verify.population import with_samples
    from dobgen.verify.sweep import point_spec

    sp = load_spec(EXAMPLES / "hdd_population.toml")
    assert member_count(with_samples(sp, 3)) == 1 + 32 + 3
    base = tomllib.loads((EXAMPLES / "hdd_population.toml").read_text())
    sw = point_spec(
        base, {"weight.base.bandwidth_hz": 50.0}, 5
    )  # --population 5: nominal + 4 samples
    assert member_count(sw) == 5 and sw.weight.bandwidth_rad_s == pytest.approx(2 * np.pi * 50)
    ms = members(sw)
    assert [m.name for m in ms] == ["nominal", "sample_1", "sample_2", "sample_3", "sample_4"]
    one = member_at(sw, 3)  # built alone, the same plant as in the list
    w = 2 * np.pi * np.array([100.0, 3000.0])
    np.testing.assert_allclose(siso(one.P_d, w), siso(ms[3].P_d, w), rtol=1e-12)
    with pytest.raises(SpecError, match="population"):
        with_samples(_spec(""), 4)


def test_measured_drive_as_a_variant(tmp_path):
    from dobgen.plant.population import build_member

    sp0 = load_spec(EXAMPLES / "hdd_discrete.toml")
    true = build_member(sp0, "x", {"resonance_1.frequency": 1.03}).P  # the "measured" drive
    f = np.geomspace(10.0, 20000.0, 400)
    H = siso(true, 2 * np.pi * f)
    (tmp_path / "drive.csv").write_text(
        "freq_hz,real,imag\n"
        + "\n".join(f"{a:.17g},{b.real:.17g},{b.imag:.17g}" for a, b in zip(f, H))
        + "\n"
    )
    spec = tmp_path / "s.toml"
    spec.write_text(
        (EXAMPLES / "hdd_discrete.toml").read_text()
        + '[population]\n[[population.variants]]\nname = "drive"\nfrd = "drive.csv"\nmax_error = '
        "0.02\n"
    )
    sp = load_spec(spec)
    ms = members(sp)
    assert [m.name for m in ms] == ["nominal", "variant:drive"]
    w = 2 * np.pi * np.array([50.0, 900.0, 3000.0, 8755.0, 12000.0])
    np.testing.assert_allclose(np.abs(siso(ms[1].P, w) / siso(true, w) - 1), 0, atol=0.02)
    before = sp.sha256
    (tmp_path / "drive.csv").write_text("# re-measured\n" + (tmp_path / "drive.csv").read_text())
    assert load_spec(spec).sha256 != before  # the data are part of the spec's identity
    spec.write_text(spec.read_text().replace("drive.csv", "missing.csv"))
    with pytest.raises(SpecError, match=r"population.variants\[0\].frd"):
        load_spec(spec)
