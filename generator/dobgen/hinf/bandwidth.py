"""Robust DO design over a plant population (issue 13, item 4), H-infinity (LMI) path.

The weight bandwidth wB of W_base is the lever that trades PES against robustness: the
search keeps the largest wB whose DO (synthesized on the nominal plant, eq. 16 in the
spec's domain) is stable on **every** member of the population and keeps the worst-case Ms
over the members within the worst-case Ms of the outer loop alone plus
``population.ms_allowance_db``.  Bisection on log wB over [wB / 16, 4 wB].

What is guaranteed and what is sampled: the H-infinity bound (and its certificate) holds
for the nominal plant only; stability and the Ms bound are checked on the listed members
(exact closed-loop poles; |S| on a dense grid refined around its peak during the search,
then :func:`dobgen.verify.population.verify_population` recomputes every figure on the chosen DO).
Between the members, only the verification's |delta T| < 1 test (uncertainty fitted from the
members) says anything.

Convex path: ``synthesis.method = "convex"`` (:mod:`dobgen.convex.convex`) takes every member's P_d as
a plant variant with its own Ms bound; ``convex.objective = "disturbance_set"`` makes the spec's
whole disturbance set the objective, and ``convex.pes_3sigma_max`` / ``pes_3sigma_cap_pct`` cap
its PES 3-sigma (nominal plant).
"""
from __future__ import annotations

import numpy as np

from dobgen.loop.analysis import disturbance_loop
from dobgen.errors import DesignError
from dobgen.lti import StateSpace, c2d, hinf_norm, output_variance, siso
from dobgen.loop.outer import loop_gain
from dobgen.plant.population import members
from dobgen.loop.sampled import running_controller
from dobgen.spec.parse import Spec

SEARCH_MARGIN_DB = 0.01     # the search's Ms test is tightened by this (the final check is exact)
GRID_POINTS = 3000


def fast_loop(P_d: StateSpace, C_d: StateSpace, K_d: StateSpace | None, delay: int) -> tuple[bool, float, float]:
    """(stable, Ms dB, PES variance) of the loop that runs: closed-loop poles, |S| on a log grid
    refined around its peak, the exact PES variance under unit white plant-input noise."""
    Cu = running_controller(C_d, K_d, delay)
    T = disturbance_loop(P_d, Cu)
    if float(np.max(np.abs(T.poles()))) >= 1.0:
        return False, float("inf"), float("inf")
    L = loop_gain(P_d, Cu)
    nyq = np.pi / P_d.dt * (1 - 1e-9)
    w = np.geomspace(2 * np.pi * 0.5, nyq, GRID_POINTS)
    S = np.abs(1 / (1 + siso(L, w)))
    k = int(np.argmax(S))
    wz = np.linspace(w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)], 200)
    ms = max(float(S[k]), float(np.max(np.abs(1 / (1 + siso(L, wz))))))
    return True, float(20 * np.log10(ms)), output_variance(T)


def do_at_bandwidth(spec: Spec, pieces, w: float) -> StateSpace | str:
    """The discrete DO the spec's synthesis gives with W_base's bandwidth at ``w`` rad/s,
    or a message saying why there is none."""
    from dobgen.pipeline.design import _synth, _with_bandwidth
    from dobgen.hinf.genplant import close_loop, generalized_plant
    from dobgen.balance import balanced
    from dobgen.hinf.weights import build_weight
    pm, ol, _, P_d, C_d, _, delay = pieces
    fs = spec.sample_rate_hz
    sp = _with_bandwidth(spec, w)
    Wc = build_weight(sp.weight)
    if spec.synthesis.domain == "continuous":
        G = generalized_plant(pm.P, ol.C, Wc)
    else:
        G = generalized_plant(P_d, C_d, c2d(Wc, fs, "tustin", prewarp_rad_s=w), bool(delay))
    try:
        syn = _synth(G, sp)
    except DesignError as e:
        return str(e)
    T = close_loop(G, syn.K)
    if not T.is_stable() or hinf_norm(T)[0] > syn.gamma * (1 + 1e-6):
        return "reconstructed DO fails its bound"
    return syn.K if G.dt else c2d(balanced(syn.K), fs, spec.implementation.discretization)


def _worst_pes_3sigma(mem, C_d, K, delay, dset) -> float:
    """Worst case over the members of the exact PES 3-sigma under the disturbance set."""
    from dobgen.loop.disturbances import figures
    return max(figures(m.P_d, running_controller(C_d, K, delay), dset, simulate_too=False).pes_3sigma_exact
               for m in mem)


def robust_bandwidth_search(spec: Spec, pieces, steps: int = 7) -> tuple[float, dict]:
    """The robust W_base bandwidth (see the module docstring).

    Feasible: the DO is stable on every member, the worst-case Ms <= the outer loop alone's +
    ``ms_allowance_db`` and, with ``pes_3sigma_max``, the worst-case PES 3-sigma under the
    spec's disturbance set (:mod:`dobgen.loop.disturbances`, exact) <= that bound.  ``objective``
    ``bandwidth``: the widest feasible bandwidth (bisection); ``pes_3sigma``: of the bisection's
    trials and a log grid below its boundary, the feasible one with the least worst-case PES
    3-sigma (the disturbance set as the synthesis objective).
    """
    from dobgen.loop.disturbances import disturbance_set
    pop = spec.population
    mem = members(spec)
    dset = disturbance_set(spec)
    use_set = pop.objective == "pes_3sigma" or pop.pes_3sigma_max is not None
    _, _, _, _, C_d, _, delay = pieces
    base = [fast_loop(m.P_d, C_d, None, delay) for m in mem]
    bad = [m.name for m, b in zip(mem, base) if not b[0]]
    if bad:
        raise DesignError(f"the outer loop alone is unstable on population member(s) {', '.join(bad[:5])}: "
                          "the robust search compares against the outer loop alone, which must hold on every member")
    ms0 = max(b[1] for b in base)
    pes0 = max(b[2] for b in base)
    p3s0 = _worst_pes_3sigma(mem, C_d, None, delay, dset) if use_set else None
    limit = ms0 + pop.ms_allowance_db
    trials = []

    def trial(w):
        K = do_at_bandwidth(spec, pieces, w)
        row = {"bandwidth_hz": w / 2 / np.pi}
        if isinstance(K, str):
            trials.append({**row, "error": K})
            return False
        res = [fast_loop(m.P_d, C_d, K, delay) for m in mem]
        unstable = [m.name for m, r in zip(mem, res) if not r[0]]
        ms = max(r[1] for r in res)
        pes = max(r[2] for r in res)
        ok = not unstable and ms <= limit - SEARCH_MARGIN_DB
        row.update({"stable_members": len(mem) - len(unstable), "unstable": unstable[:5], "worst_ms_db": ms,
                    "worst_pes_change_pct": 100 * (pes / pes0 - 1) if not unstable else None})
        if use_set and not unstable:
            row["worst_pes_3sigma"] = _worst_pes_3sigma(mem, C_d, K, delay, dset)
            if pop.pes_3sigma_max is not None:
                ok = ok and row["worst_pes_3sigma"] <= pop.pes_3sigma_max
        trials.append({**row, "ok": ok})
        return ok

    w0 = spec.weight.bandwidth_rad_s
    lo, hi = np.log(w0 / 16), np.log(4 * w0)
    if not trial(np.exp(lo)):
        raise DesignError(f"no robust DO in the bandwidth range: even with W_base's bandwidth at "
                          f"{np.exp(lo) / 2 / np.pi:.1f} Hz the DO is unstable on a member, its worst-case Ms "
                          f"exceeds {limit:.2f} dB (outer loop alone {ms0:.2f} dB + {pop.ms_allowance_db:g} dB)"
                          + (f" or its worst-case PES 3-sigma exceeds {pop.pes_3sigma_max:g}"
                             if pop.pes_3sigma_max is not None else "") + f"; trials: {trials}")
    if trial(np.exp(hi)):
        chosen = float(np.exp(hi))
    else:
        for _ in range(steps):
            mid = (lo + hi) / 2
            if trial(np.exp(mid)):
                lo = mid
            else:
                hi = mid
        chosen = float(np.exp(lo))
    if pop.objective == "pes_3sigma":
        for f in (0.75, 0.5, 0.35, 0.25):   # the boundary need not be the least PES once sensor noise counts
            if all(abs(t["bandwidth_hz"] - f * chosen / 2 / np.pi) > 1e-9 for t in trials):
                trial(f * chosen)
        ok = [t for t in trials if t.get("ok")]
        chosen = 2 * np.pi * min(ok, key=lambda t: t["worst_pes_3sigma"])["bandwidth_hz"]
    return chosen, {"kind": "robust", "members": len(mem), "limit_db": limit, "outer_alone_worst_ms_db": ms0,
                    "ms_allowance_db": pop.ms_allowance_db, "objective": pop.objective,
                    "pes_3sigma_max": pop.pes_3sigma_max, "outer_alone_worst_pes_3sigma": p3s0,
                    "spec_bandwidth_hz": w0 / 2 / np.pi, "chosen_bandwidth_hz": chosen / 2 / np.pi,
                    "trials": trials, "guaranteed": "H-inf bound on the nominal plant (certificate)",
                    "sampled": f"stability, worst-case Ms{' and PES 3-sigma' if use_set else ''} on the "
                               f"{len(mem)} listed members only"}


def report_lines(search: dict) -> list[str]:
    """The robust weight-bandwidth search, for report.md."""
    p3 = any("worst_pes_3sigma" in t for t in search["trials"])
    goal = ("the widest" if search.get("objective", "bandwidth") == "bandwidth"
            else "of the trials, the one with the least worst-case PES 3-sigma (disturbance set)")
    out = ["## Robust weight-bandwidth search (population)", "",
           f"W_base's bandwidth was searched (bisection on log wB) from the spec's {search['spec_bandwidth_hz']:.1f} Hz "
           f"and set to **{search['chosen_bandwidth_hz']:.1f} Hz**: {goal} whose DO is stable on all "
           f"{search['members']} members with worst-case Ms <= {search['limit_db']:.2f} dB (outer loop alone "
           f"{search['outer_alone_worst_ms_db']:.2f} dB + {search['ms_allowance_db']:g} dB). Guaranteed: "
           f"{search['guaranteed']}; sampled: {search['sampled']}.", "",
           "| bandwidth (Hz) | stable members | worst Ms (dB) | worst-case PES change % |"
           + (" worst PES 3-sigma |" if p3 else "") + " accepted |",
           "|---:|---:|---:|---:|" + ("---:|" if p3 else "") + "---|"]
    for t in search["trials"]:
        if "error" in t:
            out.append(f"| {t['bandwidth_hz']:.1f} | - | - | - |" + (" - |" if p3 else "") + f" no: {t['error'][:60]} |")
            continue
        pes = t["worst_pes_change_pct"]
        out.append(f"| {t['bandwidth_hz']:.1f} | {t['stable_members']} / {search['members']} | "
                   f"{t['worst_ms_db']:.3f} | {'-' if pes is None else f'{pes:+.1f}'} | "
                   + (f"{t['worst_pes_3sigma']:.4e} | " if p3 and "worst_pes_3sigma" in t else ("- | " if p3 else ""))
                   + f"{'yes' if t['ok'] else 'no'} |")
    return out + [""]
