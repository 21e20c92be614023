"""Robust H-inf design over a population: the search's boundary is real and the exact check agrees."""
import dataclasses

import pytest

from dobgen.pipeline.design import design_pieces
from dobgen.plant.population import members
from dobgen.hinf.bandwidth import do_at_bandwidth, report_lines, robust_bandwidth_search
from dobgen.spec.parse import PopulationSpec, load_spec
from dobgen.verify.population import verify_population

from conftest import EXAMPLES


def test_robust_bandwidth_search_on_gain_corners():
    sp = load_spec(EXAMPLES / "hdd_discrete.toml")
    sp = dataclasses.replace(sp, population=PopulationSpec(loop_gain=(-0.1, 0.1), design="robust",
                                                           ms_allowance_db=0.5))
    pieces = design_pieces(sp)
    w, info = robust_bandwidth_search(sp, pieces, steps=3)
    trials = info["trials"]
    assert info["members"] == 3 and info["chosen_bandwidth_hz"] == pytest.approx(w / 2 / 3.141592653589793)
    # the boundary is real: a wider trial was rejected for its worst-case Ms, the chosen one accepted
    assert any(t["bandwidth_hz"] > info["chosen_bandwidth_hz"] and not t["ok"]
               and t["worst_ms_db"] > info["limit_db"] - 0.01 for t in trials)
    chosen = [t for t in trials if abs(t["bandwidth_hz"] - info["chosen_bandwidth_hz"]) < 1e-9][0]
    assert chosen["ok"]
    # exact verification of the chosen DO on the members (independent path: sampled_metrics)
    _, _, _, _, C_d, _, delay = pieces
    rep = verify_population(members(sp), C_d, do_at_bandwidth(sp, pieces, w), delay, sp, simulate=False)
    s = rep.summary()
    assert s["all_stable_with_do"]
    assert s["worst_ms_increase_db"] <= 0.5 + 1e-3
    assert s["with"]["ms_db"]["max"] == pytest.approx(chosen["worst_ms_db"], abs=0.01)
    assert s["worst_pes_change_pct"] == pytest.approx(chosen["worst_pes_change_pct"], abs=0.05)
    assert any("Robust weight-bandwidth search" in ln for ln in report_lines(info))
