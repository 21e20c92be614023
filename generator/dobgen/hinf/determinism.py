"""The regularized LMI solution as a well-determined point: the analytic center.

The stage-2 problem (minimize t with X, Y <= t I under the gamma bound) has a set of
minimizers, not one: only the largest eigenvalues of X and Y are pinned by t, and the
controller variables Ah, Bh, Ch, Dh are free within the feasible set.  An interior-point
solver stops somewhere in that set, at a point that depends on its iteration path and so on
the roundoff of the BLAS kernel (measured: the DO's frequency response moved by 1e-4
relative between two OpenBLAS kernels at a fixed gamma bound, 24 % with the bound taken
from each kernel's own stage-1 optimum).

Here the final point is defined instead as the analytic center of

    { LMI(gamma_bound) > 0,  [[X, I], [I, Y]] >= margin I,  X < t_c I,  Y < t_c I,
      ||Ah||, ||Bh||, ||Ch||, ||Dh|| < rho }

(the maximizer of the sum of log det of every constraint block), which is unique for a
bounded set with interior, and is computed by damped Newton steps from a strictly interior
point (phase 1: the largest common margin, one SDP solve) to the roundoff floor, where the
result is set by the problem data and not by the solver's path (measured: 3e-11 relative
between the two kernels on the same scaled plant).  t_c = (1 + T_SLACK) t* with t* the
stage-2 optimum (which the solver does fix, to 1e-10), quantized by
:func:`dobgen.canonical.round_up` so that its last digits do not enter; rho = NORM_BOUND t_c.
Without the norm bounds the set is long and thin in the controller variables (the
measurement enters the LMI only through Bh C2): the center then sat at ||Bh|| = 7e4 against
270 at the stage-2 point, with a Newton Hessian of condition 1e12 whose flat directions took
the roundoff to 1e-8.  The whole problem is invariant under orthogonal changes of the state
basis (checked: a 1e-3 rotation moves the DO by 2e-11); a non-orthogonal change of 1e-8 moves
it by 5e-8, so the plant's balanced basis must be computed to that accuracy.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.linalg as sla

from dobgen.canonical import round_up
from dobgen.hinf.affine import Unsupported, affine_coefficients

__all__ = ["CenterResult", "analytic_center", "center"]

MAX_NEWTON = 200  # Newton steps (quadratic convergence: a few dozen in practice)
DECREMENT_TOL = 1e-20  # lambda^2 / 2 (the Newton decrement) at the roundoff floor: stop
FINAL_STEP = 1e-10  # below this decrement the iterates are in the quadratic-convergence region
POLISH_MAX = 400  # steps with the frozen Hessian (cheap: one gradient each)
STEP_TOL = 1e-15  # ... until the step is this small relative to the largest variable
T_SLACK = 0.1  # the center's X, Y bound: (1 + T_SLACK) x the stage-2 optimum t*
NORM_BOUND = 4.0  # ... and every controller variable's spectral norm <= NORM_BOUND x that bound
PHASE1_SOLVER = "CLARABEL"


@dataclass(frozen=True, eq=False)
class CenterResult:
    """The analytic center and how it was reached."""

    values: tuple[np.ndarray, ...]  # the variables' values at the center, in the order given
    newton_steps: int
    polish_steps: int  # frozen-Hessian steps after them
    decrement: float  # lambda^2 / 2 at the last step
    min_margin: float  # smallest eigenvalue of any block at the center
    hessian_cond: float  # condition number of the (Jacobi-scaled) Newton Hessian


def _basis(var: cp.Variable) -> list[np.ndarray]:
    """An orthonormal basis of the variable's space (symmetric: (E_ij + E_ji) / sqrt 2)."""
    shape = var.shape if var.shape else (1,)
    out = []
    if var.is_symmetric() and len(shape) == 2:
        n = shape[0]
        for i in range(n):
            for j in range(i, n):
                E = np.zeros(shape)
                if i == j:
                    E[i, i] = 1.0
                else:
                    E[i, j] = E[j, i] = 1 / np.sqrt(2)
                out.append(E)
        return out
    for k in range(int(np.prod(shape))):
        E = np.zeros(int(np.prod(shape)))
        E[k] = 1.0
        out.append(E.reshape(shape) if var.shape else float(E[0]))
    return out


def _block_expr(c) -> cp.Expression:
    """The expression a constraint requires positive (semi)definite / nonnegative."""
    if isinstance(c, cp.constraints.PSD):
        return c.expr
    if isinstance(c, (cp.constraints.Inequality,)):
        return c.args[1] - c.args[0]
    if isinstance(c, cp.constraints.NonPos):
        return -c.args[0]
    raise TypeError(f"unsupported constraint {type(c).__name__} for the analytic center")


def _affine_maps(variables, exprs):
    """F_j(x) = F_j0 + sum_k x_k F_jk for every block expression (exact for affine expressions):
    one batched walk of the expression trees (:mod:`dobgen.hinf.affine`), or, for an atom it
    does not handle, the expressions evaluated at every basis element."""
    bases = [_basis(v) for v in variables]
    try:
        F0, Fk = affine_coefficients(variables, bases, exprs)
    except Unsupported:
        return _evaluated_maps(variables, exprs, bases)
    return bases, F0, Fk


def _evaluated_maps(variables, exprs, bases):
    """The affine maps by evaluating every expression at zero and at each basis element."""
    zero = [np.zeros(v.shape) if v.shape else 0.0 for v in variables]
    for v, z in zip(variables, zero):
        v.value = z
    F0 = [np.atleast_2d(np.asarray(e.value, float)) for e in exprs]
    F0 = [(f + f.T) / 2 for f in F0]
    cols = [[] for _ in exprs]
    for v, z, basis in zip(variables, zero, bases):
        for E in basis:
            v.value = E
            for j, e in enumerate(exprs):
                f = np.atleast_2d(np.asarray(e.value, float))
                cols[j].append((f + f.T) / 2 - F0[j])
        v.value = z
    return bases, F0, [np.stack(c) for c in cols]


def _unpack(x, bases, variables):
    out, k = [], 0
    for v, basis in zip(variables, bases):
        m = len(basis)
        if v.shape:
            out.append(np.tensordot(x[k : k + m], np.stack(basis), axes=1))
        else:
            out.append(float(x[k]))
        k += m
    return out


def _pack(values, bases):
    """Coordinates of given values in the orthonormal bases (least squares: exact for members)."""
    xs = []
    for val, basis in zip(values, bases):
        if np.ndim(basis[0]) == 0:
            xs.append(np.array([float(val)]))
            continue
        Bm = np.stack([b.ravel() for b in basis], axis=1)
        xs.append(Bm.T @ np.asarray(val, float).ravel())
    return np.concatenate(xs)


def _chols(F0, Fk, x):
    Ls = []
    for f0, fk in zip(F0, Fk):
        F = f0 + np.tensordot(x, fk, axes=1)
        try:
            Ls.append(np.linalg.cholesky((F + F.T) / 2))
        except np.linalg.LinAlgError:
            return None
    return Ls


def _barrier(Ls) -> float:
    return float(-sum(2 * np.sum(np.log(np.diag(L))) for L in Ls))


def _derivatives(Ls, Fk):
    p = Fk[0].shape[0]
    g = np.zeros(p)
    H = np.zeros((p, p))
    for L, fk in zip(Ls, Fk):
        # G_k = L^-1 F_k L^-T for every k at once
        Li = sla.solve_triangular(L, np.eye(L.shape[0]), lower=True)
        G = np.einsum("ab,kbc,dc->kad", Li, fk, Li, optimize=True)
        V = G.reshape(p, -1)
        g -= np.einsum("kaa->k", G)
        H += V @ V.T
    return g, H


def _gradient(x, F0, Fk):
    """-sum_j <F_j^-1, F_jk> (the barrier's gradient alone: cheap)."""
    g = np.zeros(Fk[0].shape[0])
    for f0, fk in zip(F0, Fk):
        F = f0 + np.tensordot(x, fk, axes=1)
        Fi = np.linalg.inv((F + F.T) / 2)
        g -= fk.reshape(fk.shape[0], -1) @ Fi.ravel()
    return g


def _polish(x, F0, Fk, d, Lh):
    """Steps with the last Newton Hessian (frozen) until the step stops shrinking: in the
    flat directions of an ill-conditioned barrier the fixed point is reached linearly."""
    best, stall, k = np.inf, 0, 0
    for k in range(1, POLISH_MAX + 1):  # noqa: B007 (k: the steps taken)
        g = _gradient(x, F0, Fk)
        dx = -d * sla.cho_solve((Lh, True), d * g)
        if _chols(F0, Fk, x + dx) is None:
            break
        x = x + dx
        size = float(np.max(np.abs(dx)))
        if size <= STEP_TOL * max(float(np.max(np.abs(x))), 1.0):
            break
        stall = stall + 1 if size >= best else 0
        best = min(best, size)
        if stall >= 3:
            break
    return x, k


def analytic_center(variables, constraints, start) -> CenterResult:
    """Maximize sum_j log det F_j over the strictly feasible set of ``constraints``.

    Parameters
    ----------
    variables : list of cvxpy.Variable
        Every variable the constraints use.
    constraints : list of cvxpy constraints
        PSD constraints (``A >> B``) and scalar inequalities, all affine in ``variables``;
        their feasible set must be bounded with a nonempty interior.
    start : sequence of arrays
        A strictly feasible point (the variables' values, same order).

    Returns
    -------
    CenterResult
        The center, reached when the Newton decrement is below ``DECREMENT_TOL`` (or no
        step decreases the barrier further: the roundoff floor).

    Raises
    ------
    ValueError
        ``start`` is not strictly feasible.
    """
    exprs = [_block_expr(c) for c in constraints]
    bases, F0, Fk = _affine_maps(variables, exprs)
    x = _pack(start, bases)
    Ls = _chols(F0, Fk, x)
    if Ls is None:
        raise ValueError("the starting point is not strictly feasible")
    f = _barrier(Ls)
    steps, dec = 0, np.inf
    for steps in range(1, MAX_NEWTON + 1):  # noqa: B007 (steps: returned)
        g, H = _derivatives(Ls, Fk)
        d = 1 / np.sqrt(np.diag(H))
        Hs = H * d[:, None] * d[None, :]
        Lh = np.linalg.cholesky(Hs)
        dx = -d * sla.cho_solve((Lh, True), d * g)
        dec = float(-g @ dx) / 2
        if dec < DECREMENT_TOL:
            break
        alpha, moved = 1.0, False
        for _ in range(60):  # backtracking: stay strictly feasible, Armijo decrease
            Ln = _chols(F0, Fk, x + alpha * dx)
            if Ln is not None:
                fn = _barrier(Ln)
                if fn <= f - 0.25 * alpha * 2 * dec or (
                    dec < FINAL_STEP and fn <= f + 1e-12 * abs(f)
                ):
                    x, Ls, f, moved = x + alpha * dx, Ln, fn, True
                    break
            alpha /= 2
        if not moved or dec < FINAL_STEP:
            break
    x, polished = _polish(x, F0, Fk, d, Lh)
    Ls = _chols(F0, Fk, x)
    cond = float(np.linalg.cond(Hs))
    margin = min(float(np.linalg.eigvalsh(L @ L.T)[0]) for L in Ls)
    return CenterResult(tuple(_unpack(x, bases, variables)), steps, polished, dec, margin, cond)


def center(n: int, ny: int, nu: int, constraints_fn, t_star: float, xy_margin: float):
    """The analytic center of the regularized synthesis set (see the module docstring).

    Parameters
    ----------
    n, ny, nu : int
        States of the (scaled) generalized plant, measurements, controls.
    constraints_fn : callable
        ``constraints_fn(X, Y, Ah, Bh, Ch, Dh)`` returns the problem's LMIs at the fixed gamma
        bound (main channel, extra channels, pole disk, user constraints).
    t_star : float
        The stage-2 optimum (the smallest t with X, Y <= t I); fixed to 1e-10 by the solver.
    xy_margin : float
        [[X, I], [I, Y]] >= xy_margin I.

    Returns
    -------
    tuple
        (X, Y, Ah, Bh, Ch, Dh) at the center and a dict of what defines and certifies it.
    """
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((n, n), symmetric=True)
    Ah, Bh = cp.Variable((n, n)), cp.Variable((n, ny))
    Ch, Dh = cp.Variable((nu, n)), cp.Variable((nu, ny))
    variables = [X, Y, Ah, Bh, Ch, Dh]
    t_c = round_up((1 + T_SLACK) * t_star)
    rho = NORM_BOUND * t_c
    I = np.eye(n)
    cons = list(constraints_fn(X, Y, Ah, Bh, Ch, Dh))
    cons += [cp.bmat([[X, I], [I, Y]]) >> xy_margin * np.eye(2 * n), X << t_c * I, Y << t_c * I]
    for M in (Ah, Bh, Ch, Dh):
        a, b = M.shape
        cons.append(cp.bmat([[rho * np.eye(a), M], [M.T, rho * np.eye(b)]]) >> 0)
    # phase 1: a strictly interior point (the largest common margin of every block)
    s = cp.Variable()
    blocks = [_block_expr(c) for c in cons]
    p1 = cp.Problem(
        cp.Maximize(s),
        [(e >> s * np.eye(e.shape[0])) if e.shape and len(e.shape) == 2 else e >= s for e in blocks]
        + [s <= 1.0],
    )
    with warnings.catch_warnings():  # only its point matters: checked strictly interior below
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        p1.solve(solver=PHASE1_SOLVER)
    if p1.status not in ("optimal", "optimal_inaccurate") or s.value is None or s.value <= 0:
        raise ValueError(
            f"no strictly interior point for the analytic center (phase 1: {p1.status}, "
            f"margin {s.value})"
        )
    r = analytic_center(variables, cons, [v.value for v in variables])
    info = {
        "t_star": float(t_star),
        "t_bound": t_c,
        "norm_bound": rho,
        "phase1_margin": float(s.value),
        "newton_steps": r.newton_steps,
        "polish_steps": r.polish_steps,
        "newton_decrement": r.decrement,
        "min_block_eigenvalue": r.min_margin,
        "hessian_cond": r.hessian_cond,
    }
    return r.values, info
