"""The harness's frame transport: a raw SocketCAN socket, or any python-can bus, behind one
small interface (send a frame; receive one within a timeout; close).

On SocketCAN the harness talks to the socket itself (``struct can_frame`` through the
:mod:`socket` module): one system call per frame and no message objects, which is what lets
the closed loop run as fast as the bus answers.  Every other python-can interface (and
SocketCAN with an explicit bitrate) goes through :class:`can.BusABC`.
"""

from __future__ import annotations

import errno
import socket
import struct
import time

__all__ = ["RawSocketCan", "PythonCanWire"]

_FRAME = struct.Struct("=IB3x8s")  # struct can_frame: can_id, can_dlc, padding, data[8]
_ID_MASK = 0x7FF | 0x80000000 | 0x40000000  # CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG
_SEND_WAIT_S = 1.0  # a full TX queue (a real controller) is waited for, never dropped


class RawSocketCan:
    """A raw ``AF_CAN`` socket bound to ``channel`` that receives only the ids ``rx_ids``.

    Parameters
    ----------
    channel : str
        The network interface (``vcan0``, ``can0``).
    rx_ids : sequence of int
        Standard (11-bit) identifiers to receive; everything else is filtered in the kernel.
    """

    def __init__(self, channel: str, rx_ids):
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        try:
            s.setsockopt(
                socket.SOL_CAN_RAW,
                socket.CAN_RAW_FILTER,
                b"".join(struct.pack("=II", int(i), _ID_MASK) for i in rx_ids),
            )
            s.bind((channel,))
        except OSError:
            s.close()
            raise
        self.sock = s
        self._timeout = None  # the SO_RCVTIMEO in force (seconds)

    def send(self, arb: int, data: bytes) -> None:
        """Send one standard data frame (``data``: 0..8 bytes)."""
        frame = _FRAME.pack(arb, len(data), bytes(data))
        deadline = None
        while True:
            try:
                self.sock.send(frame)
                return
            except InterruptedError:
                continue
            except OSError as e:
                if e.errno != errno.ENOBUFS:  # the interface queue is full: wait, never drop
                    raise
            deadline = deadline or time.monotonic() + _SEND_WAIT_S
            if time.monotonic() > deadline:
                raise OSError(errno.ENOBUFS, f"CAN transmit queue full for {_SEND_WAIT_S:g} s")
            time.sleep(0.0002)

    def recv(self, timeout: float):
        """One frame as ``(id, data)``, or None when none came within ``timeout`` seconds.

        One blocking system call: the wait is the socket's receive timeout, set again only when
        ``timeout`` changes."""
        timeout = max(timeout, 1e-6)
        if timeout != self._timeout:
            sec = int(timeout)
            self.sock.setsockopt(
                socket.SOL_SOCKET,
                socket.SO_RCVTIMEO,
                struct.pack("@ll", sec, int((timeout - sec) * 1e6)),
            )
            self._timeout = timeout
        try:
            frame = self.sock.recv(16)
        except (BlockingIOError, InterruptedError):
            return None
        arb, dlc, data = _FRAME.unpack(frame)
        return arb & 0x1FFFFFFF, data[:dlc]

    def shutdown(self) -> None:
        """Close the socket."""
        self.sock.close()


class PythonCanWire:
    """Any :class:`can.BusABC` (pcan, kvaser, vector, slcan, virtual...) with the same interface."""

    def __init__(self, bus):
        import can

        self.bus = bus
        self._message = can.Message

    def send(self, arb: int, data: bytes) -> None:
        """Send one standard data frame."""
        self.bus.send(self._message(arbitration_id=arb, data=bytes(data), is_extended_id=False))

    def recv(self, timeout: float):
        """One frame as ``(id, data)``, or None when none came within ``timeout`` seconds."""
        msg = self.bus.recv(timeout=max(timeout, 0.0))
        return None if msg is None else (msg.arbitration_id, bytes(msg.data))

    def shutdown(self) -> None:
        """Close the bus."""
        self.bus.shutdown()
