"""Stability of the DO and of every population member, checked exactly and refined.

The frequency-domain conditions of the convex problem hold on a grid: ``Re(1 + G Q) > 0``
(``do_stability = "enforce"``: the DO has no pole outside the unit circle) and, per member,
``|S| <= M_i Re(conj(u_i) (1 + T Delta_i))`` (which keeps ``1 + T Delta_i`` off zero, hence the
member's loop stable, between the reference and the solution).  Next to a lightly damped
mode (zeta 0.001: a bandwidth of 2 zeta f) a condition can hold on every grid point and fail
between two of them.  So after the solve every condition is checked exactly, by the
eigenvalues of the discrete loop that runs (the DO ``K = Q (1 + G Q)^-1`` and each member's
closed loop with it), and where one fails:

* the grid is packed around every member's own lightly damped poles (not the nominal's only)
  and the nominal's zeros (where ``Delta_i = P_i / P - 1`` has its poles);
* points are added around each offending eigenvalue's frequency (``angle(z) / dt``, the
  width of its distance to the unit circle and of the nearest mode's damping);

and the problem is solved again, at most ``ROBUST_ROUNDS`` times; once every loop is stable,
each member's exact Ms (a refined peak search) against its bound is refined the same way,
around the peak's frequency.  The synthesis runs this only when the certificate of the first
solution fails, so a design that passed before is unchanged.  When the conditions cannot
be met, :class:`~dobgen.errors.DesignError` names the member (or the DO), the eigenvalue and
the constraint that failed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla

from dobgen.convex.central import central_point
from dobgen.convex.maps import frequency_grid, socs
from dobgen.convex.problem import CHECK_TOL_DB, Problem
from dobgen.convex.solve import (
    REFINE_ROUNDS,
    VARIANT_STRIDE,
    GridEval,
    Solution,
    _magnitude_constraints,
    _variance_constraints,
    _violations,
    solve,
    variant_refs,
)
from dobgen.convex.youla import do_from_q
from dobgen.errors import DesignError
from dobgen.loop.analysis import disturbance_loop
from dobgen.loop.sampled import running_controller, sampled_metrics
from dobgen.lti import StateSpace

__all__ = [
    "PACK_POINTS",
    "ROBUST_ROUNDS",
    "Violation",
    "exact_violations",
    "member_grid",
    "ms_violations",
    "robust_solve",
]

ROBUST_ROUNDS = 5  # re-solves after the exact check fails

PACK_POINTS = 9  # points packed over +-4 zeta around each member's lightly damped pole

_RHO_TOL = 1e-12  # |z| >= 1 - this: unstable (no margin is claimed beyond the eigenvalues)


@dataclass(frozen=True)
class Violation:
    """One exact failure: ``who`` (a member's name or "the DO"), its worst eigenvalue."""

    who: str
    z: complex  # the eigenvalue; an Ms excess: a point on the unit circle at its peak
    excess_db: float = 0.0  # > 0: the member is stable, its exact Ms exceeds its bound by this

    @property
    def radius(self) -> float:
        return float(abs(self.z))

    def hz(self, dt: float) -> float:
        return float(abs(np.angle(self.z)) / (2 * np.pi * dt))

    def describe(self, dt: float) -> str:
        if self.excess_db > 0:
            return (
                f"member {self.who!r}: its exact Ms exceeds its bound by {self.excess_db:.3f} dB "
                f"at {self.hz(dt):.6g} Hz (the condition held on the grid only)"
            )
        what = (
            "the DO has a pole (Re(1 + G Q) > 0 held on the grid only)"
            if self.who == "the DO"
            else f"member {self.who!r} is unstable with the DO (its Ms condition held on the "
            "grid only)"
        )
        return f"{what}: |z| = {self.radius:.6f} at {self.hz(dt):.6g} Hz"


def _light(roots: np.ndarray, fs: float, zeta_max: float = 0.2) -> list[tuple[float, float]]:
    """(Hz, zeta) of the lightly damped discrete roots (upper half plane, |z| > 0.2)."""
    out = []
    for p in roots:
        if p.imag <= 0 or abs(p) < 0.2:
            continue
        s = np.log(p) * fs
        wn = abs(s)
        z = -s.real / wn
        if z < zeta_max:
            out.append((wn / (2 * np.pi), float(z)))
    return out


def _light_poles(P_d: StateSpace) -> list[tuple[float, float]]:
    """(Hz, zeta) of the lightly damped poles of a discrete plant."""
    return _light(P_d.poles(), 1.0 / P_d.dt)


def _zeros_hz(P_d: StateSpace) -> list[tuple[float, float]]:
    """(Hz, zeta) of the lightly damped zeros of a SISO discrete plant (where Delta peaks)."""
    n = P_d.n
    M = np.block([[P_d.A, P_d.B], [P_d.C, P_d.D]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    z = sla.eigvals(M, N)
    return _light(z[np.isfinite(z)], 1.0 / P_d.dt)


def _pack(centres, fs: float, k: int = PACK_POINTS, width: float = 4.0) -> np.ndarray:
    """rad/s: ``k`` points over +-``width`` zeta around each (Hz, zeta) centre below Nyquist."""
    if not centres:
        return np.zeros(0)
    f = np.concatenate(
        [f0 * (1 + max(z, 1e-4) * np.linspace(-width, width, k)) for f0, z in centres]
    )
    f = f[(f > 0) & (f < fs / 2 * (1 - 1e-6))]
    return 2 * np.pi * f


def _centres(prob: Problem) -> tuple[list, list[list]]:
    """(Hz, zeta) of the nominal's lightly damped zeros, and of each member's poles."""
    return _zeros_hz(prob.loop.P_d), [_light_poles(P) for P in prob.variants]


def member_grid(prob: Problem, n: int) -> np.ndarray:
    """The solve grid of :func:`dobgen.convex.maps.frequency_grid` (nominal), packed also
    around every member's lightly damped poles and the nominal's lightly damped zeros."""
    P = prob.loop.P_d
    zs, per = _centres(prob)
    return np.union1d(frequency_grid(P, n), _pack(zs + [c for p in per for c in p], 1 / P.dt))


def exact_violations(prob: Problem, K: StateSpace, names=()) -> list[Violation]:
    """The DO's and every member's worst eigenvalue on or outside the unit circle (exact: the
    eigenvalues of the discrete loop that runs)."""
    out = []
    if K.n:
        pk = K.poles()
        k = int(np.argmax(np.abs(pk)))
        if abs(pk[k]) >= 1 - _RHO_TOL:
            out.append(Violation("the DO", complex(pk[k])))
    lp = prob.loop
    Cu = running_controller(lp.C_d, K, lp.delay)
    for i, P in enumerate(prob.variants):
        ev = disturbance_loop(P, Cu).poles()
        k = int(np.argmax(np.abs(ev)))
        if abs(ev[k]) >= 1 - _RHO_TOL:
            out.append(Violation(names[i] if i < len(names) else f"variant {i}", complex(ev[k])))
    return out


def ms_violations(prob: Problem, K: StateSpace, b, names=()) -> list[Violation]:
    """Members whose exact Ms with the DO (:func:`dobgen.loop.sampled.sampled_metrics`, a
    refined peak search) exceeds their bound by more than ``CHECK_TOL_DB``; the violation's
    point is the peak's frequency on the unit circle."""
    lp, out = prob.loop, []
    for i, (P, mi) in enumerate(zip(prob.variants, b.variant_ms)):
        m = sampled_metrics(P, lp.C_d, K, lp.delay)
        excess = m.ms_db - 20 * np.log10(mi)
        if m.stable and excess > CHECK_TOL_DB and np.isfinite(m.ms_hz):
            z = np.exp(2j * np.pi * m.ms_hz * lp.P_d.dt)
            out.append(Violation(names[i] if i < len(names) else f"variant {i}", z, excess))
    return out


def _around(v: Violation, prob: Problem, fs: float) -> np.ndarray:
    """Dense points around an offending eigenvalue: its frequency, over the width of its
    distance to the unit circle or of the nearest lightly damped pole, whichever is wider."""
    f0 = v.hz(1.0 / fs)
    zeta = max(abs(np.log(max(v.radius, 1e-300))) * fs / (2 * np.pi * max(f0, 1e-9)), 1e-4)
    near = [c for P in (prob.loop.P_d, *prob.variants) for c in _light_poles(P)]
    if near:
        fn, zn = min(near, key=lambda c: abs(c[0] - f0))
        if abs(fn - f0) <= 10 * max(zn, zeta) * fn:
            zeta = max(zeta, zn)
    return _pack([(f0, zeta)], fs, k=4 * PACK_POINTS + 1, width=8.0)


def _member_constraints(cp, ev: GridEval, refs, b, idx, x, scale) -> list:
    """Each member's Ms condition (as in :func:`dobgen.convex.solve.solve_once`) on its own
    grid points ``idx[k]`` only."""
    Snorm = cp.norm(socs(cp, ev.S, x, scale), 2, axis=0)
    cons = []
    for k, (D, mi) in enumerate(zip(ev.Delta, b.variant_ms)):
        vi = idx[k]
        u, Dk = refs[k][vi], D[vi]
        c0 = np.conj(u) * (1 + (1 - ev.S.a[vi]) * Dk)
        c1 = -(np.conj(u) * Dk)[:, None] * ev.S.M[vi] * scale[None, :]
        cons.append(Snorm[vi] <= mi * (c1.real @ x + c0.real))
    return cons


def _solve_members(prob: Problem, cs, bt, ev: GridEval, refs, solver: str, idx):
    """One convex solve with per-member point sets: (theta or None, status)."""
    import cvxpy as cp

    scale = 1.0 / np.maximum(np.sqrt(np.mean(np.abs(ev.S.M) ** 2, axis=0)), 1e-300)
    x = cp.Variable(prob.basis.size)
    cons = _magnitude_constraints(cp, prob, cs, replace(bt, variant_ms=()), ev, refs, None, x,
                                  scale)  # fmt: skip
    cons += _member_constraints(cp, ev, refs, bt, idx, x, scale)
    ep = (prob.pes.R * scale[None, :]) @ x + prob.pes.r
    en = (prob.noise.R * scale[None, :]) @ x + prob.noise.r
    var = _variance_constraints(cp, prob, bt, x, scale, ep, en)
    if var is None:
        return None, "infeasible"
    pr = cp.Problem(cp.Minimize(prob.objective.expr(cp, prob, cs, x, scale, ep, en)), cons + var)
    if solver == "CLARABEL":
        try:
            cpt = central_point(pr, x)
        except ValueError:
            cpt = None
        if cpt is not None and cpt.converged:
            return cpt.x * scale, "optimal"
    try:
        pr.solve(solver=solver)
    except cp.error.SolverError as e:
        return None, f"solver error: {e}"
    if pr.status not in ("optimal", "optimal_inaccurate") or x.value is None:
        return None, pr.status
    return x.value * scale, pr.status


def _solve_on(prob: Problem, cs, b, solver: str, w, wd, own: list) -> Solution:
    """The refinement loop of :func:`dobgen.convex.solve.solve` on the grids ``w`` (solve) and
    ``wd`` (check); member k's condition on every ``VARIANT_STRIDE``-th nominal grid point and
    on its own points ``own[k]`` (rad/s), plus the check grid's points where it is violated."""
    bt = b.tightened(cs.margin_db)
    base = frequency_grid(prob.loop.P_d, cs.grid_points)[::VARIANT_STRIDE]
    own = [np.union1d(base, o) for o in own]
    evd = GridEval(prob, wd)
    theta, status, rounds = None, "not run", 0
    for _ in range(REFINE_ROUNDS + 1):
        rounds += 1
        w = np.union1d(w, np.concatenate(own))
        ev = GridEval(prob, w)
        idx = [np.nonzero(np.isin(w, o))[0] for o in own]
        th, status = _solve_members(prob, cs, bt, ev, variant_refs(ev, theta), solver, idx)
        if th is None:
            break
        theta = th
        viol = _violations(prob, b, theta, evd)
        tol = CHECK_TOL_DB - cs.margin_db / 2
        bad = np.zeros(len(wd), bool)
        for key, v in viol.items():
            if key.startswith("variant"):
                k = int(key[len("variant") :])
                own[k] = np.union1d(own[k], wd[v > tol])
            else:
                bad |= v > tol
        if not any(np.max(v) > tol for v in viol.values()):
            break
        w = np.union1d(w, wd[bad])
    if theta is None:
        nan = float("nan")
        return Solution(None, status, 0.0, 0.0, nan, nan, nan, len(w), rounds, {})
    res = {k: float(np.max(v)) for k, v in _violations(prob, b, theta, evd).items()}
    obj = prob.objective.normalized(prob, theta)
    pes, noi = prob.pes.value(theta), prob.noise.value(theta)
    return Solution(theta, status, 0.0, 0.0, obj, pes, noi, len(w), rounds, res)


def robust_solve(
    prob: Problem, cs, b, solver: str, names=(), sol: Solution | None = None
) -> tuple[Solution, dict]:
    """:func:`dobgen.convex.solve.solve` (or its solution ``sol``), then the exact check of the
    DO's and every member's stability and of each member's Ms, with grid refinement until it
    passes.

    Returns the solution and a record (rounds, points added, the violations of each round).

    Raises
    ------
    DesignError
        The exact check still fails after ``ROBUST_ROUNDS`` re-solves, or a re-solve is
        infeasible: the message names the member (or the DO), its eigenvalue and the condition.
    """
    sol = solve(prob, cs, b, solver) if sol is None else sol
    record = {"rounds": 0, "added_points": 0, "violations": []}
    if sol.theta is None or not (prob.variants or cs.do_stability == "enforce"):
        return sol, record
    G, dt = prob.loop.G, prob.loop.P_d.dt
    fs = 1.0 / dt
    zs, per = _centres(prob)
    own = [_pack(zs + c, fs) for c in per]  # each member: its own modes, the nominal's zeros
    w = frequency_grid(prob.loop.P_d, cs.grid_points)
    wd = member_grid(prob, 10 * cs.grid_points)
    for rnd in range(ROBUST_ROUNDS + 1):
        K = do_from_q(prob.basis.q(sol.theta), G)
        bad = exact_violations(prob, K, names)
        if cs.do_stability != "enforce":
            bad = [v for v in bad if v.who != "the DO"]  # "verify": the synthesis says it
        if not bad:  # every loop stable: the members' Ms between grid points
            bad = ms_violations(prob, K, b, names)
        record["violations"].append([v.describe(dt) for v in bad])
        if not bad:
            return sol, record
        if rnd == ROBUST_ROUNDS:
            break
        for v in bad:
            add = _around(v, prob, fs)
            wd = np.union1d(wd, add)
            record["added_points"] += len(add)
            if v.who == "the DO":
                w = np.union1d(w, add)
            else:
                k = list(names).index(v.who) if v.who in names else int(v.who.split()[-1])
                own[k] = np.union1d(own[k], add)
        record["rounds"] = rnd + 1
        new = _solve_on(prob, cs, b, solver, w, wd, own)
        if new.theta is None:
            raise DesignError(
                f"the convex DO problem is {new.status} once the grid holds the points where "
                f"{bad[0].describe(dt)}: the bounds (per-member Ms within "
                f"{cs.variant_ms_delta_db} dB of its own, Ms, noise cap) cannot hold there"
            )
        sol = new
    worst = max(bad, key=lambda v: v.radius)
    raise DesignError(
        f"the conditions between grid points could not be established after {ROBUST_ROUNDS} "
        f"refinements ({len(bad)} failing): {worst.describe(dt)}"
    )
