"""Sums-of-modes plants, the benchmark's nine cases, the TOML loader and bad input."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from dobgen.errors import SpecError
from dobgen.lti import StateSpace, freqresp
from dobgen.multi import benchmark as bm
from dobgen.multi.spec import load, parse

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
needs_data = pytest.mark.skipif(not bm.DATA_DIR.exists(), reason="benchmark data not present")


def _sum_of_modes(f, z, k, gain, s):
    """Independent evaluation: the README's formula term by term."""
    w = 2 * np.pi * np.asarray(f, float)
    return sum(gain * ki / (s**2 + 2 * zi * wi * s + wi**2) for wi, zi, ki in zip(w, z, k))


def test_modal_realization_matches_the_mode_sum():
    w = 2 * np.pi * np.geomspace(10, 4e4, 400)
    act = bm.actuators()[0]
    for fac in ((1.0, 1.0, 1.0), (1.04, 0.8, 1.0), (0.96, 1.2, 1.0)):
        g = act.realize(*fac)
        ref = _sum_of_modes(
            np.array(bm.VCM_MODES.f_hz) * fac[0],
            np.array(bm.VCM_MODES.zeta) * fac[1],
            bm.VCM_MODES.kappa,
            bm.KP_VCM,
            1j * w,
        )
        got = freqresp(g, w)[:, 0, 0]
        assert np.max(np.abs(got - ref) / np.abs(ref)) < 1e-9
        # scaled modal blocks: entries of the order of the mode frequencies, no 1e8 spread
        blocks = np.abs(g.A[g.A != 0])
        assert blocks.max() / blocks.min() < 1e4


def test_pzt_normalised_per_temperature_before_the_gain():
    act = bm.actuators()[1]
    # README: LT PZT x1.06 and zeta x0.8, HT x0.94 and x1.2; cases 4-6 gain 1.05, 7-9 0.95
    for freq, zeta in ((1.06, 0.8), (1.0, 1.0), (0.94, 1.2)):
        raw = _sum_of_modes(
            np.array(bm.PZT_MODES.f_hz) * freq,
            np.array(bm.PZT_MODES.zeta) * zeta,
            bm.PZT_MODES.kappa,
            1.0,
            0.0,
        )
        for gain in (1.0, 1.05, 0.95):
            g = act.realize(freq, zeta, gain)
            p0 = freqresp(g, np.array([0.0]))[0, 0, 0]
            assert abs(abs(p0) - gain) < 1e-12
            s = 2j * np.pi * 3000
            ref = (
                gain
                * _sum_of_modes(
                    np.array(bm.PZT_MODES.f_hz) * freq,
                    np.array(bm.PZT_MODES.zeta) * zeta,
                    bm.PZT_MODES.kappa,
                    1.0,
                    s,
                )
                / abs(raw)
            )
            assert abs(freqresp(g, np.array([3000 * 2 * np.pi]))[0, 0, 0] - ref) < 1e-9 * abs(ref)


def test_nine_cases_as_the_readme_states():
    cases = bm.benchmark_cases()
    assert len(cases) == 9
    temp = {
        "LT": ((1.04, 0.8), (1.06, 0.8)),
        "RT": ((1.0, 1.0), (1.0, 1.0)),
        "HT": ((0.96, 1.2), (0.94, 1.2)),
    }
    for i, c in enumerate(cases):
        t = ("LT", "RT", "HT")[i % 3]
        gain = (1.0, 1.05, 0.95)[i // 3]
        (fv, zv, gv), (fp, zp, gp) = c.factors
        assert (fv, zv, gv) == (*temp[t][0], 1.0)
        assert (fp, zp, gp) == (*temp[t][1], gain)


@needs_data
def test_toml_loads_the_same_problem_as_the_module():
    p, q = load(EX / "hdd_dual_stage.toml"), bm.hdd_dual_stage()
    assert p.names == q.names and p.nominal == q.nominal and p.m == q.m == 2
    assert [c.factors for c in p.cases] == [c.factors for c in q.cases]
    np.testing.assert_array_equal(p.rro, q.rro)
    w = np.geomspace(1, 2e5, 60)
    for a, b in zip(p.noises, q.noises):
        ra, rb = freqresp(a.filt, w), freqresp(b.filt, w)
        assert np.max(np.abs(ra - rb)) <= 1e-9 * np.max(np.abs(rb))
        assert a.entry == b.entry
    for a, b in zip(p.controllers + p.filters, q.controllers + q.filters):
        np.testing.assert_array_equal(a.A, b.A)
        assert a.dt == b.dt


@needs_data
def test_triple_stage_toml_has_three_actuators():
    p = load(EX / "hdd_triple_stage.toml")
    assert p.names == ["vcm", "pzt", "ma"] and p.actuators[2].stroke_m == 10e-9


@needs_data
def test_controller_with_the_wrong_rate_is_refused():
    q = bm.hdd_dual_stage()
    c = q.controllers[1]
    slow = StateSpace(c.A, c.B, c.C, c.D, 2 * c.dt)
    with pytest.raises(SpecError, match=r"controllers\.pzt.*sample time"):
        dataclasses.replace(q, controllers=(q.controllers[0], slow))
    f = q.filters[0]
    with pytest.raises(SpecError, match=r"multirate\.filters\.vcm.*sample time"):
        dataclasses.replace(q, filters=(StateSpace(f.A, f.B, f.C, f.D, q.ts), q.filters[1]))


@needs_data
def test_actuator_counts_that_disagree_are_refused():
    q = bm.hdd_dual_stage()
    with pytest.raises(SpecError, match=r"1 given for 2 actuators"):
        dataclasses.replace(q, controllers=q.controllers[:1])
    with pytest.raises(SpecError, match=r"one \(freq, zeta, gain\) triple per actuator"):
        dataclasses.replace(q, cases=(bm.Case("x", ((1.0, 1.0, 1.0),)),))
    import tomllib

    doc = tomllib.loads((EX / "hdd_dual_stage.toml").read_text())
    del doc["controllers"]["pzt"]
    with pytest.raises(SpecError, match=r"controllers.*do not match"):
        parse(doc, EX)
    doc = tomllib.loads((EX / "hdd_dual_stage.toml").read_text())
    doc["population"]["cases"][0]["ma"] = [1.0, 1.0, 1.0]
    with pytest.raises(SpecError, match=r"unknown actuator"):
        parse(doc, EX)


def test_bad_mode_tables_are_refused():
    with pytest.raises(SpecError, match="same non-zero length"):
        bm.ModeTable((1.0, 2.0), (0.1,), (1.0, 1.0))
    with pytest.raises(SpecError, match="rigid-body"):
        bm.ModalActuator("x", bm.VCM_MODES, normalize_dc=True)
