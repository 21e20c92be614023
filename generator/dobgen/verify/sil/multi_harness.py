"""One multirate SIL job: the n-actuator controller node against the benchmark plant over CAN.

Per PES sample k the plant side sends one sensor frame (the PES e[k]) and waits for the
node's m x n command frames of sequence k (channel j on ``command_id + j``, sub-step i in byte
6); the commands are held into the plant (:class:`dobgen.verify.sil.multi_plant.BusPlant`)
and the next PES is formed: lockstep, no computation delay (the benchmark's timing).  Start-up,
control frames, fault injection and the reply waits are those of the single-actuator harness
(:mod:`dobgen.verify.sil.link`).  The job records what crossed the bus (the PES values sent,
the command values received, statuses, missing steps, events) in an ``.npz``; the comparison
with the bit-exact model and the 3 sigma are made on the host
(:mod:`dobgen.verify.sil.multi_run`), so the VM only runs the bus loop.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np

from dobgen.app import progress
from dobgen.verify.sil import frames as fr
from dobgen.verify.sil.bus import BusConfig
from dobgen.verify.sil.harness import Faults, JobLog, _exit_text, _RemoteNode
from dobgen.verify.sil.link import (
    LATE_MS,
    RESEND_S,
    SILENT_STOP,
    START_LIMIT_S,
    WATCHDOG_MS,
    Link,
    PhaseResult,
)
from dobgen.verify.sil.multi_plant import BusPlant

__all__ = ["run_multi_job", "quantize_e", "decode_u", "BlockLink"]

SUBSTEP_NONE = 0xFF  # byte 6 of an acknowledgement, start-up or CRC-status frame


def quantize_e(fmt: str, e: float, efs: float):
    """The PES on the wire: float32, or Q31 of the full scale ``efs`` (rounded, saturated)."""
    if fmt == "float32":
        return float(np.float32(e))
    q = e / efs * 2.0**31
    if q != q or q >= 2.0**31 - 0.5:
        return 2**31 - 1
    if q < -(2.0**31):
        return -(2**31)
    return int(round(q))


def decode_u(fmt: str, raw: np.ndarray, u_scale) -> np.ndarray:
    """Command values (K x m x n, as received) in physical units."""
    if fmt == "float32":
        return np.asarray(raw, np.float32).astype(float)
    return np.asarray(raw, float) * (np.asarray(u_scale, float) / 2.0**31)[None, None, :]


class BlockLink(Link):
    """:class:`dobgen.verify.sil.link.Link` receiving one m x n block of command frames per
    sensor frame."""

    def __init__(self, wire, model, node, faults, rng, n: int, m: int):
        super().__init__(wire, model, node, faults, rng)
        self.n, self.m = n, m
        self.blocks: dict[int, dict] = {}  # seq -> {(i, j): (flags, raw)}

    def send_sensor(self, k: int, yq, res: PhaseResult) -> None:
        """Send e[k] (with the injected faults); the reply's latency counts from when the
        sample was due, so a delayed sensor frame makes its reply late."""
        due = time.monotonic()
        super().send_sensor(k, yq, res)
        if (k & 0xFF) in self.sent_at:
            self.sent_at[k & 0xFF] = due

    def _take(self, seq: int, res: PhaseResult, k: int):
        """The complete block of ``seq`` (flags, raws in i, j order) or None."""
        got = self.blocks.get(seq)
        if got is None or len(got) < self.n * self.m:
            return None
        del self.blocks[seq]
        flags = 0
        raws = []
        for i in range(self.m):
            for j in range(self.n):
                f, v = got[(i, j)]
                flags |= f
                raws.append(v)
        t = self.sent_at.pop(seq, None)
        if t is not None:
            ms = (time.monotonic() - t) * 1000.0
            self.typical_s += 0.05 * (ms / 1000.0 - self.typical_s)
            res.latency_max_ms = max(res.latency_max_ms, ms)
            if ms > LATE_MS:  # an event, not a fault (a delay injected is detected by it)
                res.events.append(f"step {k}: reply arrived late ({ms:.0f} ms)")
        return flags, raws

    def recv_block(self, k: int, res: PhaseResult):
        """Block of step k: ("ok", flags, raws), ("crc", flags, None) when the node reports a
        corrupted sensor frame, or None (missing: the wait ended or a later block came)."""
        want = k & 0xFF
        blk = self._take(want, res, k)
        if blk is not None:
            return ("ok", *blk)
        deadline = time.monotonic() + self.reply_timeout()
        base, n = self.command_id, self.n
        while True:
            got = self.wire.recv(RESEND_S)
            if got is None:
                if self.node.poll() is not None or time.monotonic() > deadline:
                    self.blocks.pop(want, None)
                    return None
                continue
            j = got[0] - base
            if not 0 <= j < n:
                continue
            seq, flags, value, aux, ok = fr.unpack(got[1])
            if ok and flags & (fr.ST_ACK | fr.ST_READY):
                continue
            res.received += 1
            if not ok:
                res.events.append(f"step {k}: command frame with a bad CRC from the node")
                continue
            if flags & fr.ST_CRC and aux == SUBSTEP_NONE:
                res.events.append(f"step {k}: node reports a corrupted sensor frame (status CRC)")
                if seq == want:
                    return ("crc", flags, None)
                continue
            if aux >= self.m:
                res.events.append(f"step {k}: command frame with sub-step {aux} (>= {self.m})")
                continue
            self.blocks.setdefault(seq, {})[(aux, j)] = (flags, value)
            if seq == want:
                blk = self._take(want, res, k)
                if blk is not None:
                    return ("ok", *blk)
            elif 0 < (seq - want) & 0xFF < 8:  # a later block began: ours is incomplete
                self.blocks.pop(want, None)
                return None


def _missing(link: BlockLink, k: int, res: PhaseResult) -> bool:
    """Record a missing block; True when the phase stops (node ended, or silent)."""
    res.missing.append(k)
    if link.node.poll() is not None:
        res.events.append(
            f"step {k}: controller process ended with {_exit_text(link.node.returncode)}"
        )
        return True
    if not link.faults.any and res.missing[-SILENT_STOP:] == list(
        range(k - SILENT_STOP + 1, k + 1)
    ):
        res.events.append(f"step {k}: no commands for {SILENT_STOP} steps in a row: phase stopped")
        return True
    res.events.append(f"step {k}: command block missing or incomplete")
    return False


def run_phase(link: BlockLink, job: dict, plant: BusPlant, steps: int):
    """One phase over the bus; returns (PhaseResult, e sent (K), raw commands (K x m x n))."""
    res = PhaseResult()
    fmt, efs, us = job["format"], float(job["e_full_scale"]), job["u_full_scale"]
    n, m = link.n, link.m
    E = np.zeros(steps, np.float64 if fmt == "float32" else np.int64)
    R = np.zeros((steps, m, n), np.float64 if fmt == "float32" else np.int64)
    last = np.zeros((m, n))
    last_raw = np.zeros((m, n), R.dtype)
    plant.reset()
    bar = progress.current()
    bar.bar_start(f"SIL steps over the bus ({fmt}, {n} x {m} commands)", steps)
    decode = fr.decode_value
    scale = None if fmt == "float32" else np.asarray(us, float)[None, :] / 2.0**31
    stall = job.get("stall_at")  # the plant goes silent here (the node's watchdog is tested)
    for k in range(steps):
        if k % 100 == 99:
            bar.bar_advance(100)
        if k == stall:
            time.sleep(int(job.get("watchdog_ms", WATCHDOG_MS)) / 1000.0 + 2.0)
        eq = quantize_e(fmt, plant.pes(), efs)
        E[k] = eq
        link.send_sensor(k, eq, res)
        rep = link.recv_block(k, res)
        if rep is None or rep[0] == "crc":
            if rep is None and _missing(link, k, res):
                R[k] = last_raw
                break
            st = -1 if rep is None else rep[1]
        else:
            _, st, raws = rep
            if st & fr.ST_LOST:
                res.events.append(f"step {k}: node reports lost sensor frames")
            vals = np.array([decode(fmt, v) for v in raws]).reshape(m, n)
            last_raw = vals.astype(R.dtype)
            last = vals if scale is None else vals * scale
        R[k] = last_raw
        res.status.append(st)
        res.u.append(k)
        plant.apply(last)
    bar.bar_end()
    K = len(res.u)
    return res, E[:K], R[:K]


def _start(job: dict, cfg: BusConfig, log: JobLog):
    """Open the bus, start the node, wait for READY: (wire, node, why or None)."""
    n = len(job["channels"])
    base = job["can"]["command_id"]
    wire = cfg.wire([base + j for j in range(n)])
    log(f"bus {cfg.label} open")
    if cfg.node == "remote":
        return wire, _RemoteNode(), None
    node = subprocess.Popen(
        [
            job["node"],
            cfg.channel,
            str(int(job.get("watchdog_ms", WATCHDOG_MS))),
            str(int(START_LIMIT_S * 1000)),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    log(f"node started (pid {node.pid})")
    if Link(wire, job, node, Faults(), None).wait_ready():
        log("node ready (READY frame)")
        return wire, node, None
    if node.poll() is not None:
        return wire, node, f"the node ended before it was ready: {_exit_text(node.returncode)}"
    return wire, node, f"no READY frame from the node within {START_LIMIT_S:.0f} s"


def _phases(link, job, plant, steps, faults, log, out, traces):
    for phase, do_on in (("with", True), ("without", False)):
        if link.node.poll() is not None:
            if not traces:
                out["phases"][phase] = {
                    "error": f"not started: the node had ended ({_exit_text(link.node.returncode)})"
                }
            break
        if not (
            link.control(fr.CMD_RESET) and link.control(fr.CMD_DO_ON if do_on else fr.CMD_DO_OFF)
        ):
            out["phases"][phase] = {"error": "not started: control frame not acknowledged"}
            break
        link.kill_at = steps // 2 if faults.kill_node and phase == "with" else None
        log(f"phase {phase}: {steps} steps")
        t0 = time.monotonic()
        res, E, R = run_phase(link, job, plant, steps)
        dt = time.monotonic() - t0
        log(f"phase {phase}: {len(E)} steps in {dt:.2f} s, {len(res.missing)} blocks missing")
        traces[f"{phase}_e"], traces[f"{phase}_u"] = E, R
        traces[f"{phase}_status"] = np.asarray(res.status, np.int64)
        out["phases"][phase] = {
            "steps_run": len(E),
            "sent": res.sent,
            "received": res.received,
            "missing": len(res.missing),
            "missing_steps": res.missing[:50],
            "events": res.events[:200],
            "n_events": len(res.events),
            "throughput_steps_s": len(E) / dt if dt > 0 else float("nan"),
            "latency_max_ms": res.latency_max_ms,
        }


def run_multi_job(job: dict, bus: BusConfig | str) -> dict:
    """Run one multirate job (see the module docstring); the traces go to ``job["traces"]``.

    ``job``: ``node`` (the built node), ``tables`` (an ``.npz`` of
    :meth:`dobgen.verify.sil.multi_plant.PlantTables.runtime`), ``traces`` (where to write),
    ``format``, ``channels``, ``m``, ``e_full_scale``, ``u_full_scale``, ``can``, ``steps``
    and optionally ``inject``.
    """
    cfg = BusConfig(channel=bus) if isinstance(bus, str) else bus
    faults = Faults.parse(job.get("inject"))
    steps = int(job["steps"])
    log = JobLog()
    with np.load(job["tables"]) as z:
        plant = BusPlant({k: z[k] for k in z.files})
    out = {
        "dir": job["dir"],
        "kind": "multi",
        "format": job["format"],
        "steps": steps,
        "inject": job.get("inject") or "",
        "phases": {},
        "log": log.lines,
    }
    traces: dict = {}
    t0 = time.monotonic()
    wire = node = None
    try:
        wire, node, why = _start(job, cfg, log)
        if why is not None:
            log(why)
            out["phases"]["with"] = {"error": f"not started: {why}"}
        else:
            link = BlockLink(
                wire,
                job,
                node,
                faults,
                np.random.default_rng(7),
                len(job["channels"]),
                int(job["m"]),
            )
            _phases(link, job, plant, steps, faults, log, out, traces)
            if node.poll() is None:
                link.control(fr.CMD_STOP, limit_s=2.0)
    finally:
        if wire is not None:
            wire.shutdown()
            if node is not None:
                try:
                    node.wait(timeout=WATCHDOG_MS / 1000 + 5)
                except subprocess.TimeoutExpired:
                    node.kill()
                    node.wait()
    np.savez(Path(job["traces"]), **traces)
    out["node_exit"] = (
        "remote (on the target; its exit is not seen here)"
        if isinstance(node, _RemoteNode) or node is None
        else _exit_text(node.returncode)
    )
    out["node_stderr"] = "" if node is None else node.stderr.read().decode(errors="replace")[-2000:]
    out["wall_s"] = time.monotonic() - t0
    log(f"node {out['node_exit']}")
    return out
