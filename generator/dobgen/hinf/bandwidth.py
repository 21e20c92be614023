"""One weight-bandwidth search for the H-infinity DO: the Ms limit and the robust population.

The weight bandwidth wB of W_base is the lever that trades PES against Ms and robustness.
Both searches take the DO the design would ship at a trial bandwidth
(:func:`do_at_bandwidth`: eq. 16 in the spec's domain with the shipped weight, the
per-section prewarped :func:`dobgen.hinf.weights.discrete_weight`) and keep the widest
feasible bandwidth by bisection on log wB (:func:`widest_bandwidth`); they differ in what
is feasible:

* :func:`bandwidth_search` (``synthesis.sensitivity_limit_db``): the loop that runs keeps its
  exact Ms within the limit, over [wB / 8, min(4 wB, 0.8 x Nyquist)];
* :func:`robust_bandwidth_search` (``population.design = "robust"``): the DO is stable on
  **every** member of the population and keeps the worst-case Ms over the members within the
  worst-case Ms of the outer loop alone plus ``population.ms_allowance_db`` (and, with
  ``pes_3sigma_max``, the worst-case PES 3-sigma of the disturbance set within it), over
  [wB / 16, 4 wB].

What is guaranteed and what is sampled: the H-infinity bound (and its certificate) holds
for the nominal plant only; stability and the Ms bound of the robust search are checked on
the listed members (exact closed-loop poles; |S| on a dense grid refined around its peak
during the search, then the population verification recomputes every figure on the chosen
DO).  Between the members, only the verification's |delta T| < 1 test (uncertainty fitted
from the members) says anything.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dobgen.balance import balanced
from dobgen.errors import DesignError
from dobgen.hinf.genplant import close_loop
from dobgen.hinf.problem import generalized_plant_of, synth, weights, with_bandwidth
from dobgen.loop.analysis import disturbance_loop
from dobgen.loop.disturbances import disturbance_set, figures
from dobgen.loop.outer import loop_gain
from dobgen.loop.running import Loop
from dobgen.loop.sampled import running_controller, sampled_metrics
from dobgen.lti import StateSpace, c2d, hinf_norm, output_variance, siso
from dobgen.plant.population import members
from dobgen.spec.schema import Spec

__all__ = [
    "bandwidth_search",
    "do_at_bandwidth",
    "trial_do",
    "fast_loop",
    "robust_bandwidth_search",
    "widest_bandwidth",
]

SEARCH_MARGIN_DB = (
    0.01  # the robust search's Ms test is tightened by this (the final check is exact)
)
GRID_POINTS = 3000


def do_at_bandwidth(loop: Loop, spec: Spec, w: float) -> StateSpace | str:
    """The discrete DO the design ships with W_base's bandwidth at ``w`` rad/s (the spec's
    domain, the shipped weight), or a message saying why there is none."""
    return trial_do(loop, spec, w)[0]


def trial_do(loop: Loop, spec: Spec, w: float) -> tuple[StateSpace | str, bool]:
    """:func:`do_at_bandwidth` and whether its synthesis named a rounding boundary (the
    stage-1 optimum or the stage-2 bound within the solver's accuracy of a boundary of its
    4-digit rounding: another machine may compute a slightly different DO)."""
    sp = with_bandwidth(spec, w)
    W, W_d = weights(sp)
    G = generalized_plant_of(loop, spec.synthesis.domain, W, W_d)
    try:
        syn = synth(G, sp)
    except DesignError as e:
        return str(e), False
    near = any(
        st.get("bound_near_rounding_boundary") or st.get("optimum_near_rounding_boundary")
        for st in syn.stages
    )
    T = close_loop(G, syn.K)
    if not T.is_stable() or hinf_norm(T)[0] > syn.gamma * (1 + 1e-6):
        return "reconstructed DO fails its bound", near
    K = syn.K if G.dt else c2d(balanced(syn.K), loop.fs, spec.implementation.discretization)
    return K, near


def widest_bandwidth(lo: float, hi: float, ok: Callable[[float], bool], steps: int) -> float | None:
    """The widest feasible bandwidth by bisection on log wB over [exp(lo), exp(hi)].

    Returns None when the lower end is infeasible; ``exp(hi)`` when the upper end is feasible.
    """
    if not ok(np.exp(lo)):
        return None
    if ok(np.exp(hi)):
        return float(np.exp(hi))
    for _ in range(steps):
        mid = (lo + hi) / 2
        if ok(np.exp(mid)):
            lo = mid
        else:
            hi = mid
    return float(np.exp(lo))


def bandwidth_search(
    loop: Loop, spec: Spec, steps: int = 7, advance=lambda n=1: None
) -> tuple[float, list[dict]]:
    """Largest W_base bandwidth whose DO keeps the loop that runs within the spec's Ms limit.

    Ms is evaluated exactly on the loop that runs.  Bisection on log(wB) over [wB / 8, 4 wB],
    never above 0.8 x Nyquist (the discrete weight cannot represent a bandwidth near fs / 2).
    ``advance``: progress, called once per trial synthesis.
    """
    limit = spec.synthesis.sensitivity_limit_db
    trace: list[dict] = []

    def ok(w):
        advance()
        K_d, near = trial_do(loop, spec, w)
        if isinstance(K_d, str):
            trace.append({"bandwidth_hz": w / 2 / np.pi, "error": K_d})
            return False
        m = sampled_metrics(loop.P_d, loop.C_d, K_d, loop.delay)
        trace.append(
            {
                "bandwidth_hz": w / 2 / np.pi,
                "ms_db": m.ms_db,
                "pes_var": m.pes_var,
                "stable": m.stable,
                "bound_near_rounding_boundary": near,
            }
        )
        return m.stable and m.ms_db <= limit

    w0 = spec.weight.bandwidth_rad_s
    lo, hi = np.log(w0 / 8), min(np.log(4 * w0), np.log(0.8 * np.pi * loop.fs))
    chosen = widest_bandwidth(lo, hi, ok, steps)
    if chosen is None:
        t = trace[0]
        got = f"{t['ms_db']:.2f} dB" if t.get("stable") else "no stable DO"
        raise DesignError(
            f"synthesis.sensitivity_limit_db = {limit:g} dB is not reachable: even with the "
            f"weight bandwidth at {np.exp(lo) / 2 / np.pi:.1f} Hz the DO gives Ms {got}"
        )
    return chosen, trace


def fast_loop(
    P_d: StateSpace, C_d: StateSpace, K_d: StateSpace | None, delay: int
) -> tuple[bool, float, float]:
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


def _worst_pes_3sigma(mem, C_d, K, delay, dset) -> float:
    """Worst case over the members of the exact PES 3-sigma under the disturbance set."""
    return max(
        figures(m.P_d, running_controller(C_d, K, delay), dset, simulate_too=False).pes_3sigma_exact
        for m in mem
    )


class _RobustTrials:
    """The robust search's trials: each DO on every member, against the outer loop alone."""

    def __init__(self, loop: Loop, spec: Spec):
        self.loop, self.spec, self.pop = loop, spec, spec.population
        self.mem = members(spec)
        self.dset = disturbance_set(spec)
        self.use_set = self.pop.objective == "pes_3sigma" or self.pop.pes_3sigma_max is not None
        C_d, delay = loop.C_d, loop.delay
        base = [fast_loop(m.P_d, C_d, None, delay) for m in self.mem]
        bad = [m.name for m, b in zip(self.mem, base) if not b[0]]
        if bad:
            raise DesignError(
                f"the outer loop alone is unstable on population member(s) {', '.join(bad[:5])}: "
                "the "
                "robust search compares against the outer loop alone, which must hold on every "
                "member"
            )
        self.ms0 = max(b[1] for b in base)
        self.pes0 = max(b[2] for b in base)
        self.p3s0 = (
            _worst_pes_3sigma(self.mem, C_d, None, delay, self.dset) if self.use_set else None
        )
        self.limit = self.ms0 + self.pop.ms_allowance_db
        self.trials: list[dict] = []

    def __call__(self, w: float) -> bool:
        C_d, delay, mem = self.loop.C_d, self.loop.delay, self.mem
        K, near = trial_do(self.loop, self.spec, w)
        row = {"bandwidth_hz": w / 2 / np.pi, "bound_near_rounding_boundary": near}
        if isinstance(K, str):
            self.trials.append({**row, "error": K})
            return False
        res = [fast_loop(m.P_d, C_d, K, delay) for m in mem]
        unstable = [m.name for m, r in zip(mem, res) if not r[0]]
        ms = max(r[1] for r in res)
        pes = max(r[2] for r in res)
        ok = not unstable and ms <= self.limit - SEARCH_MARGIN_DB
        row.update(
            {
                "stable_members": len(mem) - len(unstable),
                "unstable": unstable[:5],
                "worst_ms_db": ms,
                "worst_pes_change_pct": 100 * (pes / self.pes0 - 1) if not unstable else None,
            }
        )
        if self.use_set and not unstable:
            row["worst_pes_3sigma"] = _worst_pes_3sigma(mem, C_d, K, delay, self.dset)
            if self.pop.pes_3sigma_max is not None:
                ok = ok and row["worst_pes_3sigma"] <= self.pop.pes_3sigma_max
        self.trials.append({**row, "ok": ok})
        return ok

    def infeasible(self, w: float) -> DesignError:
        pop = self.pop
        return DesignError(
            f"no robust DO in the bandwidth range: even with W_base's bandwidth at "
            f"{w / 2 / np.pi:.1f} Hz the DO is unstable on a member, its worst-case Ms "
            f"exceeds {self.limit:.2f} dB (outer loop alone {self.ms0:.2f} dB + "
            f"{pop.ms_allowance_db:g} dB)"
            + (
                f" or its worst-case PES 3-sigma exceeds {pop.pes_3sigma_max:g}"
                if pop.pes_3sigma_max is not None
                else ""
            )
            + f"; trials: {self.trials}"
        )


def robust_bandwidth_search(loop: Loop, spec: Spec, steps: int = 7) -> tuple[float, dict]:
    """The robust W_base bandwidth (see the module docstring) and the search's record.

    ``population.objective`` ``bandwidth``: the widest feasible bandwidth (bisection);
    ``pes_3sigma``: of the bisection's trials and a log grid below its boundary, the feasible
    one with the least worst-case PES 3-sigma (the disturbance set as the synthesis objective).
    """
    pop = spec.population
    t = _RobustTrials(loop, spec)
    w0 = spec.weight.bandwidth_rad_s
    lo, hi = np.log(w0 / 16), np.log(4 * w0)
    chosen = widest_bandwidth(lo, hi, t, steps)
    if chosen is None:
        raise t.infeasible(float(np.exp(lo)))
    trials = t.trials
    if pop.objective == "pes_3sigma":
        for f in (
            0.75,
            0.5,
            0.35,
            0.25,
        ):  # the boundary need not be the least PES once sensor noise counts
            if all(abs(r["bandwidth_hz"] - f * chosen / 2 / np.pi) > 1e-9 for r in trials):
                t(f * chosen)
        ok = [r for r in trials if r.get("ok")]
        chosen = 2 * np.pi * min(ok, key=lambda r: r["worst_pes_3sigma"])["bandwidth_hz"]
    use = " and PES 3-sigma" if t.use_set else ""
    return chosen, {
        "kind": "robust",
        "members": len(t.mem),
        "limit_db": t.limit,
        "outer_alone_worst_ms_db": t.ms0,
        "ms_allowance_db": pop.ms_allowance_db,
        "objective": pop.objective,
        "pes_3sigma_max": pop.pes_3sigma_max,
        "outer_alone_worst_pes_3sigma": t.p3s0,
        "spec_bandwidth_hz": w0 / 2 / np.pi,
        "chosen_bandwidth_hz": chosen / 2 / np.pi,
        "trials": trials,
        "guaranteed": "H-inf bound on the nominal plant (certificate)",
        "sampled": f"stability, worst-case Ms{use} on the {len(t.mem)} listed members only",
    }
