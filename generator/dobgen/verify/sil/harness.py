"""One SIL job: the controller node (a real process) against the Python plant over SocketCAN.

Lockstep: the plant sends y[k] and waits for u[k].  With a one-sample computation
delay y[k+1] does not depend on u[k], so two sensor frames are kept in flight.
The same loop is then run in Python with the controller model (bit-exact for the
fixed-point formats) and the traces are compared.  Every wait has a timeout.
"""
from __future__ import annotations

import io
import json
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dobgen.app import progress
from dobgen.verify.sil import frames as fr
from dobgen.verify.sil.bus import BusConfig
from dobgen.verify.sil.models import Plant, controller_model

REPLY_TIMEOUT_S = 0.5
CONTROL_TIMEOUT_S = 3.0   # a control frame is resent every 0.25 s until acknowledged
WATCHDOG_MS = 2000
LATE_MS = 80.0   # a reply slower than this is reported as late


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
    def parse(text: str | None) -> "Faults":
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
                raise ValueError(f"bad --inject item {item!r}; valid: drop=P, corrupt=P, delay=MS, kill-node")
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
                raise ValueError(f"unknown --inject item {k!r}; valid: drop=P, corrupt=P, delay=MS, kill-node")
            if k in ("drop", "corrupt") and not 0 <= x <= 0.5:
                raise ValueError(f"--inject {k} probability must be in [0, 0.5], got {x}")
            if k == "delay" and not 0 <= x <= 10000:
                raise ValueError(f"--inject delay must be 0..10000 ms, got {x}")
        return f


@dataclass
class PhaseResult:
    y: list = field(default_factory=list)
    u: list = field(default_factory=list)
    status: list = field(default_factory=list)
    missing: list = field(default_factory=list)     # steps whose reply never came
    events: list = field(default_factory=list)      # human-readable fault reports
    sent: int = 0
    received: int = 0
    latency_max_ms: float = 0.0


def disturbance(model: dict, n: int, seed: int) -> np.ndarray:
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


class _Link:
    """The bus side of the loop, with fault injection and a reorder buffer keyed by sequence."""

    def __init__(self, bus, model, node, faults: Faults, rng, log):
        self.bus, self.model, self.node, self.faults, self.rng, self.log = bus, model, node, faults, rng, log
        self.ids = model["can"]
        self.early: dict[int, tuple] = {}
        self.sent_at: dict[int, float] = {}
        self.ctl_seq = 0

    def _send(self, arb, data):
        import can
        self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))

    def send_sensor(self, k: int, yq, res: PhaseResult):
        data = bytearray(fr.pack(k, 0, fr.encode_value(self.model["format"], yq)))
        f = self.faults
        if f.drop and self.rng.random() < f.drop:
            res.events.append(f"step {k}: sensor frame dropped (injected)")
            return
        if f.corrupt and self.rng.random() < f.corrupt:
            data[2 + int(self.rng.integers(0, 4))] ^= 1 << int(self.rng.integers(0, 8))
            res.events.append(f"step {k}: sensor frame corrupted (injected)")
        if f.delay_ms and k % 50 == 25:
            time.sleep(f.delay_ms / 1000.0)
            res.events.append(f"step {k}: sensor frame delayed {f.delay_ms:g} ms (injected)")
        self.sent_at[k & 0xFF] = time.monotonic()
        self._send(self.ids["sensor_id"], bytes(data))
        res.sent += 1

    def recv_reply(self, k: int, res: PhaseResult):
        """Reply for step k: (flags, value, aux) or None after the timeout / when a later one arrived."""
        want = k & 0xFF
        if want in self.early:
            return self.early.pop(want)
        deadline = time.monotonic() + REPLY_TIMEOUT_S
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.bus.recv(timeout=left)
            if msg is None:
                if self.node.poll() is not None:
                    return None
                continue
            if msg.arbitration_id != self.ids["command_id"]:
                continue
            seq, flags, value, aux, ok = fr.unpack(msg.data)
            if ok and flags & fr.ST_ACK:   # a late acknowledgement of a resent control frame
                continue
            res.received += 1
            if not ok:
                res.events.append(f"step {k}: command frame with a bad CRC from the node")
                continue
            if flags & fr.ST_CRC:
                res.events.append(f"step {k}: node reports a corrupted sensor frame (status CRC)")
                if seq == want:
                    return (flags, value, aux)
                continue
            if seq in self.sent_at:
                lat = 1000 * (time.monotonic() - self.sent_at.pop(seq))
                res.latency_max_ms = max(res.latency_max_ms, lat)
                if lat > LATE_MS:
                    res.events.append(f"step {k}: reply arrived late ({lat:.0f} ms)")
            if seq == want:
                return (flags, value, aux)
            ahead = (seq - want) & 0xFF
            if 0 < ahead < 8:      # a later reply: ours is missing
                self.early[seq] = (flags, value, aux)
                return None

    def control(self, cmd: int) -> bool:
        """Send a control frame until the node acknowledges it (a node still starting up, or one on
        a remote target, may miss the first); every command is idempotent."""
        seq = self.ctl_seq = (self.ctl_seq + 1) & 0xFF
        deadline = time.monotonic() + CONTROL_TIMEOUT_S
        while time.monotonic() < deadline:
            self._send(self.ids["control_id"], fr.pack(seq, cmd, 0))
            resend = min(deadline, time.monotonic() + 0.25)
            while time.monotonic() < resend:
                msg = self.bus.recv(timeout=max(resend - time.monotonic(), 0.0))
                if msg is not None and msg.arbitration_id == self.ids["command_id"]:
                    s, flags, _, _, ok = fr.unpack(msg.data)
                    if ok and s == seq and flags & fr.ST_ACK:
                        return True
            if self.node.poll() is not None:
                return False
        return False


def _loop(model, plant, w, steps, stepper, res: PhaseResult):
    """The closed loop with `stepper(k, yq) -> (status, u or None)` as the controller side."""
    fmt = model["format"]
    delay = model["delay"]
    plant.reset()
    u_hist: list[float] = []
    last_u = 0 if fmt != "float32" else 0.0

    def applied(k):
        i = k - 1 if delay else k
        return u_hist[i] if i >= 0 else 0.0

    ys = []
    for k in range(steps):
        y = plant.output()
        ys.append(y)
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
        plant.x = plant.A @ plant.x + plant.B * (w[k] + applied(k))
    res.y_phys = ys
    return res


def run_bus_phase(link: _Link, model, plant, w, steps) -> PhaseResult:
    """Over the bus, pipelined by one frame when the loop has a computation delay."""
    res = PhaseResult()
    fmt = model["format"]
    delay = model["delay"]
    plant.reset()
    u_hist: list[float] = []
    last_u = 0 if fmt != "float32" else 0.0
    y0 = plant.output()
    link.send_sensor(0, plant.quantize_y(y0), res)
    res.y.append(plant.quantize_y(y0))
    bar = progress.current()  # a bar on the terminal when run in-process (native bus); no-op otherwise
    bar.bar_start(f"SIL steps over the bus ({fmt})", steps)
    for k in range(steps):
        if k % 100 == 99:
            bar.bar_advance(100)
        if delay and k + 1 < steps:   # y[k+1] needs only u[k-1]: send it before waiting for u[k]
            prev = u_hist[k - 1] if k >= 1 else 0.0
            plant.x = plant.A @ plant.x + plant.B * (w[k] + prev)
            yq = plant.quantize_y(plant.output())
            link.send_sensor(k + 1, yq, res)
            res.y.append(yq)
        rep = link.recv_reply(k, res)
        if rep is None:
            res.missing.append(k)
            if link.node.poll() is not None:
                res.events.append(f"step {k}: controller process ended with {_exit_text(link.node.returncode)}")
                break
            if (k + 1) & 0xFF in link.early:
                res.events.append(f"step {k}: reply missing (the reply to step {k + 1} came first)")
            else:
                res.events.append(f"step {k}: no reply from the node within {REPLY_TIMEOUT_S * 1000:.0f} ms")
            u = last_u
            st = -1
        else:
            flags, value, aux = rep
            if flags & fr.ST_LOST:
                res.events.append(f"step {k}: node reports lost sensor frames (lost_total {aux})")
            u = fr.decode_value(fmt, value)
            st = flags
        last_u = u
        res.u.append(u)
        res.status.append(st)
        u_hist.append(plant.u_physical(u))
        if not delay and k + 1 < steps:
            plant.x = plant.A @ plant.x + plant.B * (w[k] + u_hist[k])
            yq = plant.quantize_y(plant.output())
            link.send_sensor(k + 1, yq, res)
            res.y.append(yq)
    bar.bar_end()
    res.y = res.y[:len(res.u)]
    return res


def _exit_text(rc: int) -> str:
    if rc is None:
        return "no exit"
    if rc < 0:
        return f"signal {signal.Signals(-rc).name}"
    return {0: "exit 0 (stop)", 3: "exit 3 (watchdog: plant silent)", 4: "exit 4 (CAN socket error)"}.get(
        rc, f"exit {rc}")


def run_reference(model, w, steps, do_on: bool) -> PhaseResult:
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


def _bus_config(bus) -> BusConfig:
    return BusConfig(channel=bus) if isinstance(bus, str) else bus


def _start(cdir: Path, bus: BusConfig | str, model: dict, quiet: bool = False):
    """Start the node process (local node) and open the plant side of the bus (command frames only)."""
    cfg = _bus_config(bus)
    if cfg.node == "remote":
        node = _RemoteNode()
    else:
        pipe = subprocess.DEVNULL if quiet else subprocess.PIPE
        node = subprocess.Popen([str(cdir / "build" / "sil_node"), cfg.channel, str(WATCHDOG_MS)],
                                stdout=pipe, stderr=pipe)
    bus = cfg.open(can_filters=[{"can_id": model["can"]["command_id"], "can_mask": 0x7FF}])
    return node, bus


def _shutdown(bus, node) -> None:
    bus.shutdown()
    try:
        node.wait(timeout=3)
    except subprocess.TimeoutExpired:
        node.kill()
        node.wait()


def run_job(job: dict, bus: BusConfig | str) -> dict:
    """Run one SIL job; returns a JSON-able summary (traces included)."""
    cdir = Path(job["dir"])
    model = json.loads((cdir / "model.json").read_text())
    steps = int(job["steps"])
    faults = Faults.parse(job.get("inject"))
    rng = np.random.default_rng(7)
    fmt = model["format"]
    cfg = _bus_config(bus)
    if faults.kill_node and cfg.node == "remote":
        raise ValueError("--inject kill-node needs a local node (the harness cannot kill a node on the target)")
    node, bus = _start(cdir, cfg, model)
    dump = None
    if job.get("candump"):
        dump = subprocess.Popen(["candump", cfg.channel], stdout=open(job["candump"], "w"), stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    out = {"dir": str(cdir), "format": fmt, "steps": steps, "inject": job.get("inject") or "", "phases": {}}
    try:
        time.sleep(0.05)
        link = _Link(bus, model, node, faults, rng, None)
        plant = Plant(model)
        runs = []
        for phase, do_on in (("with", True), ("without", False)):
            if node.poll() is not None:
                break
            ok = link.control(fr.CMD_RESET) and link.control(fr.CMD_DO_ON if do_on else fr.CMD_DO_OFF)
            if not ok:
                out["phases"][phase] = {"error": "node did not acknowledge the control frame"}
                break
            w = disturbance(model, steps, seed=11)
            if faults.kill_node and phase == "with":
                import threading
                threading.Timer(0.3, lambda: node.kill()).start()
            tp = time.monotonic()
            res = run_bus_phase(link, model, plant, w, steps)
            runs.append((phase, do_on, w, res, time.monotonic() - tp))
        if node.poll() is None:
            link.control(fr.CMD_STOP)
        # the Python reference runs after the bus is quiet (the node's watchdog keeps no time for it)
        for phase, do_on, w, res, dt in runs:
            out["phases"][phase] = _compare(model, res, run_reference(model, w, steps, do_on), dt)
    finally:
        _shutdown(bus, node)
        if dump is not None:
            time.sleep(0.2)
            dump.terminate()
            dump.wait(timeout=3)
    out["node_exit"] = ("remote (on the target; its exit is not seen here)" if isinstance(node, _RemoteNode)
                        else _exit_text(node.returncode))
    out["node_stderr"] = node.stderr.read().decode(errors="replace")[-2000:]
    out["wall_s"] = time.monotonic() - t0
    return out


def _pes(y, fs_scale):
    y = np.asarray(y, float) * fs_scale
    return float(np.var(y[len(y) // 10:])) if len(y) > 20 else float("nan")


def _compare(model, res: PhaseResult, ref: PhaseResult, dt: float) -> dict:
    fmt = model["format"]
    n = len(res.u)
    scale = 1.0 if fmt == "float32" else model["y_full_scale"] / 2 ** {"q31": 31, "q15": 15}[fmt]
    u_bus, u_ref = np.asarray(res.u[:n], float), np.asarray(ref.u[:n], float)
    y_bus, y_ref = np.asarray(res.y[:n], float), np.asarray(ref.y[:n], float)
    du, dy = np.abs(u_bus - u_ref), np.abs(y_bus - y_ref)
    return {
        "steps_run": n, "sent": res.sent, "received": res.received, "missing": len(res.missing),
        "missing_steps": res.missing[:50], "events": res.events[:200], "n_events": len(res.events),
        "throughput_steps_s": n / dt if dt > 0 else float("nan"), "latency_max_ms": res.latency_max_ms,
        "u_max_abs_diff": float(du.max()) if n else 0.0, "u_rms_diff": float(np.sqrt(np.mean(du ** 2))) if n else 0.0,
        "y_max_abs_diff": float(dy.max()) if n else 0.0,
        "u_max_abs": float(np.max(np.abs(u_ref))) if n else 0.0,
        "identical": bool(n == len(ref.u) and np.array_equal(u_bus, u_ref) and np.array_equal(y_bus, y_ref)),
        "pes_var_bus": _pes(y_bus, scale), "pes_var_ref": _pes(y_ref, scale),
        "status_lost": int(sum(1 for s in res.status if s >= 0 and s & fr.ST_LOST)),
        "status_crc": int(sum(1 for e in res.events if "status CRC" in e)),
        "status_sat": int(sum(1 for s in res.status if s >= 0 and s & fr.ST_SAT)),
        "trace_y_bus": y_bus[:2000].tolist(), "trace_y_ref": y_ref[:2000].tolist(),
    }


def run_pingpong(job: dict, bus: BusConfig | str) -> dict:
    """Baseline for the benchmark: raw python-can round trips with the same node, no plant, no model."""
    import can
    cdir = Path(job["dir"])
    model = json.loads((cdir / "model.json").read_text())
    n = int(job["steps"])
    node, bus = _start(cdir, bus, model, quiet=True)
    try:
        time.sleep(0.05)
        got = 0
        t0 = time.monotonic()
        for k in range(n):
            bus.send(can.Message(arbitration_id=model["can"]["sensor_id"], data=fr.pack(k, 0, 0),
                                 is_extended_id=False))
            if bus.recv(timeout=REPLY_TIMEOUT_S) is not None:
                got += 1
        dt = time.monotonic() - t0
        bus.send(can.Message(arbitration_id=model["can"]["control_id"], data=fr.pack(1, fr.CMD_STOP, 0),
                             is_extended_id=False))
    finally:
        _shutdown(bus, node)
    return {"dir": str(cdir), "kind": "pingpong", "round_trips": got, "steps_s": got / dt}
