"""Numerical conditioning of a generalized plant before LMI synthesis.

Three transformations that leave the w -> z problem unchanged:
time scaling s = w0 s~ (A, B / w0), a balanced state basis, and unit
scaling of the measurement y and of the control u.  ``Scaling`` records
them so the controller found for the scaled problem can be mapped back.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dobgen.balance import (
    _gramians,
    balancing_transform,
    minimal_balanced,
)
from dobgen.canonical import pow2
from dobgen.hinf.genplant import Channel, GeneralizedPlant

__all__ = [
    "Scaling",
    "minimal_balanced",
    "scale_plant",
]


@dataclass(frozen=True, eq=False)
class Scaling:
    w0: float  # time scale (rad/s); 1 for discrete plants
    T: np.ndarray  # x = T x~
    sy: float  # y~ = y / sy
    su: float  # u = su u~


def _io_scales(A, B1, B2, C1, C2, discrete) -> tuple[float, float]:
    """sy, su such that y / sy and u * su have the gramian-weighted size of z and w."""
    try:
        Wc, Wo = _gramians(A, np.hstack([B1, B2]), np.vstack([C1, C2]), discrete)
        ry = np.sqrt(np.trace(C2 @ Wc @ C2.T) / max(np.trace(C1 @ Wc @ C1.T), 1e-300))
        ru = np.sqrt(np.trace(B2.T @ Wo @ B2) / max(np.trace(B1.T @ Wo @ B1), 1e-300))
        if np.isfinite(ry) and ry > 0 and np.isfinite(ru) and ru > 0:
            return float(ry), float(1.0 / ru)
    except (np.linalg.LinAlgError, ValueError):
        pass
    return 1.0, 1.0


def scale_plant(
    G: GeneralizedPlant, w0: float | None = None, balance: bool = True
) -> tuple[GeneralizedPlant, Scaling]:
    discrete = bool(G.dt)
    if w0 is None:
        if discrete:
            w0 = 1.0
        else:
            mags = np.abs(np.linalg.eigvals(G.A))
            mags = mags[mags > 0]
            w0 = pow2(float(np.exp(np.mean(np.log(mags))))) if mags.size else 1.0
    A, B1, B2 = G.A / w0, G.B1 / w0, G.B2 / w0
    C1, C2 = G.C1, G.C2
    n = G.n
    # Normalize the measurement and the control so that their channels weigh as much as
    # w and z (gramian-weighted), then balance: otherwise a plant gain of 1e9 leaves the
    # weight's states to the bottom of the Hankel spectrum and the balanced basis is singular.
    sy, su = _io_scales(A, B1, B2, C1, C2, discrete)
    sy, su = pow2(sy), pow2(su)  # exact scalings: gramian roundoff does not move them
    B2, C2 = B2 * su, C2 / sy
    T = np.eye(n)
    if balance:
        T = balancing_transform(A, np.hstack([B1, B2]), np.vstack([C1, C2]), discrete)
        Ti = np.linalg.inv(T)
        A, B1, B2, C1, C2 = Ti @ A @ T, Ti @ B1, Ti @ B2, C1 @ T, C2 @ T
    # a final unit normalization of the (balanced) measurement and control vectors
    sy2 = pow2(float(np.linalg.norm(C2)) or 1.0)
    su2 = pow2(1.0 / (float(np.linalg.norm(B2)) or 1.0))
    B2, C2 = B2 * su2, C2 / sy2
    sy, su = sy * sy2, su * su2
    Gs = GeneralizedPlant(
        A, B1, B2, C1, C2, G.D11, G.D12 * su, G.D21 / sy, G.D22 * su / sy, G.dt, (), G.fixed_modes
    )
    Ti = np.linalg.inv(T)
    extra = tuple(
        Channel(Ti @ c.B1 / w0, c.C1 @ T, c.D11, c.D12 * su, c.D21 / sy, c.bound, c.label)
        for c in G.extra
    )
    Gs = replace(Gs, extra=extra)
    return Gs, Scaling(w0, T, sy, su)
