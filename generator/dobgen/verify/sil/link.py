"""The plant side of the bus: sensor frames out (with fault injection), command frames in,
control frames until acknowledged, and the node's start-up handshake.

Timing.  Nothing here waits for a fixed time that load could exceed: the start-up handshake
and control frames wait up to :data:`START_LIMIT_S` (a limit for a node that never comes, not
a pace; control frames are resent every :data:`RESEND_S` and the node's exit ends the wait at
once).  A reply is awaited for :data:`REPLY_HANG_S` when no faults are injected (a reply that
never comes is a failure however long one waits; :data:`SILENT_STOP` missing in a row end the
phase, so a node that stopped answering is not waited for step by step); with injected
faults, where a lost frame is expected and must be noticed, for 50 typical round trips, at
least :data:`REPLY_MIN_S`.
"""

from __future__ import annotations

import time

from dobgen.verify.sil import frames as fr

__all__ = [
    "Link",
    "PhaseResult",
    "START_LIMIT_S",
    "REPLY_MIN_S",
    "REPLY_HANG_S",
    "SILENT_STOP",
    "WATCHDOG_MS",
    "LATE_MS",
]

START_LIMIT_S = 300.0  # node start-up and control acknowledgements (the node's own START_MS too)
RESEND_S = 0.25  # a control frame is resent this often until acknowledged
REPLY_MIN_S = 0.5  # with injected faults: shortest wait for a reply
REPLY_MAX_S = 4.0  # with injected faults: longest wait (below the node's watchdog)
# without injected faults: a round trip takes ~2 ms in the TCG VM unloaded; 20 s (10^4 times
# that) is a failure on any host, while a guest stalled for seconds by a loaded host is not
REPLY_HANG_S = 20.0
SILENT_STOP = 3  # without injected faults: this many replies missing in a row end the phase
WATCHDOG_MS = 30000  # the node's watchdog during a run (longer than any reply wait)
LATE_MS = 80.0  # a reply slower than this is reported as late (an event, not a fault)


class PhaseResult:
    """What one phase over the bus produced."""

    def __init__(self):
        self.y: list = []
        self.u: list = []
        self.status: list = []
        self.missing: list = []  # steps whose reply never came
        self.events: list = []  # human-readable fault reports
        self.sent = 0
        self.received = 0
        self.latency_max_ms = 0.0


class Link:
    """The bus side of the loop, with fault injection and a reorder buffer keyed by sequence.

    Parameters
    ----------
    wire : RawSocketCan or PythonCanWire
        The open bus (:meth:`dobgen.verify.sil.bus.BusConfig.wire`).
    model : dict
        model.json of the controller (format and CAN ids).
    node : subprocess.Popen or a remote stand-in
        Polled while waiting: a node that ended ends every wait.
    faults : Faults
        What to inject into sensor frames.
    rng : numpy.random.Generator
        Draws the injected faults.
    """

    def __init__(self, wire, model, node, faults, rng):
        self.wire, self.model, self.node, self.faults, self.rng = wire, model, node, faults, rng
        self.sensor_id = model["can"]["sensor_id"]
        self.command_id = model["can"]["command_id"]
        self.control_id = model["can"]["control_id"]
        self.early: dict[int, tuple] = {}
        self.sent_at: dict[int, float] = {}
        self.ctl_seq = 0
        self.typical_s = 0.0  # running mean round trip (the reply wait with injected faults)
        self.kill_at: int | None = None  # kill-node: the step before whose frame the node is killed

    def reply_timeout(self) -> float:
        """How long to wait for one reply (see the module's notes on timing)."""
        if not self.faults.any:
            return REPLY_HANG_S
        return min(REPLY_MAX_S, max(REPLY_MIN_S, 50.0 * self.typical_s))

    def send_sensor(self, k: int, yq, res: PhaseResult) -> None:
        """Send y[k] (sequence k mod 256), dropping, corrupting or delaying it as injected."""
        data = fr.pack(k, 0, fr.encode_value(self.model["format"], yq))
        f = self.faults
        if f.any:
            data = bytearray(data)
            if f.drop and self.rng.random() < f.drop:
                res.events.append(f"step {k}: sensor frame dropped (injected)")
                return
            if f.corrupt and self.rng.random() < f.corrupt:
                data[2 + int(self.rng.integers(0, 4))] ^= 1 << int(self.rng.integers(0, 8))
                res.events.append(f"step {k}: sensor frame corrupted (injected)")
            if k == self.kill_at:
                self.node.kill()
                res.events.append(f"step {k}: node killed (injected)")
            if f.delay_ms and k % 50 == 25:
                time.sleep(f.delay_ms / 1000.0)
                res.events.append(f"step {k}: sensor frame delayed {f.delay_ms:g} ms (injected)")
            data = bytes(data)
        self.sent_at[k & 0xFF] = time.monotonic()
        self.wire.send(self.sensor_id, data)
        res.sent += 1

    def _frames(self, limit_s: float):
        """Command frames as (seq, flags, value, aux, crc_ok) until ``limit_s`` passes or the node
        ends (checked whenever the bus is quiet for RESEND_S)."""
        deadline = time.monotonic() + limit_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            got = self.wire.recv(min(left, RESEND_S))
            if got is None:
                if self.node.poll() is not None:
                    return
                continue
            if got[0] == self.command_id:
                yield fr.unpack(got[1])

    def recv_reply(self, k: int, res: PhaseResult):
        """Reply for step k: (flags, value, aux); None after the wait or when a later one came."""
        want = k & 0xFF
        if want in self.early:
            return self.early.pop(want)
        recv, command_id = self.wire.recv, self.command_id
        deadline = time.monotonic() + self.reply_timeout()
        while True:
            got = recv(RESEND_S)
            if got is None:
                if self.node.poll() is not None or time.monotonic() > deadline:
                    return None
                continue
            if got[0] != command_id:
                continue
            seq, flags, value, aux, ok = fr.unpack(got[1])
            if ok and flags & (fr.ST_ACK | fr.ST_READY):  # a late acknowledgement, a start-up frame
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
            t = self.sent_at.pop(seq, None)
            if t is not None:
                lat = time.monotonic() - t
                self.typical_s += 0.05 * (lat - self.typical_s)
                ms = lat * 1000.0
                if ms > res.latency_max_ms:
                    res.latency_max_ms = ms
                if ms > LATE_MS:
                    res.events.append(f"step {k}: reply arrived late ({ms:.0f} ms)")
            if seq == want:
                return (flags, value, aux)
            if 0 < (seq - want) & 0xFF < 8:  # a later reply: ours is missing
                self.early[seq] = (flags, value, aux)
                return None

    def wait_ready(self, limit_s: float = START_LIMIT_S) -> bool:
        """The node's start-up frame (READY), within ``limit_s`` or until the node ends."""
        for _seq, flags, _v, _a, ok in self._frames(limit_s):
            if ok and flags & fr.ST_READY:
                return True
        return False

    def control(self, cmd: int, limit_s: float = START_LIMIT_S) -> bool:
        """Send a control frame until the node acknowledges it (every command is idempotent)."""
        seq = self.ctl_seq = (self.ctl_seq + 1) & 0xFF
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            self.wire.send(self.control_id, fr.pack(seq, cmd, 0))
            for s, flags, _v, _a, ok in self._frames(min(RESEND_S, deadline - time.monotonic())):
                if ok and s == seq and flags & fr.ST_ACK:
                    return True
            if self.node.poll() is not None:
                return False
        return False
