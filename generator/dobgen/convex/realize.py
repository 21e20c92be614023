"""The realized convex DO: its figures in the loop that runs, order reduction and certificate.

Every figure is re-evaluated on the realized DO in the loop that runs
(:func:`dobgen.loop.sampled.sampled_metrics` and the loop's own transfer functions, an
independent path from the affine maps of the solve); the DO is ``K = Q (1 + G Q)^-1``
(exact), balanced-truncated to the lowest order that keeps the certified figures.
"""

from __future__ import annotations

import numpy as np

from dobgen.balance import canonical_balanced, truncated
from dobgen.convex.maps import db, frequency_grid
from dobgen.convex.problem import CHECK_TOL_DB, Bounds, Problem, delta_on, uncertainty_weight
from dobgen.errors import DesignError
from dobgen.loop.analysis import disturbance_loop
from dobgen.loop.disturbances import nrpe_variance, pes_variance, runout_error
from dobgen.loop.outer import loop_gain
from dobgen.loop.sampled import running_controller, sampled_metrics, time_domain_check
from dobgen.lti import StateSpace, output_variance, series, siso

__all__ = [
    "REDUCE_MS_DB",
    "REDUCE_PES",
    "certificate_checks",
    "certify_do",
    "do_figures",
    "figures_ok",
    "reduce_order",
]


REDUCE_MS_DB = 0.05  # order reduction may cost this much Ms ...


REDUCE_PES = 0.01  # ... and this fraction of PES


def _cap_violations(b: Bounds, out: dict, with_set: bool) -> dict:
    """Excess (dB) of the realized DO's variances and runout over their caps."""
    viol = {}
    if b.noise is not None:
        viol["noise_cap"] = float(10 * np.log10(out["noise_var"] / b.noise))
    if b.pes is not None:
        viol["pes_cap"] = float(10 * np.log10(out["pes_var"] / b.pes))
    if with_set and b.dset_var is not None:
        viol["dset_var_cap"] = float(10 * np.log10(out["dset_var"] / b.dset_var))
    if with_set and b.nrpe_var is not None:
        viol["nrpe_var_cap"] = float(10 * np.log10(out["nrpe_var"] / b.nrpe_var))
    if with_set and b.rro_pp is not None:
        viol["rro_pp_cap"] = float(db(out["rro_pp"] / b.rro_pp))
    return viol


def _variant_rows(variants, names, C_d, K, Cu, delay, b: Bounds, S, T, cache, exact) -> list[dict]:
    """Stability and Ms of each plant variant with the realized DO, against its bound."""
    vs = []
    for k, P in enumerate(variants):
        st = bool(np.max(np.abs(disturbance_loop(P, Cu).poles())) < 1.0)
        if exact:
            ms_i = sampled_metrics(P, C_d, K, delay).ms_db if st else float("inf")
        else:
            ms_i = float(np.max(db(S / (1 + T * cache["Dw"][k])))) if st else float("inf")
        bound = b.variant_ms[k] if k < len(b.variant_ms) else None
        vs.append(
            {
                "name": names[k] if k < len(names) else f"variant {k}",
                "stable": st,
                "ms_db": ms_i,
                "bound_db": float(db(bound)) if bound else None,
                "met": bool(st and (bound is None or ms_i <= db(bound) + CHECK_TOL_DB)),
            }
        )
    return vs


def _closed(Tyw: StateSpace, Cu: StateSpace, P_d: StateSpace, which: str) -> StateSpace:
    """A closed-loop realization (the states of :func:`disturbance_loop`, no open-loop copy
    of the controller whose poles an unstable DO would leave unstable): ``"noise"``: the
    measurement y_m from white output noise n (S = 1 + T_yw Cu); ``"effort"``: u = Cu y from
    the plant-input disturbance w."""
    n = P_d.n
    if which == "noise":  # n enters where y does: through Cu's B and D
        B = np.vstack([P_d.B @ Cu.D, Cu.B])
        return StateSpace(Tyw.A, B, Tyw.C, np.ones((1, 1)), Tyw.dt)
    C = np.hstack([Cu.D @ P_d.C, Cu.C])
    return StateSpace(Tyw.A, Tyw.B, C.reshape(1, n + Cu.n), np.zeros((1, 1)), Tyw.dt)


def do_figures(
    P_d,
    C_d,
    K,
    delay,
    shaping,
    b: Bounds,
    w: np.ndarray,
    variants=(),
    variant_names=(),
    delta: np.ndarray | None = None,
    exact: bool = True,
    variants_exact: bool = True,
    cache: dict | None = None,
    dset=None,
) -> dict:
    """Stability, Ms, PES, output noise and every bound's worst excess on grid ``w`` for the
    DO ``K`` in the loop that runs, from the loop's own transfer functions (not from Q).

    ``exact``: Ms of the nominal loop and of each variant by
    :func:`dobgen.loop.sampled.sampled_metrics`
    (refined peak search); otherwise the peak of |S| on ``w`` (a quick screen).  ``dset``: a
    :class:`dobgen.loop.disturbances.DisturbanceSet` whose exact PES variance is added
    (``dset_var``)."""
    Cu = running_controller(C_d, K, delay)
    Tyw = disturbance_loop(P_d, Cu)
    rho = float(np.max(np.abs(Tyw.poles())))
    cache = {} if cache is None else cache
    if "Pw" not in cache:  # responses that do not depend on the DO (shared across calls)
        cache["Pw"] = siso(P_d, w)
        cache["Cw"] = siso(C_d, w) * np.exp(-1j * w * P_d.dt * delay)
        cache["Dw"] = [siso(P, w) / cache["Pw"] - 1 for P in variants]
    out = {"do_spectral_radius": float(np.max(np.abs(K.poles()))) if K.n else 0.0}
    out.update(stable=rho < 1.0, spectral_radius=rho, ms_db=float("inf"), pes_var=float("inf"))
    out["do_stable"] = out["do_spectral_radius"] < 1.0
    if dset is not None:
        out["dset_var"] = float("inf")
    if not out["stable"]:
        return out
    if dset is not None:
        out["dset_var"] = pes_variance(P_d, Cu, dset)
        if dset.runout is not None:
            out["rro_pp"] = float(np.ptp(runout_error(P_d, Cu, dset)))
        if b.nrpe_var is not None:
            out["nrpe_var"] = nrpe_variance(P_d, Cu, dset)
    out["pes_var"] = output_variance(series(shaping, Tyw) if shaping is not None else Tyw)
    out["noise_var"] = output_variance(_closed(Tyw, Cu, P_d, "noise"))
    Cuw = cache["Cw"] - siso(K, w) * np.exp(-1j * w * P_d.dt * delay)
    S = 1 / (1 - cache["Pw"] * Cuw)  # L = -P Cu (u = Cu y convention)
    T = 1 - S
    out["ms_db"] = sampled_metrics(P_d, C_d, K, delay).ms_db if exact else float(np.max(db(S)))
    dl = uncertainty_weight(b, w) if delta is None else delta
    viol = {"ms": float(np.max(db((np.abs(S) + b.ms * dl * np.abs(T)) / b.ms)))}
    viol["ms"] = max(viol["ms"], float(out["ms_db"] - db(b.ms)))
    if b.mt is not None:
        viol["mt"] = float(np.max(db(np.abs(T) / b.mt)))
    if b.effort is not None:
        viol["effort"] = float(np.max(db(np.abs(Cuw * S) / b.effort)))
    if b.rejection:
        wr = np.array([x for x, _ in b.rejection])
        S0r = 1 / (1 + siso(loop_gain(P_d, running_controller(C_d, None, delay)), wr))
        S1r = 1 / (1 + siso(loop_gain(P_d, Cu), wr))  # the rejection frequencies are off the grid
        viol["rejection"] = float(
            np.max(db(np.abs(S1r / S0r) / np.array([r for _, r in b.rejection])))
        )
    viol.update(_cap_violations(b, out, dset is not None))
    if b.effort_var is not None:  # u = Cu y under the plant-input disturbance
        uw = _closed(Tyw, Cu, P_d, "effort")
        uw = uw if shaping is None else series(shaping, uw)
        out["u_var"] = output_variance(uw)
        viol["effort_var_cap"] = float(10 * np.log10(out["u_var"] / b.effort_var))
    exact_ms = exact and variants_exact
    out["variants"] = _variant_rows(
        variants, variant_names, C_d, K, Cu, delay, b, S, T, cache, exact_ms
    )
    out["violations_db"] = viol
    return out


def figures_ok(fig: dict, tol: float = CHECK_TOL_DB) -> tuple[bool, str]:
    if not fig["do_stable"]:
        return False, f"DO unstable (|z| = {fig['do_spectral_radius']:.6f})"
    if not fig["stable"]:
        return False, f"loop unstable (spectral radius {fig['spectral_radius']:.6f})"
    bad = [f"{k} +{v:.3f} dB" for k, v in fig["violations_db"].items() if v > tol]
    bad += [f"{v['name']} Ms {v['ms_db']:.2f} dB" for v in fig["variants"] if not v["met"]]
    return (not bad), ", ".join(bad)


def _step_row(r: int, hsv, f: dict, ref: dict, ok: bool, why: str) -> dict:
    """One row of the order-reduction table."""
    row = {
        "order": r,
        "hsv_dropped": float(hsv[r]) if r < len(hsv) else 0.0,
        "ms_db": f["ms_db"],
        "pes_var": f["pes_var"],
        "noise_var": f.get("noise_var"),
        "ms_loss_db": f["ms_db"] - ref["ms_db"],
        "pes_loss_pct": 100 * (f["pes_var"] / ref["pes_var"] - 1) if f["stable"] else float("inf"),
    }
    if "dset_var" in f:
        row["dset_loss_pct"] = (
            100 * (f["dset_var"] / ref["dset_var"] - 1) if f["stable"] else float("inf")
        )
    row["accepted"] = ok
    row["reason"] = why or "keeps the certified figures"
    return row


def reduce_order(
    prob: Problem,
    b: Bounds,
    K_full: StateSpace,
    w_dense: np.ndarray,
    max_order=None,
    variant_names=(),
) -> tuple[StateSpace, tuple[dict, ...], dict]:
    """Lowest balanced-truncation order of the DO that keeps the certified figures: stable,
    Ms at most 0.05 dB and PES at most 1 % above the full order's (lower is kept: the reduced
    DO is certified on its own figures), every bound met on ``w_dense``.
    Each order is screened on the grid first; the exact figures are computed for the
    candidates that pass.  Returns the DO, one row per order tried, and its exact figures."""
    lp = prob.loop
    dl = delta_on(prob, b, w_dense)
    key = prob.objective.figure  # the objective's figure is kept within REDUCE_PES
    label = "PES" if key == "pes_var" else "disturbance-set PES variance"

    cache: dict = {}

    def figs(K, exact, variants_exact=True):
        return do_figures(
            lp.P_d,
            lp.C_d,
            K,
            lp.delay,
            prob.shaping,
            b,
            w_dense,
            prob.variants,
            variant_names,
            dl,
            exact,
            variants_exact,
            cache,
            prob.dset.ds if prob.dset is not None else None,
        )

    full_q, full_x = figs(K_full, False), None
    Kb, hsv = canonical_balanced(K_full, tol=1e-14)
    steps = []
    top = Kb.n if max_order is None else min(Kb.n, max_order)
    for r in range(1, top + 1):
        Kr = truncated(Kb, r)
        f, ref = figs(Kr, False), full_q
        ok, why = figures_ok(f)
        for attempt in ("screen", "exact"):
            if not ok:
                break
            dms = f["ms_db"] - ref["ms_db"]
            dp = f[key] / ref[key] - 1
            if dms > REDUCE_MS_DB:  # worse than the full order (better is kept)
                ok, why = False, f"Ms {dms:+.3f} dB from the full order"
            elif dp > REDUCE_PES:
                ok, why = False, f"{label} {100 * dp:+.2f} % from the full order"
            elif attempt == "screen":
                full_x = full_x or figs(K_full, True, False)
                f, ref = figs(Kr, True), full_x
                ok, why = figures_ok(f)
        steps.append(_step_row(r, hsv, f, ref, ok, why))
        if ok:
            return Kr, tuple(steps), f
    if max_order is not None and max_order < Kb.n:
        raise DesignError(
            f"no balanced truncation of the convex DO up to convex.max_order = {max_order} keeps "
            f"the certified figures (full order {K_full.n}, minimal {Kb.n}); last: "
            f"{steps[-1]['reason']}"
        )
    return Kb, tuple(steps), figs(Kb, True)


def _set_figures(prob: Problem, f: dict) -> dict:
    """The disturbance set's figures of the realized DO, with and without it."""
    out = {
        "pes_3sigma": 3 * float(np.sqrt(f["dset_var"])),
        "pes_3sigma_without": 3 * float(np.sqrt(prob.dset.base)),
        "dset_var_change_pct": 100 * (f["dset_var"] / prob.dset.base - 1),
    }
    if "nrpe_var" in f:
        out["nrpe_3sigma"] = 3 * float(np.sqrt(f["nrpe_var"]))
        out["nrpe_3sigma_without"] = 3 * float(np.sqrt(prob.dset.nrpe.base))
    if "rro_pp" in f:
        out["rro_pp"] = f["rro_pp"]
        out["rro_pp_without"] = float(np.ptp(prob.dset.rro_e0))
    return out


def _check_names(n: int, with_set: bool, time_domain: bool) -> list[str]:
    """What the certificate of a realized convex DO checks."""
    return (
        [
            "eigenvalues of the realized DO (|z| < 1: it may be switched off while running)",
            "eigenvalues of the loop that runs with the realized DO",
            f"every bound on a {n}-point grid (10x the solve grid), excess <= {CHECK_TOL_DB} dB",
            "Ms of each listed plant variant with the realized DO (exact loop figures)",
            "output-noise and PES variances of the realized DO (impulse-response energy)",
        ]
        + (
            [
                "PES 3-sigma of the disturbance set with the realized DO (exact: Lyapunov + "
                "runout DFT)"
            ]
            if with_set
            else []
        )
        + (
            ["PES variance ratio from a sample-by-sample simulation (random-phase multisine)"]
            if time_domain
            else []
        )
    )


def certify_do(
    prob: Problem,
    b: Bounds,
    K: StateSpace,
    w_solve_points: int,
    variant_names=(),
    time_domain: bool = True,
    figures: dict | None = None,
) -> dict:
    """Certificate of a realized convex DO: stability, every bound on a 10x denser grid,
    exact per-variant Ms, and the PES ratio recomputed in the time domain.  ``figures``: the
    exact :func:`do_figures` of K on that grid when already computed (order reduction)."""
    lp = prob.loop
    wc = frequency_grid(lp.P_d, 10 * w_solve_points)
    f = figures or do_figures(
        lp.P_d,
        lp.C_d,
        K,
        lp.delay,
        prob.shaping,
        b,
        wc,
        prob.variants,
        variant_names,
        delta_on(prob, b, wc),
        dset=prob.dset.ds if prob.dset is not None else None,
    )
    ok, why = figures_ok(f)
    cert = {
        "do_stable": f["do_stable"],
        "do_spectral_radius": f["do_spectral_radius"],
        "closed_loop_stable": f["stable"],
        "closed_loop_spectral_radius": f["spectral_radius"],
        "check_grid_points": int(len(wc)),
        "tolerance_db": CHECK_TOL_DB,
        "violations_db": f.get("violations_db", {}),
        "variants": f.get("variants", []),
        "ms_db": f["ms_db"],
        "pes_var": f["pes_var"],
        "noise_var": f.get("noise_var"),
        "pes_change_pct": 100 * (f["pes_var"] / prob.base.pes - 1),
        "noise_change_pct": 100 * (f["noise_var"] / prob.base.noise - 1)
        if "noise_var" in f
        else None,
        "all_met": bool(ok),
        "failed": why,
    }
    if prob.dset is not None:
        cert.update(_set_figures(prob, f))
    if time_domain and f["stable"]:
        td = time_domain_check(lp.P_d, lp.C_d, K, lp.delay, prob.shaping)
        fr = f["pes_var"] / prob.base.pes
        cert["time_domain"] = td
        cert["time_vs_frequency_error_pct"] = 100 * (td["ratio"] / fr - 1)
        cert["time_domain_agrees"] = bool(abs(td["ratio"] / fr - 1) < 0.01)
        cert["all_met"] = bool(cert["all_met"] and cert["time_domain_agrees"])
    cert["checks"] = _check_names(len(wc), prob.dset is not None, time_domain)
    return cert


def certificate_checks(cert: dict) -> list[tuple[str, bool, str]]:
    v = cert.get("violations_db", {})
    out = [
        (
            "realized DO stable (|z| < 1)",
            cert["do_stable"],
            f"max |z| = {cert['do_spectral_radius']:.6f}",
        ),
        (
            "loop that runs stable with the realized DO",
            cert["closed_loop_stable"],
            f"spectral radius {cert['closed_loop_spectral_radius']:.6f}",
        ),
    ]
    for k, x in v.items():
        out.append(
            (
                f"bound '{k}' on the {cert['check_grid_points']}-point grid",
                x <= CHECK_TOL_DB,
                f"worst excess {x:+.4f} dB",
            )
        )
    for m in cert.get("variants", []):
        bound = "no bound" if m["bound_db"] is None else f"bound {m['bound_db']:.3f} dB"
        out.append((f"Ms on {m['name']}", m["met"], f"{m['ms_db']:.3f} dB, {bound}"))
    if "time_domain_agrees" in cert:
        out.append(
            (
                "PES ratio in the time domain vs frequency domain (1 %)",
                cert["time_domain_agrees"],
                f"{cert['time_vs_frequency_error_pct']:+.3f} %",
            )
        )
    return out
