"""Dask sweeps: identical results for 1 and 2 workers, failed tasks reported, bad grids refused
early."""

import subprocess
import sys

import pytest

from conftest import EXAMPLES

BAD_VARIANT = """
[population]
loop_gain = 0.1
[[population.variants]]
name = "improper"
[population.variants.state_space]
A = [[-1.0]]
B = [[1.0]]
C = [[1.0]]
D = [[0.5]]
"""


@pytest.fixture(scope="module")
def sweep_spec(tmp_path_factory):
    p = tmp_path_factory.mktemp("sweep") / "hdd_sweep.toml"
    p.write_text((EXAMPLES / "hdd_discrete.toml").read_text() + BAD_VARIANT)
    return p


def test_sweep_same_results_for_one_and_two_workers(sweep_spec, hdd_discrete, tmp_path):
    from dobgen.report.sweep import rows_csv, write_outputs
    from dobgen.verify.sweep import run_sweep, summary

    r1 = run_sweep(sweep_spec, ["weight.base.bandwidth_hz=200"], workers=1, chunk=1)
    r2 = run_sweep(sweep_spec, ["weight.base.bandwidth_hz=200"], workers=2, chunk=1)
    assert r1.workers == 1 and r2.workers == 2
    assert rows_csv(r1) == rows_csv(r2)
    rows = r1.rows
    assert [r["member_index"] for r in rows] == [0, 1, 2, 3]
    assert [r["member"] for r in rows[:3]] == ["nominal", "corner_1", "corner_2"]
    # the failed member is a row with its parameters and the error; the others ran
    assert "strictly proper" in rows[3]["error"] and not any(r["error"] for r in rows[:3])
    # the nominal row is the design's own loop that runs (designed on a worker vs in this process)
    s = hdd_discrete.sampled
    assert rows[0]["ms_db_with"] == pytest.approx(s.with_do.ms_db, abs=1e-6)
    assert rows[0]["pes_var_with"] == pytest.approx(s.with_do.pes_var, rel=1e-6)
    sm = summary(r1)[0]
    assert sm["members"] == 4 and sm["evaluated"] == 3 and sm["stable_with"] == 3
    write_outputs(r1, tmp_path)
    assert (tmp_path / "sweep.csv").read_text() == rows_csv(r1)
    md = (tmp_path / "sweep.md").read_text()
    assert "1 member evaluation(s) failed" in md and "member 3: " in md and "strictly proper" in md


def test_sweep_bad_grid_is_refused_before_any_work(sweep_spec):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dobgen.cli",
            "sweep",
            str(sweep_spec),
            "--grid",
            "weight.base.no_such_key=1,2",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (
        r.returncode == 8 and "weight.base.no_such_key" in r.stderr and "Traceback" not in r.stderr
    )


def test_failed_design_gives_rows_with_the_error(sweep_spec):
    import tomllib

    from dobgen.report.sweep import render
    from dobgen.verify.sweep import SweepResult, member_task, parse_grid, summary

    base = tomllib.loads(sweep_spec.read_text())
    (rows, _), _ = member_task(
        base,
        {"weight.base.bandwidth_hz": 5.0},
        None,
        ({"ok": False, "error": "DesignError: no DO"}, 0),
        (0, 1),
        1,
        False,
    )
    assert [r["member_index"] for r in rows] == [0, 1]
    assert all(r["error"] == "design failed: DesignError: no DO" for r in rows)
    res = SweepResult(
        parse_grid(["weight.base.bandwidth_hz=5"]),
        ({"weight.base.bandwidth_hz": 5.0},),
        ({"ok": False, "error": "DesignError: no DO"},),
        tuple({"point": 0, **r} for r in rows),
        2,
        1,
        2,
        1.0,
        0.5,
    )
    s = summary(res)[0]
    assert not s["design_ok"] and s["evaluated"] == 0 and s["worst_ms_increase_db"] == float("inf")
    assert "failed: DesignError: no DO" in render(
        res
    ) and "weight.base.bandwidth_hz=5.0 member 1" in render(res)


def test_multi_actuator_sweep_same_rows_for_one_and_two_workers_multi(tmp_path):
    """Dual-stage: one design x one case x two noise seed sets (short runs), on 1 and on 2
    workers: the same rows; seed set 0 is the benchmark's seeds, set 1 differs from it."""
    from dobgen.verify.multi_sweep import render, run_multi_sweep
    from test_multi_cli import small_spec

    spec = small_spec(tmp_path, keep=("case2_",))
    kw = dict(n_sets=2, seconds=0.15, drop=0.05)
    r1 = run_multi_sweep(spec, workers=1, **kw)
    r2 = run_multi_sweep(spec, workers=2, **kw)
    assert r1.workers == 1 and r2.workers == 2
    assert r1.rows == r2.rows and r1.designs == r2.designs
    assert [(r["case"], r["seed_set"]) for r in r1.rows] == [("case2_RT_g1", 0), ("case2_RT_g1", 1)]
    a, b = r1.rows
    assert a["sim_without_pct"] != b["sim_without_pct"]
    (d,) = r1.designs
    assert d["ok"] and d["stable_with_do"] == 1
    # the DO improves the simulated error on both seed sets, as the exact figures say
    assert all(r["sim_with_pct"] < r["sim_without_pct"] for r in r1.rows)
    assert d["worst_with_pct"] < d["worst_without_pct"]
    assert "| (spec) | " in render(r1)


def test_multi_actuator_sweep_refuses_keys_outside_design(tmp_path):
    from dobgen.errors import UsageError
    from dobgen.verify.multi_sweep import run_multi_sweep
    from test_multi_cli import small_spec

    spec = small_spec(tmp_path, keep=("case2_",))
    with pytest.raises(UsageError, match="vary \\[design\\] keys"):
        run_multi_sweep(spec, ["drive.ts=1e-5"], workers=1)
    with pytest.raises(Exception, match="design.n_fir"):
        run_multi_sweep(spec, ["design.n_fir=0"], workers=1)
