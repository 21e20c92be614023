"""Balanced realizations and balanced truncation of LTI systems.

Square-root balancing (gramians by scipy's Lyapunov solvers, their square roots by a
symmetric eigendecomposition that tolerates semidefinite gramians), balanced truncation with
its Hankel singular values, and ``well_conditioned``: the realization every controller and DO
is shipped in.  Used by the plant, the loop, both DO methods and the code generator.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla

from dobgen.canonical import canonical_signs
from dobgen.lti import StateSpace, similarity

__all__ = [
    "balancing_transform",
    "balanced",
    "balanced_truncation",
    "canonical_balanced",
    "equalized",
    "truncated",
    "minimal_balanced",
    "well_conditioned",
]

# scipy's warning when LAPACK's ?trsyl perturbed the Lyapunov equation (a regular expression)
PERTURBED = 'Input "a" has an eigenvalue pair whose sum is very close'


def _psd_sqrt(M: np.ndarray) -> np.ndarray:
    """Factor R with R R' = M for a symmetric PSD M (eigen-based, tolerates rank loss)."""
    lam, V = np.linalg.eigh((M + M.T) / 2)
    lam = np.clip(lam, lam.max() * 1e-30, None)
    return V * np.sqrt(lam)


def balancing_transform(A, B, C, discrete: bool, passes: int = 2) -> np.ndarray:
    """T such that the realization (T^-1 A T, T^-1 B, C T) is balanced (square-root method).

    The second pass balances the once-balanced realization again: there the gramians are
    nearly diagonal and the Lyapunov solves well scaled, and the basis is fixed to ~1e-12
    instead of ~1e-9 (the LMI synthesis is sensitive to non-orthogonal basis changes)."""
    T = _balancing_pass(A, B, C, discrete)
    for _ in range(passes - 1):
        Ti = np.linalg.inv(T)
        T = T @ _balancing_pass(Ti @ A @ T, Ti @ B, C @ T, discrete)
    return T


def _balancing_pass(A, B, C, discrete: bool) -> np.ndarray:
    Wc, Wo = _gramians(A, B, C, discrete)
    Lc, Lo = _psd_sqrt(Wc), _psd_sqrt(Wo)
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    s = np.clip(s, s[0] * 1e-14, None)
    return Lc @ Vt.T / np.sqrt(s)


def _solve_gramians(A, B, C, discrete):
    if discrete:
        return sla.solve_discrete_lyapunov(A, B @ B.T), sla.solve_discrete_lyapunov(A.T, C.T @ C)
    return sla.solve_continuous_lyapunov(A, -B @ B.T), sla.solve_continuous_lyapunov(A.T, -C.T @ C)


def _gramians(A, B, C, discrete):
    """Controllability and observability gramians.

    When LAPACK's Sylvester solver has to perturb the equation (scipy warns: "an eigenvalue
    pair whose sum is very close to zero"), which on a stable but badly scaled realization
    (a sum-of-modes plant with entries of 1e10: its real Schur form is far from normal) happens
    on one BLAS kernel and not on another, the gramians are solved again in diagonally
    balanced coordinates (a similarity by powers of two, exact) and mapped back exactly.  Only
    if that solve warns too does the warning reach the caller."""
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=PERTURBED, category=RuntimeWarning)
        try:
            return _solve_gramians(A, B, C, discrete)
        except RuntimeWarning:
            pass
    _, (d, _) = sla.matrix_balance(A, permute=False, separate=True)
    Wc, Wo = _solve_gramians(
        (A * d[None, :]) / d[:, None], B / d[:, None], C * d[None, :], discrete
    )
    return Wc * d[:, None] * d[None, :], Wo / d[:, None] / d[None, :]


def balanced(g):
    """Balanced realization of a stable system (same transfer function), each state's sign
    fixed by :func:`dobgen.canonical.canonical_signs`."""
    return canonical_signs(similarity(g, balancing_transform(g.A, g.B, g.C, bool(g.dt))))


def balanced_truncation(g, tol: float = 1e-9, order: int | None = None, min_keep: int = 0):
    """Square-root balanced truncation of a stable system: keeps the states whose Hankel
    singular value exceeds ``tol`` times the largest (at most ``order``, at least ``min_keep``).
    Returns the balanced system and all Hankel singular values."""
    Wc, Wo = _gramians(g.A, g.B, g.C, bool(g.dt))
    Lc, Lo = _psd_sqrt(Wc), _psd_sqrt(Wo)
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    keep = int(np.sum(s > tol * s[0])) if s.size and s[0] > 0 else 0
    if order is not None:
        keep = min(keep, order)
    keep = max(keep, min_keep)
    sr = np.sqrt(s[:keep])
    T = Lc @ Vt.T[:, :keep] / sr  # x = T xb
    Ti = (U[:, :keep] / sr).T @ Lo.T  # xb = Ti x
    return StateSpace(Ti @ g.A @ T, Ti @ g.B, g.C @ T, g.D, g.dt), s


def minimal_balanced(g, tol: float = 1e-9):
    """Balanced realization of a stable system without its states below ``tol`` (at least one)."""
    return balanced_truncation(g, tol, min_keep=1)[0]


def equalized(K: StateSpace) -> StateSpace:
    """The same system with each state's input and output coupling equalized by a diagonal
    similarity in powers of two (exact): in coordinates scaled by 1e8 / 1e-8 the gramians lose
    the tiny Hankel singular values of nearly cancelled modes in rounding noise."""
    b, c = np.linalg.norm(K.B, axis=1), np.linalg.norm(K.C, axis=0)
    ok = (b > 0) & (c > 0)
    d = np.ones(K.n)
    d[ok] = 2.0 ** np.round(0.5 * np.log2(b[ok] / c[ok]))
    return StateSpace(K.A * d[None, :] / d[:, None], K.B / d[:, None], K.C * d[None, :], K.D, K.dt)


def canonical_balanced(K: StateSpace, tol: float = 1e-14) -> tuple[StateSpace, np.ndarray]:
    """A stable system's balanced realization without its states below ``tol`` x the largest
    Hankel singular value, computed so that roundoff does not move it: couplings equalized
    (:func:`equalized`), truncated, balanced again in the nearly balanced basis, canonical
    signs.  Its leading ``r`` states are the order-``r`` balanced truncation, to ~1e-14
    (measured on a 29-state convex DO: 2e-14 relative between two BLAS kernels, against 2e-7
    for the square-root truncation of the unequalized realization).  Returns it and its Hankel
    singular values, from the gramians of the balanced realization itself (those of ``K``
    differed in the third digit between the kernels on the same DO)."""
    Kb = balanced(balanced_truncation(equalized(K), tol, min_keep=1)[0])
    Wc, Wo = _gramians(Kb.A, Kb.B, Kb.C, bool(Kb.dt))
    return Kb, np.sqrt(np.abs(np.diag(Wc) * np.diag(Wo)))


def truncated(Kb: StateSpace, r: int) -> StateSpace:
    """The leading ``r`` states of a balanced realization (its balanced truncation)."""
    return StateSpace(Kb.A[:r, :r], Kb.B[:r], Kb.C[:, :r], Kb.D, Kb.dt)


def well_conditioned(K: StateSpace, tol: float = 1e-10) -> tuple[StateSpace, dict]:
    """A minimal balanced realization of a stable controller (square-root balanced truncation of
    the states whose Hankel singular value is below ``tol`` times the largest, which changes the
    transfer function by at most 2 n tol of its Hankel norm), else a real Schur realization
    (an orthogonal, perfectly conditioned similarity).  Returns it with what was done."""
    if K.n == 0:
        return K, {"realization": "static gain", "states": 0}
    if K.is_stable():
        K = equalized(K)
        try:
            Kb, hsv = balanced_truncation(K, tol, min_keep=1)
            if np.all(np.isfinite(Kb.A)) and Kb.is_stable():
                Kb = balanced(Kb)  # refined basis, canonical signs
                return Kb, {
                    "realization": "minimal balanced (square-root balanced truncation)",
                    "states": Kb.n,
                    "states_removed": K.n - Kb.n,
                    "hankel_sv_ratio": float(hsv[0] / hsv[Kb.n - 1])
                    if hsv[Kb.n - 1] > 0
                    else float("inf"),
                    "truncation_bound_rel": float(2 * np.sum(hsv[Kb.n :]) / hsv[0])
                    if hsv[0] > 0
                    else 0.0,
                }
        except (np.linalg.LinAlgError, ValueError):
            pass
    T, Z = sla.schur(K.A, output="real")
    return (
        canonical_signs(StateSpace(T, Z.T @ K.B, K.C @ Z, K.D, K.dt)),
        {
            "realization": "real Schur form (controller not stable: no balanced truncation)",
            "states": K.n,
        },
    )
