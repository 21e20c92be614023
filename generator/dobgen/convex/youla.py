"""Youla (Q) parametrization of every add-on DO that keeps the loop that runs stable.

The loop that runs (see :mod:`dobgen.loop.sampled`) is the ZOH plant ``P_d``, the discrete
outer loop ``C_d`` (observer-based, designed on the nominal model) and ``delay``
samples of computation delay.  Its signals, with the DO's output ``v = u_DO`` injected
where the DO acts (``u = u_C - v``, then the delay):

    plant input   = w + z^-delay (C_d y_m - v)
    measurement   y_m = y + n              (n: sensor / output noise)
    y             = P_d (plant input)

Without the DO this loop is stable; :func:`youla_loop` returns it as one discrete
system with inputs ``[w, n, v]`` and outputs ``[y, y_m, u]`` (``u`` the command
``C_d y_m - v`` before the delay).  The DO closes ``v = K y_m`` around the *stable*
map ``G = T_{y_m v}`` (the paper's f(P, C): the outer loop closed on the full plant).
Writing ``Q = K (1 - G K)^-1`` (the DO's output per unit of the measurement the loop
would have without it), every closed-loop map of the loop that runs is affine in Q:

    T_ij(Q) = T_ij + T_iv Q T_{y_m j},          e.g.  S(Q) = S_0 (1 + G Q),

and the loop with the DO is internally stable iff Q is stable (G is stable: a stable
plant's Youla parametrization, here around the running outer loop, so nothing assumes
that the outer loop's estimator model is the plant: the full ZOH plant and the delay
are inside G).  This is the Youla parametrization with the observer-based doubly
coprime factors of the running loop, re-expressed relative to the outer loop that
already runs; the inverse map is exact, not the small-Q parallel approximation:

    K = Q (1 + G Q)^-1.

A stable Q is searched in a finite orthonormal basis (:class:`Basis`): the inner
all-pass cascade of Takenaka-Malmquist: poles at z = 0 give the FIR basis
(``Q = q_0 + q_1 z^-1 + ...``), one real pole repeated gives Laguerre functions, and
pole pairs give Kautz functions.  The realization of each all-pass section is
orthogonal, so the basis functions are orthonormal in H2 without any Gram solve and
the problem stays well conditioned for poles close to the unit circle.

Pole choice (``[convex] basis``): ``fir`` (default; all poles at 0: it spans what the
delay and the deadbeat observer modes leave and reproduces the issue's independent
computation); ``laguerre``: one real pole repeated, by default z = exp(-2 pi f_c / fs)
with f_c the crossover of the loop without the DO (the time scale on which the DO acts);
``kautz``: the closed-loop poles of the running loop without the DO below fs / 4, each
``pole_repeat`` times, slowest first, then ``n_fir`` FIR taps (:func:`kautz_basis`): every
map the DO shapes carries these modes, and the unconstrained optimal Q contains them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from dobgen.loop.running import Loop
from dobgen.lti import StateSpace, freqresp, series

__all__ = [
    "N",
    "U",
    "V",
    "W",
    "Y",
    "YM",
    "Basis",
    "YoulaLoop",
    "do_from_q",
    "fir_basis",
    "inner_basis",
    "kautz_basis",
    "laguerre_basis",
    "loop_poles",
    "q_from_do",
    "youla_loop",
]

W, N, V = 0, 1, 2  # inputs of the running loop
Y, YM, U = 0, 1, 2  # outputs


@dataclass(frozen=True, eq=False)
class YoulaLoop:
    """The loop that runs without the DO as one system: inputs [w, n, v], outputs [y, y_m, u]."""

    loop: Loop
    sys: StateSpace

    @property
    def P_d(self) -> StateSpace:
        return self.loop.P_d

    @property
    def C_d(self) -> StateSpace:
        return self.loop.C_d

    @property
    def delay(self) -> int:
        return self.loop.delay

    def map(self, out: int, inp: int) -> StateSpace:
        """The SISO closed-loop map from input ``inp`` to output ``out`` (no DO)."""
        s = self.sys
        return StateSpace(s.A, s.B[:, [inp]], s.C[[out]], s.D[[out]][:, [inp]], s.dt)

    @property
    def G(self) -> StateSpace:
        """The stable map the DO controls: v -> y_m."""
        return self.map(YM, V)

    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.sys.poles())))


def youla_loop(loop: Loop) -> YoulaLoop:
    """Assemble the loop that runs (plant, discrete outer loop, delay) with the DO open."""
    P_d, C_d, delay = loop.P_d, loop.C_d, loop.delay
    if P_d.shape != (1, 1) or C_d.shape != (1, 1):
        raise ValueError("youla_loop: SISO plant and outer loop expected")
    if np.any(P_d.D != 0):
        raise ValueError("youla_loop: the ZOH plant must be strictly proper")
    Ap, Bp, Cp = P_d.A, P_d.B, P_d.C
    Ac, Bc, Cc, Dc = C_d.A, C_d.B, C_d.C, C_d.D
    npl, nc, nd = P_d.n, C_d.n, int(delay)
    n = npl + nc + nd
    sp, sc, sd = slice(0, npl), slice(npl, npl + nc), slice(npl + nc, n)
    A = np.zeros((n, n))
    B = np.zeros((n, 3))
    C = np.zeros((3, n))
    D = np.zeros((3, 3))
    # command u = Cc xc + Dc (Cp xp + n) - v
    Cu = np.zeros((1, n))
    Cu[0, sp] = (Dc @ Cp)[0]
    Cu[0, sc] = Cc[0]
    Du = np.array([0.0, Dc[0, 0], -1.0])
    A[sp, sp] = Ap
    A[sc, sp] = Bc @ Cp
    A[sc, sc] = Ac
    B[sp, W] = Bp[:, 0]
    B[sc, N] = Bc[:, 0]
    if nd:
        if nd != 1:
            raise ValueError("youla_loop: delay of 0 or 1 sample")
        A[sp, sd] = Bp
        A[sd] = Cu
        B[sd] = Du
    else:
        A[sp] += Bp @ Cu
        B[sp] += Bp @ Du[None]
    C[Y, sp] = Cp[0]
    C[YM, sp] = Cp[0]
    D[YM, N] = 1.0
    C[U] = Cu[0]
    D[U] = Du
    return YoulaLoop(loop, StateSpace(A, B, C, D, P_d.dt))


# ---------------------------------------------------------------------------
# Q <-> C_DO


def do_from_q(Q: StateSpace, G: StateSpace) -> StateSpace:
    """The DO K = Q (1 + G Q)^-1 (exact): v = Q e, e = y_m - G v (G strictly proper)."""
    if np.any(G.D != 0):
        raise ValueError("do_from_q: G must be strictly proper")
    nq, ng = Q.n, G.n
    A = np.block([[Q.A, -Q.B @ G.C], [G.B @ Q.C, G.A - G.B @ Q.D @ G.C]])
    B = np.vstack([Q.B, G.B @ Q.D])
    C = np.hstack([Q.C, -Q.D @ G.C])
    return StateSpace(A if nq + ng else np.zeros((0, 0)), B, C, Q.D, G.dt)


def q_from_do(K: StateSpace, G: StateSpace) -> StateSpace:
    """Q = K (1 - G K)^-1: the Youla parameter of a given DO (stable iff the DO stabilizes)."""
    A = np.block([[K.A, K.B @ G.C], [G.B @ K.C, G.A + G.B @ K.D @ G.C]])
    B = np.vstack([K.B, G.B @ K.D])
    C = np.hstack([K.C, K.D @ G.C])
    return StateSpace(A, B, C, K.D, G.dt)


# ---------------------------------------------------------------------------
# bases


def _allpass_section(p: complex, dt: float) -> StateSpace:
    """Stable inner section with pole p (and conj(p) if complex) in an orthogonal realization."""
    if abs(p.imag) < 1e-14:
        a = float(p.real)
        r = np.sqrt(1.0 - a * a)
        return StateSpace([[a]], [[r]], [[r]], [[-a]], dt)
    # 2nd-order all-pass (1 - p z)(1 - conj(p) z) / ((z - p)(z - conj(p))) in controllable form,
    # then the similarity that makes its controllability gramian I (orthogonal system matrix).
    den = np.real(np.poly([p, np.conj(p)]))  # z^2 + a1 z + a2
    a1, a2 = den[1], den[2]
    num = den[::-1]  # a2 z^2 + a1 z + 1
    A = np.array([[-a1, -a2], [1.0, 0.0]])
    B = np.array([[1.0], [0.0]])
    Dd = num[0]
    Cc = np.array([[num[1] - Dd * a1, num[2] - Dd * a2]])
    Wc = sla.solve_discrete_lyapunov(A, B @ B.T)
    T = np.linalg.cholesky(Wc)
    Ti = np.linalg.inv(T)
    return StateSpace(Ti @ A @ T, Ti @ B, Cc @ T, [[Dd]], dt)


@dataclass(frozen=True, eq=False)
class Basis:
    """Q(theta) = theta_0 + theta[1:] . x, with x the states of an inner cascade driven by e.

    ``A``, ``B``: the cascade's state equations (A A' + B B' = I: orthonormal functions).
    ``kind``: fir | laguerre | kautz; ``poles``: the section poles (one per section).
    """

    A: np.ndarray
    B: np.ndarray
    dt: float
    kind: str
    poles: tuple[complex, ...]
    note: str
    extra: StateSpace | None = None  # one more (stable SISO) function, e.g. a given DO's own Q

    @property
    def size(self) -> int:
        return 1 + self.A.shape[0] + (self.extra is not None)

    def _parts(self):
        n = self.A.shape[0]
        e = self.extra
        if e is None:
            return self.A, self.B, n, 0, np.zeros((1, 0)), np.zeros((1, 1))
        A = sla.block_diag(self.A, e.A) if n + e.n else np.zeros((0, 0))
        return A, np.vstack([self.B, e.B]), n, e.n, e.C, e.D

    def functions(self) -> StateSpace:
        """e -> [1, x_1, ..., x_n (, extra)]: every basis function as one output."""
        A, B, n, ne, Ce, De = self._parts()
        C = np.vstack([np.zeros((1, n + ne)), np.hstack([np.eye(n), np.zeros((n, ne))])])
        D = np.vstack([[1.0], np.zeros((n, 1))])
        if self.extra is not None:
            C = np.vstack([C, np.hstack([np.zeros((1, n)), Ce])])
            D = np.vstack([D, De])
        return StateSpace(A, B, C, D, self.dt)

    def q(self, theta: np.ndarray) -> StateSpace:
        theta = np.asarray(theta, float).ravel()
        A, B, n, ne, Ce, De = self._parts()
        if self.extra is None:
            return StateSpace(A, B, theta[None, 1:], [[theta[0]]], self.dt)
        C = np.hstack([theta[None, 1 : n + 1], theta[-1] * Ce])
        return StateSpace(A, B, C, [[theta[0] + theta[-1] * De[0, 0]]], self.dt)

    def with_function(self, g: StateSpace, label: str) -> Basis:
        """The same basis and one more function ``g`` (stable): the span then contains g."""
        return Basis(self.A, self.B, self.dt, self.kind, self.poles, f"{self.note} + {label}", g)

    def freq(self, w: np.ndarray) -> np.ndarray:
        """(len(w), size) complex responses of the basis functions."""
        if self.kind == "fir" and self.extra is None:  # x_k = z^-k e exactly
            return np.exp(-1j * np.outer(w * self.dt, np.arange(self.size)))
        return freqresp(self.functions(), w)[:, :, 0]


def inner_basis(poles, dt: float, kind: str, note: str = "") -> Basis:
    """The Takenaka-Malmquist basis of the given pole list (complex poles: one per pair)."""
    secs = [_allpass_section(complex(p), dt) for p in poles]
    if not secs:
        return Basis(np.zeros((0, 0)), np.zeros((0, 1)), dt, kind, (), note)
    g = series(*secs)
    return Basis(np.array(g.A), np.array(g.B), dt, kind, tuple(complex(p) for p in poles), note)


def fir_basis(n_taps: int, dt: float) -> Basis:
    """Q = q_0 + q_1 z^-1 + ... + q_{n-1} z^-(n-1)."""
    return inner_basis([0.0] * (n_taps - 1), dt, "fir", f"FIR, {n_taps} taps")


def laguerre_basis(n: int, pole: float, dt: float) -> Basis:
    return inner_basis(
        [pole] * (n - 1), dt, "laguerre", f"Laguerre, {n} functions, pole z = {pole:.4f}"
    )


def loop_poles(
    loop: YoulaLoop, max_hz: float | None = None, min_abs: float = 0.05
) -> list[complex]:
    """Poles of the running loop without the DO that a DO acting on them can use:
    one per conjugate pair (upper half plane), |z| >= ``min_abs`` (deadbeat modes are FIR's),
    below ``max_hz``, slowest first."""
    fs = 1.0 / loop.sys.dt
    out = []
    for p in loop.sys.poles():
        if abs(p) < min_abs or p.imag < -1e-12:
            continue
        f = abs(np.log(p)) * fs / (2 * np.pi)
        if max_hz is not None and f > max_hz:
            continue
        out.append(
            complex(p.real, max(p.imag, 0.0)) if abs(p.imag) > 1e-12 else complex(p.real, 0.0)
        )
    out.sort(key=lambda z: -abs(z))
    return out


def kautz_basis(
    loop: YoulaLoop,
    n_target: int,
    n_fir: int,
    repeat: int = 1,
    max_hz: float | None = None,
    extra_poles=(),
) -> Basis:
    """Kautz/Laguerre functions on the running loop's own poles, then FIR taps.

    Choice of poles: the closed-loop poles of the loop that runs without the DO (below
    ``max_hz``; one per conjugate pair), each ``repeat`` times, slowest first, plus any
    ``extra_poles``: every closed-loop map the DO shapes is T_ij + T_iv Q T_{y_m j}, and
    the optimal Q of the unconstrained H2 problem carries these modes (it cancels or
    reshapes them), so few functions on them go far; the FIR taps (poles at 0) span the
    fast part that the delay and the deadbeat observer modes leave.  The list is cut so
    that the number of parameters is at most ``n_target``.
    """
    pol = list(extra_poles) + [p for p in loop_poles(loop, max_hz) for _ in range(repeat)]
    chosen, n = [], 1 + max(n_fir - 1, 0)
    for p in pol:
        k = 2 if abs(p.imag) > 1e-12 else 1
        if n + k > n_target:
            break
        chosen.append(p)
        n += k
    poles = chosen + [0.0] * max(n_fir - 1, 0)
    txt = ", ".join(
        f"{abs(p):.4f}@{abs(np.angle(p)) / (2 * np.pi * loop.sys.dt):.0f} Hz" for p in chosen
    )
    return inner_basis(
        poles,
        loop.sys.dt,
        "kautz",
        f"Kautz/Laguerre on the loop's poles ({txt}) and {n_fir} FIR taps",
    )
