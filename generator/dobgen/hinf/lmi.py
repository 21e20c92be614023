"""H-infinity synthesis of the DO by LMIs (Theorem 1, corrected) and controller reconstruction.

Change of variables (Scherer, Gahinet & Chilali 1997).  With the closed-loop
Lyapunov matrix P = [[Y, N], [N', *]], P^-1 = [[X, M], [M', *]], M N' = I - X Y:

    Ah = N A_K M' + N B_K C2 X + Y B2 C_K M' + Y (A + B2 D_K C2) X
    Bh = N B_K + Y B2 D_K,   Ch = C_K M' + D_K C2 X,   Dh = D_K

and ||T_zw||_inf < g holds iff (continuous time), with the shorthands

    Ax = A X + B2 Ch        Ay = Y A + Bh C2        A0 = A + B2 Dh C2
    Bx = B1 + B2 Dh D21     By = Y B1 + Bh D21      D0 = D11 + D12 Dh D21
    Cx = C1 X + D12 Ch      Cy = C1 + D12 Dh C2

    [ Ax + Ax'   Ah' + A0   Bx     Cx'  ]
    [ *          Ay + Ay'   By     Cy'  ]  < 0
    [ *          *          -g I   D0'  ]
    [ *          *          *      -g I ]

with [[X, I], [I, Y]] > 0.  The paper's printed (1,1) and (1,4) blocks carry
typos (B2 L + L' B2', X C1' + L' D12'), and with -I / -g I on the diagonal
its bound is sqrt(g); here g multiplies both identities, so g is the norm bound.

Discrete time (bounded-real lemma, same variables and shorthands):

    [ X   I   Ax   A0   Bx    0   ]
    [ *   Y   Ah   Ay   By    0   ]
    [ *   *   X    I    0     Cx' ]  > 0
    [ *   *   *    Y    0     Cy' ]
    [ *   *   *    *    g I   D0' ]
    [ *   *   *    *    *     g I ]
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from dobgen.balance import well_conditioned
from dobgen.canonical import near_boundary, round_up
from dobgen.errors import DesignError
from dobgen.hinf import determinism
from dobgen.hinf.conditioning import scale_plant
from dobgen.hinf.genplant import GeneralizedPlant, bilinear_plant, close_loop, minimal_plant
from dobgen.hinf.reconstruct import (
    LmiSolution,
    reconstruct,
    reconstruct_conditioned,
    unscale_controller,
)
from dobgen.lti import StateSpace, c2d_bilinear, hinf_norm

__all__ = [
    "EPS",
    "FALLBACK",
    "LmiSolution",
    "SOLVER_OPTS",
    "STATUS_WORDS",
    "SolverFailure",
    "Synthesis",
    "minimal_plant",
    "reconstruct",
    "reconstruct_conditioned",
    "solve_lmi",
    "synthesize",
    "unscale_controller",
]

EPS = 1e-7  # strictness margin of the LMIs, in the scaled problem
FALLBACK = {"CLARABEL": "SCS"}  # tried when the first solver fails numerically
SOLVER_OPTS = {
    "SCS": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 200000},
    # the gamma optimum needs ~7 digits (stage 2 relaxes it by 2 %): a duality gap of
    # 1e-7 ends Clarabel's slow crawl at the degenerate optimum (I - X Y singular)
    "CLARABEL": {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7},
}
STAGE1_COND_MAX = 1e8  # the stage-1 DO is shown when cond(I - X Y) is at most this
ACCEPT_RESIDUAL = 1e-4  # a returned point with constraints met to this is "optimal"
# the stage-1 optimum's relative accuracy: a degenerate SDP optimum (on hdd.toml, continuous, an
# infimum of 1 that is not attained) where the solver stops on its path, measured 1.6e-4
# relative apart between two BLAS kernels (1.002876 vs 1.003041: gamma_opt 1.003 vs 1.004, stage-2
# bound 1.023 vs 1.024); a 4-digit rounding within this of a boundary is named
GAMMA_ACCURACY = 2e-4
OPTIMUM_NOTE = (
    " [gamma_opt lies within the solver's accuracy of a boundary of its 4-digit rounding: "
    "another machine may print the neighbouring last digit]"
)
BOUND_NOTE = (
    " [(1 + delta) gamma_opt lies within the solver's accuracy of a boundary of its 4-digit "
    "rounding: another machine may take the neighbouring bound, and so a slightly different DO]"
)
STATUS_WORDS = {
    "optimal": "optimal",
    "optimal_inaccurate": "inaccurate (solver: solution may be inaccurate)",
}


@dataclass(frozen=True, eq=False)
class Synthesis:
    """Result of the two-stage synthesis."""

    K: StateSpace  # the DO: y -> u_DO (the one used downstream)
    gamma: float  # LMI bound of the returned controller
    gamma_opt: float  # stage-1 optimum
    K_opt: StateSpace | None  # stage-1 controller (may be ill-conditioned)
    regularized: bool
    solver: str
    status: str
    solve_time_s: float
    min_eig_X: float
    min_eig_Y: float
    min_eig_XIY: float
    scaling_w0: float
    tolerance: float
    gamma_relax: float
    xy_margin: float
    stages: tuple[dict, ...] = ()  # every LMI stage: status, gamma, residual, iterations
    conditioning: dict | None = None  # condition numbers of the reconstruction
    route: str = "direct"  # "direct" or "bilinear" (discrete problem via z = (1+s)/(1-s))

    def stage_times(self) -> tuple[float, ...]:
        return tuple(s.get("time_s", 0.0) for s in self.stages)


def _sym(M):
    return (M + M.T) / 2


def _lmi(Gs: GeneralizedPlant, X, Y, Ah, Bh, Ch, Dh, g):
    A, B1, B2, C1, C2 = Gs.A, Gs.B1, Gs.B2, Gs.C1, Gs.C2
    D11, D12, D21 = Gs.D11, Gs.D12, Gs.D21
    n = Gs.n
    nw, nz = B1.shape[1], C1.shape[0]
    I = np.eye(n)
    if not Gs.dt:
        M = cp.bmat(
            [
                [
                    A @ X + X @ A.T + B2 @ Ch + Ch.T @ B2.T,
                    Ah.T + A + B2 @ Dh @ C2,
                    B1 + B2 @ Dh @ D21,
                    (C1 @ X + D12 @ Ch).T,
                ],
                [
                    (Ah.T + A + B2 @ Dh @ C2).T,
                    A.T @ Y + Y @ A + Bh @ C2 + C2.T @ Bh.T,
                    Y @ B1 + Bh @ D21,
                    (C1 + D12 @ Dh @ C2).T,
                ],
                [
                    (B1 + B2 @ Dh @ D21).T,
                    (Y @ B1 + Bh @ D21).T,
                    -g * np.eye(nw),
                    (D11 + D12 @ Dh @ D21).T,
                ],
                [C1 @ X + D12 @ Ch, C1 + D12 @ Dh @ C2, D11 + D12 @ Dh @ D21, -g * np.eye(nz)],
            ]
        )
        return _sym(M) << -EPS * np.eye(M.shape[0])
    Zwz = np.zeros((n, nz))
    r1 = [X, I, A @ X + B2 @ Ch, A + B2 @ Dh @ C2, B1 + B2 @ Dh @ D21, Zwz]
    r2 = [I, Y, Ah, Y @ A + Bh @ C2, Y @ B1 + Bh @ D21, Zwz]
    M = cp.bmat(
        [
            r1,
            r2,
            [r1[2].T, r2[2].T, X, I, np.zeros((n, nw)), (C1 @ X + D12 @ Ch).T],
            [r1[3].T, r2[3].T, I, Y, np.zeros((n, nw)), (C1 + D12 @ Dh @ C2).T],
            [
                r1[4].T,
                r2[4].T,
                np.zeros((nw, n)),
                np.zeros((nw, n)),
                g * np.eye(nw),
                (D11 + D12 @ Dh @ D21).T,
            ],
            [
                Zwz.T,
                Zwz.T,
                C1 @ X + D12 @ Ch,
                C1 + D12 @ Dh @ C2,
                (D11 + D12 @ Dh @ D21),
                g * np.eye(nz),
            ],
        ]
    )
    return _sym(M) >> EPS * np.eye(M.shape[0])


def _disk(Gs: GeneralizedPlant, X, Y, Ah, Bh, Ch, Dh, r: float):
    """Closed-loop poles in the disk |z| < r (discrete) / |s| < r (continuous, scaled units):
    [[-r P, A_cl P], [*, -r P]] < 0 in the transformed variables."""
    n = Gs.n
    I = np.eye(n)
    Pm = cp.bmat([[X, I], [I, Y]])
    AP = cp.bmat([[Gs.A @ X + Gs.B2 @ Ch, Gs.A + Gs.B2 @ Dh @ Gs.C2], [Ah, Y @ Gs.A + Bh @ Gs.C2]])
    M = cp.bmat([[-r * Pm, AP], [AP.T, -r * Pm]])
    return _sym(M) << -EPS * np.eye(4 * n)


def _solve(prob, X, solver: str, discrete: bool, allow_fallback: str) -> str:
    """Solve ``prob``; on a numerical failure, the fallback solver (when allowed).  Returns the
    solver that produced the point."""
    used = solver
    try:
        with warnings.catch_warnings():  # the stage's status says it, from a determined test
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            prob.solve(solver=solver, **SOLVER_OPTS.get(solver, {}))
        bad = prob.status not in ("optimal", "optimal_inaccurate") or X.value is None
    except cp.error.SolverError:
        bad = True
    if bad and prob.status not in ("infeasible", "unbounded", "infeasible_inaccurate"):
        if allow_fallback == "none" or (discrete and allow_fallback == "bilinear"):
            raise SolverFailure(f"LMI solver {solver} failed numerically (status '{prob.status}')")
        if solver in FALLBACK:
            used = FALLBACK[solver]
            try:
                prob.solve(solver=used, **SOLVER_OPTS.get(used, {}))
            except cp.error.SolverError as e:
                raise SolverFailure(f"LMI solvers {solver} and {used} failed: {e}") from None
        else:
            raise SolverFailure(
                f'LMI solver {solver} failed numerically; try synthesis.solver = "CLARABEL"'
            )
    return used


def _constraints(Gs, X, Y, Ah, Bh, Ch, Dh, g, pole_radius=None, extra=None) -> list:
    """The bounded-real LMIs of every channel, the pole disk and the caller's constraints."""
    cons = [_lmi(Gs, X, Y, Ah, Bh, Ch, Dh, g)]
    for k, ch in enumerate(Gs.extra):  # multi-objective: shared X, Y and controller variables
        cons.append(_lmi(Gs.channel(k), X, Y, Ah, Bh, Ch, Dh, ch.bound))
    if pole_radius is not None:
        cons.append(_disk(Gs, X, Y, Ah, Bh, Ch, Dh, pole_radius))
    if extra is not None:
        cons += extra(X, Y, Ah, Bh, Ch, Dh, g)
    return cons


def _centered(Gs, s2, gamma: float, xy_margin: float, pole_radius, extra, stages: list):
    """The analytic center of the stage-2 set at the bound ``gamma``
    (:func:`dobgen.hinf.determinism.center`): the well-determined point that replaces the
    solver's stage-2 answer, whose controller variables the stage-2 objective leaves free.
    Appends its record to ``stages``; returns (solution, time spent), s2 if it fails."""
    t0 = time.perf_counter()
    t_star = float(max(np.linalg.eigvalsh(s2.X)[-1], np.linalg.eigvalsh(s2.Y)[-1]))
    try:
        vals, info = determinism.center(
            Gs.n,
            Gs.C2.shape[0],
            Gs.B2.shape[1],
            lambda X, Y, Ah, Bh, Ch, Dh: _constraints(
                Gs, X, Y, Ah, Bh, Ch, Dh, gamma, pole_radius, extra
            ),
            t_star,
            max(EPS, xy_margin),
        )
    except (ValueError, np.linalg.LinAlgError, cp.error.SolverError) as e:
        stages.append(
            {
                "stage": "stage 3 (analytic center)",
                "status": f"failed: {e}",
                "gamma": float("nan"),
                "max_constraint_violation": float("nan"),
                "iterations": 0,
                "time_s": time.perf_counter() - t0,
            }
        )
        return s2, time.perf_counter() - t0
    dt = time.perf_counter() - t0
    stage = (
        f"stage 3 (analytic center of the stage-2 set: gamma <= {gamma:g}, "
        f"X, Y <= {info['t_bound']:g} I)"
    )
    sol = LmiSolution(*vals, gamma, "optimal", dt, 0.0, info["newton_steps"], stage)
    stages.append(dict(sol.record(), time_s=dt, **info))
    return sol, dt


def solve_lmi(
    Gs: GeneralizedPlant,
    solver: str = "CLARABEL",
    gamma_max: float | None = None,
    xy_margin: float = 0.0,
    pole_radius: float | None = None,
    extra=None,
    allow_fallback: str = "bilinear",
) -> LmiSolution:
    """Solve the LMIs on a (scaled) generalized plant.

    ``gamma_max`` None: minimize g (stage 1).  Otherwise (stage 2) g <= gamma_max,
    [[X, I], [I, Y]] >= xy_margin I, and minimize t with X <= t I, Y <= t I.
    The margin keeps I - X Y away from singular, which is what sends the
    near-optimal controller's poles to infinity; the bound keeps X, Y finite.
    """
    n, ny, nu = Gs.n, Gs.C2.shape[0], Gs.B2.shape[1]
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((n, n), symmetric=True)
    Ah = cp.Variable((n, n))
    Bh = cp.Variable((n, ny))
    Ch = cp.Variable((nu, n))
    Dh = cp.Variable((nu, ny))
    g = cp.Variable()
    I = np.eye(n)
    cons = _constraints(Gs, X, Y, Ah, Bh, Ch, Dh, g, pole_radius, extra)
    cons.append(cp.bmat([[X, I], [I, Y]]) >> max(EPS, xy_margin) * np.eye(2 * n))
    if gamma_max is None:
        obj = cp.Minimize(g)
    else:
        t = cp.Variable()
        cons += [g <= gamma_max, X << t * I, Y << t * I]
        obj = cp.Minimize(t)
    prob = cp.Problem(obj, cons)
    t0 = time.perf_counter()
    used = _solve(prob, X, solver, bool(Gs.dt), allow_fallback)
    dt = time.perf_counter() - t0
    if prob.status not in ("optimal", "optimal_inaccurate") or X.value is None:
        raise DesignError(
            f"LMI synthesis infeasible or unsolved: solver {used} returned status '{prob.status}'"
        )
    resid = max([0.0] + [float(np.max(c.violation())) for c in cons])
    status = _status_word(prob.status, resid)
    if used != solver:
        status += f" ({solver} failed numerically; solved by {used})"
    iters = int(getattr(prob.solver_stats, "num_iters", 0) or 0)
    stage = (
        "stage 1 (minimize gamma)"
        if gamma_max is None
        else "stage 2 (regularize: gamma <= (1 + delta) gamma_opt, bounded X, Y)"
    )
    v = (X.value, Y.value, Ah.value, Bh.value, Ch.value, Dh.value)
    return LmiSolution(*v, float(g.value), status, dt, resid, iters, stage)


def _status_word(raw: str, resid: float) -> str:
    """The stage's status from what its point satisfies: "optimal" when the solver returned
    one (optimal or inaccurate) with constraints met to ``ACCEPT_RESIDUAL`` (what stage 2
    accepts), else the solver's word.  At the stage-1 infimum Clarabel's stopping test passed
    on one kernel and not on another (hdd_peak: violation 0 / 1.1e-5, gamma 1.076 on both to
    the 4 digits used; stage 2's point is replaced by the analytic center)."""
    if raw in ("optimal", "optimal_inaccurate") and resid <= ACCEPT_RESIDUAL:
        return "optimal"
    return STATUS_WORDS.get(raw, raw)


def _verify(G: GeneralizedPlant, K: StateSpace) -> tuple[bool, float]:
    T = close_loop(G, K)
    if not T.is_stable():
        return False, np.inf
    return True, hinf_norm(T)[0]


class SolverFailure(DesignError):
    """The LMI solver failed numerically (as opposed to reporting infeasibility)."""


def _bilinear_synthesis(G, solver, regularize, gamma_relax, xy_margin) -> Synthesis:
    """Discrete synthesis through the bilinear map: the continuous LMIs on the mapped plant
    (same H-inf norm, same stability), the controller mapped back exactly.

    The continuous LMI has half the size of the discrete one (2n + 2 against 4n + 2 rows)
    and its scaled problem is well conditioned even with slow stable poles (|z| -> 1 maps to
    s -> 0, and the time scaling of :func:`scale_plant` brings them to unit size)."""
    Gc, D22 = bilinear_plant(G)

    def back(K0: StateSpace) -> StateSpace:
        # u = K0 (y - D22 u)  =>  u = (I + K0 D22)^-1 K0 y, realized with the feedback through D22
        E = np.linalg.inv(np.eye(K0.D.shape[0]) + K0.D @ D22)
        A = K0.A - K0.B @ D22 @ E @ K0.C
        B = K0.B @ (np.eye(D22.shape[0]) - D22 @ E @ K0.D)
        Kc = StateSpace(A, B, E @ K0.C, E @ K0.D)
        return c2d_bilinear(Kc, G.dt)

    return _two_stage(
        G, Gc, back, solver, regularize, gamma_relax, xy_margin, None, None, "bilinear"
    )


def synthesize(
    G: GeneralizedPlant,
    solver: str = "CLARABEL",
    regularize: bool = True,
    gamma_relax: float = 0.02,
    xy_margin: float = 0.03,
    pole_radius: float | None = None,
    extra=None,
) -> Synthesis:
    """Two-stage synthesis: minimize gamma, then (default) regularize within (1+delta) gamma_opt.

    A discrete problem without pole disk or extra constraints is solved through the bilinear
    map (exact: same norm, same stability; faster and better conditioned); otherwise the
    discrete LMIs are solved directly.  ``pole_radius`` (discrete only) confines the
    closed-loop poles to |z| < r in both stages.
    """
    if pole_radius is not None:
        if not G.dt:
            raise DesignError("synthesis.pole_radius applies to discrete designs only")
        fixed = max((abs(z) for z in G.fixed_modes), default=0.0)
        if pole_radius <= fixed:
            raise DesignError(
                f"synthesis.pole_radius {pole_radius:g} is infeasible: the weight's pole |z| = "
                f"{fixed:.6f} is a "
                "fixed mode of the generalized plant (unobservable from y), so no DO can move it "
                "inside the disk"
            )
    if G.dt and pole_radius is None and extra is None:
        return _bilinear_synthesis(G, solver, regularize, gamma_relax, xy_margin)
    return _two_stage(
        G, G, lambda K: K, solver, regularize, gamma_relax, xy_margin, pole_radius, extra, "direct"
    )


def s2_bound(gamma1: float, gamma_relax: float) -> float:
    """The stage-2 bound (1 + gamma_relax) gamma_opt rounded up to 4 significant digits: the
    stage-1 optimum is a degenerate SDP optimum the solver fixes to ~1e-5 only (it differed by
    1e-5 between two BLAS kernels), and its last digits must not enter the design."""
    return round_up((1 + gamma_relax) * gamma1)


def _stage2(Gs, solver, gamma1, gamma_relax, xy_margin, pole_radius, extra, stages):
    """Stage 2 with [[X, I], [I, Y]] >= margin I, the margin relaxed while the problem cannot give
    it; appends every attempt to ``stages``.  Returns (solution or None, margin, time spent)."""
    spent = 0.0
    margin = xy_margin
    for attempt in range(4):
        t0 = time.perf_counter()
        try:
            s2 = solve_lmi(
                Gs,
                solver,
                gamma_max=s2_bound(gamma1, gamma_relax),
                xy_margin=margin,
                pole_radius=pole_radius,
                extra=extra,
                allow_fallback="none",
            )
        except DesignError as e:
            stages.append(
                {
                    "stage": f"stage 2 attempt with xy_margin {margin:g}",
                    "status": f"failed: {e}",
                    "gamma": float("nan"),
                    "max_constraint_violation": float("nan"),
                    "iterations": 0,
                    "time_s": time.perf_counter() - t0,
                }
            )
            spent += time.perf_counter() - t0
            s2 = None
        else:
            spent += s2.solve_time_s
            stages.append(dict(s2.record(), time_s=s2.solve_time_s, xy_margin=margin))
            if s2.residual <= ACCEPT_RESIDUAL:
                break
            stages[-1]["status"] += " (rejected: constraint violation above 1e-4)"
            s2 = None
        margin = margin / 10 if attempt < 2 else 0.0
    return s2, margin, spent


def _unstable_reconstruction(G, Kf, cond: dict) -> DesignError:
    rho = (
        np.max(np.abs(close_loop(G, Kf).poles()))
        if G.dt
        else np.max(close_loop(G, Kf).poles().real)
    )
    what = (
        f"closed-loop spectral radius {rho:.6f}"
        if G.dt
        else f"closed-loop spectral abscissa {rho:.3g} rad/s"
    )
    return DesignError(
        "the reconstructed DO does not stabilize the generalized plant "
        f"({what}; reconstruction: cond(I - X Y) = {cond['cond_I_minus_XY']:.3g}, "
        f"cond X = {cond['cond_X']:.3g}, cond Y = {cond['cond_Y']:.3g}); "
        "the LMI solution is numerically unreliable"
    )


def _stage1_reference(G, Gs, s1, sc, back):
    """The stage-1 optimum's DO, shown for reference, or None: near the optimum I - X Y may be
    singular, so it is shown only when well determined (hdd_frd: cond 2.4e9, its figures moved
    in the 4th digit between BLAS kernels) and stabilizing."""
    try:
        K1raw, c1 = reconstruct_conditioned(Gs, s1)
        if c1["cond_I_minus_XY"] > STAGE1_COND_MAX:
            return None
        K1 = well_conditioned(back(unscale_controller(K1raw, sc)))[0]
        return K1 if _verify(G, K1)[0] else None
    except (DesignError, np.linalg.LinAlgError, ValueError):
        return None


def _two_stage(
    G, Gw, back, solver, regularize, gamma_relax, xy_margin, pole_radius, extra, route
) -> Synthesis:
    """Both LMI stages on ``Gw`` (G itself, or its bilinear image), controllers mapped to G by
    ``back``."""
    n_full = Gw.n
    Gw = minimal_plant(Gw)
    Gs, sc = scale_plant(Gw)
    fb = "scs"
    s1 = solve_lmi(Gs, solver, pole_radius=pole_radius, extra=extra, allow_fallback=fb)
    stages = [dict(s1.record(), time_s=s1.solve_time_s)]
    stages[0]["optimum_near_rounding_boundary"] = near_boundary(s1.gamma, GAMMA_ACCURACY)
    if stages[0]["optimum_near_rounding_boundary"]:
        stages[0]["stage"] += OPTIMUM_NOTE
    K1 = _stage1_reference(G, Gs, s1, sc, back)
    final, total = s1, s1.solve_time_s
    if regularize:
        # stage 2 asks [[X, I], [I, Y]] >= margin I; a margin the problem cannot give (the solver
        # fails or returns a point that violates its constraints) is relaxed, never silently kept
        s2, margin, spent = _stage2(
            Gs, solver, s1.gamma, gamma_relax, xy_margin, pole_radius, extra, stages
        )
        total += spent
        if s2 is not None:
            final, spent = _centered(
                Gs, s2, s2_bound(s1.gamma, gamma_relax), margin, pole_radius, extra, stages
            )
            # the bound is a rounded figure: say when the solver's accuracy straddles a boundary
            near = near_boundary((1 + gamma_relax) * s1.gamma, GAMMA_ACCURACY)
            stages[-1]["bound_near_rounding_boundary"] = near
            if near:
                stages[-1]["stage"] += BOUND_NOTE
            total += spent
            xy_margin = margin
        else:
            regularize = False  # the stage-1 solution is returned, and the certificate says so
    Kraw, cond = reconstruct_conditioned(Gs, final)
    Kf, real = well_conditioned(back(unscale_controller(Kraw, sc)))
    cond.update(real)
    cond.update({"plant_states": n_full, "plant_states_in_lmi": Gw.n})
    ok, _ = _verify(G, Kf)
    if not ok:
        raise _unstable_reconstruction(G, Kf, cond)
    n = Gs.n
    XIY = np.block([[final.X, np.eye(n)], [np.eye(n), final.Y]])
    kept = [
        st
        for st in stages
        if not st["stage"].startswith("stage 2 attempt") and "rejected" not in st["status"]
    ]
    worst = (
        "optimal"
        if all(st["status"] == "optimal" for st in kept)
        else "; ".join(f"{st['stage'].split(' (')[0]}: {st['status']}" for st in kept)
    )
    via = " (discrete problem solved through the bilinear map)" if route == "bilinear" else ""
    return Synthesis(
        K=Kf,
        gamma=final.gamma,
        gamma_opt=round_up(s1.gamma),  # the infimum to the digits the solver fixes
        K_opt=K1,
        regularized=regularize,
        solver=solver,
        status=worst + via,
        solve_time_s=total,
        min_eig_X=float(np.linalg.eigvalsh(final.X).min()),
        min_eig_Y=float(np.linalg.eigvalsh(final.Y).min()),
        min_eig_XIY=float(np.linalg.eigvalsh((XIY + XIY.T) / 2).min()),
        scaling_w0=sc.w0,
        tolerance=EPS,
        gamma_relax=gamma_relax,
        xy_margin=xy_margin,
        stages=tuple(stages),
        conditioning=cond,
        route=route,
    )
