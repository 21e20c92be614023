"""The CAN frame layout shared with firmware/dob_link.c, and its DBC (cantools)."""
from __future__ import annotations

import struct
from pathlib import Path

ST_SAT, ST_LOST, ST_ORDER, ST_CRC, ST_DO_ON, ST_ACK = 0x01, 0x02, 0x04, 0x08, 0x10, 0x20
CMD_DO_ON, CMD_DO_OFF, CMD_RESET, CMD_STOP = 1, 2, 3, 4


def crc8(data: bytes) -> int:
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def pack(seq: int, flags: int, value: int, aux: int = 0) -> bytes:
    body = struct.pack("<BBIB", seq & 0xFF, flags & 0xFF, value & 0xFFFFFFFF, aux & 0xFF)
    return body + bytes([crc8(body)])


def unpack(data: bytes) -> tuple[int, int, int, int, bool]:
    """(seq, flags, value as uint32, aux, crc_ok)."""
    seq, flags, value, aux = struct.unpack("<BBIB", bytes(data[:7]))
    return seq, flags, value, aux, len(data) == 8 and crc8(bytes(data[:7])) == data[7]


def encode_value(fmt: str, v) -> int:
    if fmt == "float32":
        return struct.unpack("<I", struct.pack("<f", float(v)))[0]
    return int(v) & 0xFFFFFFFF


def decode_value(fmt: str, raw: int):
    if fmt == "float32":
        return struct.unpack("<f", struct.pack("<I", raw))[0]
    return struct.unpack("<i", struct.pack("<I", raw))[0]


def write_dbc(path: Path, model: dict) -> None:
    """A DBC describing the three frames, with y and u in physical units."""
    import cantools
    from cantools.database import Database, Message, Signal
    from cantools.database.conversion import BaseConversion

    fmt = model["format"]
    frac = {"q31": 31, "q15": 15}.get(fmt)
    can = model["can"]

    def value(name, fs, unit):
        if fmt == "float32":
            return Signal(name, start=16, length=32, byte_order="little_endian", is_signed=False,
                          conversion=BaseConversion.factory(is_float=True), unit=unit)
        return Signal(name, start=16, length=32, byte_order="little_endian", is_signed=True,
                      conversion=BaseConversion.factory(scale=fs / 2 ** frac, offset=0), unit=unit)

    def common(extra):
        return ([Signal("seq", start=0, length=8, byte_order="little_endian")] + extra +
                [Signal("crc8", start=56, length=8, byte_order="little_endian")])

    status = [Signal(n, start=8 + i, length=1, byte_order="little_endian")
              for i, n in enumerate(("sat", "lost", "order", "crc_err", "do_on", "ack"))]
    msgs = [
        Message(can["sensor_id"], "sensor", 8, common([value("y", model["y_full_scale"], "y")]),
                senders=["plant"], comment="plant -> controller: measured output"),
        Message(can["command_id"], "command", 8,
                common(status + [value("u", model["u_full_scale"], "u"),
                                 Signal("lost_total", start=48, length=8, byte_order="little_endian")]),
                senders=["controller"], comment="controller -> plant: command and status"),
        Message(can["control_id"], "control", 8,
                common([Signal("cmd", start=8, length=8, byte_order="little_endian",
                               conversion=BaseConversion.factory(
                                   scale=1, offset=0, choices={1: "DO_ON", 2: "DO_OFF", 3: "RESET", 4: "STOP"}))]),
                senders=["plant"], comment="plant -> controller: DO on/off, reset, stop"),
    ]
    db = Database(messages=msgs, nodes=[cantools.database.can.Node("plant"), cantools.database.can.Node("controller")])
    cantools.database.dump_file(db, str(path))
