"""The convex DO problem's solution as a well-determined point: a fixed point of the central path.

An interior-point solver stops where its stopping test first holds (Clarabel: a relative gap
of 1e-8), at a point that depends on its iteration path and so on the roundoff of the BLAS
kernel that built the problem data.  The SOCP optimum is unique, but the solver leaves it
badly determined: measured on ois_convex, the Youla parameter moved by 1.5e-5 relative
between two OpenBLAS kernels while the objective moved by 6e-9.

Here the shipped point is defined instead as the minimizer of the barrier problem

    minimize  f(z) / mu + Phi(b - A z)   subject to  A_eq z = b_eq

on the solver's own conic form of the problem (cvxpy's Clarabel data: ``A z + s = b``,
``s`` in zero x nonnegative x second-order cones, ``f = z' P z / 2 + c' z``), with Phi the
logarithmic barrier of the cones and mu fixed by the problem itself: the power of two
nearest to ``GAP_REL |f*| / nu`` (nu the barrier parameter), so that the point is within a
duality gap of ``GAP_REL`` (relative) of the optimum and mu is not moved by the roundoff of
f*.  That minimizer is unique (a strictly convex function on a bounded feasible set) and is
reached by Newton steps to the roundoff floor from a strictly feasible start (the solver's
optimum of the problem with every cone constraint tightened by ``START_SHIFT``), where the
result is set by the problem data and not by the solver's path (measured between the two
kernels: 1.4e-12 relative on ois_convex, 5.5e-13 on hdd_convex).  The path is followed from
``mu x 100^(PATH_STEPS - 1)`` down to mu.  The point is accepted only when the last Newton
decrement is below ``ACCEPT_DECREMENT`` and its objective is within the barrier's gap of the
tightened problem's optimum; otherwise (or for cones other than zero, nonnegative and
second-order) the caller falls back to the solver's own answer, which is not determined.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from dobgen.canonical import pow2

__all__ = ["GAP_REL", "CentralPoint", "central_point"]

GAP_REL = 1e-6  # duality gap of the shipped point, relative to |objective| (figures: unmoved)
START_SHIFT = 1e-6  # the start: every cone constraint tightened by this (times the row scale)
PATH_STEPS = 3  # central-path stages: mu x 10^4, mu x 10^2, mu
PATH_FACTOR = 100.0
MAX_NEWTON = 60  # Newton steps per stage (quadratic convergence: a few dozen in practice)
DECREMENT_TOL = 1e-16  # lambda^2 / 2 below this: converged to roundoff ...
STALL_STEPS = 3  # ... or the decrement did not fall for this many steps (the roundoff floor)
ACCEPT_DECREMENT = 1e-6  # the point is the minimizer: lambda^2 / 2 below this (floor: 1e-8)


@dataclass(frozen=True, eq=False)
class CentralPoint:
    """The barrier minimizer and how it was reached."""

    x: np.ndarray  # the problem variable's value
    converged: bool  # decrement below ACCEPT_DECREMENT and objective within the gap
    newton_steps: int
    decrement: float
    mu: float
    objective: float  # f at the point (the solver's scaling)


class _Cones:
    """Slacks s = b - A z: zero rows, nonnegative rows, second-order blocks (first entry t)."""

    def __init__(self, dims, m: int):
        self.nz, self.nl = int(dims.zero), int(dims.nonneg)
        self.groups = []  # (dimension, start rows) of the second-order blocks
        starts, k = {}, self.nz + self.nl
        for d in dims.soc:
            starts.setdefault(int(d), []).append(k)
            k += int(d)
        if k != m or dims.psd or dims.exp or dims.p3d or getattr(dims, "pnd", None):
            raise ValueError("only zero, nonnegative and second-order cones are supported")
        self.groups = [(d, np.asarray(s)[:, None] + np.arange(d)) for d, s in starts.items()]
        self.nu = self.nl + 2 * sum(len(i) for _, i in self.groups)

    def interior(self, s: np.ndarray) -> bool:
        if np.any(s[self.nz : self.nz + self.nl] <= 0):
            return False
        for _, idx in self.groups:
            v = s[idx]
            if np.any(v[:, 0] <= 0) or np.any(v[:, 0] ** 2 - np.sum(v[:, 1:] ** 2, 1) <= 0):
                return False
        return True

    def barrier(self, s: np.ndarray) -> float:
        val = -np.sum(np.log(s[self.nz : self.nz + self.nl]))
        for _, idx in self.groups:
            v = s[idx]
            val -= np.sum(np.log(v[:, 0] ** 2 - np.sum(v[:, 1:] ** 2, 1)))
        return float(val)

    def derivatives(self, s: np.ndarray):
        """Gradient and (block-diagonal, sparse) Hessian of the barrier in s."""
        m = s.size
        g = np.zeros(m)
        lin = slice(self.nz, self.nz + self.nl)
        g[lin] = -1 / s[lin]
        rows = [np.arange(self.nz, self.nz + self.nl)]
        cols = [rows[0]]
        vals = [1 / s[lin] ** 2]
        for d, idx in self.groups:
            v = s[idx]
            Jv = v.copy()
            Jv[:, 1:] *= -1
            q = np.sum(v * Jv, 1)  # t^2 - |u|^2
            g[idx] = -2 * Jv / q[:, None]
            J = np.diag(np.r_[1.0, -np.ones(d - 1)])
            Hb = 4 * Jv[:, :, None] * Jv[:, None, :] / (q**2)[:, None, None]
            Hb -= 2 * J[None] / q[:, None, None]
            rows.append(np.repeat(idx, d, axis=1).ravel())
            cols.append(np.tile(idx, (1, d)).ravel())
            vals.append(Hb.ravel())
        W = sp.csr_array(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m)
        )
        return g, W


def _start(P, c, A, b, dims, cones: _Cones):
    """A strictly feasible point: Clarabel's optimum with every cone row tightened."""
    import clarabel
    from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import dims_to_solver_cones

    scale = np.maximum(abs(A).max(axis=1).toarray().ravel(), np.abs(b))
    shift = np.zeros(b.size)
    shift[cones.nz : cones.nz + cones.nl] = 1.0
    for _, idx in cones.groups:
        shift[idx[:, 0]] = 1.0
    bs = b - START_SHIFT * np.maximum(scale, 1e-300) * shift
    st = clarabel.DefaultSettings()
    st.verbose = False
    sol = clarabel.DefaultSolver(
        sp.triu(P).tocsc(), c, A.tocsc(), bs, dims_to_solver_cones(dims), st
    ).solve()
    z = np.asarray(sol.x, float)
    return z if z.size and cones.interior(b - A @ z) else None


def _newton_step(P, c, A, b, mu, cones: _Cones, z, eq):
    """The (infeasible-start) Newton step of f / mu + Phi at z under A_eq z = b_eq."""
    s = b - A @ z
    gs, W = cones.derivatives(s)
    g = (P @ z + c) / mu - A.T @ gs
    H = (P / mu + A.T @ W @ A).tocsc()
    Aeq, beq = eq
    n, k = z.size, Aeq.shape[0]
    h = H.diagonal()  # Jacobi scaling of the KKT system (a variable only equalities fix: 1)
    d = np.where(h > 0, 1 / np.sqrt(np.where(h > 0, h, 1.0)), 1.0)
    D = sp.diags_array(d)
    K = sp.block_array([[D @ H @ D, (Aeq @ D).T], [Aeq @ D, None]], format="csc")
    rhs = np.concatenate([-d * g, beq - Aeq @ z]) if k else -d * g
    lu = spla.splu(K)
    y = lu.solve(rhs)
    for _ in range(2):  # iterative refinement: the step to the accuracy of the residual
        y = y + lu.solve(rhs - K @ y)
    dz = d * y[:n]
    return dz, float(dz @ (H @ dz)) / 2


def central_point(problem, variable) -> CentralPoint:
    """The barrier minimizer of a cvxpy SOCP at its own mu (see the module docstring).

    Parameters
    ----------
    problem : cvxpy.Problem
        A problem with zero, nonnegative and second-order cone constraints (after cvxpy's
        reduction to conic form) and a convex quadratic or linear objective.
    variable : cvxpy.Variable
        The variable whose value is returned.

    Returns
    -------
    CentralPoint

    Raises
    ------
    ValueError
        No strictly feasible start, or a cone the barrier does not cover.
    """
    import cvxpy as cp

    data, _chain, inv = problem.get_problem_data(cp.CLARABEL)
    A, b, c = sp.csr_array(data["A"]), np.asarray(data["b"], float), np.asarray(data["c"], float)
    n = c.size
    P = sp.csr_array(data["P"]) if data.get("P") is not None else sp.csr_array((n, n))
    off = [i.var_offsets[variable.id] for i in inv if hasattr(i, "var_offsets")][-1]
    cones = _Cones(data["dims"], b.size)
    z = _start(P, c, A, b, data["dims"], cones)
    if z is None:
        raise ValueError("no strictly feasible start for the central point")
    eq = (A[: cones.nz].tocsc(), b[: cones.nz])
    fstar = float(z @ (P @ z) / 2 + c @ z)
    mu = pow2(GAP_REL * max(abs(fstar), 1e-12) / cones.nu)
    total = 0
    for k in range(PATH_STEPS, 0, -1):  # the central path from mu * 100^(PATH_STEPS - 1) to mu
        z, steps, dec, ok = _center(P, c, A, b, mu * PATH_FACTOR ** (k - 1), cones, z, eq)
        total += steps
        if not ok:
            break
    # the barrier minimizer is within nu mu of the optimum, which is below the tightened one's
    f = float(z @ (P @ z) / 2 + c @ z)
    ok = ok and f <= fstar + 2 * cones.nu * mu + 1e-12 * abs(fstar)
    return _result(z, off, variable, ok, total, dec, mu, P, c)


def _center(P, c, A, b, mu, cones: _Cones, z, eq):
    """Newton steps to the barrier minimizer at mu: (z, steps, last decrement, converged)."""

    def F(zz):
        return float(zz @ (P @ zz) / 2 + c @ zz) / mu + cones.barrier(b - A @ zz)

    f, best, stall, steps = F(z), np.inf, 0, 0
    for steps in range(1, MAX_NEWTON + 1):  # noqa: B007 (steps: returned)
        dz, dec = _newton_step(P, c, A, b, mu, cones, z, eq)
        if not np.isfinite(dec) or dec < 0:  # the step is not a descent step: roundoff wins
            return z, steps, np.inf, False
        if dec < DECREMENT_TOL:
            best = min(best, dec)
            break
        # the roundoff floor: near the minimizer, the decrement no longer falls (3 steps in a row)
        stall = stall + 1 if dec >= best and dec < ACCEPT_DECREMENT else 0
        best = min(best, dec)
        if stall >= STALL_STEPS:
            break
        alpha = 1.0
        for _ in range(60):  # backtracking: strictly feasible, Armijo decrease
            zn = z + alpha * dz
            if cones.interior(b - A @ zn):
                fn = F(zn)
                if fn <= f - 0.25 * alpha * 2 * dec or fn <= f + 1e-13 * abs(f):
                    break
            alpha /= 2
        else:
            break
        z, f = zn, fn
    return z, steps, best, best < ACCEPT_DECREMENT


def _result(z, off, variable, converged, steps, dec, mu, P, c) -> CentralPoint:
    x = z[off : off + int(np.prod(variable.shape or (1,)))]
    return CentralPoint(
        x.copy(), converged, steps, float(dec), float(mu), float(z @ (P @ z) / 2 + c @ z)
    )
