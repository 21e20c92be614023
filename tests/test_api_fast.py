"""``fast``: the same DO and headline figures, the skipped checks said as not established.

The full design of hdd_discrete (the session fixture) and a ``fast=True`` design of the same
spec are compared: the DO matrices bit for bit, every headline figure exactly.  The skipped
checks appear as "not established (skipped by --fast)" in the loop checks, the warnings, the
terminal lines and the report, never as "yes".  Timing is bench/bench_fast.py's job.
"""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import EXAMPLES

FIGURES = ("fc_hz", "gm_db", "pm_deg", "ms_db", "mt_db", "pes_var")


@pytest.fixture(scope="module")
def fast_discrete():
    from dobgen.pipeline.design import design
    from dobgen.spec.parse import load_spec

    return design(load_spec(EXAMPLES / "hdd_discrete.toml"), fast=True)


def test_fast_gives_the_same_do_and_headline_figures(hdd_discrete, fast_discrete):
    full, fast = hdd_discrete, fast_discrete
    assert not full.fast and fast.fast
    for k in "ABCD":
        assert np.array_equal(getattr(full.sampled.K_d, k), getattr(fast.sampled.K_d, k))
        assert np.array_equal(getattr(full.do.K, k), getattr(fast.do.K, k))
    mf, mq = full.metrics(), fast.metrics()
    assert mq["pes_improvement_pct"] == mf["pes_improvement_pct"]  # shown, not NaN
    assert np.isfinite(mq["pes_improvement_pct"])
    assert (mq["gamma"], mq["gamma_opt"], mq["stable"]) == (
        mf["gamma"],
        mf["gamma_opt"],
        mf["stable"],
    )
    for side in ("without", "with"):
        for k in FIGURES:
            assert mq[side][k] == mf[side][k], (side, k)
    assert [c.as_dict() for c in fast.do.checks] == [c.as_dict() for c in full.do.checks]


def test_fast_says_what_it_skipped(hdd_discrete, fast_discrete):
    from dobgen.report.design import render_report

    full, fast = hdd_discrete, fast_discrete
    assert full.sampled.checks["pes"]["verdict"] == "yes"  # the full run cross-checks it
    pes = fast.sampled.checks["pes"]
    assert pes["verdict"] == "not established" and "skipped by --fast" in pes["detail"]
    assert fast.sampled.time_domain.get("skipped") and not full.sampled.time_domain.get("skipped")
    assert any("PES variance, two ways" in w and "--fast" in w for w in fast.warnings)
    assert len(fast.warnings) == len(full.warnings) + 1
    lines = "\n".join(fast.verdicts.lines)
    assert "skipped by --fast: the limit-of-performance solve" in lines
    assert "time-domain check" in lines and "yes" not in lines.split("skipped by --fast")[-1]
    md = render_report(fast)
    assert "**Designed with --fast:**" in md
    assert "PES variance, two ways: not established" in md
    assert "Time-domain check: not run (skipped by --fast)" in md
    lim = md[md.index("## Limit of performance") :].split("\n## ")[0]
    assert "Not computed: skipped by --fast" in lim
    full_md = render_report(full)
    assert "--fast" not in full_md and "PES variance, two ways: yes" in full_md


def test_cli_fast_flag_reaches_the_design_and_strict_counts_the_skip(monkeypatch, fast_discrete):
    import dobgen.pipeline.design as pipeline
    from dobgen.cli import main
    from dobgen.errors import EXIT_STRICT

    seen = {}

    def fake(spec, population_check=True, fast=False):
        seen["fast"] = fast
        return fast_discrete

    monkeypatch.setattr(pipeline, "design", fake)
    spec = str(EXAMPLES / "hdd_discrete.toml")
    r = CliRunner().invoke(main, ["design", spec, "--fast", "--strict"])
    assert seen["fast"] is True
    assert "dobgen: skipped by --fast:" in r.output
    assert "dobgen: warning: loop check not established: PES variance, two ways" in r.output
    assert r.exit_code == EXIT_STRICT  # a skipped check is a doubt --strict counts
    CliRunner().invoke(main, ["design", spec])
    assert seen["fast"] is False


def test_fast_on_a_convex_design_skips_only_the_limit(hdd_convex):
    """The convex certificate runs its own time-domain check: --fast leaves it in and says it
    skipped the limit-of-performance solve only; the DO is the same."""
    from dobgen.pipeline.design import FAST_SKIPS, design
    from dobgen.report.design import render_report

    fast = design(hdd_convex.spec, fast=True)
    for k in "ABCD":
        assert np.array_equal(getattr(fast.sampled.K_d, k), getattr(hdd_convex.sampled.K_d, k))
    assert fast.skipped == FAST_SKIPS[:1] and hdd_convex.skipped == ()
    assert fast.sampled.time_domain == hdd_convex.sampled.time_domain  # the method's own run
    assert fast.warnings == hdd_convex.warnings
    md = render_report(fast)
    assert f"**Designed with --fast:** skipped {FAST_SKIPS[0]} (" in md
    assert "Not computed: skipped by --fast" in md and "Time-domain check: not run" not in md
    assert (
        fast.verdicts.lines[-1] == f"dobgen: skipped by --fast: {FAST_SKIPS[0]} (not established)"
    )
