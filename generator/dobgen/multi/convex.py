"""Convex (Youla) design of a DO with n outputs for the multi-actuator loop.

Q(z) = theta_0 + Theta (zI - A_b)^-1 B_b on an orthonormal basis (see :mod:`basis`), so every
nominal closed-loop map is affine in the coefficients theta.  For each case i (frequency data
from :mod:`freqdata`):

* objective: the worst case over the cases of the variance of the fine-rate position error
  (noise + RRO), an epigraph over one convex quadratic per case.  Off the nominal the error is
  ``T0 + Tw q s Tr`` with ``s = 1/(1 - Delta q)``; s is frozen at the previous iterate
  (fixed-point iterations), which is exact on the nominal and at convergence;
* Ms: ``|S0 (1 - Delta q) + a q b| <= gamma_i Re(1 - Delta q)`` on every grid frequency: a
  second-order cone per point and a sufficient condition for ``|S_i| <= gamma_i`` (since
  ``|1 - Delta q| >= Re(1 - Delta q)``); it also keeps ``Re(1 - Delta q) > 0``, so the Nyquist
  curve of ``1 - Delta q`` cannot encircle 0: case i stays stable (exact eigenvalue check
  after the solve, with refinement of the grid and of gamma_i where it fails);
* stroke: ``k^2 var(y_act) <= stroke^2`` (k = PEAK_K) for every actuator with a limit;
* effort: ``var(v_a) <= effort_factor * var(v_a without the DO)`` per actuator.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from dobgen.errors import DesignError
from dobgen.multi.basis import basis_response

__all__ = [
    "Options",
    "Solution",
    "quadratic",
    "ms_rows",
    "solve",
    "sensitivity",
    "column_scale",
    "local_peaks",
    "stroke_floor",
]


@dataclass(frozen=True)
class Options:
    """Design settings (see the module docstring)."""

    n_fir: int = 20
    repeat: int = 1
    ms_margin_db: float = 1.0
    grid_margin_db: float = 0.05
    cluster: int = 21
    stroke_k: float = 5.0
    effort_factor: float | None = 4.0
    fixed_point: int = 2
    max_cuts: int = 6
    refine: int = 4
    n_log: int = 1000
    ms_stride: int = 2
    solver: str = "CLARABEL"
    verbose: bool = True
    strict: bool = True


@dataclass
class Solution:
    theta: np.ndarray  # (n, 1 + nb)
    worst: float  # the solver's worst-case objective (normalized)
    per_case: np.ndarray  # the normalized objective per case
    status: str
    binding: list = field(default_factory=list)
    seconds: float = 0.0


def log(msg: str, verbose: bool = True) -> None:
    if verbose:
        print(f"[multi] {msg}", file=sys.stderr, flush=True)


def quadratic(g, Phi: np.ndarray, s: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(H, f, c) with J(theta) = theta' H theta + 2 f' theta + c for one group of one case."""
    nb = Phi.shape[1]
    cw = g.wt * np.abs(s) ** 2 * g.tr2
    H = np.zeros((n * nb, n * nb))
    for a in range(n):
        for c in range(n):
            blk = Phi.conj().T @ ((cw * g.M[:, a, c])[:, None] * Phi)
            H[a * nb : (a + 1) * nb, c * nb : (c + 1) * nb] = blk.real
    H = 0.5 * (H + H.T)
    f = np.concatenate([(Phi.T @ (g.wt * s * g.g0[:, a])).real for a in range(n)])
    return H, f, float(np.sum(g.wt * g.a0))


def _factor(H, f, c):
    """J = ||L theta + l||^2 + c0 from (H, f, c)."""
    lam, U = np.linalg.eigh(H)
    keep = lam > 1e-13 * max(float(lam[-1]), 1e-300)
    sq = np.sqrt(lam[keep])
    L = sq[:, None] * U[:, keep].T
    l = (U[:, keep].T @ f) / sq
    return L, l, c - float(l @ l)


def ms_rows(cd, Phi_ms: np.ndarray, n: int):
    """(S0, l, d) with S_i-numerator S0 + l theta and Re(1 - Delta q) = 1 - d theta."""
    kr = lambda X: np.einsum("ka,kb->kab", X, Phi_ms).reshape(len(Phi_ms), -1)
    Dk = kr(cd.delta_ms)
    Ak = kr(cd.a_pes * cd.b_rro[:, None])
    return cd.s0, Ak - cd.s0[:, None] * Dk, Dk.real


def _s_factor(g, Phi, theta):
    if theta is None:
        return np.ones(len(Phi), complex)
    q = Phi @ theta.T  # (K, n)
    return 1.0 / (1.0 - np.sum(g.delta * q, axis=1))


def sensitivity(cd, Phi_ms: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(|S_i|, Re(1 - Delta q)) with the DO on the whole Ms grid, from the frequency data."""
    q = Phi_ms @ theta.T
    den = 1.0 - np.sum(cd.delta_ms * q, axis=1)
    S = cd.s0 + np.sum(cd.a_pes * q, axis=1) * cd.b_rro / den
    return np.abs(S), den.real


def column_scale(data, Phi_ms: np.ndarray, n: int) -> np.ndarray:
    """Scale of each coefficient: 1 / RMS over the grid of |PES <- inj_a| |r <- rro| |phi_b|."""
    cd = data[0]
    out = []
    for a in range(n):
        mag = np.abs(cd.a_pes[:, a] * cd.b_rro)[:, None] * np.abs(Phi_ms)
        out.append(1.0 / np.maximum(np.sqrt(np.mean(mag**2, axis=0)), 1e-300))
    return np.concatenate(out)


def solve(
    data: list,
    Phi: np.ndarray,
    Phi_ms: np.ndarray,
    gammas,
    n: int,
    norm: float,
    limits: dict,
    opts: Options,
    theta_prev=None,
    active=None,
    scale=None,
) -> Solution:
    """One convex problem: ``data`` per case, ``gammas`` the Ms limits (absolute), ``norm``
    the objective's normalization, ``limits``: group name -> absolute variance cap,
    ``active[i]``: the Ms grid indices constrained for case i (all if None), ``scale``: the
    coefficients' scale (theta = scale * variable)."""
    t0 = time.time()
    nb = Phi.shape[1]
    D = np.ones(n * nb) if scale is None else scale
    th = cp.Variable(n * nb)
    t = cp.Variable()
    cons, per = [], []
    for i, cd in enumerate(data):
        for name, cap in limits.items():
            g = cd.groups[name]
            H, f, c = quadratic(g, Phi, _s_factor(g, Phi, theta_prev), n)
            L, l, c0 = _factor(D[:, None] * H * D[None, :] / cap, D * f / cap, c / cap)
            cons.append(cp.sum_squares(L @ th + l) + c0 <= 1.0)
        g = cd.groups["error"]
        H, f, c = quadratic(g, Phi, _s_factor(g, Phi, theta_prev), n)
        L, l, c0 = _factor(D[:, None] * H * D[None, :] / norm, D * f / norm, c / norm)
        expr = cp.sum_squares(L @ th + l) + c0
        per.append(expr)
        cons.append(expr <= t)
        idx = np.arange(len(Phi_ms)) if active is None else np.asarray(active[i], int)
        cons += _ms_cones(cd, Phi_ms, n, idx, D, th, gammas[i])
    prob = cp.Problem(cp.Minimize(t), cons)
    try:
        prob.solve(solver=opts.solver)
    except cp.error.SolverError as exc:
        raise DesignError(f"the convex DO problem could not be solved: {exc}") from None
    if prob.status not in ("optimal", "optimal_inaccurate") or th.value is None:
        return Solution(
            np.zeros((n, nb)), float("nan"), np.array([]), prob.status, seconds=time.time() - t0
        )
    vals = np.array([float(e.value) for e in per])
    return Solution(
        (D * th.value).reshape(n, nb), float(t.value), vals, prob.status, seconds=time.time() - t0
    )


def _ms_cones(cd, Phi_ms, n: int, idx: np.ndarray, D: np.ndarray, th, gamma: float) -> list:
    """The Ms constraints of one case at the grid points ``idx``: |S(theta)| <= gamma written
    as second-order cones in the scaled parameter ``th`` (theta = D th)."""
    if not idx.size:
        return []
    S0, lrow, d = ms_rows(cd, Phi_ms, n)
    S0, lrow, d = S0[idx], lrow[idx] * D[None, :], d[idx] * D[None, :]
    X = cp.vstack([S0.real + lrow.real @ th, S0.imag + lrow.imag @ th])
    return [cp.norm(X, 2, axis=0) <= gamma * (1 - d @ th)]


def stroke_floor(data, Phi, Phi_ms, gammas, n, limits, opts, active, scale):
    """The smallest common factor t on the stroke caps that some Q in the basis reaches,
    with the Ms cones at the ``active`` points and the effort caps as in :func:`solve`:
    ``min t`` s.t. ``var_i(y_a) <= t cap_a`` for every case i and limited actuator a.
    Returns (t, (stroke group, case index) of the largest ratio at the optimum, status,
    theta (n x nb) or None)."""
    nb = Phi.shape[1]
    D = scale
    th, t = cp.Variable(n * nb), cp.Variable()
    cons, ratios = [], []
    for i, cd in enumerate(data):
        for name, cap in limits.items():
            g = cd.groups[name]
            H, f, c = quadratic(g, Phi, np.ones(len(Phi), complex), n)
            L, l, c0 = _factor(D[:, None] * H * D[None, :] / cap, D * f / cap, c / cap)
            expr = cp.sum_squares(L @ th + l) + c0
            if name.startswith("stroke_"):
                ratios.append((expr, name, i))
                cons.append(expr <= t)
            else:
                cons.append(expr <= 1.0)
        cons += _ms_cones(cd, Phi_ms, n, np.asarray(active[i], int), D, th, gammas[i])
    prob = cp.Problem(cp.Minimize(t), cons)
    try:
        prob.solve(solver=opts.solver)
    except cp.error.SolverError as exc:
        raise DesignError(f"the stroke feasibility problem could not be solved: {exc}") from None
    if t.value is None or th.value is None:
        return float("inf"), None, prob.status, None
    k = int(np.argmax([float(e.value) for e, _, _ in ratios]))
    return float(t.value), ratios[k][1:], prob.status, (D * th.value).reshape(n, nb)


def local_peaks(x: np.ndarray, top: int) -> np.ndarray:
    """Indices of the ``top`` largest local maxima of x (ends included)."""
    xp = np.r_[-np.inf, x, -np.inf]
    loc = np.nonzero((xp[1:-1] >= xp[:-2]) & (xp[1:-1] >= xp[2:]))[0]
    return loc[np.argsort(x[loc])[::-1][:top]]


def basis_matrices(Ab, Bb, w, dt):
    """Basis responses at the objective and Ms frequencies."""
    return basis_response(Ab, Bb, w, dt)
