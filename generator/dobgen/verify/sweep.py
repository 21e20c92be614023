"""Parameter sweeps x plant populations on Dask distributed (issue 13, item 5).

``dobgen sweep SPEC --grid key=v1,v2 ... --population N`` designs the DO at every grid point
(the spec with the dotted ``key`` set to each value, e.g. ``weight.base.bandwidth_hz``) and
verifies each design on the population (:mod:`dobgen.verify.population`, the loop that runs).

Tasks are pure functions of their arguments: one design task per grid point, and member
tasks (``chunk`` members each) that take the design's controllers.  Nothing depends on the
worker, the order of completion or a global random state: the population is drawn from the
spec's ``population.seed`` (the same plants at every grid point), and the simulation noise of
member i comes from ``numpy.random.SeedSequence([seed, i])``, so results are identical for 1
worker and many.  Tasks are submitted in batches (at most ``batch`` in flight).  A failed task
(design error, exception, lost worker) is a row with its parameters and the error; the sweep
goes on.

The cluster is a LocalCluster of process workers with one thread each and BLAS/OpenMP pinned
to one thread, or an existing Dask scheduler (``scheduler`` address).
"""
from __future__ import annotations

import copy
import csv
import io
import itertools
import math
import os
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dobgen.errors import DobgenError, SpecError

PIN = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
ROW_KEYS = ("point", "member_index", "member", "error", "stable_without", "stable_with", "ms_db_without",
            "ms_db_with", "gm_db_without", "gm_db_with", "pm_deg_without", "pm_deg_with", "pes_var_without",
            "pes_var_with", "pes_change_pct", "pes_3sigma_without", "pes_3sigma_with", "nrpe_3sigma_without",
            "nrpe_3sigma_with", "rpe_pp_without", "rpe_pp_with")


# ---------------------------------------------------------------------------
# the grid


@dataclass(frozen=True)
class Axis:
    """One ``--grid`` key and its values."""
    key: str                   # dotted spec path, e.g. weight.base.bandwidth_hz or plant.sections[2].zeta
    values: tuple


def _value(text: str):
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text          # a bare word: a string


def parse_grid(items) -> tuple[Axis, ...]:
    """``["key=v1,v2", ...]`` -> axes; values as TOML scalars (numbers, booleans, strings)."""
    from dobgen.errors import UsageError
    axes = []
    for it in items:
        if "=" not in it:
            raise UsageError("--grid", f"expected key=v1,v2,..., got {it!r}")
        k, v = it.split("=", 1)
        k = k.strip()
        raw = v.split(",")
        if not k or not v.strip():
            raise UsageError("--grid", f"expected key=v1,v2,... with at least one value, got {it!r}")
        if any(not x.strip() for x in raw):
            raise UsageError("--grid", f"an empty value in {it!r} (two commas, or a comma at an end)")
        if any(not part or part.strip() != part for part in k.split(".")):
            raise UsageError("--grid", f"expected a dotted spec key such as weight.base.bandwidth_hz, got {k!r}")
        vals = tuple(_value(x) for x in raw)
        if len(set(map(repr, vals))) != len(vals):
            raise UsageError("--grid", f"a value is given twice in {it!r}")
        if any(a.key == k for a in axes):
            raise UsageError("--grid", f"key {k!r} given twice")
        axes.append(Axis(k, vals))
    return tuple(axes)


def points(axes) -> list[dict]:
    """Every grid point (the product of the axes) as ``{key: value}``; one empty point without axes."""
    if not axes:
        return [{}]
    return [dict(zip([a.key for a in axes], combo)) for combo in itertools.product(*[a.values for a in axes])]


def _set(data: dict, dotted: str, value) -> None:
    node = data
    parts = dotted.split(".")
    for i, p in enumerate(parts):
        idx = None
        if p.endswith("]") and "[" in p:
            p, raw = p[:-1].split("[", 1)
            try:
                idx = int(raw)
            except ValueError:
                raise SpecError(dotted, f"bad index [{raw}]") from None
        last = i == len(parts) - 1
        if idx is None:
            if last:
                node[p] = value
                return
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise SpecError(dotted, f"{p} is not a table")
        else:
            arr = node.get(p)
            if not isinstance(arr, list) or not -len(arr) <= idx < len(arr):
                raise SpecError(dotted, f"{p} has no entry [{idx}]")
            if last:
                arr[idx] = value
                return
            node = arr[idx]


def population_tables(data: dict, n: int | None) -> dict:
    """``--population N``: the nominal plant and N - 1 seeded random members of the ranges."""
    if not n:
        return data
    pop = dict(data.get("population") or {})
    if "population" not in data:
        raise SpecError("--population", "the spec has no [population] table with ranges to sample")
    if n > 1 and not pop.get("loop_gain") and not pop.get("sections"):
        raise SpecError("--population", f"{n} members need ranges to sample (population.loop_gain or "
                        "[[population.sections]]); the spec's [population] has none (its variants are used "
                        "without --population)")
    pop["corners"] = False
    pop["samples"] = n - 1
    pop.pop("variants", None)
    out = dict(data)
    out["population"] = pop
    return out


def point_data(base: dict, point: dict, population_n: int | None) -> dict:
    data = copy.deepcopy(base)
    for k, v in point.items():
        _set(data, k, v)
    return population_tables(data, population_n)


def point_spec(base: dict, point: dict, population_n: int | None):
    from dobgen.spec.parse import parse_spec
    return parse_spec(point_data(base, point, population_n))


# ---------------------------------------------------------------------------
# tasks (run on the workers)


def _pin():
    for k, v in PIN.items():
        os.environ.setdefault(k, v)
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(1)
    except ImportError:  # pragma: no cover
        pass


def _quiet(fn):
    """Run a task with its numerical warnings counted, not printed by the worker."""
    import functools
    import warnings

    @functools.wraps(fn)
    def run(*a, **kw):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out = fn(*a, **kw)
        return out, len(caught)
    return run


@_quiet
def design_task(base: dict, point: dict, population_n: int | None) -> dict:
    """Design at one grid point; the controllers of the loop that runs, or the error."""
    _pin()
    t0 = time.perf_counter()
    try:
        from dobgen.pipeline.design import design
        spec = point_spec(base, point, population_n)
        d = design(spec, population_check=False)
        s = d.sampled
        out = {"ok": True, "C_d": s.C_d.to_dict(), "K_d": s.K_d.to_dict(), "delay": s.delay,
               "shaping": s.shaping.to_dict() if s.shaping is not None else None,
               "nominal_pes_change_pct": -s.pes_improvement_pct,
               "nominal_ms_increase_db": s.with_do.ms_db - s.without.ms_db,
               "chosen_bandwidth_hz": (d.ms_search or {}).get("chosen_bandwidth_hz"),
               "do_order": s.K_d.n}
    except Exception as e:  # noqa: BLE001  a failed task is a result row, not the end of the sweep
        out = {"ok": False, "error": f"{type(e).__name__}: {e}"}
    out["seconds"] = time.perf_counter() - t0
    return out


def member_seed(seed: int, index: int) -> int:
    """The seed of member ``index``: independent of the worker and the chunking."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


@_quiet
def member_task(base: dict, point: dict, population_n: int | None, des: tuple[dict, int], indices: tuple[int, ...],
                seed: int, simulate: bool) -> tuple[list[dict], float]:
    """Rows for members ``indices`` of one grid point's design (``des``: the design task's result)."""
    des = des[0]
    _pin()
    t0 = time.perf_counter()
    rows = []
    try:
        from dobgen.loop.disturbances import disturbance_set
        from dobgen.lti import StateSpace
        from dobgen.plant.population import member_at
        from dobgen.verify.population import evaluate_member
        spec = point_spec(base, point, population_n)
        if not des["ok"]:
            raise DobgenError(f"design failed: {des['error']}")
        C_d, K_d = StateSpace.from_dict(des["C_d"]), StateSpace.from_dict(des["K_d"])
        sh = StateSpace.from_dict(des["shaping"]) if des["shaping"] else None
        ds0 = disturbance_set(spec)
        for i in indices:
            m = member_at(spec, i)
            r = evaluate_member(m, C_d, K_d, des["delay"], replace(ds0, seed=member_seed(seed, i)), sh, simulate)
            rows.append(_row(i, r))
    except Exception as e:  # noqa: BLE001
        done = {r["member_index"] for r in rows}
        msg = str(e) if isinstance(e, DobgenError) else f"{type(e).__name__}: {e}"
        rows += [{"member_index": i, "member": "", "error": msg} for i in indices if i not in done]
    return rows, time.perf_counter() - t0


def _row(i: int, r) -> dict:
    a, b, fa, fb = r.without, r.with_do, r.fig_without, r.fig_with
    return {"member_index": i, "member": r.name, "error": "", "stable_without": a.stable, "stable_with": b.stable,
            "ms_db_without": a.ms_db, "ms_db_with": b.ms_db, "gm_db_without": a.gm_db, "gm_db_with": b.gm_db,
            "pm_deg_without": a.pm_deg, "pm_deg_with": b.pm_deg, "pes_var_without": a.pes_var,
            "pes_var_with": b.pes_var, "pes_change_pct": r.pes_change_pct,
            "pes_3sigma_without": fa.pes_3sigma_sim, "pes_3sigma_with": fb.pes_3sigma_sim,
            "nrpe_3sigma_without": fa.nrpe_3sigma_sim, "nrpe_3sigma_with": fb.nrpe_3sigma_sim,
            "rpe_pp_without": fa.rpe_pp_sim, "rpe_pp_with": fb.rpe_pp_sim}


# ---------------------------------------------------------------------------
# the driver


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Rows (one per grid point x member), timing and the failed evaluations of a sweep."""
    axes: tuple[Axis, ...]
    points: tuple[dict, ...]
    designs: tuple[dict, ...]        # per point (controllers dropped)
    rows: tuple[dict, ...]           # per (point, member), sorted
    members: int
    workers: int
    tasks: int
    wall_s: float = field(compare=False)
    task_s: float = field(compare=False)     # summed compute time inside the tasks
    warnings: int = 0                        # numerical warnings caught inside the tasks

    @property
    def overhead_share(self) -> float:
        """1 - task compute time / (wall time x workers): scheduling, transfer and idle time."""
        return 1.0 - self.task_s / (self.wall_s * self.workers) if self.wall_s > 0 else float("nan")

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r.get("error")]


SCHEDULER_TIMEOUT_S = 10.0
MAX_WORKERS_PER_CORE = 4


def _connect(Client, scheduler: str, timeout_s: float = SCHEDULER_TIMEOUT_S):
    """A Client of the scheduler at ``scheduler``, or a UsageError within ``timeout_s`` (plus 1 s).

    distributed's own ``timeout`` covers the TCP connect, not a peer that accepts the
    connection and never answers the handshake (that hangs until the peer closes): the
    connection is made on a daemon thread and abandoned at the deadline.
    """
    import threading

    from dobgen.errors import UsageError
    box: dict = {}

    def attempt():
        try:
            box["client"] = Client(scheduler, timeout=f"{timeout_s:g}s")
        except BaseException as e:  # noqa: BLE001  reported below, on the caller's thread
            box["error"] = e

    th = threading.Thread(target=attempt, name="dobgen-scheduler-connect", daemon=True)
    th.start()
    th.join(timeout_s + 1.0)
    if th.is_alive():
        raise UsageError("--scheduler", f"the Dask scheduler at {scheduler} accepted the connection but did not "
                         f"answer within {timeout_s:g} s: is it a Dask scheduler (tcp://host:port, default port 8786)?")
    e = box.get("error")
    if e is not None:
        if isinstance(e, (OSError, TimeoutError, ValueError, TypeError)):
            raise UsageError("--scheduler", f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
        raise e
    return box["client"]


def _client(workers: int | None, scheduler: str | None):
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        from dobgen.errors import MissingExtra
        raise MissingExtra("sweeps", "dask.distributed", "sweep") from None
    if scheduler:
        from dobgen.errors import UsageError
        if workers:
            raise UsageError("--workers", "--workers sizes the local cluster; with --scheduler the cluster's own "
                             "workers run the tasks: give one of them")
        client = _connect(Client, scheduler)
        try:   # a scheduler without workers would leave every task waiting, silently
            client.wait_for_workers(1, timeout=SCHEDULER_TIMEOUT_S)
        except (TimeoutError, OSError) as e:
            client.close()
            raise UsageError("--scheduler", f"the Dask scheduler at {scheduler} has no workers (none joined within "
                             f"{SCHEDULER_TIMEOUT_S:g} s): start some (dask worker {scheduler})") from None
        return client, None
    n = workers or os.cpu_count() or 1
    cap = MAX_WORKERS_PER_CORE * (os.cpu_count() or 1)
    if n > cap:
        from dobgen.errors import UsageError
        raise UsageError("--workers", f"{n} local worker processes on {os.cpu_count()} core(s): at most {cap} "
                         f"({MAX_WORKERS_PER_CORE} per core; each is a Python process with its own solvers); "
                         "for more, start a Dask cluster and pass --scheduler")
    with dask.config.set({"distributed.nanny.pre-spawn-environ": dict(PIN),
                          "distributed.worker.daemon": False, "distributed.logging.distributed": "error"}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=50)
        return Client(cluster), cluster


def _progress(label: str, total: int):
    from dobgen.verify.population import _progress_bar
    return _progress_bar(label, total)


def run_sweep(spec_path: str | Path, grid=(), population_n: int | None = None, workers: int | None = None,
              scheduler: str | None = None, chunk: int = 4, batch: int | None = None,
              simulate: bool = False, seed: int | None = None) -> SweepResult:
    """Design and verify every grid point on the population, on Dask."""
    from dobgen.plant.population import member_count
    path = Path(spec_path)
    try:
        base = tomllib.loads(path.read_text())
    except OSError as e:
        raise SpecError("<file>", f"cannot read {path}: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError("<file>", f"{path} is not valid TOML: {e}") from None
    plant = base.get("plant")
    if isinstance(plant, dict) and isinstance(plant.get("frd"), str):   # measured data: relative to the spec
        plant["frd"] = str((path.parent / plant["frd"]).resolve())
    for v in (base.get("population") or {}).get("variants") or []:
        if isinstance(v, dict) and isinstance(v.get("frd"), str):
            v["frd"] = str((path.parent / v["frd"]).resolve())
    axes = parse_grid(grid) if grid and isinstance(grid[0], str) else tuple(grid)
    pts = points(axes)
    specs = [point_spec(base, p, population_n) for p in pts]       # every point validated before any work
    n_mem = member_count(specs[0])
    if any(member_count(s) != n_mem for s in specs):
        raise SpecError("--grid", "the grid changes the number of population members; keep it fixed")
    seed = seed if seed is not None else (specs[0].population.seed if specs[0].population else 1)
    chunks = [tuple(range(i, min(i + chunk, n_mem))) for i in range(0, n_mem, chunk)]
    client, cluster = _client(workers, scheduler)
    try:
        nw = len(client.scheduler_info().get("workers", {})) or (workers or 1)
        window = batch or 4 * nw
        from distributed import as_completed
        t0 = time.perf_counter()
        queue = [(pi, c) for pi in range(len(pts)) for c in chunks]
        left = {pi: len(chunks) for pi in range(len(pts))}
        dfut, designs = {}, {}
        rows: dict[tuple[int, int], dict] = {}
        task_s = 0.0
        n_warn = 0
        ac = as_completed()
        meta = {}

        # the designs first (they gate their members), then the member tasks, at most `window` in flight
        for pi in range(len(pts)):
            dfut[pi] = client.submit(design_task, base, pts[pi], population_n, pure=False)

        def submit(pi, c):
            f = client.submit(member_task, base, pts[pi], population_n, dfut[pi], c, seed, simulate, pure=False)
            meta[f.key] = (pi, c)
            ac.add(f)

        with _progress("sweep", len(queue)) as advance:
            while queue and ac.count() < window:
                submit(*queue.pop(0))
            for f in ac:
                pi, c = meta.pop(f.key)
                try:
                    (got, secs), nw_ = f.result()
                    task_s += secs
                    n_warn += nw_
                except Exception as e:  # noqa: BLE001  lost worker, unpicklable result, ...
                    got = [{"member_index": i, "member": "", "error": f"task failed: {type(e).__name__}: {e}"}
                           for i in c]
                for r in got:
                    rows[(pi, r["member_index"])] = {"point": pi, **r}
                left[pi] -= 1
                if left[pi] == 0:
                    try:
                        d, nw_ = dfut[pi].result()
                        task_s += d["seconds"]
                        n_warn += nw_
                        designs[pi] = {k: v for k, v in d.items() if k not in ("C_d", "K_d", "shaping", "seconds")}
                    except Exception as e:  # noqa: BLE001
                        designs[pi] = {"ok": False, "error": f"task failed: {type(e).__name__}: {e}"}
                    del dfut[pi]
                advance()
                while queue and ac.count() < window:
                    submit(*queue.pop(0))
        wall = time.perf_counter() - t0
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    ordered = tuple(rows[k] for k in sorted(rows))
    return SweepResult(axes, tuple(pts), tuple(designs[i] for i in range(len(pts))), ordered, n_mem, nw,
                       len(chunks) * len(pts) + len(pts), wall, task_s, n_warn)


# ---------------------------------------------------------------------------
# outputs


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return "" if v is None else str(v)


def rows_csv(res: SweepResult) -> str:
    """sweep.csv: one row per grid point and member."""
    keys = [a.key for a in res.axes]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys + list(ROW_KEYS))
    for r in res.rows:
        p = res.points[r["point"]]
        w.writerow([_fmt(p[k]) for k in keys] + [_fmt(r.get(k)) for k in ROW_KEYS])
    return buf.getvalue()


def summary(res: SweepResult) -> list[dict]:
    """Per grid point: design figures and the population's worst case."""
    out = []
    for pi, p in enumerate(res.points):
        rs = [r for r in res.rows if r["point"] == pi and not r.get("error")]
        d = res.designs[pi]
        n = res.members
        ok = [r for r in rs if r["stable_with"]]
        alone = [r for r in rs if r["stable_without"]]
        row = {**p, "design_ok": d.get("ok", False), "design_error": d.get("error", ""),
               "members": n, "evaluated": len(rs), "stable_with": len(ok), "stable_without": len(alone),
               "fraction_stable_with": len(ok) / n if n else float("nan")}
        all_ok = len(ok) == n and len(alone) == n
        ms1 = max((r["ms_db_with"] for r in ok), default=float("nan"))
        ms0 = max((r["ms_db_without"] for r in alone), default=float("nan"))
        pv1 = max((r["pes_var_with"] for r in ok), default=float("nan"))
        pv0 = max((r["pes_var_without"] for r in alone), default=float("nan"))
        row.update({"worst_ms_db_with": ms1 if len(ok) == n else float("inf"), "worst_ms_db_without": ms0 if len(alone) == n else float("inf"),
                    "worst_ms_increase_db": (ms1 - ms0) if all_ok else float("inf"),
                    "worst_pes_change_pct": 100 * (pv1 / pv0 - 1) if all_ok else float("inf"),
                    "mean_pes_change_pct": float(np.mean([r["pes_change_pct"] for r in ok])) if ok else float("nan"),
                    "nominal_pes_change_pct": d.get("nominal_pes_change_pct"),
                    "nominal_ms_increase_db": d.get("nominal_ms_increase_db"),
                    "chosen_bandwidth_hz": d.get("chosen_bandwidth_hz")})
        out.append(row)
    return out


def summary_csv(res: SweepResult) -> str:
    """sweep_summary.csv: one row per grid point (worst case, fraction stable)."""
    rows = summary(res)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    keys = list(rows[0].keys()) if rows else []
    w.writerow(keys)
    for r in rows:
        w.writerow([_fmt(r[k]) for k in keys])
    return buf.getvalue()


def render(res: SweepResult) -> str:
    """sweep.md: the summary table and the failed evaluations."""
    keys = [a.key for a in res.axes]
    out = ["# Sweep", "", f"{len(res.points)} grid point(s) x {res.members} population member(s); the design is "
           "made at each grid point on the nominal plant and verified on every member (the loop that runs).", "",
           "| " + " | ".join(keys + ["design", "stable with DO", "worst Ms with / without (dB)",
                                     "worst-case PES change %", "mean PES change %"]) + " |",
           "|" + "---|" * (len(keys) + 5)]
    for r in summary(res):
        des = "ok" if r["design_ok"] else f"failed: {r['design_error']}"
        out.append("| " + " | ".join([_fmt(r[k]) for k in keys] + [
            des, f"{r['stable_with']} / {r['members']}",
            f"{r['worst_ms_db_with']:.2f} / {r['worst_ms_db_without']:.2f}",
            f"{r['worst_pes_change_pct']:+.1f}", f"{r['mean_pes_change_pct']:+.1f}"]) + " |")
    bad = res.failed
    if bad:
        out += ["", f"{len(bad)} member evaluation(s) failed (listed with their parameters):", ""]
        for r in bad[:50]:
            p = res.points[r["point"]]
            out.append(f"- {', '.join(f'{k}={p[k]}' for k in keys)} member {r['member_index']}: {r['error']}")
    return "\n".join(out) + "\n"


def make_plots(res: SweepResult, outdir: Path) -> list[Path]:
    """sweep.png (with matplotlib): the worst-case figures over the grid."""
    from dobgen.verify.population import PNG_META, figure
    if figure() is None:
        return []
    rows = summary(res)
    varying = [a for a in res.axes if len(a.values) > 1]
    one = len(varying) == 1 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in varying[0].values)
    x = [r[varying[0].key] for r in rows] if one else list(range(len(rows)))
    fig, ax = figure(3, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(x, [r["fraction_stable_with"] for r in rows], "o-")
    ax[0].set_ylabel("fraction stable (DO)")
    ax[1].plot(x, [r["worst_ms_db_with"] for r in rows], "o-", label="with DO")
    ax[1].plot(x, [r["worst_ms_db_without"] for r in rows], "s--", label="outer loop alone")
    ax[1].set_ylabel("worst-case Ms (dB)")
    ax[1].legend()
    ax[2].plot(x, [r["worst_pes_change_pct"] for r in rows], "o-", label="worst case")
    ax[2].plot(x, [r["mean_pes_change_pct"] for r in rows], "s--", label="mean")
    ax[2].set_ylabel("PES variance change (%)")
    ax[2].legend()
    ax[2].set_xlabel(varying[0].key if one else "grid point")
    if one and all(v > 0 for v in x):
        ax[2].set_xscale("log")
    fig.tight_layout()
    f = Path(outdir) / "sweep.png"
    fig.savefig(f, dpi=90, metadata=PNG_META)
    return [f]


def write_outputs(res: SweepResult, outdir: Path) -> None:
    """Write sweep.csv, sweep_summary.csv, sweep.md and sweep.png into ``outdir``."""
    outdir = Path(outdir)
    (outdir / "sweep.csv").write_text(rows_csv(res))
    (outdir / "sweep_summary.csv").write_text(summary_csv(res))
    (outdir / "sweep.md").write_text(render(res))
    try:
        import pyarrow  # noqa: F401
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq
        pq.write_table(pcsv.read_csv(io.BytesIO(rows_csv(res).encode())), outdir / "sweep.parquet")
    except ImportError:
        pass
    make_plots(res, outdir)
