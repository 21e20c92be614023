"""Fixed-point scaling, quantization and the bit-exact model of the generated integer code.

Scaling (per state, analytic): with the input normalized to y~ = y / Y_fs, each
state is divided by the l1 norm of the impulse response from y~ to that state,
so |x~_i| <= 1 for every input with |y~| <= 1.  Both outputs (u_C and u_DO)
share one scale U = l1(y~ -> u_C) + l1(y~ -> u_DO), so u = u_C - u_DO fits too.

Coefficients: row i of [A~ B~] (and of [C~ D~]) is stored in Q(F - c_i) with
c_i = ceil(log2(row l1 norm)), F = 31 (q31) or 15 (q15).  Then every partial
sum of the row's products is below 2^(2F) in magnitude, so an int64 (q31) or
int32 (q15) accumulator cannot overflow.  The result is shifted right by
F - c_i with round-half-up (add 2^(s-1), arithmetic shift) and saturated.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CodegenError
from .lti import StateSpace

FORMATS = ("float32", "q31", "q15")
FRAC = {"q31": 31, "q15": 15}
L1_SAMPLES = 200000


def l1_state_norms(g: StateSpace, tol: float = 1e-13) -> tuple[np.ndarray, np.ndarray]:
    """l1 norms of the impulse responses from the input to each state and to each output."""
    n = g.n
    x = g.B[:, 0].copy()
    acc_x = np.zeros(n)
    acc_y = np.abs(g.D[:, 0]).copy()
    for k in range(L1_SAMPLES):
        acc_x += np.abs(x)
        acc_y += np.abs(g.C @ x)
        x = g.A @ x
        if k > 50 and np.max(np.abs(x)) < tol * max(1e-300, np.max(acc_x)):
            break
    else:
        raise CodegenError("impulse response does not decay: the controller part is not stable "
                           "enough for l1 state scaling (unstable parts need a float32 format)")
    return acc_x, acc_y


@dataclass(frozen=True, eq=False)
class ScaledPart:
    """x~[k+1] = A x~ + B y~, o~ = C x~ + D y~ in normalized units (|x~|, |y~|, |o~| <= 1)."""
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state_scale: np.ndarray


@dataclass(frozen=True, eq=False)
class Scaled:
    y_full_scale: float
    u_full_scale: float
    C: ScaledPart
    DO: ScaledPart


def _scale_part(g: StateSpace, yfs: float, ufs: float) -> ScaledPart:
    nx, _ = l1_state_norms(StateSpace(g.A, g.B * yfs, g.C, g.D * yfs, g.dt))
    s = np.where(nx > 0, nx, 1.0)
    return ScaledPart(g.A * (1 / s)[:, None] * s[None, :], g.B * yfs / s[:, None], g.C * s[None, :] / ufs,
                      g.D * yfs / ufs, s)


def scale(C: StateSpace, DO: StateSpace, y_full_scale: float) -> Scaled:
    _, uc = l1_state_norms(StateSpace(C.A, C.B * y_full_scale, C.C, C.D * y_full_scale, C.dt))
    _, ud = l1_state_norms(StateSpace(DO.A, DO.B * y_full_scale, DO.C, DO.D * y_full_scale, DO.dt))
    ufs = float(uc[0] + ud[0]) * (1 + 1e-9)
    return Scaled(y_full_scale, ufs, _scale_part(C, y_full_scale, ufs), _scale_part(DO, y_full_scale, ufs))


@dataclass(frozen=True, eq=False)
class QMatrix:
    """Rows of [M N] as integers in Q(F - shift_i)."""
    coef: np.ndarray      # int64 array (rows, cols)
    shift: np.ndarray     # int per row: c_i (coefficient integer bits)

    def value(self, frac: int) -> np.ndarray:
        return self.coef.astype(float) / (2.0 ** (frac - self.shift))[:, None]


def quantize_rows(M: np.ndarray, frac: int) -> QMatrix:
    l1 = np.sum(np.abs(M), axis=1)
    shift = np.maximum(0, np.ceil(np.log2(np.maximum(l1, 1e-300)) + 1e-12)).astype(int)
    shift = np.where(l1 > 0, shift, 0)
    if np.any(shift > frac - 2):
        raise CodegenError(f"a coefficient row has l1 norm {l1.max():.3g}: too large for Q{frac} "
                           f"(needs {int(shift.max())} integer bits)")
    q = np.round(M * (2.0 ** (frac - shift))[:, None]).astype(np.int64)
    lim = 2 ** frac - 1
    return QMatrix(np.clip(q, -lim, lim), shift)


@dataclass(frozen=True, eq=False)
class QPart:
    AB: QMatrix   # state update rows
    CD: QMatrix   # output row
    n: int


def quantize_part(p: ScaledPart, frac: int) -> QPart:
    return QPart(quantize_rows(np.hstack([p.A, p.B]), frac), quantize_rows(np.hstack([p.C, p.D]), frac),
                 p.A.shape[0])


def dequantized(q: QPart, frac: int) -> StateSpace:
    AB, CD = q.AB.value(frac), q.CD.value(frac)
    n = q.n
    return StateSpace(AB[:, :n], AB[:, n:], CD[:, :n], CD[:, n:], 1.0)


# ----------------------------------------------------------------------------
# bit-exact integer model (the reference for the C tests)


def _rshift_round(acc: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Round half up: floor((acc + 2^(s-1)) / 2^s); numpy >> on int64 is arithmetic (floor)."""
    s = np.asarray(s, dtype=np.int64)
    half = np.where(s > 0, np.left_shift(np.int64(1), np.maximum(s - 1, 0)), 0)
    return np.right_shift(acc + half, s)


def _sat(v: np.ndarray, frac: int) -> np.ndarray:
    return np.clip(v, -(2 ** frac), 2 ** frac - 1)


def row_step(q: QMatrix, vec: np.ndarray, frac: int) -> np.ndarray:
    """sat(round(sum_j q_ij v_j >> (F - c_i))) with exact integer accumulation."""
    acc = q.coef @ vec.astype(np.int64)
    return _sat(_rshift_round(acc, frac - q.shift), frac)


def simulate_fixed(qc: QPart, qd: QPart, y: np.ndarray, frac: int, do_on: np.ndarray | None = None,
                   xc0=None, xd0=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the integer controller on integer inputs y (already in Q(frac)).

    Returns (u, u_C, u_DO) integer traces; u = sat(u_C - en * u_DO).
    """
    y = np.asarray(y, dtype=np.int64)
    y = _sat(y, frac)
    N = len(y)
    en = np.ones(N, dtype=bool) if do_on is None else np.asarray(do_on, bool)
    xc = np.zeros(qc.n, np.int64) if xc0 is None else np.array(xc0, np.int64)
    xd = np.zeros(qd.n, np.int64) if xd0 is None else np.array(xd0, np.int64)
    u = np.zeros(N, np.int64)
    uc = np.zeros(N, np.int64)
    ud = np.zeros(N, np.int64)
    for k in range(N):
        vc = np.append(xc, y[k])
        vd = np.append(xd, y[k])
        uc[k] = row_step(qc.CD, vc, frac)[0]
        ud[k] = row_step(qd.CD, vd, frac)[0]
        u[k] = _sat(uc[k] - ud[k], frac) if en[k] else uc[k]
        xc = row_step(qc.AB, vc, frac)
        xd = row_step(qd.AB, vd, frac)
    return u, uc, ud


def simulate_float(p_c: ScaledPart, p_d: ScaledPart, y: np.ndarray, dtype=np.float64,
                   do_on: np.ndarray | None = None) -> np.ndarray:
    """Reference (normalized units) of the float controllers: returns u~."""
    N = len(y)
    en = np.ones(N, dtype=bool) if do_on is None else np.asarray(do_on, bool)
    mats = [np.asarray(m, dtype) for m in (p_c.A, p_c.B, p_c.C, p_c.D, p_d.A, p_d.B, p_d.C, p_d.D)]
    Ac, Bc, Cc, Dc, Ad, Bd, Cd, Dd = mats
    xc = np.zeros(Ac.shape[0], dtype)
    xd = np.zeros(Ad.shape[0], dtype)
    u = np.zeros(N, dtype)
    for k in range(N):
        yk = dtype(y[k])
        uc = (Cc @ xc)[0] + Dc[0, 0] * yk
        ud = (Cd @ xd)[0] + Dd[0, 0] * yk
        u[k] = uc - ud if en[k] else uc
        xc = Ac @ xc + Bc[:, 0] * yk
        xd = Ad @ xd + Bd[:, 0] * yk
    return u
