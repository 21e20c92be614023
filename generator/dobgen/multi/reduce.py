"""Reduction of the DO by balanced truncation and its export as plain data.

The DO (inputs [e, v_tot (n)], outputs the n injections, at the PES period) is stable by
construction (observer and basis); its Gramians are computed with the inputs and outputs
weighted by their closed-loop RMS values so that a unit in every channel means the same
thing; the square-root method gives the truncated realization (stable, same D, in
particular still no feedthrough from v_tot).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from dobgen.errors import DesignError
from dobgen.lti import StateSpace

__all__ = ["hankel_balance", "truncate", "export_do", "output_rms"]


def _gram(A, B):
    P = sla.solve_discrete_lyapunov(A, B @ B.T, method="bilinear")
    return 0.5 * (P + P.T)


def _sqrt_psd(P):
    lam, U = np.linalg.eigh(P)
    return U * np.sqrt(np.clip(lam, 0, None))[None, :]


def hankel_balance(g: StateSpace, w_in: np.ndarray, w_out: np.ndarray):
    """(Hankel singular values, T, Ti) of ``diag(1/w_out) g diag(w_in)`` (x = T xb)."""
    if not g.is_stable():
        raise DesignError("balanced truncation needs a stable DO")
    B = g.B * w_in[None, :]
    C = g.C / w_out[:, None]
    _, (sca, _) = sla.matrix_balance(g.A, permute=False, separate=True)
    Ab = (g.A * sca[None, :]) / sca[:, None]
    P = _gram(Ab, B / sca[:, None])
    Q = _gram(Ab.T, (C * sca[None, :]).T)
    Lp, Lq = _sqrt_psd(P), _sqrt_psd(Q)
    U, hsv, Vt = np.linalg.svd(Lq.T @ Lp)
    return hsv, Lp, Lq, U, Vt, sca


def output_rms(g: StateSpace, w_in: np.ndarray) -> np.ndarray:
    """RMS of every output under independent white inputs of RMS ``w_in`` (output weights)."""
    B = g.B * np.asarray(w_in, float)[None, :]
    _, (sca, _) = sla.matrix_balance(g.A, permute=False, separate=True)
    Ab = (g.A * sca[None, :]) / sca[:, None]
    P = _gram(Ab, B / sca[:, None])
    C = g.C * sca[None, :]
    D = g.D * np.asarray(w_in, float)[None, :]
    return np.sqrt(np.maximum(np.diag(C @ P @ C.T + D @ D.T), 1e-300))


def truncate(g: StateSpace, order: int, w_in, w_out) -> StateSpace:
    """Balanced truncation of ``g`` to ``order`` states (weights as in :func:`hankel_balance`)."""
    hsv, Lp, Lq, U, Vt, sca = hankel_balance(g, np.asarray(w_in, float), np.asarray(w_out, float))
    r = int(min(order, np.sum(hsv > 1e-14 * hsv[0])))
    s = hsv[:r] ** -0.5
    T = (Lp @ Vt[:r].T) * s[None, :]  # balanced coordinates of the scaled system
    Ti = (s[:, None] * U[:, :r].T) @ Lq.T
    Ab = (g.A * sca[None, :]) / sca[:, None]
    A = Ti @ Ab @ T
    B = Ti @ (g.B / sca[:, None])
    C = (g.C * sca[None, :]) @ T
    return StateSpace(A, B, C, g.D, g.dt)


def export_do(do: StateSpace, names, reduced_from: int | None = None) -> dict:
    """Plain data (lists of floats, names, rate) that a code generator can take."""
    return {
        "kind": "multi_actuator_do",
        "dt": do.dt,
        "rate_hz": 1.0 / do.dt,
        "inputs": ["e"] + [f"v_{n}" for n in names],
        "outputs": [f"inj_{n}" for n in names],
        "order": do.n,
        "reduced_from": reduced_from,
        "A": do.A.tolist(),
        "B": do.B.tolist(),
        "C": do.C.tolist(),
        "D": do.D.tolist(),
        "note": "x[k+1] = A x + B [e; v_tot], inj = C x + D [e; v_tot]; v_tot = the outer "
        "controllers' commands plus inj (D has no v_tot part: compute inj from e "
        "and x first)",
    }
