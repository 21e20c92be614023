"""Loop analysis without / with the DO on the full plant P (Table 2 figures).

* loop figures (fc, GM, PM, fs, Ms) of L = P * (-(C_y->uC) + K_DO); see loop_metrics.
* ``mt_db``: peak of the torque (input-disturbance) function |P / (1 + L)|, in dB of
  the plant's output unit per input unit (for the HDD example: model position
  units per ampere).
* ``pes_var``: variance of the position error y under unit-variance white noise at
  the plant input, the continuous closed loop w -> y ZOH-discretized at the spec's
  sample rate (= the accumulated discrete PSD over 0..fs/2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.balance import well_conditioned
from dobgen.loop.figures import LoopFigures, default_grid, loop_figures
from dobgen.loop.outer import loop_gain
from dobgen.lti import StateSpace, c2d, output_variance, parallel, siso

__all__ = [
    "LoopMetrics",
    "analyse",
    "controller_with_do",
    "disturbance_loop",
    "pes_variance",
]


@dataclass(frozen=True)
class LoopMetrics:
    figures: LoopFigures
    mt_db: float
    pes_var: float

    def as_dict(self) -> dict:
        d = self.figures.as_dict()
        d.update({"mt_db": self.mt_db, "pes_var": self.pes_var})
        return d


def controller_with_do(C: StateSpace, K: StateSpace | None) -> StateSpace:
    """The y -> u map of the whole controller: u = u_C - u_DO."""
    return C if K is None else parallel(C, K, -1.0)


def disturbance_loop(P: StateSpace, Cu: StateSpace) -> StateSpace:
    """Closed loop from the plant-input disturbance w to y, with u = Cu y + w."""
    A = np.block([[P.A + P.B @ Cu.D @ P.C, P.B @ Cu.C], [Cu.B @ P.C, Cu.A]])
    B = np.vstack([P.B, np.zeros((Cu.n, 1))])
    C = np.hstack([P.C, np.zeros((1, Cu.n))])
    return StateSpace(A, B, C, np.zeros((1, 1)), P.dt)


def pes_variance(P: StateSpace, Cu: StateSpace, fs: float) -> float:
    T = disturbance_loop(P, Cu)
    if not T.is_stable():
        return float("inf")
    if not T.dt:
        T = c2d(T, fs)  # ZOH of the closed loop; the variance sum is diagonally balanced inside
    return output_variance(T)


def analyse(P: StateSpace, C: StateSpace, K: StateSpace | None, fs: float) -> LoopMetrics:
    if K is not None:
        K = well_conditioned(K)[0]
    Cu = controller_with_do(C, K)
    L = loop_gain(P, Cu)
    w = default_grid(L)
    Lw = siso(L, w)
    Pw = siso(P, w)
    mt = float(20 * np.log10(np.max(np.abs(Pw / (1 + Lw)))))

    def factors(x):  # L = -P (C - K): the independent evaluation for Ms
        return -siso(P, x) * (siso(C, x) - (siso(K, x) if K is not None else 0.0))

    return LoopMetrics(loop_figures(L, w, factors=factors), mt, pes_variance(P, Cu, fs))
