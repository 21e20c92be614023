"""Orthonormal basis of stable discrete transfer functions for the Youla parameter Q.

The basis is the state vector of a cascade of balanced all-pass sections: a first-order
section per real pole a (a = 0: a pure delay, the FIR basis; a repeated: Laguerre) and a
second-order section per complex pair (Kautz).  A balanced all-pass has an orthogonal system
matrix, and so has their cascade; hence ``A A' + B B' = I``: the states are orthonormal in
H2 (the Takenaka-Malmquist / generalized orthonormal basis), whatever the poles, and the
realization is as well conditioned as possible.  Q(z) = theta_0 + Theta (zI - A)^-1 B.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.signal as ss

from dobgen.errors import DesignError

__all__ = ["allpass_section", "orthonormal_basis", "basis_response", "benchmark_poles"]


def allpass_section(p: complex) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of the balanced all-pass with pole p (real: order 1, complex: the pair)."""
    if abs(p) >= 1.0:
        raise DesignError(f"basis pole {p} is not inside the unit circle")
    if abs(np.imag(p)) < 1e-14:
        a = float(np.real(p))
        s = np.sqrt(1.0 - a * a)
        return np.array([[a]]), np.array([[s]]), np.array([[s]]), np.array([[-a]])
    re, r2 = float(np.real(p)), float(abs(p) ** 2)
    A, B, C, D = ss.tf2ss([r2, -2 * re, 1.0], [1.0, -2 * re, r2])
    P = sla.solve_discrete_lyapunov(A, B @ B.T)
    T = np.linalg.cholesky(P)  # x = T x~ gives the identity Gramian
    Ti = np.linalg.inv(T)
    A, B, C = Ti @ A @ T, Ti @ B, C @ T
    return A, B, C, D


def orthonormal_basis(poles) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the cascade; one entry per real pole or per complex pair (give one of the
    pair).  The states are the basis functions."""
    blocks = [allpass_section(complex(p)) for p in poles]
    n = sum(b[0].shape[0] for b in blocks)
    A, B = np.zeros((n, n)), np.zeros((n, 1))
    # the input of section k is the all-pass output of sections 0..k-1: y_k = C_k x_k + D_k u_k
    c_in = np.zeros((1, n))  # how the current section's input depends on the states so far
    d_in = 1.0
    off = 0
    for Ak, Bk, Ck, Dk in blocks:
        m = Ak.shape[0]
        sl = slice(off, off + m)
        A[sl, sl] = Ak
        A[sl, :off] += Bk @ c_in[:, :off]
        B[sl, 0] = (Bk * d_in)[:, 0]
        new_c = np.zeros((1, n))
        new_c[:, :off] = Dk @ c_in[:, :off]
        new_c[:, sl] = Ck
        c_in, d_in = new_c, float(Dk[0, 0] * d_in)
        off += m
    err = np.max(np.abs(A @ A.T + B @ B.T - np.eye(n))) if n else 0.0
    if err > 1e-8:
        raise DesignError(f"basis construction lost orthonormality ({err:.2e})")
    return A, B


def basis_response(A: np.ndarray, B: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """[1, (zI - A)^-1 B] at z = exp(j w dt): shape (len(w), 1 + nb)."""
    z = np.exp(1j * np.asarray(w) * dt)
    nb = A.shape[0]
    out = np.ones((len(z), 1 + nb), complex)
    if nb:
        lam, V = np.linalg.eig(A)
        if np.linalg.cond(V) < 1e8:
            VB = np.linalg.solve(V, B[:, 0].astype(complex))
            out[:, 1:] = ((1.0 / (z[:, None] - lam[None, :])) * VB[None, :]) @ V.T
        else:
            H, U = sla.hessenberg(A, calc_q=True)
            Ub = U.T @ B
            for i in range(0, len(z), 256):
                zc = z[i : i + 256]
                M = zc[:, None, None] * np.eye(nb)[None] - H[None]
                X = np.linalg.solve(M, np.broadcast_to(Ub.astype(complex), (len(zc), nb, 1)))
                out[i : i + 256, 1:] = (U[None] @ X)[..., 0]
    return out


def benchmark_poles(noises, dt: float, n_fir: int, repeat: int = 1) -> list:
    """Basis poles: ``n_fir`` delays and every disturbance filter pole at the PES rate
    (``repeat`` times each), upper-half-plane member of each complex pair."""
    out = [0.0] * n_fir
    for s in noises:
        for lam in np.linalg.eigvals(s.filt.A):
            if np.imag(lam) < -1e-9:
                continue
            z = np.exp(lam * dt)
            out += [z] * repeat
    return out
