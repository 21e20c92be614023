"""Plants written as sums of modes, realized in a well-conditioned real modal form.

Every mode ``kappa * K / (s^2 + 2 zeta w s + w^2)`` becomes one 2x2 block

    x1' = w x2,   x2' = -w x1 - 2 zeta w x2 + b u,   y = c x1,   b c w = kappa K,

with ``|b| = |c| = sqrt(|kappa K| / w)``: the block's entries are of the order of ``w`` and
its input and output weights are equal, so no companion form and no badly scaled state
appears.  A rigid-body mode (``w = 0``, a double integrator) uses a time scale ``w_scale``
in place of ``w``.  The blocks are stacked block-diagonally: one actuator is a sum of modes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.errors import SpecError
from dobgen.lti import StateSpace
from dobgen.plant.modal import mode_block  # one scaled modal block for both plant forms

__all__ = ["ModeTable", "mode_block", "modal_ss", "ModalActuator", "dc_gain"]


@dataclass(frozen=True)
class ModeTable:
    """Modes of one actuator: frequencies (Hz), damping ratios, residues (kappa)."""

    f_hz: tuple
    zeta: tuple
    kappa: tuple

    def __post_init__(self):
        f, z, k = (np.asarray(a, float) for a in (self.f_hz, self.zeta, self.kappa))
        if not (f.ndim == z.ndim == k.ndim == 1 and f.size == z.size == k.size and f.size):
            raise SpecError(
                "modes",
                f"f, zeta and kappa need the same non-zero length "
                f"(got {f.size}, {z.size}, {k.size})",
            )
        if np.any(f < 0) or np.any(z < 0) or not np.all(np.isfinite(np.r_[f, z, k])):
            raise SpecError("modes", "frequencies and damping ratios must be finite and >= 0")
        if np.sum(f == 0) > 1:
            raise SpecError("modes", "at most one rigid-body (f = 0) mode per actuator")

    def scaled(self, freq: float = 1.0, zeta: float = 1.0) -> ModeTable:
        """The table with every frequency times ``freq`` and every damping ratio times ``zeta``."""
        return ModeTable(
            tuple(np.asarray(self.f_hz) * freq),
            tuple(np.asarray(self.zeta) * zeta),
            tuple(self.kappa),
        )


def modal_ss(table: ModeTable, gain: float = 1.0) -> StateSpace:
    """Block-diagonal modal realization of
    ``gain * sum_i kappa_i / (s^2 + 2 zeta_i w_i s + w_i^2)``."""
    w = 2.0 * np.pi * np.asarray(table.f_hz, float)
    n = 2 * w.size
    A, B, C = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
    for i, (wi, zi, ki) in enumerate(zip(w, table.zeta, table.kappa)):
        a, b, c = mode_block(float(wi), float(zi), float(ki) * gain)
        A[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = a
        B[2 * i : 2 * i + 2, 0] = b
        C[0, 2 * i : 2 * i + 2] = c
    return StateSpace(A, B, C, np.zeros((1, 1)))


def dc_gain(table: ModeTable, gain: float = 1.0) -> float:
    """G(0) of the sum of modes; infinite with a rigid-body mode."""
    f = np.asarray(table.f_hz, float)
    if np.any(f == 0):
        return float("inf")
    w = 2.0 * np.pi * f
    return float(gain * np.sum(np.asarray(table.kappa, float) / w**2))


@dataclass(frozen=True)
class ModalActuator:
    """One actuator: a mode table, a gain, an optional ``|G(0)| = 1`` normalisation, a stroke
    limit.

    ``normalize_dc``: the sum of modes is divided by its ``|G(0)|`` after the case's frequency
    and damping factors and before the case's gain factor (the benchmark's PZT rule).
    ``stroke_m``: the largest allowed ``|displacement|`` of this actuator (m), or None.
    """

    name: str
    modes: ModeTable
    gain: float = 1.0
    normalize_dc: bool = False
    stroke_m: float | None = None

    def __post_init__(self):
        if self.normalize_dc and np.any(np.asarray(self.modes.f_hz) == 0):
            raise SpecError(
                f"plant.actuators.{self.name}.normalize_dc",
                "cannot normalise |G(0)| = 1 with a rigid-body (f = 0) mode",
            )
        if self.stroke_m is not None and not self.stroke_m > 0:
            raise SpecError(f"plant.actuators.{self.name}.stroke", "must be > 0")

    def realize(self, freq: float = 1.0, zeta: float = 1.0, gain: float = 1.0) -> StateSpace:
        """Continuous state space of this actuator in one population case."""
        table = self.modes.scaled(freq, zeta)
        k = self.gain
        if self.normalize_dc:
            g0 = dc_gain(table, k)
            if g0 == 0.0:
                raise SpecError(f"plant.actuators.{self.name}", "G(0) = 0: cannot normalise")
            k = k / abs(g0)
        return modal_ss(table, k * gain)
