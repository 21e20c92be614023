"""A DO in residual form as one MIMO block: inputs e and the held commands v, n outputs.

The DO of ``dobgen.multi`` reads ``[e, v_1 .. v_n]`` (v = c + g d, the commands it helps to
make) and has no feedthrough from v. Its states are stable, so with every input bounded (v is
clamped at its full scale, the saturation of q31) every state is bounded by its l1 norm from
the inputs: a fixed-point scaling exists whatever the loop through v does open loop (the DO
plus the outer controllers may be an unstable controller that only the plant stabilizes).

Per PES sample: the n output rows ``d_j = C_j x + D_j0 e`` (they read the states and e), then
the commands ``v_j = clamp(c_j + g d_j)``, then the state rows ``x+ = A x + B [e; v]``. The
block is balanced (balanced truncation to ``order``), then put in real block-diagonal (modal)
form, so a state row reads its own mode, e and the commands only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.balance import balanced_truncation
from dobgen.codegen.program import MIN_SHIFT, l1_matrix, round_sat
from dobgen.errors import CodegenError
from dobgen.lti import StateSpace

__all__ = ["MimoDO", "prepare_mimo", "MimoState", "V_HEADROOM", "mimo_system", "reduce_do"]

#: the held commands' full scale over the open-loop bound of c + d(e) (v saturates beyond)
V_HEADROOM = 4.0
#: the states' scale over their l1 bound (room for the quantized coefficients and rounding)
STATE_MARGIN = 1e-3
MODAL_MAX_COND = 1e8


@dataclass(frozen=True, eq=False)
class MimoDO:
    """Rows over the value vector ``[x (N), e, v (n)]``: n output rows, then N state rows.
    ``coef`` are physical (float32) or integers in Q(frac - shift) (fixed)."""

    name: str
    N: int
    n: int
    sys: StateSpace  # the reduced, balanced DO (physical)
    hsv: tuple
    scale: np.ndarray  # per value: physical full scale
    out_scale: np.ndarray  # per output row (= the channel's v scale)
    rows: tuple  # ((sources, coefficients), ...)
    rshift: tuple  # fixed: per row
    fixed: bool
    fast: tuple = ()  # fixed: per row, rounds without saturation (bounded below 1)

    @property
    def macs(self) -> int:
        return sum(len(s) for s, _ in self.rows)


def reduce_do(do: StateSpace, order: int | None) -> tuple[StateSpace, np.ndarray]:
    if np.max(np.abs(np.linalg.eigvals(do.A))) >= 1.0 - 1e-12:
        raise CodegenError("the DO in residual form must be stable (its states run open loop)")
    if np.any(do.D[:, 1:] != 0):
        raise CodegenError("the DO has feedthrough from the commands v: an algebraic loop")
    return balanced_truncation(do, 1e-9, order, min_keep=1)


def _quantize(coefs: list[float], frac: int, what: str) -> tuple[list[int], int]:
    l1 = float(np.sum(np.abs(coefs)))
    sh = max(int(np.ceil(np.log2(l1) - 1e-12)) if l1 > 0 else 0, MIN_SHIFT)
    if sh > frac - 2:
        raise CodegenError(f"{what}: coefficient l1 norm {l1:.3g} too large for Q{frac}")
    lim = 2**frac - 1
    return [int(np.clip(np.round(c * 2.0 ** (frac - sh)), -lim, lim)) for c in coefs], frac - sh


def modal_form(g: StateSpace) -> StateSpace | None:
    """Real block-diagonal form (1x1 real poles, 2x2 rotation blocks), or None when the
    eigenvectors are ill-conditioned."""
    lam, V = np.linalg.eig(g.A)
    cols, used = [], set()
    for i in np.argsort(np.abs(np.angle(lam)) + 1e-9 * np.arange(len(lam))):
        if i in used:
            continue
        used.add(i)
        if abs(lam[i].imag) <= 1e-12 * max(1.0, abs(lam[i])):
            cols.append(V[:, i].real[:, None])
            continue
        j = min(
            (j for j in range(len(lam)) if j not in used),
            key=lambda j: abs(lam[j] - np.conj(lam[i])),
        )
        used.add(j)
        cols.append(np.column_stack([V[:, i].real, V[:, i].imag]))
    T = np.hstack(cols)
    if not np.linalg.cond(T) < MODAL_MAX_COND:
        return None
    Ti = np.linalg.inv(T)
    A = Ti @ g.A @ T
    A[np.abs(A) < 1e-13 * np.max(np.abs(A))] = 0.0  # the exact zeros of the block form
    return StateSpace(A, Ti @ g.B, g.C @ T, g.D, g.dt)


def _state_bounds(An, Bn, lsb: float) -> np.ndarray:
    """|x_i| / full scale for normalized inputs |u| <= 1, rounding of every state row incl."""
    N = An.shape[0]
    lin = l1_matrix(An, Bn, np.eye(N), np.zeros((N, Bn.shape[1]))).value.sum(axis=1)
    err = l1_matrix(An, np.eye(N), np.eye(N), np.eye(N)).value.sum(axis=1) * 0.5 * lsb
    return lin + err


def prepare_mimo(do: StateSpace, fmt, order, e_fs: float, v_scale, structure="modal") -> MimoDO:
    """Reduce, scale (every state by its l1 bound from the bounded inputs) and quantize.
    ``structure``: ``modal`` (block-diagonal A; dense when ill-conditioned) or ``dense``."""
    g, hsv = reduce_do(do, order)
    if structure == "modal":
        g = modal_form(g) or g
    N, n = g.n, g.shape[0]
    in_scale = np.r_[e_fs, np.asarray(v_scale, float)]
    l1x = l1_matrix(g.A, g.B, np.eye(N), np.zeros((N, n + 1))).value
    sx = np.maximum(l1x @ in_scale, 1e-300) * (1 + STATE_MARGIN)
    scale = np.r_[sx, in_scale]
    out_scale = np.asarray(v_scale, float)
    M = np.vstack([np.hstack([g.C, g.D[:, :1], np.zeros((n, n))]), np.hstack([g.A, g.B])])
    row_scale = np.r_[out_scale, sx]
    rows, shifts, deq = [], [], np.zeros_like(M)
    for k in range(n + N):
        src = [s for s in range(N + 1 + n) if M[k, s] != 0.0]
        if not fmt.fixed:
            rows.append((tuple(src), tuple(float(np.float32(M[k, s])) for s in src)))
            continue
        c = [M[k, s] * scale[s] / row_scale[k] for s in src]
        q, rs = _quantize(c, fmt.frac, f"DO row {k}")
        rows.append((tuple(src), tuple(q)))
        shifts.append(rs)
        deq[k, src] = np.asarray(q, float) / 2.0**rs
    fast = ()
    if fmt.fixed:  # state rows whose bound (quantized, rounding incl.) stays below full scale
        nb = _state_bounds(deq[n:, :N], deq[n:, N:], fmt.lsb)
        fast = tuple(
            [False] * n + [bool(b <= 1 - fmt.lsb and shifts[n + i] <= 32) for i, b in enumerate(nb)]
        )
    return MimoDO(
        "do",
        N,
        n,
        g,
        tuple(float(x) for x in hsv),
        scale,
        out_scale,
        tuple(rows),
        tuple(shifts),
        fmt.fixed,
        fast,
    )


def mimo_system(b: MimoDO, dt: float) -> StateSpace:
    """The block as it runs (its coefficients, physical units): inputs ``[e, v (n)]``, the n
    injections out (the rows' rounding not included)."""
    N, n = b.N, b.n
    M = np.zeros((n + N, N + 1 + n))
    row_scale = np.r_[b.out_scale, b.scale[:N]]
    for k, (src, cs) in enumerate(b.rows):
        for s, c in zip(src, cs):
            M[k, s] = c / 2.0 ** b.rshift[k] * row_scale[k] / b.scale[s] if b.fixed else c
    C, D = M[:n, :N], np.hstack([M[:n, N : N + 1], np.zeros((n, n))])
    return StateSpace(M[n:, :N], M[n:, N:], C, D, dt)


class MimoState:
    """The residual DO stepped like the C: ``outputs()`` then ``update(e, v)``."""

    def __init__(self, b: MimoDO, frac: int | None):
        self.b, self.frac = b, frac
        self.x = [0 if b.fixed else np.float32(0)] * b.N

    def _row(self, k: int, vals):
        src, cs = self.b.rows[k]
        if self.b.fixed:
            acc = 0
            for s, c in zip(src, cs):
                acc += c * vals[s]
            return round_sat(acc, self.b.rshift[k], self.frac)
        acc = np.float32(cs[0]) * vals[src[0]]
        for s, c in zip(src[1:], cs[1:]):
            acc = np.float32(acc + np.float32(np.float32(c) * vals[s]))
        return np.float32(acc)

    def outputs(self, e) -> list:
        vals = list(self.x) + [e] + [0] * self.b.n
        return [self._row(k, vals) for k in range(self.b.n)]

    def update(self, e, v) -> None:
        vals = list(self.x) + [e] + list(v)
        n = self.b.n
        self.x = [self._row(n + i, vals) for i in range(self.b.N)]
