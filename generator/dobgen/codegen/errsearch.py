"""A search for the input sequence that maximizes the fixed-point output error.

The error of the generated controller against the exact (float64, unquantized) one is a
linear part (the coefficient quantization: the impulse response g of H_q - H) plus the
rounding errors.  The search starts from the full-scale sign sequence that maximizes the
linear part at the last sample (y[T-k] = sign(g[k]) full scale, and its negation), then
flips single input signs at random positions and keeps a flip when the largest |error|
over the sequence grows.  It is a lower bound of the true worst case, printed beside the
analytic bound (an upper bound) in codegen.md.
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.cmodel import ControllerModel
from dobgen.codegen.program import simulate_program

__all__ = ["SEARCH_EVALUATIONS", "SEARCH_LENGTH", "search_worst_error"]

SEARCH_LENGTH = 192
SEARCH_EVALUATIONS = 120


def _error(model: ControllerModel, exact, y: np.ndarray, frac: int) -> float:
    model.reset()
    model.ramp = 1 << model.ramp_log2
    u, _, _ = model.run(y, np.ones(len(y), bool))
    yref = y.astype(float) / 2**frac
    uref = (simulate_program(exact[0], yref) - simulate_program(exact[1], yref)) * 2**frac
    return float(np.max(np.abs(u - uref)))


def search_worst_error(
    fmt: str, pc, pd, ramp_log2: int, yfs: float, frac: int, rng: np.random.Generator
) -> dict:
    """Largest |u - u_exact| (LSB) found, with the search's settings."""
    model = ControllerModel(fmt, {"C": pc.q, "DO": pd.q}, ramp_log2, yfs)
    exact = (pc.scaled.prog, pd.scaled.prog)
    n = SEARCH_LENGTH
    imp = np.r_[1.0, np.zeros(n - 1)]
    g = (simulate_program(pc.run, imp) - simulate_program(pd.run, imp)) - (
        simulate_program(exact[0], imp) - simulate_program(exact[1], imp)
    )
    top, bot = 2**frac - 1, -(2**frac)
    best_y, best = None, -1.0
    for sign in (1, -1):
        y = np.where(sign * g[::-1] >= 0, top, bot).astype(np.int64)
        e = _error(model, exact, y, frac)
        if e > best:
            best_y, best = y, e
    start = best
    for _ in range(SEARCH_EVALUATIONS):
        y = best_y.copy()
        k = int(rng.integers(0, n))
        y[k] = bot if y[k] == top else top
        e = _error(model, exact, y, frac)
        if e > best:
            best_y, best = y, e
    return {"max_lsb": best, "start_lsb": start, "length": n, "evaluations": SEARCH_EVALUATIONS + 2}
