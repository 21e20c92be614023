"""Multi-actuator sweeps on Dask: designs at the grid points x the cases x noise seed sets.

``dobgen sweep SPEC`` for a multi-actuator SPEC: every grid point (``--grid design.KEY=...``,
keys of the ``[design]`` table; no grid: the spec as it is) is one design task (the loops
without the DO, the convex DO, its exact figures per case); every (point, case, seed set) is
one simulation task (the benchmark-structure simulation without and with the point's DO).
Seed set j is :func:`dobgen.verify.multi_verify.seed_set` (0: the benchmark's seeds 1..N),
so ``--population N`` gives N seed sets per case.

Tasks are pure functions of their arguments (the problem, the options, the case index, the
seeds); nothing depends on the worker, the order of completion or a global random state, so
the rows are identical for 1 worker and many.  A failed design is reported in its point's
row; its simulation rows carry the error.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from dobgen.errors import DobgenError, UsageError
from dobgen.multi.design import baseline, design
from dobgen.multi.design_file import figures_row
from dobgen.multi.problem import Problem
from dobgen.multi.run import options_for
from dobgen.multi.simulate import simulate
from dobgen.multi.spec import design_options, load
from dobgen.verify.grid import parse_grid, points
from dobgen.verify.multi_verify import seed_set
from dobgen.verify.sweep import MAX_GRID_POINTS, client_for, pin_threads

#: simulations of one sweep (points x cases x seed sets)
MAX_SIM_TASKS = 10_000

__all__ = [
    "MAX_SIM_TASKS",
    "MultiSweep",
    "multi_design_task",
    "multi_sim_task",
    "run_multi_sweep",
    "point_problem",
    "render",
]


@dataclass
class MultiSweep:
    """Grid points, per point the design's summary, the simulation rows (sorted by point,
    case, seed set), the worker count and the wall time."""

    points: tuple
    designs: tuple
    rows: tuple
    workers: int
    tasks: int
    wall_s: float


def point_problem(p: Problem, point: dict) -> Problem:
    """The problem with the point's ``design.KEY`` values in its [design] table (checked)."""
    d = dict(p.meta.get("design", {}))
    for k, v in point.items():
        if not k.startswith("design.") or k.count(".") != 1:
            raise UsageError(
                "--grid", f"multi-actuator sweeps vary [design] keys (design.n_fir=...), got {k!r}"
            )
        d[k.split(".", 1)[1]] = v
    q = dataclasses.replace(p, meta={**p.meta, "design": d})
    design_options(q)
    return q


def multi_design_task(p: Problem, point: dict) -> dict:
    """Design at one grid point: the DO and the exact figures per case, or the error."""
    pin_threads()
    try:
        q = point_problem(p, point)
        loops, base = baseline(q)
        d = design(q, options_for(q), loops, base)
    except DobgenError as exc:
        return {"ok": False, "error": str(exc), "do": None}
    names = [c.name for c in q.cases]
    return {
        "ok": True,
        "error": "",
        "do": d.do,
        "without_do": [figures_row(n, f) for n, f in zip(names, d.base)],
        "with_do": [figures_row(n, f) for n, f in zip(names, d.figures)],
        "order": int(d.do.n),
    }


def _sim(p, i, do, seeds, seconds, drop):
    r = simulate(p, p.cases[i], do=do, seconds=seconds, drop=drop, seeds=seeds)
    return float(r.three_sigma_pct), {k: float(v * 1e9) for k, v in sorted(r.max_abs.items())}


def multi_sim_task(p, dres, pi, i, j, seconds, drop) -> dict:
    """One (point, case, seed set): the simulation without and with the point's DO."""
    pin_threads()
    seeds = seed_set(p, j)
    row = {"point": pi, "case": p.cases[i].name, "case_index": i, "seed_set": j, "error": ""}
    row["sim_without_pct"], row["max_abs_without_nm"] = _sim(p, i, None, seeds, seconds, drop)
    if not dres["ok"]:
        row.update(sim_with_pct=None, max_abs_with_nm=None, error=dres["error"])
    elif not dres["with_do"][i]["stable"]:
        row.update(sim_with_pct=None, max_abs_with_nm=None, error="unstable with the DO")
    else:
        row["sim_with_pct"], row["max_abs_with_nm"] = _sim(p, i, dres["do"], seeds, seconds, drop)
    return row


def _design_summary(d: dict) -> dict:
    if not d["ok"]:
        return {"ok": False, "error": d["error"]}
    w = [r["three_sigma_pct"] for r in d["with_do"]]
    return {
        "ok": True,
        "error": "",
        "order": d["order"],
        "stable_with_do": int(sum(r["stable"] for r in d["with_do"])),
        "worst_without_pct": max(r["three_sigma_pct"] for r in d["without_do"]),
        "worst_with_pct": None if any(x is None for x in w) else max(w),
        "with_do": d["with_do"],
    }


def run_multi_sweep(
    spec_path,
    grid=(),
    n_sets: int = 1,
    workers: int | None = None,
    scheduler: str | None = None,
    seconds: float = 1.1,
    drop: float = 0.1,
) -> MultiSweep:
    """See the module docstring; every point's options are checked before any task runs."""
    p = load(spec_path)
    axes = parse_grid(grid) if grid and isinstance(grid[0], str) else tuple(grid)
    if math.prod(len(a.values) for a in axes) > MAX_GRID_POINTS:
        raise UsageError("--grid", f"at most {MAX_GRID_POINTS} points: each is a full design")
    if n_sets < 1:
        raise UsageError("--population", "at least one seed set")
    pts = points(axes)
    n_tasks = len(pts) * len(p.cases) * n_sets
    if n_tasks > MAX_SIM_TASKS:
        raise UsageError(
            "--population",
            f"{len(pts)} point(s) x {len(p.cases)} cases x {n_sets} seed sets = {n_tasks} "
            f"simulations; at most {MAX_SIM_TASKS} (each is a {seconds:g} s run at ts/n_fine)",
        )
    for pt in pts:
        point_problem(p, pt)
    client, cluster = client_for(workers, scheduler)
    try:
        nw = len(client.scheduler_info().get("workers", {})) or (workers or 1)
        t0 = time.perf_counter()
        dfut = [client.submit(multi_design_task, p, pt, pure=False) for pt in pts]
        futs = [
            client.submit(multi_sim_task, p, dfut[pi], pi, i, j, seconds, drop, pure=False)
            for pi in range(len(pts))
            for i in range(len(p.cases))
            for j in range(n_sets)
        ]
        rows = client.gather(futs)
        designs = [_design_summary(d) for d in client.gather(dfut)]
        wall = time.perf_counter() - t0
    finally:
        _close(client, cluster)
    rows = sorted(rows, key=lambda r: (r["point"], r["case_index"], r["seed_set"]))
    return MultiSweep(tuple(pts), tuple(designs), tuple(rows), nw, len(dfut) + len(futs), wall)


def _close(client, cluster) -> None:
    """Close with short timeouts and no exception of its own: a signal's cleanup (SIGTERM
    during a sweep) must not wait a minute on the scheduler or end in a traceback."""
    for obj in (client, cluster):
        if obj is None:
            continue
        try:
            obj.close(timeout=5)
        except (TimeoutError, OSError, RuntimeError):
            pass


def _f(x, fmt=".3f"):
    return "-" if x is None else format(x, fmt)


def _worst(vals):
    vals = [v for v in vals if v is not None]
    return max(vals) if vals else None


def render(s: MultiSweep) -> str:
    """Per grid point: the design (order, stable cases, exact worst case) and the simulated
    worst and mean over the cases x seed sets, without and with the DO."""
    out = [
        "| point | DO order | stable with DO | exact worst % Tp, no DO → DO | sim worst % Tp, "
        "no DO → DO | sim mean % Tp, no DO → DO | runs |",
        "|---|---|---|---|---|---|---|",
    ]
    for pi, (pt, d) in enumerate(zip(s.points, s.designs)):
        rs = [r for r in s.rows if r["point"] == pi]
        label = ", ".join(f"{k}={v}" for k, v in pt.items()) or "(spec)"
        if not d["ok"]:
            out.append(f"| {label} | design failed: {d['error']} | | | | | {len(rs)} |")
            continue
        w0, w1 = [r["sim_without_pct"] for r in rs], [r["sim_with_pct"] for r in rs]
        m1 = None if any(x is None for x in w1) else float(np.mean(w1))
        out.append(
            f"| {label} | {d['order']} | {d['stable_with_do']}/{len(d['with_do'])} | "
            f"{_f(d['worst_without_pct'])} → {_f(d['worst_with_pct'])} | "
            f"{_f(_worst(w0))} → {_f(_worst(w1))} | {_f(float(np.mean(w0)))} → {_f(m1)} | "
            f"{len(rs)} |"
        )
    return "\n".join(out) + "\n"
