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
1.5 s of CPU, and every first-call cost are then in both figures).  Wall and CPU time (user +
system, this process or the child) are both printed: on a shared machine the wall-clock ratio
moves with the load, the CPU ratio much less.
"""

from __future__ import annotations

import argparse
import os
import resource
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


def _timed_cli(spec: Path, fast: bool) -> tuple[float, float]:
    """(wall, CPU) seconds of one command in this process."""
    args = ["design", str(spec)] + (["--fast"] if fast else [])
    t, c = time.perf_counter(), time.process_time()
    r = CliRunner().invoke(main, args, catch_exceptions=False)
    dt, dc = time.perf_counter() - t, time.process_time() - c
    if r.exit_code != 0:
        raise SystemExit(f"dobgen {' '.join(args)} exited {r.exit_code}:\n{r.output}")
    return dt, dc


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _timed_process(spec: Path, fast: bool) -> tuple[float, float]:
    """(wall, CPU: user + system) seconds of one command as a fresh process."""
    args = [sys.executable, "-m", "dobgen", "design", str(spec)] + (["--fast"] if fast else [])
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    t, c = time.perf_counter(), _children_cpu()
    r = subprocess.run(args, capture_output=True, text=True, env=env)
    dt, dc = time.perf_counter() - t, _children_cpu() - c
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(args)} exited {r.returncode}:\n{r.stderr}")
    return dt, dc


def _print_pair(label: str, full: list, fast: list) -> None:
    """Medians of wall and CPU time, and the ratios full / fast of each."""
    wf, wq = (statistics.median(t[0] for t in x) for x in (full, fast))
    cf, cq = (statistics.median(t[1] for t in x) for x in (full, fast))
    print(
        f"{label}: wall {wf:.2f} s vs --fast {wq:.2f} s: {wf / wq:.2f} x; "
        f"CPU {cf:.2f} s vs --fast {cq:.2f} s: {cf / cq:.2f} x"
    )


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
    for label, runs in (("", full), (" --fast", fast)):
        each = ", ".join(f"{t[0]:.2f}" for t in runs)
        cpu = ", ".join(f"{t[1]:.2f}" for t in runs)
        print(f"dobgen design {spec.name}{label}: wall runs {each} s; CPU runs {cpu} s")
    _print_pair("one process", full, fast)
    if a.cold:
        pf, pq = [], []
        for _ in range(a.repeat):
            pf.append(_timed_process(spec, False))
            pq.append(_timed_process(spec, True))
        _print_pair("fresh processes", pf, pq)
    print("same DO and headline figures:", _same(spec))


if __name__ == "__main__":
    main_()
