"""Solving the convex DO problem: cvxpy with grid refinement, and the diagnosis of infeasibility.

The problem is solved with cvxpy (Clarabel by default), scaled so that every coefficient
acts O(1) on the sensitivity; with Clarabel, the point returned is the central-path point of
:mod:`dobgen.convex.central` (a well-determined function of the problem data, within a
relative duality gap of 1e-6 of the optimum; its Newton steps are the iterations reported),
else the solver's own optimum; between grid points the bounds are re-checked on a 10x
denser grid and violated frequencies are added (a cutting-plane refinement), and the
per-member Ms conditions are re-linearized when one of them is nearly active.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from dobgen.convex.central import central_point
from dobgen.convex.maps import FreqMap, db, freq_map, frequency_grid, socs
from dobgen.convex.problem import CHECK_TOL_DB, Bounds, Problem, delta_on
from dobgen.convex.youla import YM, N, U, V, Y
from dobgen.lti import freqresp, siso

__all__ = [
    "REFINE_ROUNDS",
    "VARIANT_ACTIVE_DB",
    "VARIANT_ROUNDS",
    "VARIANT_STRIDE",
    "GridEval",
    "Solution",
    "diagnose_infeasible",
    "solve",
    "solve_once",
    "variant_refs",
]


REFINE_ROUNDS = 4  # grid refinements after the first solve


VARIANT_ROUNDS = 2  # re-linearizations of the per-variant Ms conditions ...


VARIANT_ACTIVE_DB = 0.1  # ... when one is within this of its bound at the solution


VARIANT_STRIDE = 3  # per-member conditions on every 3rd solve-grid point (+ every violated point)


@dataclass(frozen=True, eq=False)
class Solution:
    theta: np.ndarray
    status: str
    solve_time_s: float
    setup_time_s: float
    objective: float
    pes: float
    noise: float
    grid_points: int
    rounds: int
    residuals: dict


class GridEval:
    """Frequency data of the problem on one grid (shared by the solve and the checks)."""

    def __init__(self, prob: Problem, w: np.ndarray):
        self.w = w
        lp, bs = prob.loop, prob.basis
        Bw = bs.freq(w)
        F = freqresp(lp.sys, w)  # every map of the loop at once

        def fm(i, j):
            return FreqMap(F[:, i, j], (F[:, i, V] * F[:, YM, j])[:, None] * Bw)

        self.S = fm(YM, N)
        tyn = fm(Y, N)
        self.T = FreqMap(-tyn.a, -tyn.M)  # T = 1 - S = -T_yn
        self.U = fm(U, N)
        self.R = FreqMap(np.ones(len(w), complex), F[:, YM, V][:, None] * Bw)  # S / S_0 = 1 + G Q
        Pw = siso(lp.P_d, w)
        self.Delta = [siso(P, w) / Pw - 1 for P in prob.variants]


def _magnitude_constraints(cp, prob: Problem, cs, b: Bounds, ev: GridEval, refs, vidx, x, scale):
    """The frequency-domain bounds on the grid of ``ev`` (second-order cones)."""
    w = ev.w
    cons = []
    Snorm = cp.norm(socs(cp, ev.S, x, scale), 2, axis=0)
    delta = delta_on(prob, b, w)
    if np.any(delta > 0):
        Tnorm = cp.norm(socs(cp, ev.T, x, scale), 2, axis=0)
        cons.append(Snorm + b.ms * cp.multiply(delta, Tnorm) <= b.ms)
    else:
        cons.append(Snorm <= b.ms)
    if b.mt is not None:
        cons.append(cp.norm(socs(cp, ev.T, x, scale), 2, axis=0) <= b.mt)
    if b.effort is not None:
        sc = 1.0 / prob.base.effort
        cons.append(
            cp.norm(socs(cp, FreqMap(ev.U.a * sc, ev.U.M * sc), x, scale), 2, axis=0)
            <= b.effort * sc
        )
    for wr, r in b.rejection:
        fr = freq_map(prob.loop, prob.basis, YM, N, np.array([wr]))
        s0 = abs(fr.a[0])
        cons.append(cp.norm(socs(cp, FreqMap(fr.a / s0, fr.M / s0), x, scale), 2, axis=0) <= r)
    vi = np.arange(len(w)) if vidx is None else vidx  # grid points of the per-member conditions
    Sv = Snorm[vi] if vidx is not None else Snorm
    for k, (D, mi) in enumerate(zip(ev.Delta, b.variant_ms)):
        # |S| <= M_i Re(conj(u) (1 + (1 - S) Delta)),  u = phase of the same at the reference
        u, Dk = refs[k][vi], D[vi]
        c0 = np.conj(u) * (1 + (1 - ev.S.a[vi]) * Dk)
        c1 = -(np.conj(u) * Dk)[:, None] * ev.S.M[vi] * scale[None, :]
        cons.append(Sv <= mi * (c1.real @ x + c0.real))
    if cs.do_stability == "enforce":
        cons.append((ev.R.M * scale[None, :]).real @ x + 1.0 >= 0.02)
    return cons


def _variance_constraints(cp, prob: Problem, b: Bounds, x, scale, ep, en):
    """The variance caps (normalized by the loop without the DO); None: a cap is infeasible."""
    pes, noi = prob.pes, prob.noise
    cons = []
    for cap_v, m, e in ((b.noise, noi, en), (b.pes, pes, ep)):
        if cap_v is not None:
            cap = cap_v - m.rest
            if cap <= 0:
                return None
            cons.append(cp.norm(e / np.sqrt(m.base)) <= np.sqrt(cap / m.base))
    if b.effort_var is not None:
        uv = prob.u_var
        cap = b.effort_var - uv.rest
        if cap <= 0:
            return None
        cons.append(
            cp.norm(((uv.R * scale[None, :]) @ x + uv.r) / np.sqrt(uv.base))
            <= np.sqrt(cap / uv.base)
        )
    if b.dset_var is not None:
        cons.append(prob.dset.expr(cp, x, scale) / prob.dset.base <= b.dset_var / prob.dset.base)
    if b.nrpe_var is not None:
        nm = prob.dset.nrpe
        cons.append(
            cp.sum_squares((nm.R * scale[None, :]) @ x + nm.r) / nm.base <= b.nrpe_var / nm.base
        )
    if b.rro_pp is not None:
        d = prob.dset
        e = (d.rro_E * scale[None, :]) @ x + d.rro_e0
        cons.append((cp.max(e) - cp.min(e)) / b.rro_pp <= 1.0)
    return cons


def solve_once(
    prob: Problem, cs, b: Bounds, ev: GridEval, refs, solver: str, vidx: np.ndarray | None = None
):
    """One convex solve on the grid of ``ev``: (theta or None, status, setup s, solve s,
    iterations)."""
    import cvxpy as cp

    t0 = time.perf_counter()
    # scaling: theta = scale * x, each column acts with unit RMS on the sensitivity
    scale = 1.0 / np.maximum(np.sqrt(np.mean(np.abs(ev.S.M) ** 2, axis=0)), 1e-300)
    x = cp.Variable(prob.basis.size)
    cons = _magnitude_constraints(cp, prob, cs, b, ev, refs, vidx, x, scale)
    ep = (prob.pes.R * scale[None, :]) @ x + prob.pes.r
    en = (prob.noise.R * scale[None, :]) @ x + prob.noise.r
    var = _variance_constraints(cp, prob, b, x, scale, ep, en)
    if var is None:
        return None, "infeasible", time.perf_counter() - t0, 0.0, scale
    cons += var
    J = prob.objective.expr(cp, prob, cs, x, scale, ep, en)
    pr = cp.Problem(cp.Minimize(J), cons)
    t1 = time.perf_counter()
    if solver == "CLARABEL":
        try:
            cpt = central_point(pr, x)
        except ValueError:
            cpt = None
        if cpt is not None and cpt.converged:  # else: the solver's own point (not determined)
            return cpt.x * scale, "optimal", t1 - t0, time.perf_counter() - t1, cpt.newton_steps
    try:
        pr.solve(solver=solver)
    except cp.error.SolverError:
        try:
            pr.solve(solver="SCS", eps_abs=1e-7, eps_rel=1e-7, max_iters=10000)
        except cp.error.SolverError as e:
            return None, f"solver error: {e}", t1 - t0, time.perf_counter() - t1, scale
    t2 = time.perf_counter()
    it = getattr(pr.solver_stats, "num_iters", None)
    if pr.status not in ("optimal", "optimal_inaccurate") or x.value is None:
        return None, pr.status, t1 - t0, t2 - t1, it
    return x.value * scale, pr.status, t1 - t0, t2 - t1, it


def _violations(prob: Problem, b: Bounds, theta: np.ndarray, ev: GridEval) -> dict:
    """Excess (dB, positive: violated) of each frequency-domain bound on the grid of ``ev``."""
    w = ev.w
    S = np.abs(ev.S.value(theta))
    T = np.abs(ev.T.value(theta))
    out = {}
    delta = delta_on(prob, b, w)
    lhs = S + b.ms * delta * T
    out["ms"] = db(lhs / b.ms)
    if b.mt is not None:
        out["mt"] = db(T / b.mt)
    if b.effort is not None:
        out["effort"] = db(np.abs(ev.U.value(theta)) / b.effort)
    Sc = ev.S.value(theta)
    for k, (D, mi) in enumerate(zip(ev.Delta, b.variant_ms)):
        Si = np.abs(Sc / (1 + (1 - Sc) * D))
        out[f"variant{k}"] = db(Si / mi)
    return out


def variant_refs(ev: GridEval, theta):
    """Unit phases of 1 + T Delta_i at theta (None: theta = 0)."""
    S = ev.S.a if theta is None else ev.S.value(theta)
    out = []
    for D in ev.Delta:
        z = 1 + (1 - S) * D
        out.append(z / np.maximum(np.abs(z), 1e-300))
    return out


def solve(prob: Problem, cs, b: Bounds, solver: str = "CLARABEL") -> Solution:
    """The convex optimum for bounds ``b`` (tightened by ``cs.margin_db``), grid-refined."""
    bt = b.tightened(cs.margin_db)
    w = frequency_grid(prob.loop.P_d, cs.grid_points)
    wd = frequency_grid(prob.loop.P_d, 10 * cs.grid_points)
    evd = GridEval(prob, wd)
    wv = w[
        ::VARIANT_STRIDE
    ]  # the per-member conditions start on a coarser grid; the check adds points
    theta = None
    iters: list = []
    total_solve = total_setup = 0.0
    rounds = 0
    status = "not run"
    for rnd in range(REFINE_ROUNDS + 1 + (VARIANT_ROUNDS if prob.variants else 0)):
        rounds = rnd + 1
        ev = GridEval(prob, w)
        refs = variant_refs(ev, theta)
        vidx = np.nonzero(np.isin(w, wv))[0] if prob.variants else None
        th, status, ts, tv, it = solve_once(prob, cs, bt, ev, refs, solver, vidx)
        total_setup += ts
        total_solve += tv
        iters.append(it)
        if th is None:
            if theta is None:
                return Solution(
                    None,
                    status,
                    total_solve,
                    total_setup,
                    float("nan"),
                    float("nan"),
                    float("nan"),
                    len(w),
                    rounds,
                    {},
                )
            break  # a refinement made it infeasible: keep the last feasible iterate
        prev, theta = theta, th
        viol = _violations(prob, b, theta, evd)
        bad = np.zeros(len(wd), bool)
        for v in viol.values():
            bad |= v > CHECK_TOL_DB - cs.margin_db / 2
        moved = prev is None or np.max(np.abs(theta - prev)) > 1e-6 * max(
            np.max(np.abs(theta)), 1e-300
        )
        # re-linearize the per-variant conditions only when one of them (as solved) is nearly active
        Sv = ev.S.value(theta)
        active = any(
            np.max(
                db(np.abs(Sv) / (mi * np.maximum(np.real(np.conj(u) * (1 + (1 - Sv) * D)), 1e-300)))
            )
            > -VARIANT_ACTIVE_DB - cs.margin_db
            for u, D, mi in zip(refs, ev.Delta, bt.variant_ms)
        )
        if not bad.any() and (not active or not moved or rnd >= VARIANT_ROUNDS):
            break
        if bad.any():
            w = np.unique(np.concatenate([w, wd[bad]]))
            wv = np.union1d(wv, wd[bad])
    pes, noi = prob.pes.value(theta), prob.noise.value(theta)
    viol = _violations(prob, b, theta, evd)
    res = {k: float(np.max(v)) for k, v in viol.items()}
    res["pes_cap"] = (pes / b.pes - 1) if b.pes else None
    res["noise_cap"] = (noi / b.noise - 1) if b.noise else None
    res["effort_var_cap"] = (prob.u_var.value(theta) / b.effort_var - 1) if b.effort_var else None
    if b.dset_var:
        res["dset_var_cap"] = prob.dset.value(theta) / b.dset_var - 1
    if b.nrpe_var:
        res["nrpe_var_cap"] = prob.dset.nrpe.value(theta) / b.nrpe_var - 1
    if b.rro_pp:
        res["rro_pp_cap"] = float(np.ptp(prob.dset.rro_e0 + prob.dset.rro_E @ theta)) / b.rro_pp - 1
    res["solver_iterations"] = iters
    obj = prob.objective.normalized(prob, theta)
    return Solution(theta, status, total_solve, total_setup, obj, pes, noi, len(w), rounds, res)


def _feasible(prob, cs, b, solver) -> bool:
    ev = GridEval(prob, frequency_grid(prob.loop.P_d, cs.grid_points))
    return solve_once(prob, cs, b, ev, variant_refs(ev, None), solver)[0] is not None


_BOUND_NAMES = {
    "ms": "Ms bound",
    "noise": "output-noise cap",
    "pes": "PES cap",
    "mt": "Mt bound",
    "effort": "effort bound",
    "effort_var": "control-effort variance cap",
    "dset_var": "disturbance-set PES 3-sigma cap",
    "rro_pp": "runout peak-to-peak cap",
    "nrpe_var": "NRPE 3-sigma cap",
    "rejection": "rejection bounds",
    "variant_ms": "per-variant Ms bounds",
    "delta": "robust-Ms uncertainty",
}
_EMPTY = {"noise": None, "pes": None, "mt": None, "effort": None, "effort_var": None}
_EMPTY.update(
    {"dset_var": None, "rro_pp": None, "nrpe_var": None, "rejection": (), "variant_ms": ()}
)
_EMPTY["delta"] = 0.0
_SCALAR = ("ms", "noise", "pes", "mt", "effort", "effort_var", "dset_var", "rro_pp", "nrpe_var")
_POWER = ("noise", "pes", "effort_var", "dset_var", "nrpe_var")


def _smallest_allowance(prob: Problem, cs, bt: Bounds, key: str, label: str, solver: str) -> str:
    """Bisection on the allowance of one binding scalar bound (dB; power caps: 10 log10)."""
    lo, hi = 0.0, 6.0
    cur = getattr(bt, key)
    power = key in _POWER
    k = (lambda a: 10 ** (a / 10)) if power else (lambda a: 10 ** (a / 20))
    if not _feasible(prob, cs, replace(bt, **{key: cur * k(hi)}), solver):
        return f"the {label} binds: infeasible even with {hi:g} dB more"
    for _ in range(8):  # to 6 / 256 dB
        mid = (lo + hi) / 2
        if _feasible(prob, cs, replace(bt, **{key: cur * k(mid)}), solver):
            hi = mid
        else:
            lo = mid
    if key == "dset_var":
        return (
            f"the {label} binds: the smallest feasible PES 3-sigma is "
            f"{3 * np.sqrt(cur * k(hi)):.4g} "
            f"(asked for {3 * np.sqrt(cur):.4g}, solve margin included)"
        )
    if power:
        return (
            f"the {label} binds: the smallest feasible cap is {100 * (k(hi) - 1):+.2f} % "
            "above the "
            f"one asked for"
        )
    return f"the {label} binds: the smallest feasible allowance is {hi:.3f} dB more than asked for"


def diagnose_infeasible(prob: Problem, cs, b: Bounds, solver: str = "CLARABEL") -> str:
    """Name the bound whose removal makes the problem feasible, and the smallest feasible
    allowance for it (bisection).  Each trial is a convex feasibility solve."""
    bt = b.tightened(cs.margin_db)
    for key, label in _BOUND_NAMES.items():
        if key == "ms":
            trial = replace(bt, ms=bt.ms * 10)
        elif key == "delta":
            if bt.delta == 0.0 and bt.delta_hf is None:
                continue
            trial = replace(bt, delta=0.0, delta_hf=None)
        elif getattr(bt, key) in (None, (), 0.0):
            continue
        else:
            trial = replace(bt, **{key: _EMPTY[key]})
        if not _feasible(prob, cs, trial, solver):
            continue
        if key in _SCALAR:
            return _smallest_allowance(prob, cs, bt, key, label, solver)
        return f"the {label} bind: the problem is feasible without them"
    return "no single bound explains it: several bounds conflict"
