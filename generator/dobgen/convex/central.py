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

from dobgen.canonical import pow2
from dobgen.convex.kkt import NewtonSystem

__all__ = ["GAP_REL", "CentralPoint", "central_point"]

GAP_REL = 1e-6  # duality gap of the shipped point, relative to |objective| (figures: unmoved)
START_SHIFT = 1e-6  # the start: every cone constraint tightened by this (times the row scale)
PATH_STEPS = 3  # central-path stages: mu x 10^4, mu x 10^2, mu
PATH_FACTOR = 100.0
MAX_NEWTON = 60  # Newton steps per stage (quadratic convergence: a few dozen in practice)
DECREMENT_TOL = 1e-16  # lambda^2 / 2 below this: converged to roundoff ...
STALL_STEPS = 3  # ... or the decrement did not fall for this many steps (the roundoff floor)
ACCEPT_DECREMENT = 1e-6  # the point is the minimizer: lambda^2 / 2 below this (floor: 1e-8)
PATH_DECREMENT = 1e-3  # a stage before the last ends here: near enough the path for the next
FLOOR_RATIO = 100.0  # below ACCEPT_DECREMENT, a decrement that fell by less: the roundoff floor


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

    def pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the barrier Hessian's entries, in the order of
        :meth:`derivatives`' values (nonnegative diagonal, then each cone block row-major)."""
        rows = [np.arange(self.nz, self.nz + self.nl)]
        cols = [rows[0]]
        for d, idx in self.groups:
            rows.append(np.repeat(idx, d, axis=1).ravel())
            cols.append(np.tile(idx, (1, d)).ravel())
        return np.concatenate(rows), np.concatenate(cols)

    def derivatives(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gradient of the barrier in s and its block-diagonal Hessian's entries (in the
        order of :meth:`pattern`)."""
        g = np.zeros(s.size)
        lin = slice(self.nz, self.nz + self.nl)
        g[lin] = -1 / s[lin]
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
            vals.append(Hb.ravel())
        return g, np.concatenate(vals)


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
    """The (infeasible-start) Newton step of f / mu + Phi at z under A_eq z = b_eq, and the
    decrement dz' H dz / 2 (``eq``: the equalities' rows, right-hand side and the problem's
    :class:`~dobgen.convex.kkt.NewtonSystem`)."""
    s = b - A @ z
    gs, w = cones.derivatives(s)
    g = (P @ z + c) / mu - A.T @ gs
    Aeq, beq, system = eq
    dz, quad = system.solve(w, mu, g, beq - Aeq @ z)
    return dz, quad / 2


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
    Aeq = A[: cones.nz].tocsc()
    eq = (Aeq, b[: cones.nz], NewtonSystem(P, A, Aeq, *cones.pattern()))
    fstar = float(z @ (P @ z) / 2 + c @ z)
    mu = pow2(GAP_REL * max(abs(fstar), 1e-12) / cones.nu)
    total = 0
    for k in range(PATH_STEPS, 0, -1):  # the central path from mu * 100^(PATH_STEPS - 1) to mu
        tol = DECREMENT_TOL if k == 1 else PATH_DECREMENT
        z, steps, dec, ok = _center(P, c, A, b, mu * PATH_FACTOR ** (k - 1), cones, z, eq, tol)
        total += steps
        if not ok:
            break
    # the barrier minimizer is within nu mu of the optimum, which is below the tightened one's
    f = float(z @ (P @ z) / 2 + c @ z)
    ok = ok and f <= fstar + 2 * cones.nu * mu + 1e-12 * abs(fstar)
    return _result(z, off, variable, ok, total, dec, mu, P, c)


def _center(P, c, A, b, mu, cones: _Cones, z, eq, tol: float = DECREMENT_TOL):
    """Newton steps to the barrier minimizer at mu: (z, steps, last decrement, converged).

    Ends when the decrement is below ``tol``, or at the roundoff floor: the decrement was
    below ACCEPT_DECREMENT and the next one did not fall by FLOOR_RATIO (a Newton step in its
    quadratic phase squares it), or did not fall for STALL_STEPS steps."""

    def F(zz):
        return float(zz @ (P @ zz) / 2 + c @ zz) / mu + cones.barrier(b - A @ zz)

    f, best, stall, steps, prev = F(z), np.inf, 0, 0, np.inf
    for steps in range(1, MAX_NEWTON + 1):  # noqa: B007 (steps: returned)
        dz, dec = _newton_step(P, c, A, b, mu, cones, z, eq)
        if not np.isfinite(dec) or dec < 0:  # the step is not a descent step: roundoff wins
            return z, steps, np.inf, False
        if dec < tol or (prev < ACCEPT_DECREMENT and dec * FLOOR_RATIO > prev):
            best = min(best, dec)
            break
        prev = dec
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
    return z, steps, best, best < max(tol, ACCEPT_DECREMENT)


def _result(z, off, variable, converged, steps, dec, mu, P, c) -> CentralPoint:
    x = z[off : off + int(np.prod(variable.shape or (1,)))]
    return CentralPoint(
        x.copy(), converged, steps, float(dec), float(mu), float(z @ (P @ z) / 2 + c @ z)
    )
