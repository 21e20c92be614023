"""The CAN frame layout shared with firmware/dob_link.c (the DBC: :mod:`dobgen.codegen.dbc`)."""

from __future__ import annotations

import struct
from pathlib import Path

from dobgen.codegen.dbc import render_dbc

__all__ = [
    "ST_SAT",
    "ST_LOST",
    "ST_ORDER",
    "ST_CRC",
    "ST_DO_ON",
    "ST_ACK",
    "ST_READY",
    "CMD_DO_ON",
    "CMD_DO_OFF",
    "CMD_RESET",
    "CMD_STOP",
    "crc8",
    "pack",
    "unpack",
    "encode_value",
    "decode_value",
    "write_dbc",
]

ST_SAT, ST_LOST, ST_ORDER, ST_CRC, ST_DO_ON, ST_ACK, ST_READY = (
    0x01,
    0x02,
    0x04,
    0x08,
    0x10,
    0x20,
    0x40,
)
CMD_DO_ON, CMD_DO_OFF, CMD_RESET, CMD_STOP = 1, 2, 3, 4


def _crc_table() -> bytes:
    table = []
    for i in range(256):
        crc = i
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return bytes(table)


_CRC_TABLE = _crc_table()
_BODY = struct.Struct("<BBIB")


def crc8(data: bytes) -> int:
    """CRC-8/ATM (polynomial 0x07, init 0, no reflection) of ``data``, one table lookup a byte."""
    crc = 0
    for b in data:
        crc = _CRC_TABLE[crc ^ b]
    return crc


def pack(seq: int, flags: int, value: int, aux: int = 0) -> bytes:
    body = _BODY.pack(seq & 0xFF, flags & 0xFF, value & 0xFFFFFFFF, aux & 0xFF)
    return body + bytes((crc8(body),))


def unpack(data: bytes) -> tuple[int, int, int, int, bool]:
    """(seq, flags, value as uint32, aux, crc_ok)."""
    data = bytes(data)
    seq, flags, value, aux = _BODY.unpack(data[:7])
    return seq, flags, value, aux, len(data) == 8 and crc8(data[:7]) == data[7]


def encode_value(fmt: str, v) -> int:
    if fmt == "float32":
        return struct.unpack("<I", struct.pack("<f", float(v)))[0]
    return int(v) & 0xFFFFFFFF


def decode_value(fmt: str, raw: int):
    if fmt == "float32":
        return struct.unpack("<f", struct.pack("<I", raw))[0]
    return struct.unpack("<i", struct.pack("<I", raw))[0]


def write_dbc(path: Path, model: dict) -> None:
    """Write the DBC of a controller model (see :func:`dobgen.verify.sil.dbc.render_dbc`)."""
    Path(path).write_text(render_dbc(model))
