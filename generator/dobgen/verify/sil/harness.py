"""One SIL job: the controller node (a real process) against the Python plant over SocketCAN.

Start-up is a handshake, not a timer: the plant side opens the bus (and the candump
recorder) first, then starts the node and waits for its READY frame; control frames are
resent until acknowledged.  Lockstep: the plant sends y[k] and waits for u[k].  With a
one-sample computation delay y[k+1] does not depend on u[k], so two sensor frames are kept
in flight.  The same loop is then run in Python with the controller model (bit-exact for
the fixed-point formats) and the traces are compared.  Waits: :mod:`dobgen.verify.sil.link`.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dobgen.app import progress
from dobgen.verify.sil import frames as fr
from dobgen.verify.sil.bus import BusConfig
from dobgen.verify.sil.link import (
    LATE_MS,
    REPLY_HANG_S,
    SILENT_STOP,
    START_LIMIT_S,
    WATCHDOG_MS,
    Link,
    PhaseResult,
)
from dobgen.verify.sil.models import Plant, controller_model

__all__ = [
    "Faults",
    "PhaseResult",
    "disturbance",
    "run_bus_phase",
    "run_reference",
    "run_job",
    "run_pingpong",
    "LATE_MS",
]


@dataclass
class Faults:
    drop: float = 0.0
    corrupt: float = 0.0
    delay_ms: float = 0.0
    kill_node: bool = False

    @property
    def any(self) -> bool:
        return bool(self.drop or self.corrupt or self.delay_ms or self.kill_node)

    @staticmethod
    def parse(text: str | None) -> Faults:
        f = Faults()
        if not text:
            return f
        for item in text.split(","):
            item = item.strip()
            if not item:
                continue
            if item == "kill-node":
                f.kill_node = True
                continue
            if "=" not in item:
                raise ValueError(
                    f"bad --inject item {item!r}; valid: drop=P, corrupt=P, delay=MS, kill-node"
                )
            k, v = item.split("=", 1)
            try:
                x = float(v)
            except ValueError:
                raise ValueError(f"bad --inject value {item!r}: expected a number") from None
            if k == "drop":
                f.drop = x
            elif k == "corrupt":
                f.corrupt = x
            elif k == "delay":
                f.delay_ms = x
            else:
                raise ValueError(
                    f"unknown --inject item {k!r}; valid: drop=P, corrupt=P, delay=MS, kill-node"
                )
            if k in ("drop", "corrupt") and not 0 <= x <= 0.5:
                raise ValueError(f"--inject {k} probability must be in [0, 0.5], got {x}")
            if k == "delay" and not 0 <= x <= 10000:
                raise ValueError(f"--inject delay must be 0..10000 ms, got {x}")
        return f


def disturbance(model: dict, n: int, seed: int) -> np.ndarray:
    """The plant-input disturbance of a phase (white, or white through the spec's low-pass)."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(n)
    d = model.get("disturbance", {"kind": "white"})
    if d.get("kind") == "lowpass":
        from scipy.signal import cont2discrete, lfilter

        num, den = np.array([1.0]), np.array([1.0])
        for _ in range(int(d["order"])):
            den = np.polymul(den, [1.0 / d["corner_rad_s"], 1.0])
        nd, dd, _ = cont2discrete((num, den), 1.0 / model["fs"], method="zoh")
        e = lfilter(np.ravel(nd), dd, e)
    return e


def _stepper(plant):
    """``v -> y'``: the plant's fused step, or ``x <- A x + B v`` for a plant given as A, B, x."""
    step = getattr(plant, "step", None)
    if step is not None:
        return step

    def linear(v):
        plant.x = plant.A @ plant.x + plant.B * v
        return plant.output()

    return linear


def _loop(model, plant, w, steps, stepper, res: PhaseResult):
    """The closed loop with `stepper(k, yq) -> (status, u or None)` as the controller side."""
    delay = model["delay"]
    plant.reset()
    advance = _stepper(plant)
    u_hist: list[float] = []
    last_u = 0 if model["format"] != "float32" else 0.0
    y = plant.output()
    for k in range(steps):
        yq = plant.quantize_y(y)
        st, u = stepper(k, yq)
        if u is None:
            res.missing.append(k)
            u = last_u
        last_u = u
        res.y.append(yq)
        res.u.append(u)
        res.status.append(st)
        u_hist.append(plant.u_physical(u))
        applied = (u_hist[k - 1] if k else 0.0) if delay else u_hist[k]
        y = advance(w[k] + applied)
    return res


def _missing(link, k: int, res: PhaseResult) -> bool:
    """Record a missing reply; True when the node has ended (the phase stops)."""
    res.missing.append(k)
    if link.node.poll() is not None:
        res.events.append(
            f"step {k}: controller process ended with {_exit_text(link.node.returncode)}"
        )
        return True
    if not link.faults.any and res.missing[-SILENT_STOP:] == list(
        range(k - SILENT_STOP + 1, k + 1)
    ):
        res.events.append(
            f"step {k}: no reply for {SILENT_STOP} steps in a row (waiting "
            f"{link.reply_timeout():.0f} s each): the node does not answer; phase stopped"
        )
        return True
    if (k + 1) & 0xFF in link.early:
        res.events.append(f"step {k}: reply missing (the reply to step {k + 1} came first)")
    else:
        res.events.append(
            f"step {k}: no reply from the node within {link.reply_timeout() * 1000:.0f} ms"
        )
    return False


def run_bus_phase(link: Link, model, plant, w, steps) -> PhaseResult:
    """Over the bus, pipelined by one frame when the loop has a computation delay."""
    res = PhaseResult()
    fmt = model["format"]
    delay = model["delay"]
    plant.reset()
    advance = _stepper(plant)
    quantize, u_physical, decode = plant.quantize_y, plant.u_physical, fr.decode_value
    send, recv = link.send_sensor, link.recv_reply
    u_hist: list[float] = []
    last_u = 0 if fmt != "float32" else 0.0
    yq = quantize(plant.output())
    send(0, yq, res)
    res.y.append(yq)
    # a bar on the terminal when run in-process (native bus); lines in the VM's log
    bar = progress.current()
    bar.bar_start(f"SIL steps over the bus ({fmt})", steps)
    for k in range(steps):
        if k % 100 == 99:
            bar.bar_advance(100)
        if delay and k + 1 < steps:  # y[k+1] needs only u[k-1]: send it before waiting for u[k]
            yq = quantize(advance(w[k] + (u_hist[k - 1] if k else 0.0)))
            send(k + 1, yq, res)
            res.y.append(yq)
        rep = recv(k, res)
        if rep is None:
            if _missing(link, k, res):
                break
            u, st = last_u, -1
        else:
            st, value, aux = rep
            if st & fr.ST_LOST:
                res.events.append(f"step {k}: node reports lost sensor frames (lost_total {aux})")
            u = decode(fmt, value)
        last_u = u
        res.u.append(u)
        res.status.append(st)
        u_hist.append(u_physical(u))
        if not delay and k + 1 < steps:
            yq = quantize(advance(w[k] + u_hist[k]))
            send(k + 1, yq, res)
            res.y.append(yq)
    bar.bar_end()
    res.y = res.y[: len(res.u)]
    return res


def _exit_text(rc: int) -> str:
    if rc is None:
        return "no exit"
    if rc < 0:
        return f"signal {signal.Signals(-rc).name}"
    return {
        0: "exit 0 (stop)",
        2: "exit 2 (bad arguments)",
        3: "exit 3 (watchdog or start-up limit: plant silent)",
        4: "exit 4 (CAN socket error)",
    }.get(rc, f"exit {rc}")


def run_reference(model, w, steps, do_on: bool) -> PhaseResult:
    """The same loop with the Python controller model (bit-exact for fixed point)."""
    ctrl = controller_model(model)
    ctrl.enabled = do_on
    plant = Plant(model)
    res = PhaseResult()

    def stepper(k, yq):
        u, sat = ctrl.step(yq)
        return ((fr.ST_SAT if sat else 0) | (fr.ST_DO_ON if do_on else 0)), u

    return _loop(model, plant, w, steps, stepper, res)


class _RemoteNode:
    """The node runs on the target (``--node remote``): nothing to start, poll or kill here."""

    returncode = None
    stderr = io.BytesIO(b"")

    def poll(self):
        return None

    def wait(self, timeout=None):
        return None

    def kill(self):
        raise RuntimeError("kill-node needs a local node")


class JobLog:
    """Time-stamped lines of one job: kept in its result, and sent to the progress reporter
    (``dobgen sil --verbose``; the VM's log, line by line)."""

    def __init__(self):
        self.t0 = time.monotonic()
        self.lines: list[str] = []

    def __call__(self, message: str) -> None:
        line = f"+{time.monotonic() - self.t0:.2f} s: {message}"
        self.lines.append(line)
        progress.detail(f"SIL: {line}")


def _bus_config(bus) -> BusConfig:
    return BusConfig(channel=bus) if isinstance(bus, str) else bus


def _receivers(channel: str) -> int:
    """Sockets registered on ``channel`` (the kernel's CAN receive lists), -1 if not readable."""
    n = 0
    try:
        for name in os.listdir("/proc/net/can"):
            if name.startswith("rcvlist_"):
                with open(f"/proc/net/can/{name}") as f:
                    n += sum(1 for line in f if line.split()[:1] == [channel])
    except OSError:
        return -1
    return n


def _start_candump(path: str, channel: str, log: JobLog):
    """candump recording ``channel`` into ``path``, started before the node and waited for until
    its socket is registered (so that the recording holds the whole conversation)."""
    before = _receivers(channel)
    dump = subprocess.Popen(["candump", channel], stdout=open(path, "w"), stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + START_LIMIT_S
    while before >= 0 and _receivers(channel) <= before and dump.poll() is None:
        if time.monotonic() > deadline:
            break
        time.sleep(0.02)
    if before < 0:
        time.sleep(1.0)  # no /proc/net/can to ask: a pause instead
    log(
        f"candump on {channel} "
        + ("listening" if dump.poll() is None else f"ended ({dump.returncode})")
    )
    return dump


def _start(
    cdir: Path,
    cfg: BusConfig,
    model: dict,
    log: JobLog,
    quiet: bool = False,
    python_can: bool = False,
    watchdog_ms: int = WATCHDOG_MS,
    start_ms: int = int(START_LIMIT_S * 1000),
):
    """Open the plant side of the bus, then start the node (a local one) and wait for its READY
    frame.  Returns (wire, node, why): ``why`` is None when the node is up, else the reason."""
    wire = cfg.wire([model["can"]["command_id"]], python_can=python_can)
    log(f"bus {cfg.label} open")
    if cfg.node == "remote":
        log("node on the target: no start-up frame to wait for (control frames are resent)")
        return wire, _RemoteNode(), None
    pipe = subprocess.DEVNULL if quiet else subprocess.PIPE
    node = subprocess.Popen(
        [str(cdir / "build" / "sil_node"), cfg.channel, str(watchdog_ms), str(start_ms)],
        stdout=pipe,
        stderr=pipe,
    )
    log(f"node started (pid {node.pid})")
    probe = Link(wire, model, node, Faults(), None)
    if probe.wait_ready():
        log("node ready (READY frame)")
        return wire, node, None
    if node.poll() is not None:
        return wire, node, f"the node ended before it was ready: {_exit_text(node.returncode)}"
    return wire, node, f"no READY frame from the node within {START_LIMIT_S:.0f} s"


def _shutdown(wire, node, dump) -> None:
    wire.shutdown()
    try:
        node.wait(timeout=WATCHDOG_MS / 1000 + 5)  # after STOP at once; else its watchdog ends it
    except subprocess.TimeoutExpired:
        node.kill()
        node.wait()
    if dump is not None:
        time.sleep(0.2)
        dump.terminate()
        dump.wait(timeout=START_LIMIT_S)


def _phases(link: Link, model, plant, w, steps, faults, log: JobLog, out: dict) -> list:
    """Both phases over the bus (DO on, DO off); each that cannot start says why in ``out``."""
    runs = []
    for phase, do_on in (("with", True), ("without", False)):
        if link.node.poll() is not None:
            why = f"not started: the node had ended ({_exit_text(link.node.returncode)})"
            log(f"phase {phase}: {why}")
            if not runs:  # after a phase ran (a killed node) the verdict judges what did run
                out["phases"][phase] = {"error": why}
            break
        if not (
            link.control(fr.CMD_RESET) and link.control(fr.CMD_DO_ON if do_on else fr.CMD_DO_OFF)
        ):
            why = (
                f"the node ended ({_exit_text(link.node.returncode)})"
                if link.node.poll() is not None
                else f"no acknowledgement within {START_LIMIT_S:.0f} s"
            )
            out["phases"][phase] = {"error": f"not started: control frame not acknowledged: {why}"}
            log(f"phase {phase}: {out['phases'][phase]['error']}")
            break
        # kill-node: half way through the first phase, by step (not by a timer load could outrun)
        link.kill_at = steps // 2 if faults.kill_node and phase == "with" else None
        log(f"phase {phase}: {steps} steps")
        tp = time.monotonic()
        res = run_bus_phase(link, model, plant, w, steps)
        runs.append((phase, do_on, res, time.monotonic() - tp))
        log(
            f"phase {phase}: {len(res.u)} steps in {runs[-1][3]:.2f} s, "
            f"{len(res.missing)} replies missing"
        )
    return runs


def run_job(job: dict, bus: BusConfig | str) -> dict:
    """Run one SIL job; returns a JSON-able summary (traces and the job's log included).

    ``job``: ``dir`` (a codegen output), ``steps`` (per phase), optional ``inject`` (faults),
    ``candump`` (a recording path), ``watchdog_ms`` / ``start_ms`` (the node's limits) and
    ``hold_s`` (seconds between the node's READY frame and the first control frame).
    """
    cdir = Path(job["dir"])
    model = json.loads((cdir / "model.json").read_text())
    steps = int(job["steps"])
    faults = Faults.parse(job.get("inject"))
    cfg = _bus_config(bus)
    if faults.kill_node and cfg.node == "remote":
        raise ValueError(
            "--inject kill-node needs a local node (the harness cannot kill a node on the target)"
        )
    log = JobLog()
    w = disturbance(model, steps, seed=11).tolist()  # the same disturbance in both phases
    plant = Plant(model)
    out = {
        "dir": str(cdir),
        "format": model["format"],
        "steps": steps,
        "inject": job.get("inject") or "",
        "phases": {},
        "log": log.lines,
    }
    t0 = time.monotonic()
    wire = node = dump = None
    try:
        if job.get("candump"):
            dump = _start_candump(job["candump"], cfg.channel, log)
        wire, node, why = _start(
            cdir,
            cfg,
            model,
            log,
            watchdog_ms=int(job.get("watchdog_ms", WATCHDOG_MS)),
            start_ms=int(job.get("start_ms", START_LIMIT_S * 1000)),
        )
        runs = []
        if why is None and job.get("hold_s"):  # a plant side slow to begin (the start-up limit)
            log(f"holding {float(job['hold_s']):g} s before the first control frame")
            time.sleep(float(job["hold_s"]))
        if why is not None:
            log(why)
            out["phases"]["with"] = {"error": f"not started: {why}"}
        else:
            link = Link(wire, model, node, faults, np.random.default_rng(7))
            runs = _phases(link, model, plant, w, steps, faults, log, out)
            if node.poll() is None:
                link.control(fr.CMD_STOP, limit_s=2.0)
        # the Python reference runs after the bus is quiet (no watchdog keeps time for it)
        for phase, do_on, res, dt in runs:
            log(f"reference {phase}: the Python model, {steps} steps")
            out["phases"][phase] = _compare(model, res, run_reference(model, w, steps, do_on), dt)
    finally:
        if wire is not None:
            _shutdown(wire, node or _RemoteNode(), dump)
    out["node_exit"] = (
        "remote (on the target; its exit is not seen here)"
        if isinstance(node, _RemoteNode)
        else _exit_text(node.returncode)
    )
    out["node_stderr"] = node.stderr.read().decode(errors="replace")[-2000:]
    out["wall_s"] = time.monotonic() - t0
    log(f"node {out['node_exit']}")
    return out


def _pes(y, fs_scale):
    y = np.asarray(y, float) * fs_scale
    return float(np.var(y[len(y) // 10 :])) if len(y) > 20 else float("nan")


def _compare(model, res: PhaseResult, ref: PhaseResult, dt: float) -> dict:
    fmt = model["format"]
    n = len(res.u)
    scale = 1.0 if fmt == "float32" else model["y_full_scale"] / 2 ** {"q31": 31, "q15": 15}[fmt]
    u_bus, u_ref = np.asarray(res.u[:n], float), np.asarray(ref.u[:n], float)
    y_bus, y_ref = np.asarray(res.y[:n], float), np.asarray(ref.y[:n], float)
    du, dy = np.abs(u_bus - u_ref), np.abs(y_bus - y_ref)
    return {
        "steps_run": n,
        "sent": res.sent,
        "received": res.received,
        "missing": len(res.missing),
        "missing_steps": res.missing[:50],
        "events": res.events[:200],
        "n_events": len(res.events),
        "throughput_steps_s": n / dt if dt > 0 else float("nan"),
        "latency_max_ms": res.latency_max_ms,
        "u_max_abs_diff": float(du.max()) if n else 0.0,
        "u_rms_diff": float(np.sqrt(np.mean(du**2))) if n else 0.0,
        "y_max_abs_diff": float(dy.max()) if n else 0.0,
        "u_max_abs": float(np.max(np.abs(u_ref))) if n else 0.0,
        "identical": bool(
            n == len(ref.u) and np.array_equal(u_bus, u_ref) and np.array_equal(y_bus, y_ref)
        ),
        "pes_var_bus": _pes(y_bus, scale),
        "pes_var_ref": _pes(y_ref, scale),
        "status_lost": int(sum(1 for s in res.status if s >= 0 and s & fr.ST_LOST)),
        "status_crc": int(sum(1 for e in res.events if "status CRC" in e)),
        "status_sat": int(sum(1 for s in res.status if s >= 0 and s & fr.ST_SAT)),
        "trace_y_bus": y_bus[:2000].tolist(),
        "trace_y_ref": y_ref[:2000].tolist(),
    }


def run_pingpong(job: dict, bus: BusConfig | str) -> dict:
    """Baseline for the benchmark: round trips with the same node, no plant, no model.

    ``job["wire"]``: ``"python-can"`` (default; :class:`can.Bus` and its messages) or
    ``"socket"`` (the harness's own raw SocketCAN transport).
    """
    cdir = Path(job["dir"])
    model = json.loads((cdir / "model.json").read_text())
    n = int(job["steps"])
    cfg = _bus_config(bus)
    kind = job.get("wire", "python-can")
    wire, node, why = _start(
        cdir, cfg, model, JobLog(), quiet=True, python_can=kind == "python-can"
    )
    try:
        if why is not None:
            raise RuntimeError(why)
        got = 0
        sensor = model["can"]["sensor_id"]
        t0 = time.monotonic()
        for k in range(n):
            wire.send(sensor, fr.pack(k, 0, 0))
            if wire.recv(REPLY_HANG_S) is not None:
                got += 1
        dt = time.monotonic() - t0
        wire.send(model["can"]["control_id"], fr.pack(1, fr.CMD_STOP, 0))
    finally:
        _shutdown(wire, node, None)
    return {
        "dir": str(cdir),
        "kind": "pingpong",
        "wire": kind,
        "round_trips": got,
        "steps_s": got / dt,
    }
