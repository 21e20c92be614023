"""The bit-exact model replayed on the PES values that crossed the bus, fast enough for long runs.

The reference is :class:`dobgen.codegen.multi_model.MultiModel` (from ``multi.json``).  Its
residual DO (:class:`dobgen.codegen.multi_mimo.MimoState`) steps term by term in Python: on
the benchmark's convex DO (124 states, ~16 000 terms per PES sample) that is ~50 ms per
sample in float32 and a few ms in q31, hours for the benchmark's 1.1 s.  :class:`FastMimo`
computes the same rows with numpy, exactly:

* q31: the products summed exactly (the C's 64-bit sums): each value split in 16-bit halves so
  that every partial sum fits in int64, recombined as Python integers, then the C's rounding
  and saturation (:func:`dobgen.codegen.program.round_sat`) per row;
* float32: the C's left-to-right single-precision order, one term position at a time across
  all rows (rows shorter than the longest are masked, never padded with additions).

:func:`replay` runs the reference on the first :data:`CHECK_STEPS` samples of every phase
next to the fast model and refuses to go on if they differ in one bit.
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.multi_model import MultiModel
from dobgen.codegen.program import round_sat
from dobgen.errors import VerificationError

__all__ = ["FastMimo", "FastModel", "replay", "CHECK_STEPS"]

#: samples of every phase also run through the reference model (and compared bit for bit)
CHECK_STEPS = 300


class FastMimo:
    """The residual DO's rows (``b``: a MimoDO or its multi.json form), stepped like the C:
    ``outputs(e)`` then ``update(e, v)`` (the interface of MimoState)."""

    def __init__(self, b, frac: int | None):
        self.b, self.frac, self.fixed = b, frac, bool(b.fixed)
        N, n = b.N, b.n
        width = N + 1 + n
        rows = b.rows
        if self.fixed:
            M = np.zeros((len(rows), width), np.int64)
            for k, (src, cs) in enumerate(rows):
                for s, c in zip(src, cs):
                    M[k, s] += int(c)
            # every partial sum of 16-bit halves fits in int64 below 2^46 per row; else exact
            # Python integers (slower)
            big = max(int(np.abs(M[k]).sum()) for k in range(len(rows))) if rows else 0
            self.M = M if big < 2**46 else M.astype(object)
            self.shift = [int(s) for s in b.rshift]
        else:
            T = max(len(src) for src, _ in rows)
            self.src = np.zeros((len(rows), T), np.int64)
            self.coef = np.zeros((len(rows), T), np.float32)
            self.mask = np.zeros((len(rows), T), bool)
            for k, (src, cs) in enumerate(rows):
                self.src[k, : len(src)] = src
                self.coef[k, : len(src)] = np.asarray(cs, np.float32)
                self.mask[k, : len(src)] = True
        self.x = [0 if self.fixed else np.float32(0)] * N

    def _rows(self, sel: slice, vals):
        if self.fixed:
            v = np.asarray(vals, np.int64)
            hi, lo = v >> 16, v & 0xFFFF
            M = self.M[sel]
            sh, sl = M @ hi, M @ lo
            shifts = self.shift[sel]
            return [
                round_sat((int(a) << 16) + int(b), s, self.frac) for a, b, s in zip(sh, sl, shifts)
            ]
        v = np.asarray(vals, np.float32)
        mask = self.mask[sel]
        prod = self.coef[sel] * v[self.src[sel]]  # every product rounded once, as in the C
        acc = prod[:, 0]
        for t in range(1, prod.shape[1]):
            acc = np.where(mask[:, t], acc + prod[:, t], acc)
        return list(acc)

    def outputs(self, e) -> list:
        vals = list(self.x) + [e] + [0] * self.b.n
        return self._rows(slice(0, self.b.n), vals)

    def update(self, e, v) -> None:
        vals = list(self.x) + [e] + list(v)
        self.x = self._rows(slice(self.b.n, self.b.n + self.b.N), vals)


class FastModel(MultiModel):
    """:class:`MultiModel` with the residual DO stepped by :class:`FastMimo`."""

    def reset(self):
        super().reset()
        if self.mimo is not None:
            self.mstate = FastMimo(self.mimo, self.fmt.frac)


def _bits(u: np.ndarray, f32: bool) -> np.ndarray:
    return np.asarray(u, np.float32).view(np.uint32) if f32 else np.asarray(u, np.int64)


def replay(fig: dict, traces: dict, phases) -> dict:
    """Per phase: the model's commands on the PES values sent, against those received."""
    f32 = fig["format"] == "float32"
    fast, ref = FastModel.from_json(fig), MultiModel.from_json(fig)
    out = {}
    for name in phases:
        e, got = traces[f"{name}_e"], traces[f"{name}_u"]
        for mdl in (fast, ref):  # the same reset and DO switch as the node's control frames
            mdl.reset()
            mdl.enabled = name == "with"
        u = np.zeros(got.shape, np.float32 if f32 else np.int64)
        for k, x in enumerate(e):
            ek = np.float32(x) if f32 else int(x)
            u[k] = fast.step(ek)
            if k < CHECK_STEPS and not np.array_equal(_bits(u[k], f32), _bits(ref.step(ek), f32)):
                raise VerificationError(
                    f"internal: the fast replay differs from the model at step {k} ({name})"
                )
        diff = _bits(u, f32) != _bits(got, f32)
        du = np.abs(u.astype(float) - got.astype(float))
        bad = np.flatnonzero(diff.any(axis=(1, 2)))
        out[name] = {
            "identical": bool(len(e) > 0 and not bad.size),
            "mismatched_steps": int(bad.size),
            "first_mismatch": int(bad[0]) if bad.size else None,
            "max_abs_diff": float(du.max()) if du.size else 0.0,
        }
    return out
