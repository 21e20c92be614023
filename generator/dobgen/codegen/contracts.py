"""Bound boxes of the generated float32 code and the constants of its ACSL contracts.

A float32 part checks every row value against a box, ``|t_k| <= BOX_FACTOR * l1_k``
(``l1_k`` the row's l1 bound from the input, times the input full scale; for a part
with a marginal mode the bound over the test horizon, times ``BOX_FACTOR_MARGINAL``),
and resets the part when one leaves it (NaN fails the comparison too).  State ``i``
takes the box of the slot it copies (a row, the clamped input, or another state of a
delay line).  The boxes make the contract one-step inductive by construction: a state
inside its box and an input inside full scale give finite row values (no overflow, see
``max_row_sum``), and the stored states are inside their boxes again, or zero.  The
l1 bound being an all-time bound, the reset never acts for an input within full scale.

Fixed formats need no box: the row accumulators cannot overflow for any int32/int16
state (the row scaling bounds the sum of |coefficients|), and the rounding helper
saturates, so the full integer range is mapped into itself.
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.numformat import PartRun
from dobgen.errors import CodegenError

__all__ = ["BOX_FACTOR", "BOX_FACTOR_MARGINAL", "float_boxes", "limits_literals", "max_row_sum"]

BOX_FACTOR = 4.0
BOX_FACTOR_MARGINAL = 1024.0
F32_MAX = float(np.finfo(np.float32).max)
F32_TINY = float(np.finfo(np.float32).tiny)


def _up32(v: float) -> float:
    """The smallest float32 >= v."""
    f = np.float32(v)
    if float(f) < v:
        f = np.nextafter(f, np.float32(np.inf))
    return float(f)


def _lit(v: float) -> str:
    s = f"{np.float32(v).item():.9g}"
    if "e" not in s and "." not in s:
        s += ".0"
    return s + "f"


def slot_boxes(r: PartRun, y_scale: float) -> np.ndarray:
    """Box half-width of every slot (states, input, rows) of a float32 part, float32-exact."""
    p = r.phys
    n = p.n
    factor = BOX_FACTOR if r.bounded else BOX_FACTOR_MARGINAL
    box = np.full(p.nslots, np.nan)
    box[n] = _up32(y_scale)
    for k in range(len(p.rows)):
        box[n + 1 + k] = _up32(max(factor * float(r.scaled.scale[n + 1 + k]), F32_TINY))
    for _ in range(n + 1):  # states take the box of the slot they copy (delay lines resolve)
        for i, src in enumerate(p.next_state):
            box[i] = box[src]
    if np.any(np.isnan(box[:n])):
        raise CodegenError("internal: a state copies itself in a cycle (no box)")
    return box


def max_row_sum(r: PartRun, box: np.ndarray) -> float:
    """Largest sum of |coefficient| * box over the rows (must stay far below FLT_MAX)."""
    p = r.run
    return max((sum(abs(c) * box[s] for s, c in row.terms) for row in p.rows), default=0.0)


def float_boxes(r: PartRun, key: str, y_scale: float) -> tuple[list, list]:
    """(row checks ``[(name, literal)]``, state boxes ``[(field, literal)]``) of one part."""
    box = slot_boxes(r, y_scale)
    if max_row_sum(r, box) * 2 > F32_MAX:
        raise CodegenError(
            "float32: a row's value could overflow inside the state boxes "
            "(coefficients or full scale too large for single precision)"
        )
    n = r.phys.n
    checks = [(f"t{k}", _lit(box[n + 1 + k])) for k in range(len(r.phys.rows))]
    states = [(f"x{key}[{i}]", _lit(box[i])) for i in range(n)]
    return checks, states


def limits_literals(fmt: str) -> tuple[str, str]:
    """The full output range in C, as the contracts and init spell it."""
    return {"q31": ("INT32_MIN", "INT32_MAX"), "q15": ("INT16_MIN", "INT16_MAX")}.get(
        fmt, ("-3.40282347e+38f", "3.40282347e+38f")
    )
