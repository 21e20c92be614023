"""Benchmark of `dobgen sweep` on Dask and the HDD population targets.

Not a timed test: it prints measurements and ratios against a baseline run in the same process.

    python bench/bench_sweep.py                 # throughput vs workers, overhead, scaling
    efficiency
    python bench/bench_sweep.py --targets       # robust DO of examples/hdd_population.toml vs the
    targets

Throughput: tasks per second for the same sweep (grid of weight bandwidths x population) on
1, 2, ... workers up to the core count.  Scheduler overhead share: 1 - (compute time summed
inside the tasks) / (wall time x workers), i.e. scheduling, transfer and idle time; goal < 2 %.
Scaling efficiency: T_1 / (n T_n); goal >= 0.8 up to the core count.  The machine may be shared:
the numbers are what this run measured.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "hdd_population_hinf.toml"


def throughput(workers_list, grid, population, chunk, simulate):
    from dobgen.report.sweep import rows_csv
    from dobgen.verify.sweep import run_sweep

    out = []
    ref = None
    for n in workers_list:
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        r = run_sweep(SPEC, grid, population, workers=n, chunk=chunk, simulate=simulate)
        total = time.perf_counter() - t0
        same = ref is None or rows_csv(r) == ref
        ref = ref or rows_csv(r)
        out.append((n, r, total, same))
        print(
            f"workers {n}: {r.tasks} tasks, sweep wall {r.wall_s:.2f} s (with cluster start/stop "
            f"{total:.2f} s), "
            f"{r.tasks / r.wall_s:.2f} tasks/s, compute in tasks {r.task_s:.2f} s, scheduler+idle "
            "share "
            f"{100 * r.overhead_share:.2f} %, failed {len(r.failed)}, results identical to 1 "
            f"worker: {same}; "
            f"load average before the run {load:.2f}",
            flush=True,
        )
    t1, c1 = out[0][1].wall_s, out[0][1].task_s
    for n, r, _, _ in out[1:]:
        print(
            f"scaling efficiency at {n} workers: T1 / (n Tn) = {t1 / (n * r.wall_s):.3f}; the "
            "same work took "
            f"{r.task_s / c1:.2f} x the compute time inside the tasks (1.00 on free cores: above "
            "that, the "
            f"workers shared the cores with other processes)"
        )
    return out


def targets():
    from dobgen.pipeline.design import design
    from dobgen.spec.parse import load_spec

    sp = load_spec(ROOT / "examples" / "hdd_population.toml")
    t0 = time.perf_counter()
    d = design(sp)
    s = d.population.summary()
    n = s["members"]
    print(
        f"hdd_population ({sp.synthesis.method}): design + verification on {n} members in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    ok1 = s["with"]["stable"] == n
    ok2 = s["worst_ms_increase_db"] <= 0.5
    ok3 = s["worst_pes_change_pct"] <= -20.0
    print(
        f"  stable with the DO on {s['with']['stable']}/{n} members (target 100 %): "
        f"{'met' if ok1 else 'NOT met'}"
    )
    print(
        f"  worst-case Ms {s['with']['ms_db']['max']:.3f} dB vs outer loop alone "
        f"{s['without']['ms_db']['max']:.3f} dB:"
        f" {s['worst_ms_increase_db']:+.3f} dB (target <= +0.5 dB): {'met' if ok2 else 'NOT met'}"
    )
    print(
        f"  worst-case PES variance {s['with']['pes_var']['max']:.4e} vs "
        f"{s['without']['pes_var']['max']:.4e}: "
        f"{s['worst_pes_change_pct']:+.1f} % (target <= -20 %): {'met' if ok3 else 'NOT met'}"
    )
    print(
        f"  disturbance set: worst PES 3-sigma {s['with']['pes_3sigma_exact']['max']:.4e} vs "
        f"{s['without']['pes_3sigma_exact']['max']:.4e} (exact); NRPE 3-sigma (sim) "
        f"{s['with']['nrpe_3sigma_sim']['max']:.4e} vs {s['without']['nrpe_3sigma_sim']['max']:.4e}"
    )
    return ok1 and ok2 and ok3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--targets", action="store_true")
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--bandwidths", default="50,100,200,400")
    ap.add_argument("--chunk", type=int, default=4)
    ap.add_argument("--sim", action="store_true")
    a = ap.parse_args()
    if a.targets:
        sys.exit(0 if targets() else 1)
    cores = os.cpu_count() or 1
    grid = [f"weight.base.bandwidth_hz={a.bandwidths}", "population.design=nominal"]
    print(
        f"sweep of {SPEC.name}: {grid}, population {a.population}, chunk {a.chunk}; {cores} cores"
    )
    throughput(list(range(1, cores + 1)), grid, a.population, a.chunk, a.sim)


if __name__ == "__main__":
    main()
