"""Parameter sweeps x plant populations on Dask distributed.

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

import math
import os
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dobgen.app import progress
from dobgen.errors import DobgenError, MissingExtra, SpecError, UsageError
from dobgen.loop.disturbances import disturbance_set
from dobgen.loop.population import evaluate_member
from dobgen.lti import StateSpace
from dobgen.pipeline.design import design
from dobgen.plant.population import member_at, member_count
from dobgen.spec.reader import MAX_SPEC_BYTES, read_regular
from dobgen.verify.grid import Axis, parse_grid, point_data, point_spec, points, population_tables

__all__ = [
    "Axis",
    "MAX_WORKERS_PER_CORE",
    "PIN",
    "ROW_KEYS",
    "SCHEDULER_TIMEOUT_S",
    "SweepResult",
    "client_for",
    "pin_threads",
    "design_task",
    "member_seed",
    "member_task",
    "parse_grid",
    "point_data",
    "point_spec",
    "points",
    "population_tables",
    "run_sweep",
    "summary",
]

PIN = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
ROW_KEYS = (
    "point",
    "member_index",
    "member",
    "error",
    "stable_without",
    "stable_with",
    "ms_db_without",
    "ms_db_with",
    "gm_db_without",
    "gm_db_with",
    "pm_deg_without",
    "pm_deg_with",
    "pes_var_without",
    "pes_var_with",
    "pes_change_pct",
    "pes_3sigma_without",
    "pes_3sigma_with",
    "nrpe_3sigma_without",
    "nrpe_3sigma_with",
    "rpe_pp_without",
    "rpe_pp_with",
)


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
        spec = point_spec(base, point, population_n)
        d = design(spec, population_check=False)
        s = d.sampled
        out = {
            "ok": True,
            "C_d": s.loop.C_d.to_dict(),
            "K_d": s.K_d.to_dict(),
            "delay": s.loop.delay,
            "shaping": s.loop.shaping.to_dict() if s.loop.shaping is not None else None,
            "nominal_pes_change_pct": -s.pes_improvement_pct,
            "nominal_ms_increase_db": s.with_do.ms_db - s.without.ms_db,
            "chosen_bandwidth_hz": (d.ms_search or {}).get("chosen_bandwidth_hz"),
            "do_order": s.K_d.n,
        }
    except Exception as e:  # noqa: BLE001  a failed task is a result row, not the end of the sweep
        out = {"ok": False, "error": f"{type(e).__name__}: {e}"}
    out["seconds"] = time.perf_counter() - t0
    return out


def member_seed(seed: int, index: int) -> int:
    """The seed of member ``index``: independent of the worker and the chunking."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


@_quiet
def member_task(
    base: dict,
    point: dict,
    population_n: int | None,
    des: tuple[dict, int],
    indices: tuple[int, ...],
    seed: int,
    simulate: bool,
) -> tuple[list[dict], float]:
    """Rows for members ``indices`` of one grid point's design (``des``: the design task's
    result)."""
    des = des[0]
    _pin()
    t0 = time.perf_counter()
    rows = []
    try:
        spec = point_spec(base, point, population_n)
        if not des["ok"]:
            raise DobgenError(f"design failed: {des['error']}")
        C_d, K_d = StateSpace.from_dict(des["C_d"]), StateSpace.from_dict(des["K_d"])
        sh = StateSpace.from_dict(des["shaping"]) if des["shaping"] else None
        ds0 = disturbance_set(spec)
        for i in indices:
            m = member_at(spec, i)
            r = evaluate_member(
                m, C_d, K_d, des["delay"], replace(ds0, seed=member_seed(seed, i)), sh, simulate
            )
            rows.append(_row(i, r))
    except Exception as e:  # noqa: BLE001
        done = {r["member_index"] for r in rows}
        msg = str(e) if isinstance(e, DobgenError) else f"{type(e).__name__}: {e}"
        rows += [{"member_index": i, "member": "", "error": msg} for i in indices if i not in done]
    return rows, time.perf_counter() - t0


def _row(i: int, r) -> dict:
    a, b, fa, fb = r.without, r.with_do, r.fig_without, r.fig_with
    return {
        "member_index": i,
        "member": r.name,
        "error": "",
        "stable_without": a.stable,
        "stable_with": b.stable,
        "ms_db_without": a.ms_db,
        "ms_db_with": b.ms_db,
        "gm_db_without": a.gm_db,
        "gm_db_with": b.gm_db,
        "pm_deg_without": a.pm_deg,
        "pm_deg_with": b.pm_deg,
        "pes_var_without": a.pes_var,
        "pes_var_with": b.pes_var,
        "pes_change_pct": r.pes_change_pct,
        "pes_3sigma_without": fa.pes_3sigma_sim,
        "pes_3sigma_with": fb.pes_3sigma_sim,
        "nrpe_3sigma_without": fa.nrpe_3sigma_sim,
        "nrpe_3sigma_with": fb.nrpe_3sigma_sim,
        "rpe_pp_without": fa.rpe_pp_sim,
        "rpe_pp_with": fb.rpe_pp_sim,
    }


# ---------------------------------------------------------------------------
# the driver


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Rows (one per grid point x member), timing and the failed evaluations of a sweep."""

    axes: tuple[Axis, ...]
    points: tuple[dict, ...]
    designs: tuple[dict, ...]  # per point (controllers dropped)
    rows: tuple[dict, ...]  # per (point, member), sorted
    members: int
    workers: int
    tasks: int
    wall_s: float = field(compare=False)
    task_s: float = field(compare=False)  # summed compute time inside the tasks
    warnings: int = 0  # numerical warnings caught inside the tasks

    @property
    def overhead_share(self) -> float:
        """1 - task compute time / (wall time x workers): scheduling, transfer and idle time."""
        return 1.0 - self.task_s / (self.wall_s * self.workers) if self.wall_s > 0 else float("nan")

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r.get("error")]


SCHEDULER_TIMEOUT_S = 10.0
MAX_GRID_POINTS = 10_000  # grid points of one sweep: each is a full design
MAX_WORKERS_PER_CORE = 4


SCHEMES = ("tcp", "tls", "ws", "wss", "inproc")


def _check_address(scheduler: str) -> None:
    """A scheduler address dobgen can hand to Dask: scheme://host:port (port 1..65535)."""
    from urllib.parse import urlsplit

    bad = UsageError(
        "--scheduler",
        f"{scheduler!r} is not a scheduler address: expected scheme://host:port with a scheme "
        f"among {', '.join(SCHEMES)} and a port 1..65535 (e.g. tcp://127.0.0.1:8786)",
    )
    try:
        u = urlsplit(scheduler)
        port = u.port
    except ValueError:
        raise bad from None
    if u.scheme == "inproc" and u.netloc:  # an in-process scheduler: inproc://host/pid/n
        return
    if u.scheme not in SCHEMES or not u.hostname or port is None:
        raise bad
    if u.path not in ("", "/") or u.query or u.fragment or (port is not None and port < 1):
        raise bad


def _connect(Client, scheduler: str, timeout_s: float = SCHEDULER_TIMEOUT_S):
    """A Client of the scheduler at ``scheduler``, or a UsageError within ``timeout_s`` (plus 1 s).

    distributed's own ``timeout`` covers the TCP connect, not a peer that accepts the
    connection and never answers the handshake (that hangs until the peer closes): the
    connection is made on a daemon thread and abandoned at the deadline.
    """
    import threading

    _check_address(scheduler)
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
        raise UsageError(
            "--scheduler",
            f"the Dask scheduler at {scheduler} accepted the connection but did not "
            f"answer within {timeout_s:g} s: is it a Dask scheduler (tcp://host:port, default "
            "port 8786)?",
        )
    e = box.get("error")
    if e is not None:
        if isinstance(e, (OSError, TimeoutError, ValueError, TypeError)):
            raise UsageError(
                "--scheduler", f"cannot reach the Dask scheduler at {scheduler}: {e}"
            ) from None
        raise e
    return box["client"]


def _client(workers: int | None, scheduler: str | None):
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise MissingExtra("sweeps", "dask.distributed", "sweep") from None
    if scheduler:
        if workers:
            raise UsageError(
                "--workers",
                "--workers sizes the local cluster; with --scheduler the cluster's own "
                "workers run the tasks: give one of them",
            )
        client = _connect(Client, scheduler)
        try:  # a scheduler without workers would leave every task waiting, silently
            client.wait_for_workers(1, timeout=SCHEDULER_TIMEOUT_S)
        except (TimeoutError, OSError):
            client.close()
            raise UsageError(
                "--scheduler",
                f"the Dask scheduler at {scheduler} has no workers (none joined within "
                f"{SCHEDULER_TIMEOUT_S:g} s): start some (dask worker {scheduler})",
            ) from None
        return client, None
    n = workers or os.cpu_count() or 1
    cap = MAX_WORKERS_PER_CORE * (os.cpu_count() or 1)
    if n > cap:
        raise UsageError(
            "--workers",
            f"{n} local worker processes on {os.cpu_count()} core(s): at most {cap} "
            f"({MAX_WORKERS_PER_CORE} per core; each is a Python process with its own solvers); "
            "for more, start a Dask cluster and pass --scheduler",
        )
    with dask.config.set(
        {
            "distributed.nanny.pre-spawn-environ": dict(PIN),
            "distributed.worker.daemon": False,
            "distributed.logging.distributed": "error",
        }
    ):
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=50,
        )
        return Client(cluster), cluster


#: the cluster of a sweep (also the multi-actuator sweep's): (client, local cluster or None)
client_for = _client
#: pin BLAS/OpenMP to one thread in a task
pin_threads = _pin


def _progress(label: str, total: int):
    return progress.bar(label, total)


def _read_base(path: Path) -> dict:
    """The spec's TOML data, its measured-data paths made absolute (relative to the spec)."""
    raw = read_regular(path, "<file>", MAX_SPEC_BYTES)  # a FIFO or device is refused at once
    try:
        base = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise SpecError("<file>", f"{path} is not UTF-8 text (byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError("<file>", f"{path} is not valid TOML: {e}") from None
    except RecursionError:
        raise SpecError("<file>", f"{path} nests tables or arrays too deeply") from None
    plant = base.get("plant")
    if isinstance(plant, dict) and isinstance(
        plant.get("frd"), str
    ):  # measured data: relative to the spec
        plant["frd"] = str((path.parent / plant["frd"]).resolve())
    for v in (base.get("population") or {}).get("variants") or []:
        if isinstance(v, dict) and isinstance(v.get("frd"), str):
            v["frd"] = str((path.parent / v["frd"]).resolve())
    return base


def _member_result(f, c) -> tuple[list[dict], float, int]:
    """The rows of a finished member task (a failed task: one error row per member)."""
    try:
        (got, secs), nw_ = f.result()
        return got, secs, nw_
    except Exception as e:  # noqa: BLE001  lost worker, unpicklable result, ...
        err = f"task failed: {type(e).__name__}: {e}"
        return [{"member_index": i, "member": "", "error": err} for i in c], 0.0, 0


def _design_result(fut) -> tuple[dict, float, int]:
    """The figures of a finished design task (without its systems), or its error."""
    try:
        d, nw_ = fut.result()
    except Exception as e:  # noqa: BLE001
        return {"ok": False, "error": f"task failed: {type(e).__name__}: {e}"}, 0.0, 0
    keep = {k: v for k, v in d.items() if k not in ("C_d", "K_d", "shaping", "seconds")}
    return keep, d["seconds"], nw_


def _members_and_seed(base: dict, pts, population_n, seed) -> tuple[int, int]:
    """Every point's spec validated before any work; the (fixed) member count and the seed."""
    specs = [point_spec(base, p, population_n) for p in pts]
    n_mem = member_count(specs[0])
    if any(member_count(s) != n_mem for s in specs):
        raise SpecError(
            "--grid", "the grid changes the number of population members; keep it fixed"
        )
    seed = seed if seed is not None else (specs[0].population.seed if specs[0].population else 1)
    return n_mem, seed


def run_sweep(
    spec_path: str | Path,
    grid=(),
    population_n: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    chunk: int = 4,
    batch: int | None = None,
    simulate: bool = False,
    seed: int | None = None,
) -> SweepResult:
    """Design and verify every grid point on the population, on Dask."""
    base = _read_base(Path(spec_path))
    axes = parse_grid(grid) if grid and isinstance(grid[0], str) else tuple(grid)
    n_points = math.prod(len(a.values) for a in axes)
    if n_points > MAX_GRID_POINTS:
        raise UsageError(
            "--grid",
            f"the grid has {n_points} points (the product of its axes); at most "
            f"{MAX_GRID_POINTS}: each point is a full design",
        )
    pts = points(axes)
    n_mem, seed = _members_and_seed(base, pts, population_n, seed)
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

        # the designs first (they gate their members), then the member tasks, at most `window` in
        # flight
        for pi in range(len(pts)):
            dfut[pi] = client.submit(design_task, base, pts[pi], population_n, pure=False)

        def submit(pi, c):
            f = client.submit(
                member_task, base, pts[pi], population_n, dfut[pi], c, seed, simulate, pure=False
            )
            meta[f.key] = (pi, c)
            ac.add(f)

        with _progress("sweep", len(queue)) as advance:
            while queue and ac.count() < window:
                submit(*queue.pop(0))
            for f in ac:
                pi, c = meta.pop(f.key)
                got, secs, nw_ = _member_result(f, c)
                task_s += secs
                n_warn += nw_
                for r in got:
                    rows[(pi, r["member_index"])] = {"point": pi, **r}
                left[pi] -= 1
                if left[pi] == 0:
                    designs[pi], secs, nw_ = _design_result(dfut[pi])
                    task_s += secs
                    n_warn += nw_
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
    tasks = len(chunks) * len(pts) + len(pts)
    designs_t = tuple(designs[i] for i in range(len(pts)))
    return SweepResult(axes, tuple(pts), designs_t, ordered, n_mem, nw, tasks, wall, task_s, n_warn)


# ---------------------------------------------------------------------------
# results


def summary(res: SweepResult) -> list[dict]:
    """Per grid point: design figures and the population's worst case."""
    out = []
    for pi, p in enumerate(res.points):
        rs = [r for r in res.rows if r["point"] == pi and not r.get("error")]
        d = res.designs[pi]
        n = res.members
        ok = [r for r in rs if r["stable_with"]]
        alone = [r for r in rs if r["stable_without"]]
        row = {
            **p,
            "design_ok": d.get("ok", False),
            "design_error": d.get("error", ""),
            "members": n,
            "evaluated": len(rs),
            "stable_with": len(ok),
            "stable_without": len(alone),
            "fraction_stable_with": len(ok) / n if n else float("nan"),
        }
        all_ok = len(ok) == n and len(alone) == n
        ms1 = max((r["ms_db_with"] for r in ok), default=float("nan"))
        ms0 = max((r["ms_db_without"] for r in alone), default=float("nan"))
        pv1 = max((r["pes_var_with"] for r in ok), default=float("nan"))
        pv0 = max((r["pes_var_without"] for r in alone), default=float("nan"))
        row.update(
            {
                "worst_ms_db_with": ms1 if len(ok) == n else float("inf"),
                "worst_ms_db_without": ms0 if len(alone) == n else float("inf"),
                "worst_ms_increase_db": (ms1 - ms0) if all_ok else float("inf"),
                "worst_pes_change_pct": 100 * (pv1 / pv0 - 1) if all_ok else float("inf"),
                "mean_pes_change_pct": float(np.mean([r["pes_change_pct"] for r in ok]))
                if ok
                else float("nan"),
                "nominal_pes_change_pct": d.get("nominal_pes_change_pct"),
                "nominal_ms_increase_db": d.get("nominal_ms_increase_db"),
                "chosen_bandwidth_hz": d.get("chosen_bandwidth_hz"),
            }
        )
        out.append(row)
    return out
