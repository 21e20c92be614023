"""Straight-line row programs: the common form every controller structure is compiled to.

A program computes one controller part (outer loop C or DO) per sample as a
sequence of *rows*.  Value slots are numbered: ``0 .. n-1`` the states at the
start of the step, ``n`` the input y, ``n + 1 + k`` the result of row k.  Row k
is a linear combination of earlier slots; after the rows, state i takes the
value of slot ``next_state[i]`` (a row, the input, or another state for a
delay line) and the part's output is slot ``out``.

Dense, modal and second-order-section structures differ only in the rows they
emit; scaling, quantization, error bounds, the bit-exact model and the C code
are computed here once for all of them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla

from dobgen.errors import CodegenError

__all__ = [
    "L1_MAX_SAMPLES",
    "L1_BLOCK",
    "Row",
    "Program",
    "L1",
    "l1_matrix",
    "SLOW_POLE",
    "TailBound",
    "ScaledProgram",
    "slot_l1",
    "scale_program",
    "l2_noise_gain",
    "error_gains",
    "impulse",
    "diff_l1",
    "QProgram",
    "MIN_SHIFT",
    "quantize_program",
    "EXHAUSTIVE_TERMS",
    "ROUNDING_HORIZON",
    "optimize_rounding",
    "round_sat",
    "FixedState",
    "Float32State",
    "simulate_program",
]

L1_MAX_SAMPLES = 1 << 21
L1_BLOCK = 512


@dataclass(frozen=True)
class Row:
    terms: tuple[tuple[int, float], ...]  # (source slot, coefficient)
    label: str


@dataclass(frozen=True, eq=False)
class Program:
    n: int
    rows: tuple[Row, ...]
    next_state: tuple[int, ...]
    out: int
    state_labels: tuple[str, ...]
    origin: tuple[int, ...] = ()  # how the structure built it (a cascade: its section order)

    def __post_init__(self):
        for k, r in enumerate(self.rows):
            for s, _ in r.terms:
                if not 0 <= s < self.n + 1 + k:
                    raise ValueError(f"row {k} reads slot {s} before it is computed")
        if len(self.next_state) != self.n or not self.n + 1 <= self.out < self.nslots:
            raise ValueError("bad program wiring")

    @property
    def nslots(self) -> int:
        return self.n + 1 + len(self.rows)

    @property
    def macs(self) -> int:
        return sum(len(r.terms) for r in self.rows)

    def slot_name(self, s: int) -> str:
        if s < self.n:
            return f"x{s}"
        return "y" if s == self.n else f"t{s - self.n - 1}"

    def maps(self) -> np.ndarray:
        """Each slot as a linear map of [x (n), y, e (one rounding error per row)]."""
        n, R = self.n, len(self.rows)
        L = np.zeros((self.nslots, n + 1 + R))
        L[: n + 1, : n + 1] = np.eye(n + 1)
        for k, r in enumerate(self.rows):
            s = n + 1 + k
            for src, c in r.terms:
                L[s] += c * L[src]
            L[s, n + 1 + k] += 1.0
        return L

    def system(self):
        """(A, B, Be, C, D, De, Cn, Dn): state update and output, error inputs, all-slot outputs."""
        L = self.maps()
        n = self.n
        nx = L[list(self.next_state)]
        return (
            nx[:, :n],
            nx[:, n : n + 1],
            nx[:, n + 1 :],
            L[self.out : self.out + 1, :n],
            L[self.out : self.out + 1, n : n + 1],
            L[self.out : self.out + 1, n + 1 :],
            L[:, :n],
            L[:, n : n + 1],
        )

    def with_coefficients(self, coefs: list[list[float]]) -> Program:
        rows = tuple(
            Row(tuple((s, float(c)) for (s, _), c in zip(r.terms, cs)), r.label)
            for r, cs in zip(self.rows, coefs)
        )
        return replace(self, rows=rows)


# ----------------------------------------------------------------------------
# l1 norms of impulse responses, with a rigorous tail bound


@dataclass(frozen=True)
class L1:
    value: np.ndarray  # (outputs, inputs) upper bounds of sum_k |h_k|
    samples: int
    finite: bool  # False: marginal/unstable, value is the finite-horizon sum


def l1_matrix(
    A, B, C, D, horizon: int | None = None, rel_tol: float = 1e-9, max_samples: int = L1_MAX_SAMPLES
) -> L1:
    """sum_k |h_k| for every input/output pair of (A, B, C, D), h_0 = D, h_k = C A^(k-1) B.

    Stable A: summed in blocks until the tail bound (see :class:`TailBound`) is below
    ``rel_tol`` of each output's largest sum, then the tail bound is added: an upper bound.
    Marginal or unstable A (or ``horizon`` given): the sum over ``horizon`` samples, finite=False.
    """
    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, C, D))
    n = A.shape[0]
    acc = np.abs(D).copy()
    if n == 0:
        return L1(acc, 1, True)
    rho_a = float(np.max(np.abs(np.linalg.eigvals(A))))
    stable = rho_a < 1.0 - 1e-12 and horizon is None
    limit = max_samples if horizon is None else int(horizon)
    tb = None
    if stable:  # iterate in the block-diagonal coordinates of the tail bound
        tb = TailBound(A, C)
        A, B, C = tb.A, tb.Si @ B, tb.C
    # first block of states: X[k] = A^k B
    K = min(L1_BLOCK, max(limit, 1))
    X = np.empty((K, n, B.shape[1]))
    X[0] = B
    for k in range(1, K):
        X[k] = A @ X[k - 1]
    AK = np.linalg.matrix_power(A, K)
    done = 0
    while True:
        take = min(K, limit - done)
        acc += np.sum(np.abs(np.einsum("ij,kjm->kim", C, X[:take])), axis=0)
        done += take
        if done >= limit:
            break
        X = np.einsum("ij,kjm->kim", AK, X)
        if stable:
            # stop once the over-estimating part of the tail bound is negligible: an exact
            # single-slow-pole tail (|z| = 0.9999...) is added in closed form
            scale = np.maximum(
                acc, np.max(acc, axis=1, keepdims=True)
            )  # relative to each output's largest
            if np.all(tb.loose(X[0]) <= rel_tol * np.maximum(scale, 1e-300)):
                return L1(acc + tb(X[0]), done, True)
        if not np.all(np.isfinite(X)):
            break
    if stable:
        return L1(acc + tb(X[0]), done, True)
    return L1(acc, done, False)


SLOW_POLE = 0.995  # poles above this radius get their own (modal) tail bound


class _Lyap:
    """|C A^k x| <= ||c||_{P^-1} rho^k ||x||_P with A' P A <= rho^2 P; plus, when the
    eigenvectors are well conditioned, the modal bound sum_i |C v_i| |z_i| / (1 - |lambda_i|)."""

    def __init__(self, A, C):
        n = A.shape[0]
        ra = float(np.max(np.abs(np.linalg.eigvals(A)))) if n else 0.0
        self.rho = ra + 0.5 * (1 - ra)
        P = sla.solve_discrete_lyapunov(A.T / self.rho, np.eye(n))
        self.P = (P + P.T) / 2
        self.Cdual = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", C, np.linalg.inv(self.P), C), 0))
        lam, V = np.linalg.eig(A)
        self.modal = (
            (V, np.abs(C @ V), 1.0 / (1.0 - np.abs(lam))) if np.linalg.cond(V) < 1e6 else None
        )
        # one real pole: |C A^k x| = |c x| |lambda|^k, so the modal sum is the exact tail
        self.exact = n == 1

    def __call__(self, x):
        xn = np.sqrt(np.maximum(np.einsum("jm,jl,lm->m", x, self.P, x), 0))
        t = self.Cdual[:, None] * xn[None, :] / (1 - self.rho)
        if self.modal is not None:
            V, CV, g = self.modal
            z = np.abs(np.linalg.solve(V, x))
            t = np.minimum(t, ((CV * g[None, :]) @ z) * (1 + 1e-6) + 1e-300)
        return t


class TailBound:
    """Upper bound of sum_{k>=0} |C A^k x| (the rest of an impulse response from state x).

    Slow poles (|z| > SLOW_POLE) are split off by an ordered real Schur form and a Sylvester
    equation (well conditioned even with repeated fast poles, e.g. delay lines): in the
    coordinates w = S^-1 x the dynamics are block diagonal, so the two parts evolve without
    cancellation and are bounded separately (triangle inequality): the fast part by a
    Lyapunov contraction, the slow part by its modal sum (exact for one real pole).
    ``A, C`` of the object are the system in those coordinates; ``Si`` maps states into them.
    """

    def __init__(self, A, C):
        n = A.shape[0]
        T, Z, k = sla.schur(A, output="real", sort=lambda re, im: abs(complex(re, im)) > SLOW_POLE)
        if k in (0, n):
            self.Si, self.A, self.C = np.eye(n), A, C
            self.parts = [(slice(0, n), _Lyap(A, C))]
            return
        X = sla.solve_sylvester(T[:k, :k], -T[k:, k:], -T[:k, k:])
        S = Z @ np.block([[np.eye(k), X], [np.zeros((n - k, k)), np.eye(n - k)]])
        self.Si = np.linalg.inv(S)
        self.A = sla.block_diag(T[:k, :k], T[k:, k:])
        self.C = C @ S
        self.parts = [
            (slice(0, k), _Lyap(T[:k, :k], self.C[:, :k])),
            (slice(k, n), _Lyap(T[k:, k:], self.C[:, k:])),
        ]

    def __call__(self, w):
        return sum(b(w[sl]) for sl, b in self.parts)

    def loose(self, w):
        """The part of the bound that over-estimates (the exact single-pole tails left out)."""
        return sum(b(w[sl]) for sl, b in self.parts if not b.exact)


# ----------------------------------------------------------------------------
# scaling: every slot normalized by its l1 bound


@dataclass(frozen=True, eq=False)
class ScaledProgram:
    """The program in normalized units: |slot| <= 1 whenever |y| <= y_scale (if ``bounded``)."""

    prog: Program  # normalized coefficients
    scale: np.ndarray  # physical = normalized * scale, per slot
    bounded: bool  # False: marginal part, scales are finite-horizon figures
    l1_samples: int


def slot_l1(prog: Program, horizon: int | None = None) -> L1:
    A, B, _, _, _, _, Cn, Dn = prog.system()
    return l1_matrix(A, B, Cn, Dn, horizon)


def scale_program(prog: Program, y_scale: float, out_scale: float, l1: L1) -> ScaledProgram:
    n = prog.n
    s = l1.value[:, 0] * y_scale
    s = np.where(s > 0, s, 1.0)
    s[n] = y_scale
    s[prog.out] = out_scale
    # states are copies of the slot that feeds them (delay lines chain through states)
    for _ in range(n + 1):
        for i, src in enumerate(prog.next_state):
            s[i] = s[src]
    coefs = [[c * s[src] / s[n + 1 + k] for src, c in r.terms] for k, r in enumerate(prog.rows)]
    return ScaledProgram(prog.with_coefficients(coefs), s, l1.finite, l1.samples)


def l2_noise_gain(prog: Program) -> float:
    """Output variance from unit-variance rounding noise at every row, each slot scaled by
    its l2 norm from y (the classic fast proxy used to rank section orders)."""
    A, B, _, _, _, _, Cn, Dn = prog.system()
    n = prog.n
    if n == 0 or not np.max(np.abs(np.linalg.eigvals(A))) < 1.0 - 1e-12:
        return 0.0  # no variance for marginal parts: every order ranks the same
    Wc = sla.solve_discrete_lyapunov(A, B @ B.T)
    s = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", Cn, Wc, Cn) + Dn[:, 0] ** 2, 1e-300))
    s[n] = 1.0
    for _ in range(n + 1):
        for i, src in enumerate(prog.next_state):
            s[i] = s[src]
    coefs = [[c * s[src] / s[n + 1 + k] for src, c in r.terms] for k, r in enumerate(prog.rows)]
    q = prog.with_coefficients(coefs)
    A, _, Be, C, _, De, _, _ = q.system()
    Wo = sla.solve_discrete_lyapunov(A.T, C.T @ C)
    return float(np.sum(np.einsum("ik,ij,jk->k", Be, Wo, Be) + De[0] ** 2))


def error_gains(prog: Program, horizon: int | None = None) -> L1:
    """l1 norm from a unit error added to each row's result to the part's output."""
    A, _, Be, C, _, De, _, _ = prog.system()
    return l1_matrix(A, Be, C, De, horizon)


def impulse(prog: Program, N: int) -> np.ndarray:
    A, B, _, C, D, _, _, _ = prog.system()
    h = np.zeros(N)
    x = B[:, 0].copy()
    h[0] = D[0, 0]
    for k in range(1, N):
        h[k] = float(C[0] @ x)
        x = A @ x
    return h


def diff_l1(
    p: Program, q: Program, horizon: int | None = None, max_samples: int = L1_MAX_SAMPLES
) -> L1:
    """l1 norm of the difference of two programs' input-output impulse responses."""
    A1, B1, _, C1, D1, _, _, _ = p.system()
    A2, B2, _, C2, D2, _, _, _ = q.system()
    return l1_matrix(
        sla.block_diag(A1, A2),
        np.vstack([B1, B2]),
        np.hstack([C1, -C2]),
        D1 - D2,
        horizon,
        max_samples=max_samples,
    )


# ----------------------------------------------------------------------------
# quantized program and its bit-exact integer model


@dataclass(frozen=True, eq=False)
class QProgram:
    """Row k: coefficients coef[k] (integers in Q(frac - shift[k])), result in Q(frac)."""

    prog: Program  # the normalized float program (for labels and wiring)
    coef: tuple[tuple[int, ...], ...]
    shift: tuple[int, ...]  # integer bits c_k of row k (may be negative)
    frac: int

    def rshift(self, k: int) -> int:
        return self.frac - self.shift[k]

    def dequantized(self) -> Program:
        return self.prog.with_coefficients(
            [[c / 2.0 ** (self.frac - sh) for c in cs] for cs, sh in zip(self.coef, self.shift)]
        )


MIN_SHIFT = -8


def quantize_program(sp: ScaledProgram, frac: int) -> QProgram:
    coefs, shifts = [], []
    lim = 2**frac - 1
    for k, r in enumerate(sp.prog.rows):
        l1 = sum(abs(c) for _, c in r.terms)
        sh = int(np.ceil(np.log2(l1) - 1e-12)) if l1 > 0 else 0
        sh = max(sh, MIN_SHIFT)
        if sh > frac - 2:
            raise CodegenError(
                f"row {k} ({r.label}) has coefficient l1 norm {l1:.3g}: too large for "
                f"Q{frac} (needs {sh} integer bits)"
            )
        q = [int(np.clip(np.round(c * 2.0 ** (frac - sh)), -lim, lim)) for _, c in r.terms]
        coefs.append(tuple(q))
        shifts.append(sh)
    return QProgram(sp.prog, tuple(coefs), tuple(shifts), frac)


EXHAUSTIVE_TERMS = 6  # rows with at most this many terms try every floor/ceil combination
ROUNDING_HORIZON = 2048  # samples of the error response the rounding choice looks at


def optimize_rounding(sp: ScaledProgram, q: QProgram) -> QProgram:
    """Round each coefficient up or down so that the l1 norm of the output error caused by
    coefficient quantization (``diff_l1``) is smallest: every combination for short rows
    (section rows), one coordinate pass for long ones. Each coefficient stays within one
    integer of its exact value, so the accumulator bounds are unchanged."""
    lim = 2**q.frac - 1
    coef = [list(c) for c in q.coef]

    def err() -> float:  # over a fixed horizon: a ranking only, the bound is computed afterwards
        qq = QProgram(q.prog, tuple(tuple(c) for c in coef), q.shift, q.frac)
        return float(diff_l1(sp.prog, qq.dequantized(), horizon=ROUNDING_HORIZON).value[0, 0])

    best = err()
    for k, r in enumerate(sp.prog.rows):
        exact = [c * 2.0 ** (q.frac - q.shift[k]) for _, c in r.terms]
        lo = [int(np.clip(np.floor(v), -lim, lim)) for v in exact]
        if len(exact) <= EXHAUSTIVE_TERMS:
            keep = list(coef[k])
            for combo in itertools.product((0, 1), repeat=len(exact)):
                coef[k] = [min(a + b, lim) for a, b in zip(lo, combo)]
                e = err()
                if e < best:
                    best, keep = e, list(coef[k])
            coef[k] = keep
        else:
            for j in range(len(exact)):
                old = coef[k][j]
                coef[k][j] = lo[j] + 1 if old == lo[j] else lo[j]
                coef[k][j] = min(coef[k][j], lim)
                e = err()
                if e < best:
                    best = e
                else:
                    coef[k][j] = old
    return QProgram(q.prog, tuple(tuple(c) for c in coef), q.shift, q.frac)


def round_sat(acc: int, s: int, frac: int) -> int:
    """floor((acc + 2^(s-1)) / 2^s) saturated to Q(frac): the C helpers dob_rnd_sat_q31/q15."""
    v = (acc + (1 << (s - 1))) >> s
    return max(-(1 << frac), min((1 << frac) - 1, v))


class FixedState:
    """One part's integer state, stepped exactly like the generated C."""

    def __init__(self, q: QProgram):
        self.q = q
        self.plan = [
            (tuple(s for s, _ in r.terms), cs, q.rshift(k))
            for k, (r, cs) in enumerate(zip(q.prog.rows, q.coef))
        ]
        self.x = [0] * q.prog.n

    def step(self, y: int) -> int:
        v = self.x + [y]
        frac = self.q.frac
        for srcs, cs, s in self.plan:
            acc = 0
            for src, c in zip(srcs, cs):
                acc += c * v[src]
            v.append(round_sat(acc, s, frac))
        self.x = [v[i] for i in self.q.prog.next_state]
        return v[self.q.prog.out]


class Float32State:
    """One part in float32, the C's left-to-right evaluation (no contraction to FMA)."""

    def __init__(self, prog: Program):
        self.prog = prog
        self.plan = [
            (tuple(s for s, _ in r.terms), tuple(np.float32(c) for _, c in r.terms))
            for r in prog.rows
        ]
        self.x = [np.float32(0)] * prog.n

    def step(self, y) -> np.float32:
        v = self.x + [np.float32(y)]
        for srcs, cs in self.plan:
            acc = cs[0] * v[srcs[0]]
            for src, c in zip(srcs[1:], cs[1:]):
                acc = np.float32(acc + np.float32(c * v[src]))
            v.append(np.float32(acc))
        self.x = [v[i] for i in self.prog.next_state]
        return v[self.prog.out]

    def reset(self):
        self.x = [np.float32(0)] * self.prog.n


def simulate_program(prog: Program, y: np.ndarray) -> np.ndarray:
    """float64 reference of one part (state-space form of the program)."""
    A, B, _, C, D, _, _, _ = prog.system()
    x = np.zeros(prog.n)
    out = np.empty(len(y))
    for k, yk in enumerate(np.asarray(y, float)):
        out[k] = float(C[0] @ x) + D[0, 0] * yk
        x = A @ x + B[:, 0] * yk
    return out
