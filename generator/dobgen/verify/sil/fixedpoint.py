"""Legacy row-kernel integer model (model.json files written before the row programs).

Generated controllers are modelled by :mod:`dobgen.codegen.program` /
:mod:`dobgen.codegen.cmodel`; this module keeps the format constants and the model of the
run-time row kernels
(firmware/dob_rows_<fmt>.c, still used by bench/bench_cstep.py as the old baseline): row i
of a matrix is stored in Q(F - c_i), summed exactly, shifted right by F - c_i with
round-half-up and saturated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.errors import CodegenError

__all__ = ["FORMATS", "FRAC", "QMatrix", "quantize_rows", "row_step"]

FORMATS = ("float32", "q31", "q15")
FRAC = {"q31": 31, "q15": 15}


@dataclass(frozen=True, eq=False)
class QMatrix:
    """Rows of [M N] as integers in Q(F - shift_i)."""

    coef: np.ndarray  # int64 array (rows, cols)
    shift: np.ndarray  # int per row: c_i (coefficient integer bits)

    def value(self, frac: int) -> np.ndarray:
        return self.coef.astype(float) / (2.0 ** (frac - self.shift))[:, None]


def quantize_rows(M: np.ndarray, frac: int) -> QMatrix:
    l1 = np.sum(np.abs(M), axis=1)
    shift = np.maximum(0, np.ceil(np.log2(np.maximum(l1, 1e-300)) + 1e-12)).astype(int)
    shift = np.where(l1 > 0, shift, 0)
    if np.any(shift > frac - 2):
        raise CodegenError(
            f"a coefficient row has l1 norm {l1.max():.3g}: too large for Q{frac} "
            f"(needs {int(shift.max())} integer bits)"
        )
    q = np.round(M * (2.0 ** (frac - shift))[:, None]).astype(np.int64)
    lim = 2**frac - 1
    return QMatrix(np.clip(q, -lim, lim), shift)


def _rshift_round(acc: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Round half up: floor((acc + 2^(s-1)) / 2^s); numpy >> on int64 is arithmetic (floor)."""
    s = np.asarray(s, dtype=np.int64)
    half = np.where(s > 0, np.left_shift(np.int64(1), np.maximum(s - 1, 0)), 0)
    return np.right_shift(acc + half, s)


def _sat(v: np.ndarray, frac: int) -> np.ndarray:
    return np.clip(v, -(2**frac), 2**frac - 1)


def row_step(q: QMatrix, vec: np.ndarray, frac: int) -> np.ndarray:
    """sat(round(sum_j q_ij v_j >> (F - c_i))) with exact integer accumulation."""
    acc = q.coef @ vec.astype(np.int64)
    return _sat(_rshift_round(acc, frac - q.shift), frac)
