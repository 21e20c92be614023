"""The convex DO synthesis: solve, realize, reduce and certify the DO for the loop that runs."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dobgen.convex.maps import db, frequency_grid
from dobgen.convex.problem import Baseline, Bounds, bounds_from_spec, build_problem
from dobgen.convex.realize import certify_do, reduce_order
from dobgen.convex.robust import robust_solve
from dobgen.convex.solve import diagnose_infeasible, solve
from dobgen.convex.youla import YoulaLoop, do_from_q
from dobgen.errors import DesignError
from dobgen.loop.running import Loop
from dobgen.lti import StateSpace

__all__ = ["ConvexResult", "bounds_dict", "synthesize_convex"]


@dataclass(frozen=True, eq=False)
class ConvexResult:
    """Everything the convex synthesis did, for the report and design.json."""

    basis: str
    n_params: int
    bounds: dict  # the bounds asked for, in dB / variances
    baseline: dict
    solver: str
    status: str
    solve_time_s: float  # cvxpy + solver, all rounds (not in files: wall time)
    setup_time_s: float
    rounds: int
    grid_points: int
    residuals: dict
    optimum: dict  # full-order optimum: PES, noise (affine maps, exact H2)
    Q: StateSpace
    K_full: StateSpace
    reduction: tuple[dict, ...]  # one row per order tried
    order: int
    certificate: dict
    synthesis_time_s: float = 0.0  # problem build + solve (wall; not in files)
    objective: dict = field(
        default_factory=dict
    )  # which objective, its value without / at the optimum

    def as_dict(self) -> dict:
        return {
            "objective": self.objective,
            "basis": self.basis,
            "n_params": self.n_params,
            "bounds": self.bounds,
            "baseline": self.baseline,
            "solver": self.solver,
            "status": self.status,
            "rounds": self.rounds,
            "grid_points": self.grid_points,
            "residuals": self.residuals,
            "optimum": self.optimum,
            "full_order": self.K_full.n,
            "order": self.order,
            "reduction": list(self.reduction),
            "certificate": self.certificate,
            "Q": self.Q.to_dict(),
        }


def bounds_dict(b: Bounds, base: Baseline) -> dict:
    return {
        "ms_db": float(db(b.ms)),
        "ms_without_db": float(db(base.ms)),
        "mt_db": float(db(b.mt)) if b.mt else None,
        "noise_cap_pct": 100 * (b.noise / base.noise - 1) if b.noise else None,
        "pes_cap_pct": 100 * (b.pes / base.pes - 1) if b.pes else None,
        "effort_delta_db": float(db(b.effort / base.effort)) if b.effort else None,
        "effort_var_cap_pct": 100 * (b.effort_var / base.u_var - 1) if b.effort_var else None,
        "pes_3sigma_max": 3 * float(np.sqrt(b.dset_var)) if b.dset_var else None,
        "rro_pp_max": b.rro_pp,
        "nrpe_3sigma_max": 3 * float(np.sqrt(b.nrpe_var)) if b.nrpe_var else None,
        "pes_3sigma_without": 3 * float(np.sqrt(base.dset_var))
        if base.dset_var is not None
        else None,
        "rejection": [{"freq_hz": w / 2 / np.pi, "max_db": float(db(r))} for w, r in b.rejection],
        "uncertainty": b.delta,
        "uncertainty_hf": b.delta_hf,
        "uncertainty_corner_hz": b.delta_wc / 2 / np.pi if b.delta_hf is not None else None,
        "variant_ms_db": [float(db(m)) for m in b.variant_ms],
    }


def _infeasible(prob, cs, b: Bounds, solver: str, status: str) -> DesignError:
    """The error of an infeasible problem: the binding bound and its smallest feasible allowance."""
    why = diagnose_infeasible(prob, cs, b, solver)
    noise = f", output noise <= {100 * (b.noise / prob.base.noise - 1):+.1f} %" if b.noise else ""
    return DesignError(
        f"the convex DO problem is {status}: {why} (bounds: Ms <= {db(b.ms):.2f} dB"
        + noise
        + (f", PES <= {100 * (b.pes / prob.base.pes - 1):+.1f} %" if b.pes else "")
        + (f", PES 3-sigma <= {3 * np.sqrt(b.dset_var):.4g}" if b.dset_var else "")
        + ")"
    )


def _unstable_do(K_full: StateSpace, cs) -> DesignError:
    rho = float(np.max(np.abs(K_full.poles())))
    hint = (
        ""
        if cs.do_stability == "enforce"
        else '; set convex.do_stability = "enforce" to restrict the search to stable DOs '
        "(Re(1 + G Q) > 0)"
    )
    return DesignError(
        f"the convex optimum needs an unstable DO (pole at |z| = {rho:.6f}): it could not be "
        f"switched off while its states keep running{hint}"
    )


def _realized(prob, cs, b, sol, wd, names, time_domain):
    """(full-order DO, reduced DO, reduction rows, certificate) of a solution."""
    K_full = do_from_q(prob.basis.q(sol.theta), prob.loop.G)
    if not K_full.is_stable():
        raise _unstable_do(K_full, cs)
    K, steps, fig = reduce_order(prob, b, K_full, wd, cs.max_order, names)
    return K_full, K, steps, certify_do(prob, b, K, cs.grid_points, names, time_domain, fig)


def _objective(prob, cs, sol, cert) -> dict:
    """The objective's name, description and value (and the set's PES 3-sigma figures)."""
    obj = {
        "name": prob.objective.name,
        "description": prob.objective.describe(cs),
        "optimum_normalized": float(sol.objective),
    }
    if prob.dset is not None:
        obj.update(
            {
                "pes_3sigma_without": 3 * float(np.sqrt(prob.dset.base)),
                "pes_3sigma_optimum": 3 * float(np.sqrt(prob.dset.value(sol.theta))),
                "pes_3sigma_realized": cert["pes_3sigma"],
            }
        )
    return obj


def synthesize_convex(
    loop: Loop | YoulaLoop,
    cs,
    variants=(),
    shaping=None,
    peaks_w=(),
    solver: str = "CLARABEL",
    variant_names=(),
    time_domain: bool = True,
    dset=None,
) -> tuple[ConvexResult, StateSpace]:
    """Solve, realize, reduce and certify the convex DO for the loop that runs.

    ``variants``: discrete plants (ZOH at the loop's rate) on which Ms must hold, each within
    ``cs.variant_ms_delta_db`` of its own Ms without the DO.  ``dset``: the spec's disturbance
    set (:func:`spec_disturbance_set`) for objective "disturbance_set" and the PES 3-sigma caps.
    """
    t0 = time.perf_counter()
    prob = build_problem(loop, cs, variants, shaping, peaks_w, dset=dset)
    loop = prob.loop
    b = bounds_from_spec(prob, cs)
    sol = solve(prob, cs, b, solver)
    t_syn = time.perf_counter() - t0
    if sol.theta is None:
        raise _infeasible(prob, cs, b, solver, sol.status)
    wd = frequency_grid(loop.P_d, 10 * cs.grid_points)
    try:
        K_full, K, steps, cert = _realized(prob, cs, b, sol, wd, variant_names, time_domain)
    except DesignError:
        if not (prob.variants or cs.do_stability == "enforce"):
            raise
        cert = None
    if cert is None or (not cert["all_met"] and (prob.variants or cs.do_stability == "enforce")):
        # the conditions held on the grid only: exact check, refined grid, solved again
        sol, refined = robust_solve(prob, cs, b, solver, variant_names, sol)
        if refined["rounds"]:
            K_full, K, steps, cert = _realized(prob, cs, b, sol, wd, variant_names, time_domain)
            cert["refinement"] = refined
        elif cert is None:
            raise _unstable_do(do_from_q(prob.basis.q(sol.theta), loop.G), cs)
    Q = prob.basis.q(sol.theta)
    obj = _objective(prob, cs, sol, cert)
    return ConvexResult(
        basis=prob.basis.note,
        n_params=prob.basis.size,
        bounds=bounds_dict(b, prob.base),
        baseline={
            "pes_var": prob.base.pes,
            "noise_var": prob.base.noise,
            "ms_db": float(db(prob.base.ms)),
            "effort_peak": prob.base.effort,
            "variant_ms_db": [float(db(m)) for m in prob.base.variant_ms],
        },
        solver=solver,
        status=sol.status,
        solve_time_s=sol.solve_time_s,
        setup_time_s=sol.setup_time_s,
        rounds=sol.rounds,
        grid_points=sol.grid_points,
        residuals=sol.residuals,
        optimum={
            "pes_var": sol.pes,
            "noise_var": sol.noise,
            "pes_change_pct": 100 * (sol.pes / prob.base.pes - 1),
            "noise_change_pct": 100 * (sol.noise / prob.base.noise - 1),
        },
        Q=Q,
        K_full=K_full,
        reduction=steps,
        order=K.n,
        certificate=cert,
        synthesis_time_s=t_syn,
        objective=obj,
    ), K
