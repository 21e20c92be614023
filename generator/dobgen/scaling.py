"""Numerical conditioning of a generalized plant before LMI synthesis.

Three transformations that leave the w -> z problem unchanged:
time scaling s = w0 s~ (A, B / w0), a balanced state basis, and unit
scaling of the measurement y and of the control u.  ``Scaling`` records
them so the controller found for the scaled problem can be mapped back.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .genplant import Channel, GeneralizedPlant


@dataclass(frozen=True, eq=False)
class Scaling:
    w0: float        # time scale (rad/s); 1 for discrete plants
    T: np.ndarray    # x = T x~
    sy: float        # y~ = y / sy
    su: float        # u = su u~


def _psd_sqrt(M: np.ndarray) -> np.ndarray:
    """Factor R with R R' = M for a symmetric PSD M (eigen-based, tolerates rank loss)."""
    lam, V = np.linalg.eigh((M + M.T) / 2)
    lam = np.clip(lam, lam.max() * 1e-30, None)
    return V * np.sqrt(lam)


def balancing_transform(A, B, C, discrete: bool) -> np.ndarray:
    """T such that the realization (T^-1 A T, T^-1 B, C T) is balanced (square-root method)."""
    if discrete:
        Wc = sla.solve_discrete_lyapunov(A, B @ B.T)
        Wo = sla.solve_discrete_lyapunov(A.T, C.T @ C)
    else:
        Wc = sla.solve_continuous_lyapunov(A, -B @ B.T)
        Wo = sla.solve_continuous_lyapunov(A.T, -C.T @ C)
    Lc, Lo = _psd_sqrt(Wc), _psd_sqrt(Wo)
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    s = np.clip(s, s[0] * 1e-14, None)
    return Lc @ Vt.T / np.sqrt(s)


def _gramians(A, B, C, discrete):
    if discrete:
        return sla.solve_discrete_lyapunov(A, B @ B.T), sla.solve_discrete_lyapunov(A.T, C.T @ C)
    return sla.solve_continuous_lyapunov(A, -B @ B.T), sla.solve_continuous_lyapunov(A.T, -C.T @ C)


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


def scale_plant(G: GeneralizedPlant, w0: float | None = None, balance: bool = True) -> tuple[GeneralizedPlant, Scaling]:
    discrete = bool(G.dt)
    if w0 is None:
        if discrete:
            w0 = 1.0
        else:
            mags = np.abs(np.linalg.eigvals(G.A))
            mags = mags[mags > 0]
            w0 = float(np.exp(np.mean(np.log(mags)))) if mags.size else 1.0
    A, B1, B2 = G.A / w0, G.B1 / w0, G.B2 / w0
    C1, C2 = G.C1, G.C2
    n = G.n
    # Normalize the measurement and the control so that their channels weigh as much as
    # w and z (gramian-weighted), then balance: otherwise a plant gain of 1e9 leaves the
    # weight's states to the bottom of the Hankel spectrum and the balanced basis is singular.
    sy, su = _io_scales(A, B1, B2, C1, C2, discrete)
    B2, C2 = B2 * su, C2 / sy
    T = np.eye(n)
    if balance:
        T = balancing_transform(A, np.hstack([B1, B2]), np.vstack([C1, C2]), discrete)
        Ti = np.linalg.inv(T)
        A, B1, B2, C1, C2 = Ti @ A @ T, Ti @ B1, Ti @ B2, C1 @ T, C2 @ T
    # a final unit normalization of the (balanced) measurement and control vectors
    sy2 = float(np.linalg.norm(C2)) or 1.0
    su2 = 1.0 / (float(np.linalg.norm(B2)) or 1.0)
    B2, C2 = B2 * su2, C2 / sy2
    sy, su = sy * sy2, su * su2
    Gs = GeneralizedPlant(A, B1, B2, C1, C2, G.D11, G.D12 * su, G.D21 / sy, G.D22 * su / sy, G.dt,
                          (), G.fixed_modes)
    Ti = np.linalg.inv(T)
    extra = tuple(Channel(Ti @ c.B1 / w0, c.C1 @ T, c.D11, c.D12 * su, c.D21 / sy, c.bound, c.label)
                  for c in G.extra)
    from dataclasses import replace
    Gs = replace(Gs, extra=extra)
    return Gs, Scaling(w0, T, sy, su)


def balanced(g):
    """Balanced realization of a stable system (same transfer function)."""
    from .lti import similarity
    return similarity(g, balancing_transform(g.A, g.B, g.C, bool(g.dt)))


def balanced_truncation(g, tol: float = 1e-9, order: int | None = None, min_keep: int = 0):
    """Square-root balanced truncation of a stable system: keeps the states whose Hankel
    singular value exceeds ``tol`` times the largest (at most ``order``, at least ``min_keep``).
    Returns the balanced system and all Hankel singular values."""
    from .lti import StateSpace
    Wc, Wo = _gramians(g.A, g.B, g.C, bool(g.dt))
    Lc, Lo = _psd_sqrt(Wc), _psd_sqrt(Wo)
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    keep = int(np.sum(s > tol * s[0])) if s.size and s[0] > 0 else 0
    if order is not None:
        keep = min(keep, order)
    keep = max(keep, min_keep)
    sr = np.sqrt(s[:keep])
    T = Lc @ Vt.T[:, :keep] / sr          # x = T xb
    Ti = (U[:, :keep] / sr).T @ Lo.T      # xb = Ti x
    return StateSpace(Ti @ g.A @ T, Ti @ g.B, g.C @ T, g.D, g.dt), s


def minimal_balanced(g, tol: float = 1e-9):
    """Balanced realization of a stable system without its states below ``tol`` (at least one)."""
    return balanced_truncation(g, tol, min_keep=1)[0]
