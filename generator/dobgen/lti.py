"""A small immutable state-space type and the few operations the pipeline needs.

Continuous systems have ``dt == 0``; discrete ones carry their sample time.
Arrays are stored read-only so a result object can be shared safely.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.signal as ss


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    if a.ndim != 2:
        a = np.atleast_2d(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class StateSpace:
    """x' = A x + B u, y = C x + D u (``dt`` = 0) or x[k+1] = ... (``dt`` > 0)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float = 0.0

    def __post_init__(self):
        A = _ro(self.A) if np.size(self.A) else np.zeros((0, 0))
        n = A.shape[0]
        B = _ro(self.B) if np.size(self.B) else np.zeros((n, np.shape(self.D)[1] if np.ndim(self.D) == 2 else 1))
        C = _ro(self.C) if np.size(self.C) else np.zeros((np.shape(self.D)[0] if np.ndim(self.D) == 2 else 1, n))
        D = _ro(self.D)
        for a in (A, B, C):
            a.setflags(write=False)
        if A.shape != (n, n) or B.shape[0] != n or C.shape[1] != n or D.shape != (C.shape[0], B.shape[1]):
            raise ValueError(f"inconsistent shapes A{A.shape} B{B.shape} C{C.shape} D{D.shape}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "D", D)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        return self.D.shape

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A) if self.n else np.zeros(0)

    def is_stable(self, margin: float = 0.0) -> bool:
        p = self.poles()
        if not p.size:
            return True
        if self.dt:
            return bool(np.max(np.abs(p)) < 1.0 - margin)
        return bool(np.max(p.real) < -margin)

    def to_dict(self) -> dict:
        return {"A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(),
                "D": self.D.tolist(), "dt": self.dt}

    @staticmethod
    def from_dict(d: dict) -> "StateSpace":
        n = len(d["A"])
        A = np.array(d["A"], float).reshape(n, n)
        D = np.array(d["D"], float)
        B = np.array(d["B"], float).reshape(n, D.shape[1])
        C = np.array(d["C"], float).reshape(D.shape[0], n)
        return StateSpace(A, B, C, D, float(d.get("dt", 0.0)))


def tf2ss(num, den) -> StateSpace:
    """SISO transfer function (polynomials in s) to a state-space realization."""
    num = np.trim_zeros(np.asarray(num, float), "f")
    den = np.trim_zeros(np.asarray(den, float), "f")
    if len(den) == 1:  # a pure gain: no states (scipy returns a spurious one)
        return StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[-1] / den[0]]]))
    A, B, C, D = ss.tf2ss(num, den)
    return StateSpace(A, B, C, D)


def series(*systems: StateSpace) -> StateSpace:
    """``series(G1, G2, ...)`` is G_k ... G2 G1 (signal flows left to right)."""
    out = systems[0]
    for g in systems[1:]:
        A = np.block([[out.A, np.zeros((out.n, g.n))], [g.B @ out.C, g.A]])
        B = np.vstack([out.B, g.B @ out.D])
        C = np.hstack([g.D @ out.C, g.C])
        D = g.D @ out.D
        out = StateSpace(A, B, C, D, out.dt)
    return out


def parallel(g1: StateSpace, g2: StateSpace, sign: float = 1.0) -> StateSpace:
    """g1 + sign * g2."""
    A = sla.block_diag(g1.A, g2.A)
    B = np.vstack([g1.B, g2.B])
    C = np.hstack([g1.C, sign * g2.C])
    return StateSpace(A, B, C, g1.D + sign * g2.D, g1.dt)


def scale_io(g: StateSpace, left: float = 1.0, right: float = 1.0) -> StateSpace:
    return StateSpace(g.A, g.B * right, left * g.C, left * g.D * right, g.dt)


def similarity(g: StateSpace, T: np.ndarray) -> StateSpace:
    """Realization in the coordinates x = T x~."""
    Ti = np.linalg.inv(T)
    return StateSpace(Ti @ g.A @ T, Ti @ g.B, g.C @ T, g.D, g.dt)


def freqresp(g: StateSpace, w: np.ndarray) -> np.ndarray:
    """Frequency response at angular frequencies ``w`` (rad/s); shape (len(w), p, m).

    For a discrete system the response is evaluated at z = exp(j w dt).
    """
    w = np.asarray(w, float)
    s = np.exp(1j * w * g.dt) if g.dt else 1j * w
    if g.n == 0:
        return np.broadcast_to(g.D, (len(w),) + g.D.shape).astype(complex)
    # Hessenberg form keeps the per-frequency solves well conditioned and cheap.
    H, Q = sla.hessenberg(g.A, calc_q=True)
    Bq, Cq = Q.T @ g.B, g.C @ Q
    eye = np.eye(g.n)
    M = s[:, None, None] * eye[None] - H[None]
    X = np.linalg.solve(M, np.broadcast_to(Bq, (len(w),) + Bq.shape))
    return Cq[None] @ X + g.D[None]


def siso(g: StateSpace, w: np.ndarray) -> np.ndarray:
    return freqresp(g, w)[:, 0, 0]


def _zoh_stiff(g: StateSpace, dt: float, limit: float = 40.0) -> StateSpace:
    """ZOH that stays exact for modes far above Nyquist (|lambda| dt > limit).

    Such modes decay within one sample to below exp(-limit); the state is split
    (real Schur form + Sylvester decoupling) and their ZOH is taken as its limit
    Ad = 0, Bd = -A_f^-1 B_f, which avoids overflow in the matrix exponential.
    """
    n = g.n
    Tm, Z, k = sla.schur(g.A, output="real", sort=lambda re, im: abs(complex(re, im)) * dt <= limit)
    if k == n:
        A, B, C, D, _ = ss.cont2discrete((g.A, g.B, g.C, g.D), dt, method="zoh")
        return StateSpace(A, B, C, D, dt)
    T11, T12, T22 = Tm[:k, :k], Tm[:k, k:], Tm[k:, k:]
    Xs = sla.solve_sylvester(T11, -T22, -T12) if k else np.zeros((0, n - k))
    S = Z @ np.block([[np.eye(k), Xs], [np.zeros((n - k, k)), np.eye(n - k)]])
    Bt = np.linalg.solve(S, g.B)
    Ct = g.C @ S
    if k:
        A1, B1, _, _, _ = ss.cont2discrete((T11, Bt[:k], Ct[:, :k], g.D), dt, method="zoh")
    else:
        A1, B1 = np.zeros((0, 0)), np.zeros((0, g.B.shape[1]))
    Bf = -np.linalg.solve(T22, Bt[k:])
    Ad = sla.block_diag(A1, np.zeros((n - k, n - k)))
    return StateSpace(Ad, np.vstack([B1, Bf]), Ct, g.D, dt)


def c2d(g: StateSpace, fs: float, method: str = "zoh", prewarp_rad_s: float | None = None) -> StateSpace:
    """Discretize at sample rate ``fs`` (Hz): ``zoh`` or ``tustin`` (optional prewarp)."""
    dt = 1.0 / fs
    if method == "zoh":
        return _zoh_stiff(g, dt)
    if method == "tustin":
        dt_eff = dt
        if prewarp_rad_s:
            # scale time so that the prewarp frequency maps exactly
            dt_eff = dt * np.tan(prewarp_rad_s * dt / 2) * 2 / (prewarp_rad_s * dt)
        A, B, C, D, _ = ss.cont2discrete((g.A, g.B, g.C, g.D), dt_eff, method="bilinear")
        return StateSpace(A, B, C, D, dt)
    raise ValueError(f"unknown discretization {method!r}; valid: zoh, tustin")


def _impulse_energy(g: StateSpace, max_steps: int = 2_000_000) -> float | None:
    """sum_k |h[k]|^2 of a stable discrete system, summed until the state has decayed by 1e-10.

    Unlike a Lyapunov solve it is not disturbed by nearly uncontrollable or unobservable modes
    close to the unit circle (they are neither excited nor seen).  None if it does not converge.
    """
    X = g.B.copy()                       # states for every input column
    acc = float(np.sum(g.D ** 2))
    peak = float(np.max(np.abs(X))) or 1.0
    for k in range(max_steps):
        Y = g.C @ X
        acc += float(np.sum(Y * Y))
        X = g.A @ X
        m = float(np.max(np.abs(X)))
        peak = max(peak, m)
        if k > 50 and m < 1e-10 * peak:
            return acc
        if not np.isfinite(m):
            return None
    return None


def output_variance(g: StateSpace) -> float:
    """Stationary output variance under unit-variance white input (discrete) or
    unit-intensity white noise (continuous): trace(C P C') + D D' term."""
    if g.dt:
        v = _impulse_energy(g)
        if v is not None:
            return v
        method = "direct" if g.n <= 40 else "bilinear"
        P = sla.solve_discrete_lyapunov(g.A, g.B @ g.B.T, method=method)
        return float(np.trace(g.C @ P @ g.C.T + g.D @ g.D.T))
    P = sla.solve_continuous_lyapunov(g.A, -g.B @ g.B.T)
    return float(np.trace(g.C @ P @ g.C.T))


def hinf_norm(g: StateSpace, w_lo: float = 1e-2, w_hi: float | None = None, n: int = 4000) -> tuple[float, float]:
    """H-infinity norm (peak gain) by a dense log sweep refined around the peak.

    Returns (norm, frequency rad/s).  For discrete systems the sweep covers
    up to the Nyquist frequency.
    """
    if w_hi is None:
        if g.dt:
            w_hi = np.pi / g.dt
        else:
            p = np.abs(g.poles()) if g.n else np.array([1.0])
            w_hi = 100 * max(1.0, float(np.max(p)))
    w = np.geomspace(w_lo, w_hi, n)
    w = np.concatenate([w, np.abs(g.poles().imag)[np.abs(g.poles().imag) > 0]]) if g.n else w
    w = np.unique(w[(w > 0) & (w <= w_hi)])

    def peak(ws):
        sv = np.linalg.svd(freqresp(g, ws), compute_uv=False)[:, 0]
        i = int(np.argmax(sv))
        return sv[i], ws[i], i

    val, wp, i = peak(w)
    for _ in range(4):  # zoom into the peak
        lo = w[max(i - 1, 0)]
        hi = w[min(i + 1, len(w) - 1)]
        w = np.geomspace(lo, hi, 200) if lo > 0 else np.linspace(lo, hi, 200)
        v2, wp2, i = peak(w)
        if v2 >= val:
            val, wp = v2, wp2
    # value at infinity / Nyquist counts too
    dinf = float(np.linalg.svd(g.D, compute_uv=False)[0]) if not g.dt else val
    if dinf > val:
        return dinf, float("inf")
    return float(val), float(wp)


def d2c_bilinear(g: StateSpace) -> StateSpace:
    """Continuous system with the same H-infinity norm (bilinear map z = (1 + s) / (1 - s)).

    Needs no pole at z = -1.  Frequencies are warped, gains are not.
    """
    n = g.n
    M = np.linalg.inv(g.A + np.eye(n))
    A = M @ (g.A - np.eye(n))
    B = np.sqrt(2.0) * M @ g.B
    C = np.sqrt(2.0) * g.C @ M
    D = g.D - g.C @ M @ g.B
    return StateSpace(A, B, C, D, 0.0)


def c2d_bilinear(g: StateSpace, dt: float) -> StateSpace:
    """Inverse of :func:`d2c_bilinear`: the discrete system (sample time ``dt``) with s = (z - 1) / (z + 1)."""
    n = g.n
    M = np.linalg.inv(np.eye(n) - g.A)
    A = M @ (np.eye(n) + g.A)
    B = np.sqrt(2.0) * M @ g.B
    C = np.sqrt(2.0) * g.C @ M
    D = g.D + g.C @ M @ g.B
    return StateSpace(A, B, C, D, dt)
