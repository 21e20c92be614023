"""Robust H-inf design over a population: the search's boundary is real and the exact check
agrees."""

import dataclasses

import pytest

from conftest import EXAMPLES
from dobgen.hinf.bandwidth import do_at_bandwidth, robust_bandwidth_search
from dobgen.loop.running import build_loop
from dobgen.plant.population import members
from dobgen.report.robust import report_lines
from dobgen.spec.parse import PopulationSpec, load_spec
from dobgen.verify.population import verify_population


def test_robust_bandwidth_search_on_gain_corners():
    sp = load_spec(EXAMPLES / "hdd_discrete.toml")
    sp = dataclasses.replace(
        sp, population=PopulationSpec(loop_gain=(-0.1, 0.1), design="robust", ms_allowance_db=0.5)
    )
    loop = build_loop(sp)
    w, info = robust_bandwidth_search(loop, sp, steps=3)
    trials = info["trials"]
    assert info["members"] == 3 and info["chosen_bandwidth_hz"] == pytest.approx(
        w / 2 / 3.141592653589793
    )
    # the boundary is real: a wider trial was rejected for its worst-case Ms, the chosen one
    # accepted
    assert any(
        t["bandwidth_hz"] > info["chosen_bandwidth_hz"]
        and not t["ok"]
        and t["worst_ms_db"] > info["limit_db"] - 0.01
        for t in trials
    )
    chosen = [t for t in trials if abs(t["bandwidth_hz"] - info["chosen_bandwidth_hz"]) < 1e-9][0]
    assert chosen["ok"]
    # exact verification of the chosen DO on the members (independent path: sampled_metrics)
    K = do_at_bandwidth(loop, sp, w)
    rep = verify_population(members(sp), loop.C_d, K, loop.delay, sp, simulate=False)
    s = rep.summary()
    assert s["all_stable_with_do"]
    assert s["worst_ms_increase_db"] <= 0.5 + 1e-3
    assert s["with"]["ms_db"]["max"] == pytest.approx(chosen["worst_ms_db"], abs=0.01)
    assert s["worst_pes_change_pct"] == pytest.approx(chosen["worst_pes_change_pct"], abs=0.05)
    assert any("Robust weight-bandwidth search" in ln for ln in report_lines(info))


def test_robust_design_with_a_peak_ships_the_do_its_search_verified():
    """hdd_peak (W_peak at 480 Hz) designed robustly on gain corners: the DO the search evaluated
    at the chosen bandwidth is the DO the design ships (same weight: each section prewarped at its
    own frequency, so |W| peaks at the spec's 480 Hz), and the search's worst-case Ms over the
    members is the exact one the population verification finds for the shipped DO."""
    import numpy as np

    from dobgen.lti import siso
    from dobgen.pipeline.design import design

    sp = load_spec(EXAMPLES / "hdd_peak.toml")
    sp = dataclasses.replace(
        sp, population=PopulationSpec(loop_gain=(-0.1, 0.1), design="robust", ms_allowance_db=0.5)
    )
    d = design(sp)
    info = d.ms_search
    w = 2 * np.pi * info["chosen_bandwidth_hz"]
    # the shipped weight peaks where the spec puts it (a single prewarp moved it to 477 Hz)
    f = np.linspace(470.0, 490.0, 2001)
    W_d = d.do.W_d
    assert f[int(np.argmax(np.abs(siso(W_d, 2 * np.pi * f))))] == pytest.approx(480.0, abs=0.02)
    # the search's DO at the chosen bandwidth is the shipped DO
    K = do_at_bandwidth(d.loop, sp, w)
    wf = 2 * np.pi * np.geomspace(1.0, 0.49 * sp.sample_rate_hz, 400)
    assert np.max(np.abs(siso(K, wf) / siso(d.sampled.K_d, wf) - 1)) < 1e-6
    chosen = [
        t for t in info["trials"] if t.get("ok") and abs(t["bandwidth_hz"] - w / 2 / np.pi) < 1e-9
    ]
    s = d.population.summary()
    assert s["all_stable_with_do"]
    assert s["with"]["ms_db"]["max"] == pytest.approx(chosen[0]["worst_ms_db"], abs=0.01)
