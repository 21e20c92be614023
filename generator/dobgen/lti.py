"""A small immutable state-space type and the few operations the pipeline needs.

Continuous systems have ``dt == 0``; discrete ones carry their sample time.
Arrays are stored read-only so a result object can be shared safely.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

__all__ = [
    "StateSpace",
    "tf2ss",
    "series",
    "parallel",
    "scale_io",
    "similarity",
    "freqresp",
    "siso",
    "c2d",
    "output_variance",
    "hinf_norm",
    "refine_peaks",
    "hinf_norm_grid",
    "peak_grid",
    "d2c_bilinear",
    "c2d_bilinear",
]

CHUNK_BYTES = 1 << 24  # frequency responses: at most 16 MB of matrices per batch of frequencies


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
        B = (
            _ro(self.B)
            if np.size(self.B)
            else np.zeros((n, np.shape(self.D)[1] if np.ndim(self.D) == 2 else 1))
        )
        C = (
            _ro(self.C)
            if np.size(self.C)
            else np.zeros((np.shape(self.D)[0] if np.ndim(self.D) == 2 else 1, n))
        )
        D = _ro(self.D)
        for a in (A, B, C):
            a.setflags(write=False)
        if (
            A.shape != (n, n)
            or B.shape[0] != n
            or C.shape[1] != n
            or D.shape != (C.shape[0], B.shape[1])
        ):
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
        return {
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "dt": self.dt,
        }

    @staticmethod
    def from_dict(d: dict) -> StateSpace:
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
        return StateSpace(
            np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[-1] / den[0]]])
        )
    return StateSpace(*_controller_form(num, den))


def _controller_form(num: np.ndarray, den: np.ndarray):
    """scipy.signal.tf2ss's controller canonical form, the same operations in the same order
    (bit-identical), without importing scipy.signal (0.8 s of start-up: it loads scipy.stats).
    The cases that scipy warns about or refuses (a numerator longer than the denominator, an
    all-zero or nearly zero leading numerator coefficient) go to scipy itself."""
    if len(num) == 0 or len(den) < 2 or len(num) > len(den):
        return _signal().tf2ss(num, den)
    num, den = num / den[0], den / den[0]
    if abs(num[0]) <= 1e-14:  # scipy trims it with a BadCoefficients warning
        return _signal().tf2ss(num, den)
    K = len(den)
    num = np.hstack((np.zeros(K - len(num)), num))[None, :]
    D = np.atleast_2d(num[:, 0])
    A = np.r_[-np.array([den[1:]]), np.eye(K - 2, K - 1)]
    B = np.eye(K - 1, 1)
    C = num[:, 1:] - np.outer(num[:, 0], den[1:])
    return A, B, C, D.reshape((C.shape[0], B.shape[1]))


def _signal():
    import scipy.signal  # noqa: PLC0415 (loaded only where needed: its import is slow)

    return scipy.signal


def _zoh(a, b, dt: float):
    """scipy.signal.cont2discrete(..., method="zoh")'s Ad, Bd (the same operations)."""
    em_upper = np.hstack((a, b))
    em_lower = np.hstack((np.zeros((b.shape[1], a.shape[0])), np.zeros((b.shape[1], b.shape[1]))))
    ms = sla.expm(dt * np.vstack((em_upper, em_lower)))[: a.shape[0], :]
    return ms[:, 0 : a.shape[1]], ms[:, a.shape[1] :]


def _tustin(a, b, c, d, dt: float):
    """scipy.signal.cont2discrete(..., method="bilinear") (gbt with alpha 1/2, the same
    operations)."""
    alpha = 0.5
    ima = np.eye(a.shape[0]) - alpha * dt * a
    ad = sla.solve(ima, np.eye(a.shape[0]) + (1.0 - alpha) * dt * a)
    bd = sla.solve(ima, dt * b)
    cd = sla.solve(ima.transpose(), c.transpose()).transpose()
    return ad, bd, cd, d + alpha * np.dot(c, bd)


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
    # A diagonal balance first (exact: powers of two): an orthogonal Hessenberg reduction of a
    # badly scaled realization (a plant gain of 1e8 beside unit entries) mixes the small entries
    # into rounding noise of the large ones and moves the response near slow poles by percent.
    # The Hessenberg form then keeps the per-frequency solves cheap.
    _, (sca, _) = sla.matrix_balance(g.A, permute=False, separate=True)
    Ab = (g.A * sca[None, :]) / sca[:, None]
    Bb, Cb = g.B / sca[:, None], g.C * sca[None, :]
    if len(w) > 64 and g.n > 2:
        r = _modal_response(Ab, Bb, Cb, g.D, s)
        if r is not None:
            return r
    H, Q = sla.hessenberg(Ab, calc_q=True)
    Bq, Cq = Q.T @ Bb, Cb @ Q
    return _chunked_solve(H, Bq, Cq, g.D, s)


def _chunk(n: int, m: int) -> int:
    """Frequencies per batch: the batch's n x n complex matrices within CHUNK_BYTES."""
    return max(1, CHUNK_BYTES // (16 * max(n * (n + m), 1)))


def _chunked_solve(H, B, C, D, s) -> np.ndarray:
    """C (s_k I - H)^-1 B + D for every s_k, in batches of frequencies: the memory is bounded
    by CHUNK_BYTES (a 250-state loop at 20,000 frequencies needs 20 GB in one batch), and each
    frequency's solve is the same LAPACK call as in one batch (the results are identical)."""
    n, m = B.shape
    out = np.empty((len(s), C.shape[0], m), complex)
    eye = np.eye(n)
    step = _chunk(n, m)
    for i in range(0, len(s), step):
        sk = s[i : i + step]
        M = sk[:, None, None] * eye[None] - H[None]
        X = np.linalg.solve(M, np.broadcast_to(B, (len(sk),) + B.shape))
        out[i : i + step] = C[None] @ X + D[None]
    return out


def _dense(A, B, C, D, s):
    return _chunked_solve(A, B.astype(complex), C, D, s)


def _modal_response(A, B, C, D, s, cond_max: float = 1e6, check_tol: float = 1e-9):
    """G(s) = C V (s - lambda)^-1 V^-1 B + D: O(n) per frequency instead of a dense solve.
    Used only when the eigenvector matrix is well conditioned, and only if it reproduces the
    dense solve at 12 frequencies spread over the grid (else None: the caller solves densely)."""
    lam, V = np.linalg.eig(A)
    if not np.all(np.isfinite(lam)) or np.linalg.cond(V) > cond_max:
        return None
    Bm = np.linalg.solve(V, B.astype(complex))  # n x m
    Cm = C @ V  # p x n
    R = 1.0 / (s[:, None] - lam[None, :])  # N x n
    out = np.einsum("pn,kn,nm->kpm", Cm, R, Bm) + D[None]
    probe = np.unique(np.linspace(0, len(s) - 1, 12).astype(int))
    ref = _dense(A, B, C, D, s[probe])
    err = np.max(np.abs(out[probe] - ref)) / max(float(np.max(np.abs(ref))), 1e-300)
    return out if err <= check_tol else None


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
        A, B = _zoh(g.A, g.B, dt)
        return StateSpace(A, B, g.C, g.D, dt)
    T11, T12, T22 = Tm[:k, :k], Tm[:k, k:], Tm[k:, k:]
    Xs = sla.solve_sylvester(T11, -T22, -T12) if k else np.zeros((0, n - k))
    S = Z @ np.block([[np.eye(k), Xs], [np.zeros((n - k, k)), np.eye(n - k)]])
    Bt = np.linalg.solve(S, g.B)
    Ct = g.C @ S
    if k:
        A1, B1 = _zoh(T11, Bt[:k], dt)
    else:
        A1, B1 = np.zeros((0, 0)), np.zeros((0, g.B.shape[1]))
    Bf = -np.linalg.solve(T22, Bt[k:])
    Ad = sla.block_diag(A1, np.zeros((n - k, n - k)))
    return StateSpace(Ad, np.vstack([B1, Bf]), Ct, g.D, dt)


def c2d(
    g: StateSpace, fs: float, method: str = "zoh", prewarp_rad_s: float | None = None
) -> StateSpace:
    """Discretize at sample rate ``fs`` (Hz): ``zoh`` or ``tustin`` (optional prewarp)."""
    if g.n and method in ("zoh", "tustin"):
        # discretize in diagonally balanced coordinates (exact powers of two) and map back: the
        # matrix exponential of a badly scaled realization (plant gain 1e8) loses digits
        _, (sca, _) = sla.matrix_balance(g.A, permute=False, separate=True)
        if np.any(sca != 1.0):
            gb = StateSpace(
                (g.A * sca[None, :]) / sca[:, None], g.B / sca[:, None], g.C * sca[None, :], g.D
            )
            d = _c2d_raw(gb, fs, method, prewarp_rad_s)
            if d.n == g.n:
                return StateSpace(
                    (d.A * sca[:, None]) / sca[None, :],
                    d.B * sca[:, None],
                    d.C / sca[None, :],
                    d.D,
                    d.dt,
                )
    return _c2d_raw(g, fs, method, prewarp_rad_s)


def _c2d_raw(g: StateSpace, fs: float, method: str, prewarp_rad_s: float | None) -> StateSpace:
    dt = 1.0 / fs
    if method == "zoh":
        return _zoh_stiff(g, dt)
    if method == "tustin":
        dt_eff = dt
        if prewarp_rad_s:
            # scale time so that the prewarp frequency maps exactly
            dt_eff = dt * np.tan(prewarp_rad_s * dt / 2) * 2 / (prewarp_rad_s * dt)
        A, B, C, D = _tustin(g.A, g.B, g.C, g.D, dt_eff)
        return StateSpace(A, B, C, D, dt)
    raise ValueError(f"unknown discretization {method!r}; valid: zoh, tustin")


def _impulse_energy(g: StateSpace, max_doublings: int = 64) -> float | None:
    """sum_k |h[k]|^2 of a stable discrete system by doubling (Smith's method):
    P <- P + A_k P A_k', A_k <- A_k^2 sums 2^k terms of the controllability series per step.

    Every term is positive semidefinite, so unlike a Lyapunov solve (Kronecker or Schur) no
    cancellation occurs and nearly uncontrollable or unobservable modes close to z = 1 cannot
    produce a negative or inflated variance; a pole at 0.99999 needs 21 doublings.  The
    realization is diagonally balanced first (exact).  None if it does not converge.
    """
    _, (sca, _) = sla.matrix_balance(g.A, permute=False, separate=True)
    A = (g.A * sca[None, :]) / sca[:, None]
    B, C = g.B / sca[:, None], g.C * sca[None, :]
    P = B @ B.T
    Ak = A
    for _ in range(max_doublings):
        P_next = P + Ak @ P @ Ak.T
        Ak = Ak @ Ak
        if not np.all(np.isfinite(P_next)) or not np.all(np.isfinite(Ak)):
            return None
        done = (
            np.max(np.abs(P_next - P)) <= 1e-16 * np.max(np.abs(P_next))
            and np.max(np.abs(Ak)) < 1e-8
        )
        P = P_next
        if done:
            return float(np.trace(C @ P @ C.T) + np.sum(g.D**2))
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


def _sigma_max(g: StateSpace, w: np.ndarray) -> np.ndarray:
    r = freqresp(g, w)
    if r.shape[1] == 1 and r.shape[2] == 1:
        return np.abs(r[:, 0, 0])
    return np.linalg.svd(r, compute_uv=False)[:, 0]


def _hamiltonian_peak(A, B, C, D, tol: float) -> tuple[float, float]:
    """L-infinity norm of a continuous system without imaginary-axis poles, by the
    Boyd-Balakrishnan / Bruinsma-Steinbuch level-set iteration on the Hamiltonian:
    a level g is exceeded somewhere iff H(g) has imaginary eigenvalues, and the
    midpoints between them carry the next, larger lower bound.  Returns (norm, w)."""
    g_sys = StateSpace(A, B, C, D)
    n = A.shape[0]
    p = np.linalg.eigvals(A) if n else np.zeros(0)
    # test frequencies: 0, every pole's natural and damped frequency (never misses a resonance
    # as the first lower bound), and infinity (D)
    cands = np.unique(np.concatenate([[0.0], np.abs(p), np.abs(p.imag)]))
    vals = _sigma_max(g_sys, cands)
    i = int(np.argmax(vals))
    lb, wp = float(vals[i]), float(cands[i])
    dn = float(np.linalg.svd(D, compute_uv=False)[0]) if D.size else 0.0
    if dn > lb:
        lb, wp = dn, float("inf")
    if n == 0 or lb == 0.0:
        return lb, wp
    m, q = D.shape[1], D.shape[0]
    for _ in range(100):
        gam = (1.0 + 2.0 * tol) * lb
        R = D.T @ D - gam**2 * np.eye(m)
        S = D @ D.T - gam**2 * np.eye(q)
        Ri = np.linalg.inv(R)
        H = np.block(
            [
                [A - B @ Ri @ D.T @ C, -gam * B @ Ri @ B.T],
                [gam * C.T @ np.linalg.solve(S, C), -(A - B @ Ri @ D.T @ C).T],
            ]
        )
        ev = np.linalg.eigvals(H)
        scale = max(1.0, float(np.max(np.abs(ev))))
        imag = np.sort(np.abs(ev[np.abs(ev.real) <= 1e-8 * scale].imag))
        imag = imag[imag > 0] if imag.size > 1 else imag
        if imag.size == 0:
            break
        mids = np.concatenate([(imag[:-1] + imag[1:]) / 2, imag])
        vals = _sigma_max(g_sys, mids)
        j = int(np.argmax(vals))
        if vals[j] <= gam:  # no level above gam after all: the detection was rounding
            break
        lb, wp = float(vals[j]), float(mids[j])
    return lb, wp


def hinf_norm(
    g: StateSpace,
    w_lo: float | None = None,
    w_hi: float | None = None,
    n: int | None = None,
    tol: float = 1e-9,
) -> tuple[float, float]:
    """H-infinity norm (peak gain) and its frequency (rad/s) by Hamiltonian level sets.

    The method cannot miss a narrow peak (a zeta = 0.001 resonance): a level is exceeded
    anywhere iff the Hamiltonian has an imaginary eigenvalue.  Discrete systems are mapped
    by the bilinear transform z = (1 + s) / (1 - s), which keeps the norm, and the
    frequency is mapped back.  The realization is first diagonally balanced and, for
    continuous systems, time-scaled; both are exact similarities.  ``w_lo``, ``w_hi`` and
    ``n`` are accepted for compatibility and not used: the result does not depend on a grid.
    """
    if g.n == 0:
        return float(np.linalg.svd(g.D, compute_uv=False)[0]), float("inf")
    h = d2c_bilinear(g) if g.dt else g
    _, (sca, _) = sla.matrix_balance(h.A, permute=False, separate=True)
    A = (h.A * sca[None, :]) / sca[:, None]
    B, C = h.B / sca[:, None], h.C * sca[None, :]
    w0 = float(np.max(np.abs(np.linalg.eigvals(A)))) or 1.0
    if not g.dt:
        A, B, C = A / w0, B / np.sqrt(w0), C / np.sqrt(w0)
    val, wp = _hamiltonian_peak(A, B, C, h.D, tol)
    if g.dt:
        wp = 2.0 * np.arctan(wp) / g.dt if np.isfinite(wp) else np.pi / g.dt
    else:
        wp = wp * w0
    return float(val), float(wp)


def refine_peaks(
    f, w: np.ndarray, values: np.ndarray, peaks: int, rounds: int, points: int
) -> tuple[float, float]:
    """The largest value of ``f`` (a vectorized function of frequency) near a grid.

    ``values = f(w)`` on the grid, then the ``peaks`` highest local maxima each zoomed in
    ``rounds`` times on ``points`` equally spaced points between the neighbours of the best
    point so far.  Returns (value, frequency).
    """
    k = int(np.argmax(values))
    val, wp = float(values[k]), float(w[k])
    loc = np.nonzero((values[1:-1] >= values[:-2]) & (values[1:-1] >= values[2:]))[0] + 1
    loc = loc[np.argsort(values[loc])[::-1][:peaks]]
    for i in loc:
        lo, hi = w[i - 1], w[i + 1]
        for _ in range(rounds):
            ws = np.linspace(lo, hi, points)
            s2 = f(ws)
            k = int(np.argmax(s2))
            if s2[k] > val:
                val, wp = float(s2[k]), float(ws[k])
            lo, hi = ws[max(k - 1, 0)], ws[min(k + 1, points - 1)]
    return val, wp


def hinf_norm_grid(g: StateSpace, n: int = 4000) -> tuple[float, float]:
    """H-infinity norm by a log sweep refined around every lightly damped pole and every
    local maximum: an evaluation independent of :func:`hinf_norm` (used to cross-check it)."""
    w = peak_grid(g, n)
    val, wp = refine_peaks(
        lambda x: _sigma_max(g, x), w, _sigma_max(g, w), peaks=40, rounds=3, points=41
    )
    if not g.dt:
        dn = float(np.linalg.svd(g.D, compute_uv=False)[0])
        if dn > val:
            return dn, float("inf")
    return val, wp


def peak_grid(
    g: StateSpace, n: int = 4000, w_lo: float | None = None, w_hi: float | None = None
) -> np.ndarray:
    """Log grid (to Nyquist for discrete systems) plus a dense cluster of points around
    every pole narrower than a few grid steps: +-25 half-bandwidths at 1/2 half-bandwidth
    spacing, so that a resonance however light is sampled across its peak."""
    p = g.poles() if g.n else np.zeros(0)
    if g.dt:
        w_hi = w_hi or np.pi / g.dt * (1 - 1e-9)
        # continuous-equivalent pole: s = log(z) / dt
        p = p[np.abs(p) > 0]
        p = np.log(p.astype(complex)) / g.dt
    elif w_hi is None:
        w_hi = 100 * max(1.0, float(np.max(np.abs(p)))) if p.size else 1e6
    if w_lo is None:
        nz = np.abs(p[np.abs(p) > 0])
        w_lo = max(1e-3, 1e-4 * float(np.min(nz))) if nz.size else 1e-3
    parts = [np.geomspace(w_lo, w_hi, n)]
    step = np.log(w_hi / w_lo) / n  # relative spacing of the log grid
    for s in p:
        wd, hb = abs(s.imag), max(abs(s.real), 1e-12 * abs(s))
        if wd > 0 and hb < 8 * step * wd:  # a resonance narrower than a few grid steps
            parts.append(wd + hb * np.linspace(-25, 25, 101))
            parts.append(abs(s) + hb * np.linspace(-25, 25, 101))
    w = np.unique(np.concatenate(parts))
    return w[(w > 0) & (w <= w_hi)]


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
    """Inverse of :func:`d2c_bilinear`.

    The discrete system (sample time ``dt``) with s = (z - 1) / (z + 1).
    """
    n = g.n
    M = np.linalg.inv(np.eye(n) - g.A)
    A = M @ (np.eye(n) + g.A)
    B = np.sqrt(2.0) * M @ g.B
    C = np.sqrt(2.0) * g.C @ M
    D = g.D + g.C @ M @ g.B
    return StateSpace(A, B, C, D, dt)
