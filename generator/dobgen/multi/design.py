"""The DO design on a multi-actuator problem: data, convex solves, exact checks, refinement.

1. every case's loop with the given controllers is lifted to the PES rate and its exact
   figures computed (the reference for the Ms limits, the effort caps and the ratios);
2. the residual generator is built on the nominal case, the basis from the options; if the
   loop without the DO exceeds a stroke cap, one convex solve finds the smallest stroke
   any DO in the basis reaches (a DesignError with the binding case and that allowance if
   the cap is below it);
3. fixed-point convex solves (:mod:`convex`);
4. the DO is realized and every case's loop with it is closed and checked exactly
   (eigenvalues, Hamiltonian Ms, Lyapunov variance, RRO periodic state); where a case is
   unstable or over its Ms limit, grid points are added around the offending frequency and
   that case's gamma is tightened by the excess, and the problem is solved again; where the
   exact variance of a command exceeds its effort cap, or the exact peak bound of an
   actuator (with the RRO's periodic part) its stroke, that cap is tightened by the excess.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dobgen.errors import DesignError
from dobgen.lti import StateSpace
from dobgen.multi.basis import basis_response, benchmark_poles, orthonormal_basis
from dobgen.multi.checks import command_variance
from dobgen.multi.convex import (
    Options,
    Solution,
    column_scale,
    local_peaks,
    log,
    sensitivity,
    solve,
    stroke_floor,
)
from dobgen.multi.figures import loop_figures
from dobgen.multi.freqdata import case_data, freq_grid
from dobgen.multi.multirate import Lifted, lift_loop, lift_plant
from dobgen.multi.observer import close_do, do_block, residual_generator
from dobgen.multi.problem import Problem

__all__ = ["Design", "baseline", "design", "closed_with_do", "effort_capped", "figures_with_do"]


@dataclass
class Design:
    """A DO design: the DO (inputs [e, v_tot (n)], outputs n injections, at ts), its parts,
    the figures without and with it per case, and the solve record."""

    do: StateSpace
    theta: np.ndarray
    basis: tuple
    residual: StateSpace
    base: list
    figures: list
    gammas: np.ndarray
    solution: Solution
    rounds: int
    seconds: float
    notes: list


def baseline(p: Problem) -> tuple[list, list]:
    """(lifted loops, exact figures) of every case with the given controllers."""
    loops, figs = [], []
    for c in p.cases:
        L = lift_loop(p, c)
        f = loop_figures(L, p.rro, p.track_pitch, p.names)
        if not f.stable:
            raise DesignError(
                f"the given controllers do not stabilize case {c.name} "
                f"(spectral radius {f.radius:.6f})"
            )
        loops.append(L)
        figs.append(f)
    return loops, figs


def closed_with_do(L: Lifted, do: StateSpace) -> Lifted:
    """The lifted loop with the DO closed (inputs w and rro remain)."""
    g, o = L.sys, L.outputs
    meas = list(range(*o["pes"].indices(g.shape[0]))) + list(range(*o["v"].indices(g.shape[0])))
    inj = list(range(*L.inputs["inj"].indices(g.shape[1])))
    cl = close_do(g, do, meas, inj)
    return Lifted(cl, {"w": L.inputs["w"], "rro": L.inputs["rro"]}, L.outputs, L.noise_var)


def figures_with_do(
    p: Problem, loops, do: StateSpace, grid: bool = True, verbose: bool = False
) -> list:
    """Exact figures of every case's loop with the DO."""
    out = []
    for L, c in zip(loops, p.cases):
        out.append(loop_figures(closed_with_do(L, do), p.rro, p.track_pitch, p.names, grid))
        log(f"  {c.name}: {out[-1].three_sigma_pct:.3f} % Tp, Ms {out[-1].ms_db:.2f} dB", verbose)
    return out


def _groups(p: Problem, L: Lifted) -> dict:
    o, nf = L.outputs, p.n_fine
    rows = lambda sl: list(range(*sl.indices(L.sys.shape[0])))
    out = {"error": (rows(o["e_fine"]), 1.0 / nf)}
    for a, act in enumerate(p.actuators):
        if act.stroke_m is not None:
            out[f"stroke_{act.name}"] = (rows(o[f"y_{act.name}"]), 1.0 / nf)
        out[f"effort_{act.name}"] = ([rows(o["v"])[a]], 1.0)
    return out


def _limits(p: Problem, data0, opts: Options, tight=None) -> dict:
    """Variance caps per group; ``tight[name]``: the factor an exact check put on a cap."""
    tight = tight or {}
    out = {}
    for act in p.actuators:
        if act.stroke_m is not None:
            cap = (act.stroke_m / opts.stroke_k) ** 2
            out[f"stroke_{act.name}"] = cap * tight.get(f"stroke_{act.name}", 1.0)
    if opts.effort_factor:
        grp = {a.name: data0.groups[f"effort_{a.name}"] for a in p.actuators}
        base = {n: float(np.sum(g.wt * g.a0)) for n, g in grp.items()}
        for name in effort_capped(list(base.values()), p.names):
            out[f"effort_{name}"] = (
                opts.effort_factor * tight.get(f"effort_{name}", 1.0) * base[name]
            )
    return out


def effort_capped(v0, names) -> list:
    """The actuators whose command has an effort cap: those with a command without the DO
    (variance above 1e-20 of the largest); an actuator with no outer action has none (a
    multiple of zero would forbid the DO to use it), only its stroke limits it."""
    top = max(max(v0), 1e-300)
    return [n for n, v in zip(names, v0) if v > 1e-20 * top]


def _effort_excess(p: Problem, loops, do, v0, opts: Options) -> dict:
    """Exact ratio (worst case) of var(v_a) with the DO to the nominal one without, for every
    actuator over its effort cap (the solve's variance is a quadrature on the grid)."""
    if not opts.effort_factor:
        return {}
    v1 = np.array([command_variance(closed_with_do(L, do), p.rro) for L in loops])
    r = np.max(v1, axis=0) / np.maximum(v0, 1e-300)
    capped = effort_capped(list(v0), p.names)
    return {
        f"effort_{n}": (float(r[a]), opts.effort_factor / float(r[a]))
        for a, n in enumerate(p.names)
        if n in capped and r[a] > opts.effort_factor * (1 + 1e-6)
    }


def _stroke_excess(p: Problem, figs) -> dict:
    """Actuators whose exact peak bound (periodic part + k sigma, every case) exceeds the
    stroke, with the factor on the variance cap that would bring the noise part into the room
    the periodic part leaves (the solve caps k^2 var only, without the periodic peak)."""
    out = {}
    for act in p.actuators:
        if act.stroke_m is not None:
            f = max(figs, key=lambda f: f.act_peak_bound[act.name])
            pk, per = f.act_peak_bound[act.name], f.act_periodic.get(act.name, 0.0)
            r = pk / act.stroke_m
            if r > 1.0 + 1e-6:  # the noise part must shrink to the room the periodic part leaves
                room = max(act.stroke_m - per, 0.5 * act.stroke_m) / max(pk - per, 1e-300)
                out[f"stroke_{act.name}"] = (r, min(room, 1.0 / r) ** 2)
    return out


def _grid(p, loops, poles, opts, extra):
    allp = np.concatenate([L.sys.poles() for L in loops] + [np.asarray(poles, complex)])
    w = freq_grid(p.ts, allp, n_log=opts.n_log, per=opts.cluster)
    return np.unique(np.concatenate([w, extra]))


def _build_data(p, loops, R, w):
    groups = _groups(p, loops[0])
    return [case_data(L, R, w, p.rro, groups) for L in loops]


def _stroke_check(p, data, Phi, Phi_ms, gammas, limits, opts):
    """Before the design: if the loop without the DO exceeds a stroke cap on some case, the
    smallest common factor t on the stroke caps any DO in the basis reaches (convex solves,
    the Ms cones at the points of the design's constraint generation, the effort caps):
    every added point can only raise t, so t > 1 at any iteration proves the caps
    infeasible: a DesignError that names the binding actuator and case and gives the
    smallest allowance (a lower bound).  Otherwise the design goes on."""
    caps = {k: v for k, v in limits.items() if k.startswith("stroke_")}
    over = [
        (float(np.sum(cd.groups[k].wt * cd.groups[k].a0)) / cap, k, i)
        for i, cd in enumerate(data)
        for k, cap in caps.items()
    ]
    if not over or max(over)[0] <= 1.0:
        return
    scale = column_scale(data, Phi_ms, p.n)
    active = [set(local_peaks(np.abs(cd.s0), 40)) | set(range(0, len(Phi_ms), 40)) for cd in data]
    log(
        "the loop without the DO exceeds a stroke cap: checking that some DO meets it", opts.verbose
    )
    for _ in range(opts.max_cuts + 1):
        t, binding, status, theta = stroke_floor(
            data, Phi, Phi_ms, gammas, p.n, limits, opts, [sorted(a) for a in active], scale
        )
        if theta is None:
            raise DesignError(f"the stroke feasibility problem is {status}")
        added = 0
        for i, cd in enumerate(data):  # Ms points violated between the constrained ones
            S, re = sensitivity(cd, Phi_ms, theta)
            excess = np.where(re <= 0, np.inf, S / gammas[i] - 1.0)
            new = {int(k) for k in local_peaks(excess, 25) if excess[k] > 1e-4} - active[i]
            active[i] |= new
            added += len(new)
        log(f"  stroke floor: factor {t:.4g} on the caps, {added} Ms points added", opts.verbose)
        if t > 1.0 or not added:  # more points can only raise t
            break
    if t <= 1.0:
        return
    name, i = binding
    act = next(a for a in p.actuators if f"stroke_{a.name}" == name)
    need = act.stroke_m * np.sqrt(t)
    raise DesignError(
        f"the stroke of {act.name} ({act.stroke_m * 1e9:.3g} nm) cannot be met on case "
        f"{p.cases[i].name}: no DO in the basis brings its {opts.stroke_k:g}-sigma bound below "
        f"{need * 1e9:.3g} nm with the Ms limits (own + {opts.ms_margin_db:g} dB, on the "
        f"design grid) and the effort caps held (solver: {status}); the smallest "
        f"feasible stroke allowance is at least {need * 1e9:.3g} nm (without the DO: "
        f"{act.stroke_m * np.sqrt(max(o[0] for o in over if o[1] == name)) * 1e9:.3g} nm)"
    )


def _generate(p, data, Phi, Phi_ms, gammas, norm, limits, opts):
    """Fixed-point iterations on s with constraint generation on the Ms grid: each solve
    constrains the active points; the violated local maxima of |S_i| (or points where
    Re(1 - Delta q) <= 0) over the whole grid join the active set."""
    scale = column_scale(data, Phi_ms, p.n)
    active = [set(local_peaks(np.abs(cd.s0), 40)) | set(range(0, len(Phi_ms), 40)) for cd in data]
    theta_prev, sol = None, None
    for it in range(opts.fixed_point + opts.max_cuts):
        sol = solve(
            data,
            Phi,
            Phi_ms,
            gammas,
            p.n,
            norm,
            limits,
            opts,
            theta_prev,
            [sorted(a) for a in active],
            scale,
        )
        if sol.status not in ("optimal", "optimal_inaccurate"):
            raise DesignError(
                f"the DO problem is {sol.status} (Ms limits +{opts.ms_margin_db}"
                f" dB, stroke k={opts.stroke_k}, effort x{opts.effort_factor})"
            )
        added = 0
        for i, cd in enumerate(data):
            S, re = sensitivity(cd, Phi_ms, sol.theta)
            excess = np.where(re <= 0, np.inf, S / gammas[i] - 1.0)
            cand = [int(k) for k in local_peaks(excess, 25) if excess[k] > 1e-4]
            new = set(cand) - active[i]
            active[i] |= new
            added += len(new)
        log(
            f"  solve {it}: {sol.status}, worst normalized variance {sol.worst:.4f}, "
            f"{added} Ms points added ({sol.seconds:.1f} s)",
            opts.verbose,
        )
        theta_prev = sol.theta
        if not added and it >= opts.fixed_point - 1:
            break
    return sol


def _check(p, loops, do, gammas_limit, verbose):
    figs = figures_with_do(p, loops, do, grid=False, verbose=verbose)
    bad = []
    for i, f in enumerate(figs):
        if not f.stable or f.ms > gammas_limit[i] * (1 + 1e-6):
            bad.append(i)
    return figs, bad


def design(p: Problem, opts: Options = Options(), loops=None, base=None) -> Design:
    """See the module docstring."""
    t_start = time.time()
    v = opts.verbose
    if loops is None:
        log("lifting the loops and computing the figures without the DO", v)
        loops, base = baseline(p)
    R = residual_generator(lift_plant(p, p.cases[p.nominal]))
    poles = benchmark_poles(p.noises, p.ts, opts.n_fir, opts.repeat)
    Ab, Bb = orthonormal_basis(poles)
    limit = np.array([f.ms for f in base]) * 10 ** (opts.ms_margin_db / 20)
    gammas = limit * 10 ** (-opts.grid_margin_db / 20)
    extra = np.zeros(0)
    notes, theta, sol, figs, tight = [], None, None, None, {}
    v0 = command_variance(loops[p.nominal], p.rro) if opts.effort_factor else None
    for rnd in range(opts.refine + 1):
        w = _grid(p, loops, poles, opts, extra)
        log(f"round {rnd}: frequency data on {len(w)} points, {len(p.cases)} cases", v)
        data = _build_data(p, loops, R, w)
        Phi, Phi_ms = basis_response(Ab, Bb, data[0].w, p.ts), basis_response(Ab, Bb, w, p.ts)
        norm = max(float(np.sum(d.groups["error"].wt * d.groups["error"].a0)) for d in data)
        limits = _limits(p, data[p.nominal], opts, tight)
        if rnd == 0:
            _stroke_check(p, data, Phi, Phi_ms, gammas, limits, opts)
        sol = _generate(p, data, Phi, Phi_ms, gammas, norm, limits, opts)
        theta = sol.theta
        do = do_block(R, Ab, Bb, theta)
        figs, bad = _check(p, loops, do, limit, v)
        over = {} if bad else _effort_excess(p, loops, do, v0, opts) | _stroke_excess(p, figs)
        log(
            f"  exact check: worst 3 sigma {max(f.three_sigma_pct for f in figs):.3f} % Tp, "
            f"violations {[p.cases[i].name for i in bad] + sorted(over)}",
            v,
        )
        if not bad and not over:
            break
        for name, (r, factor) in over.items():
            tight[name] = tight.get(name, 1.0) * factor * (1 - 2e-3)
            notes.append(f"round {rnd}: {name} exact {r:.4f} x its cap; cap tightened")
        for i in bad:
            f = figs[i]
            if f.stable:
                gammas[i] *= limit[i] / f.ms
                wp = 2 * np.pi * f.ms_hz
                extra = np.concatenate([extra, wp * (1 + np.linspace(-0.02, 0.02, 41))])
                notes.append(
                    f"round {rnd}: {p.cases[i].name} Ms {f.ms_db:.3f} dB over its "
                    f"limit {20 * np.log10(limit[i]):.3f} dB at {f.ms_hz:.0f} Hz"
                )
            else:
                gammas[i] *= 0.97
                notes.append(
                    f"round {rnd}: {p.cases[i].name} unstable "
                    f"(radius {f.radius:.6f}); gamma tightened"
                )
    else:
        if opts.strict:
            raise DesignError(
                "no DO met every Ms limit, stroke, effort cap and stability after "
                f"{opts.refine} refinements: " + "; ".join(notes[-len(p.cases) :])
            )
        notes.append("NOT MET after the last refinement (strict = False): see the figures")
    return Design(
        do, theta, (Ab, Bb), R, base, figs, gammas, sol, rnd, time.time() - t_start, notes
    )
