"""A sum of modes realized in a well-conditioned real modal form, and checked.

Every mode ``r / (s^2 + 2 zeta w s + w^2)`` (``r`` = gain x residue) is one 2x2 block

    x1' = w x2,   x2' = -w x1 - 2 zeta w x2 + b u,   y = c x1,   b c w = r,

with ``|b| = |c| = sqrt(|r| / w)``: the entries are of the order of ``w``, input and output
weights are equal, no polynomial and no companion form appears.  The rigid body
(``w = 0``, ``r / s^2``) uses the time scale ``RIGID_SCALE`` in place of ``w``.  The blocks are
stacked block-diagonally.

:func:`check_realization` compares the realization with the transfer function it claims to
be (the mode sum evaluated term by term) and its ZOH model with the sum of the ZOH models of
the blocks, each discretized on its own; a disagreement is a :class:`DesignError` naming the
worst mode, never a silently wrong plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.errors import DesignError
from dobgen.lti import StateSpace, c2d, siso
from dobgen.spec.schema import ModalPlantSpec

__all__ = [
    "RIGID_SCALE",
    "REALIZATION_RTOL",
    "ModeSet",
    "check_realization",
    "mode_block",
    "mode_response",
    "modal_ss",
]

RIGID_SCALE = 2.0 * np.pi * 1.0e3  # rad/s: keeps the rigid block's entries near the others'

REALIZATION_RTOL = 1e-8  # relative to sum_i |term_i| (no cancellation can hide an error)


@dataclass(frozen=True)
class ModeSet:
    """The modes of one plant (a member of a population is one of these): names, Hz,
    damping ratios, residues (gain included)."""

    names: tuple[str, ...]
    f_hz: np.ndarray
    zeta: np.ndarray
    residue: np.ndarray

    @staticmethod
    def of(spec: ModalPlantSpec, names=None) -> ModeSet:
        """The spec's table (only the modes in ``names`` when given), residues times gain."""
        keep = [i for i, n in enumerate(spec.names) if names is None or n in names]
        return ModeSet(
            tuple(spec.names[i] for i in keep),
            np.array([spec.f_hz[i] for i in keep], float),
            np.array([spec.zeta[i] for i in keep], float),
            spec.gain * np.array([spec.residue[i] for i in keep], float),
        )

    def varied(self, factors: dict) -> ModeSet:
        """Each mode's frequency, damping and residue times ``factors[name][key]``."""
        f, z, r = self.f_hz.copy(), self.zeta.copy(), self.residue.copy()
        for i, n in enumerate(self.names):
            g = factors.get(n, {})
            f[i] *= g.get("frequency", 1.0)
            z[i] *= g.get("damping", 1.0)
            r[i] *= g.get("gain", 1.0)
        return ModeSet(self.names, f, z, r)


def mode_block(w: float, zeta: float, residue: float):
    """(A, b, c) of one mode ``residue / (s^2 + 2 zeta w s + w^2)`` in the scaled form."""
    ws = w if w > 0 else RIGID_SCALE
    A = np.array([[0.0, ws], [-w * w / ws, -2.0 * zeta * w]])
    if residue == 0.0:
        return A, np.array([0.0, 1.0]), np.array([0.0, 0.0])
    mag = np.sqrt(abs(residue) / ws)
    return A, np.array([0.0, mag]), np.array([residue / (ws * mag), 0.0])


def _blocks(m: ModeSet):
    w = 2.0 * np.pi * m.f_hz
    return [mode_block(float(wi), float(zi), float(ri)) for wi, zi, ri in zip(w, m.zeta, m.residue)]


def modal_ss(m: ModeSet) -> StateSpace:
    """Block-diagonal modal realization of ``sum_i residue_i / (s^2 + 2 zeta_i w_i s + w_i^2)``."""
    n = 2 * len(m.names)
    A, B, C = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
    for i, (a, b, c) in enumerate(_blocks(m)):
        A[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = a
        B[2 * i : 2 * i + 2, 0] = b
        C[0, 2 * i : 2 * i + 2] = c
    return StateSpace(A, B, C, np.zeros((1, 1)))


def mode_response(m: ModeSet, w: np.ndarray) -> np.ndarray:
    """(frequencies x modes) responses of the terms, from the table alone (no realization)."""
    s = 1j * np.asarray(w, float)[:, None]
    wn = 2.0 * np.pi * m.f_hz[None, :]
    return m.residue[None, :] / (s * s + 2.0 * m.zeta[None, :] * wn * s + wn * wn)


def _check_points(m: ModeSet, fs: float) -> np.ndarray:
    """rad/s: decades around, and +-zeta around, every mode; a log sweep to Nyquist."""
    w0 = 2 * np.pi * m.f_hz[m.f_hz > 0]
    z0 = np.maximum(m.zeta[m.f_hz > 0], 1e-6)
    near = [w0 * (1 + k * z0) for k in (-3.0, -1.0, 0.0, 1.0, 3.0)]
    w = np.concatenate(near + [w0 / 10, w0 * 10, np.geomspace(1.0, np.pi * fs, 200)])
    return np.unique(w[w > 0])


def _worst(err: np.ndarray, m: ModeSet, w: np.ndarray) -> str:
    k = int(np.nanargmax(np.where(np.isfinite(err), err, np.inf)))
    f = w[k] / 2 / np.pi
    near = m.names[int(np.argmin(np.abs(m.f_hz - f)))] if len(m.names) else "-"
    return f"{float(err[k]):.3g} at {f:.6g} Hz (next to mode {near!r})"


def check_realization(m: ModeSet, P: StateSpace, P_d: StateSpace | None, fs: float, label: str):
    """Raise :class:`DesignError` when the realization ``P`` (and its ZOH ``P_d``) is not the
    mode sum it claims to be: the continuous response against the terms of the table, the
    discrete one against the sum of the blocks' own ZOH models, both relative to
    ``sum_i |term_i|`` (within ``REALIZATION_RTOL``)."""
    for a in (P.A, P.B, P.C) + ((P_d.A, P_d.B, P_d.C) if P_d is not None else ()):
        if not np.all(np.isfinite(a)):
            raise DesignError(f"{label}: the modal realization is not finite")
    w = _check_points(m, fs)
    terms = mode_response(m, w)
    scale = np.sum(np.abs(terms), axis=1)
    err = np.abs(siso(P, w) - terms.sum(axis=1)) / scale
    if not np.all(err <= REALIZATION_RTOL):
        raise DesignError(
            f"{label}: the modal realization differs from its mode table by {_worst(err, m, w)}"
        )
    if P_d is None:
        return
    wd = w[w < np.pi * fs * (1 - 1e-9)]
    parts = np.zeros((len(wd), len(m.names)), complex)
    for i, (a, b, c) in enumerate(_blocks(m)):
        g = c2d(StateSpace(a, b[:, None], c[None, :], np.zeros((1, 1))), fs, "zoh")
        parts[:, i] = siso(g, wd)
    scale = np.maximum(np.sum(np.abs(parts), axis=1), 1e-300)
    err = np.abs(siso(P_d, wd) - parts.sum(axis=1)) / scale
    if not np.all(err <= REALIZATION_RTOL):
        raise DesignError(
            f"{label}: the ZOH model differs from the modes' own ZOH models by {_worst(err, m, wd)}"
        )
