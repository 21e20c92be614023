"""Which CAN bus the SIL uses: a python-can interface and channel, and where the node runs.

``interface`` is any python-can interface name (``socketcan``, ``pcan``, ``kvaser``,
``vector``, ``slcan``, ...), ``channel`` its channel, ``bitrate`` is passed to
:class:`can.Bus` when given (SocketCAN takes its bitrate from ``ip link``, not from
here).  ``node = "local"`` starts the generated ``sil_node`` on this machine (it speaks
SocketCAN, so ``interface`` must be ``socketcan``); ``node = "remote"`` means the node
runs on the target (a Linux board: ``./build/sil_node can0``) and only the harness runs
here.  The default, ``socketcan``/``vcan0``/local, is a virtual bus: created natively
where the kernel has CAN, else inside the SIL VM.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass

from dobgen.errors import MissingExtra, UsageError
from dobgen.verify.sil.wire import PythonCanWire, RawSocketCan

__all__ = ["BusConfig"]


_IFNAME = re.compile(
    r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,14}"
)  # Linux IFNAMSIZ - 1, no '/', ':' or blanks


def _can():
    try:
        import can
    except ImportError:
        raise MissingExtra("the SIL harness", "python-can", "sil") from None
    return can


@dataclass(frozen=True)
class BusConfig:
    """The CAN bus of a SIL run: python-can interface, channel, bitrate and where the node runs."""

    interface: str = "socketcan"
    channel: str = "vcan0"
    bitrate: int | None = None
    node: str = "local"  # local | remote

    @property
    def virtual(self) -> bool:
        """A SocketCAN vcan the SIL may create itself (natively or in the VM)."""
        return self.interface == "socketcan" and self.channel.startswith("vcan")

    @property
    def label(self) -> str:
        rate = f" at {self.bitrate} bit/s" if self.bitrate else ""
        return f"{self.interface} {self.channel}{rate}, node {self.node}"

    def validate(self) -> BusConfig:
        """Check the options before any build or bus bring-up; returns self."""
        can = _can()
        if self.interface not in can.interfaces.VALID_INTERFACES:
            raise UsageError(
                "--interface",
                f"unknown python-can interface {self.interface!r}; valid: "
                f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))}",
            )
        if not isinstance(self.channel, str) or not self.channel:
            raise UsageError(
                "--channel", "expected a channel name (e.g. vcan0, can0, PCAN_USBBUS1)"
            )
        if self.interface == "socketcan" and not _IFNAME.fullmatch(self.channel):
            raise UsageError(
                "--channel",
                f"{self.channel!r} is not a Linux network interface name (1-15 letters, "
                "digits, '_', '-', '.', e.g. vcan0 or can0)",
            )
        if self.bitrate is not None and not 10_000 <= self.bitrate <= 8_000_000:
            raise UsageError("--bitrate", f"expected 10000..8000000 bit/s, got {self.bitrate}")
        if self.node not in ("local", "remote"):
            raise UsageError("--node", f"expected local or remote, got {self.node!r}")
        if self.node == "local" and self.interface != "socketcan":
            raise UsageError(
                "--node",
                f"the generated node speaks SocketCAN: with --interface {self.interface} "
                "run it on the target and pass --node remote",
            )
        return self

    def open(self, can_filters=None):
        """The plant side of the bus (:class:`can.BusABC`)."""
        can = _can()
        kw = {"interface": self.interface, "channel": self.channel, "receive_own_messages": False}
        if self.bitrate:
            kw["bitrate"] = self.bitrate
        if can_filters is not None:
            kw["can_filters"] = can_filters
        return can.Bus(**kw)

    def wire(self, rx_ids, python_can: bool = False):
        """The plant side's frame transport, receiving only the ids ``rx_ids``: the raw socket on
        SocketCAN (:class:`dobgen.verify.sil.wire.RawSocketCan`), else (or with ``python_can``) the
        python-can bus."""
        if self.interface == "socketcan" and not python_can:
            return RawSocketCan(self.channel, rx_ids)
        return PythonCanWire(
            self.open(can_filters=[{"can_id": int(i), "can_mask": 0x7FF} for i in rx_ids])
        )

    def as_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict | None) -> BusConfig:
        return BusConfig(**d) if d else BusConfig()
