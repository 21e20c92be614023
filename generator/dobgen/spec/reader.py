"""Reading TOML tables: key paths, leftover keys and typed values, each error naming its key.

Frequencies carry their unit in the key name (``*_hz`` or ``*_rad_s``; both, or neither, is an
error).  Every reader raises :class:`dobgen.errors.SpecError` with the full key path.
"""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path
from typing import Any

from dobgen.errors import SpecError

__all__ = [
    "Table",
    "read_matrix",
    "read_poly",
    "read_range",
    "read_int",
    "read_bool",
    "read_tables",
]

MAX_SPEC_BYTES = 4 << 20  # a spec is a few kB; 4 MiB leaves room for long state spaces
MAX_DATA_BYTES = 256 << 20  # a measured frequency response (.csv, .npz, .mat)


def read_regular(path: str | os.PathLike, where: str, limit: int) -> bytes:
    """The bytes of ``path``, refused unless it is a regular file of at most ``limit`` bytes.

    A FIFO, a device or a directory is refused at once (the file is opened non-blocking and
    checked before any read), and so is a file larger than ``limit``.

    Parameters
    ----------
    path : str or path-like
    where : str
        The key path the error names (``<file>``, ``plant.frd``).
    limit : int
        The largest size read, in bytes.

    Returns
    -------
    bytes
    """
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as e:
        raise SpecError(where, f"cannot read {p}: {e.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise SpecError(where, f"{p} is not a regular file (a directory, FIFO or device)")
        if st.st_size > limit:
            raise SpecError(where, f"{p} is {st.st_size} bytes; dobgen reads at most {limit}")
        with os.fdopen(os.dup(fd), "rb") as f:
            raw = f.read(limit + 1)
    except OSError as e:
        raise SpecError(where, f"cannot read {p}: {e.strerror}") from None
    finally:
        os.close(fd)
    if len(raw) > limit:
        raise SpecError(where, f"{p} is larger than {limit} bytes, the most dobgen reads")
    return raw


class Table:
    """A TOML table being consumed; remembers its key path and leftover keys."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, dict):
            raise SpecError(path or "<root>", f"expected a table, got {type(data).__name__}")
        self.data = data
        self.path = path
        self.used: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def has(self, k: str) -> bool:
        return k in self.data

    def get(
        self,
        k: str,
        default: Any = ...,
    ) -> Any:
        self.used.add(k)
        if k not in self.data:
            if default is ...:
                raise SpecError(self.key(k), "required key is missing")
            return default
        return self.data[k]

    def number(
        self, k: str, default: Any = ..., *, positive=False, nonneg=False, lo=None, hi=None
    ) -> float:
        v = self.get(k, default)
        if v is default and default is not ...:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SpecError(self.key(k), f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise SpecError(self.key(k), f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise SpecError(self.key(k), f"expected a positive number, got {v!r}")
        if nonneg and v < 0:
            raise SpecError(self.key(k), f"expected a number >= 0, got {v!r}")
        if lo is not None and v < lo:
            raise SpecError(self.key(k), f"expected a number >= {lo}, got {v!r}")
        if hi is not None and v > hi:
            raise SpecError(self.key(k), f"expected a number <= {hi}, got {v!r}")
        return v

    def string(self, k: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.get(k, default)
        if not isinstance(v, str):
            raise SpecError(self.key(k), f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            raise SpecError(self.key(k), f"got {v!r}; valid choices: {', '.join(choices)}")
        return v

    def freq(self, stem: str, default: Any = ...) -> float:
        """A frequency given as ``<stem>_hz`` or ``<stem>_rad_s``; returns rad/s."""
        hz, rad = f"{stem}_hz", f"{stem}_rad_s"
        if self.has(hz) and self.has(rad):
            raise SpecError(self.key(stem), f"give either {hz} or {rad}, not both")
        if self.has(hz):
            return 2 * math.pi * self.number(hz, positive=True)
        if self.has(rad):
            return self.number(rad, positive=True)
        if default is not ...:
            return default
        raise SpecError(self.key(stem), f"required: {hz} (Hz) or {rad} (rad/s)")

    def finish(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            valid = ", ".join(sorted(self.used))
            raise SpecError(self.key(extra[0]), f"unknown key; valid keys here: {valid}")


def read_matrix(v: Any, path: str) -> tuple[tuple[float, ...], ...]:
    if not isinstance(v, list) or not v or not all(isinstance(r, list) for r in v):
        raise SpecError(path, "expected a non-empty array of arrays of numbers")
    n = len(v[0])
    rows = []
    for i, r in enumerate(v):
        if len(r) != n:
            raise SpecError(f"{path}[{i}]", f"expected {n} entries, got {len(r)}")
        for j, x in enumerate(r):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise SpecError(f"{path}[{i}][{j}]", f"expected a finite number, got {x!r}")
        rows.append(tuple(float(x) for x in r))
    return tuple(rows)


def read_poly(v: Any, path: str) -> tuple[float, ...]:
    if not isinstance(v, list) or not v:
        raise SpecError(path, "expected a non-empty array of numbers (highest power of s first)")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise SpecError(f"{path}[{i}]", f"expected a finite number, got {x!r}")
        out.append(float(x))
    if out[0] == 0:
        raise SpecError(path, "leading coefficient must be non-zero")
    return tuple(out)


def read_range(t: Table, k: str, lo_limit: float) -> tuple[float, float]:
    """A relative variation: r (symmetric, 1 -/+ r) or [lo, hi] offsets."""
    if not t.has(k):
        t.get(k, None)
        return (0.0, 0.0)
    v = t.get(k)
    if isinstance(v, list):
        if len(v) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
            raise SpecError(
                t.key(k), f"expected a number r (for 1 -/+ r) or [lo, hi] offsets, got {v!r}"
            )
        lo, hi = float(v[0]), float(v[1])
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise SpecError(t.key(k), f"expected finite [lo, hi] with lo <= hi, got {v!r}")
    else:
        r = t.number(k, nonneg=True)
        lo, hi = -r, r
    if lo <= lo_limit:
        raise SpecError(
            t.key(k),
            f"the factor 1 {'-' if lo < 0 else '+'} {abs(lo):g} = {1 + lo:g} must stay "
            f"above {1 + lo_limit:g} (a relative variation r must be below 1)",
        )
    return (lo, hi)


def read_int(t: Table, k: str, default: int, lo: int, hi: int) -> int:
    v = t.get(k, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise SpecError(t.key(k), f"expected an integer {lo}..{hi}, got {v!r}")
    return int(v)


def read_bool(t: Table, k: str, default: bool) -> bool:
    v = t.get(k, default)
    if not isinstance(v, bool):
        raise SpecError(t.key(k), f"expected true or false, got {v!r}")
    return v


def read_tables(t: Table, k: str) -> list[Table]:
    """An optional array of tables under key ``k``."""
    raw = t.get(k, [])
    if not isinstance(raw, list):
        raise SpecError(t.key(k), "expected an array of tables")
    return [Table(item, f"{t.key(k)}[{i}]") for i, item in enumerate(raw)]
