"""``dobgen design SPEC --fast`` against ``dobgen design SPEC``, timed in one process.

Both runs go through the command line (click's test runner, stdout captured): the design, the
report printed to stdout and the verdict lines.  The modules are imported and one fast run made
first (a warm-up that neither timed run pays for), then the full run and the fast run alternate
``--repeat`` times; the
median of each is compared.  The DO and the headline figures of both runs are printed side by
side (they must be the same: ``--fast`` only skips the limit-of-performance solve and the
time-domain check).

    OPENBLAS_NUM_THREADS=1 python bench/bench_fast.py [examples/hdd_discrete.toml] [--repeat N]
        [--cold]

``--cold`` also times each command as a fresh process (``python -m dobgen``: the imports, about
2-7 s depending on the load, and every first-call cost are then in both figures).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from click.testing import CliRunner

import dobgen.pipeline.design as pipeline
from dobgen.cli import main
from dobgen.report.design import render_report  # noqa: F401  (imported before timing)
from dobgen.spec.parse import load_spec

ROOT = Path(__file__).resolve().parent.parent
HEADLINE = ("pes_improvement_pct", "gamma")
LOOP = ("fc_hz", "gm_db", "pm_deg", "ms_db", "pes_var")


def _timed_cli(spec: Path, fast: bool) -> float:
    args = ["design", str(spec)] + (["--fast"] if fast else [])
    t = time.perf_counter()
    r = CliRunner().invoke(main, args, catch_exceptions=False)
    dt = time.perf_counter() - t
    if r.exit_code != 0:
        raise SystemExit(f"dobgen {' '.join(args)} exited {r.exit_code}:\n{r.output}")
    return dt


def _timed_process(spec: Path, fast: bool) -> float:
    args = [sys.executable, "-m", "dobgen", "design", str(spec)] + (["--fast"] if fast else [])
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    t = time.perf_counter()
    r = subprocess.run(args, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(args)} exited {r.returncode}:\n{r.stderr}")
    return dt


def _same(spec: Path) -> bool:
    """Design twice in the API (full, fast): the DO matrices and headline figures compared."""
    sp = load_spec(spec)
    full, fast = pipeline.design(sp), pipeline.design(sp, fast=True)
    same = all(
        np.array_equal(getattr(full.sampled.K_d, k), getattr(fast.sampled.K_d, k)) for k in "ABCD"
    )
    mf, mq = full.metrics(), fast.metrics()
    print(f"DO matrices identical: {same} (order {full.sampled.K_d.n})")
    for k in HEADLINE:
        print(f"  {k:22s} full {mf[k]: .10g}   fast {mq[k]: .10g}")
        same &= mf[k] == mq[k]
    for side in ("without", "with"):
        for k in LOOP:
            a, b = mf[side][k], mq[side][k]
            print(f"  {side:7s} {k:14s} full {a: .10g}   fast {b: .10g}")
            same &= a == b
    return bool(same)


def main_() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="?", default=str(ROOT / "examples" / "hdd_discrete.toml"))
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--cold", action="store_true", help="also time fresh processes")
    a = ap.parse_args()
    spec = Path(a.spec)
    _timed_cli(spec, True)  # warm-up, not counted: solver and first-call costs paid here
    full, fast = [], []
    for _ in range(a.repeat):
        full.append(_timed_cli(spec, False))
        fast.append(_timed_cli(spec, True))
    tf, tq = statistics.median(full), statistics.median(fast)
    for label, med, runs in (("", tf, full), (" --fast", tq, fast)):
        each = ", ".join(f"{t:.2f}" for t in runs)
        print(f"dobgen design {spec.name}{label}: {med:7.2f} s (runs: {each})")
    print(f"ratio full / fast (one process): {tf / tq:.2f} x")
    if a.cold:
        cf = [(_timed_process(spec, False), _timed_process(spec, True)) for _ in range(a.repeat)]
        mf, mq = statistics.median(c[0] for c in cf), statistics.median(c[1] for c in cf)
        print(f"fresh processes: {mf:.2f} s vs --fast {mq:.2f} s: {mf / mq:.2f} x")
    print("same DO and headline figures:", _same(spec))


if __name__ == "__main__":
    main_()
