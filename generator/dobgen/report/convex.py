"""The convex synthesis sections of report.md and the line ``dobgen design`` prints."""

from __future__ import annotations

from dobgen.app import progress
from dobgen.convex.method import limit_of_performance
from dobgen.convex.problem import CHECK_TOL_DB
from dobgen.convex.realize import REDUCE_MS_DB, REDUCE_PES, certificate_checks
from dobgen.convex.synthesis import ConvexResult

__all__ = ["cli_summary", "limit_lines", "report_lines"]


def _yn(ok: bool) -> str:
    return "yes" if ok else "NO"


def _bound_lines(r: ConvexResult, cs) -> list[str]:
    """The hard bounds of the convex problem, one phrase each."""
    b, c = r.bounds, r.certificate
    bl = [f"Ms <= {b['ms_db']:.2f} dB (without the DO {b['ms_without_db']:.2f} dB)"]
    if b["mt_db"] is not None:
        bl.append(f"|T| <= {b['mt_db']:.2f} dB")
    if b["noise_cap_pct"] is not None:
        bl.append(f"output-noise variance {b['noise_cap_pct']:+.1f} % at most")
    else:  # stated, so that a reader sees the DO may amplify the sensor noise without limit
        bl.append("output-noise variance not capped (convex.noise_cap_pct not set)")
    if b["pes_cap_pct"] is not None:
        bl.append(f"PES variance {b['pes_cap_pct']:+.1f} % at most")
    if b["effort_delta_db"] is not None:
        bl.append(f"peak |K S| <= without the DO {b['effort_delta_db']:+.2f} dB")
    if b.get("effort_var_cap_pct") is not None:
        bl.append(
            f"variance of u under the plant-input disturbance {b['effort_var_cap_pct']:+.1f} % at "
            "most"
        )
    if b.get("nrpe_3sigma_max") is not None:
        bl.append(
            f"NRPE 3-sigma (expected over the revolutions) <= {b['nrpe_3sigma_max']:.4g} (without "
            "the DO "
            f"{c.get('nrpe_3sigma_without', float('nan')):.4g})"
        )
    if b.get("rro_pp_max") is not None:
        bl.append(
            f"peak-to-peak steady-state runout error <= {b['rro_pp_max']:.4g} (without the DO "
            f"{c.get('rro_pp_without', float('nan')):.4g})"
        )
    if b.get("pes_3sigma_max") is not None:
        bl.append(
            f"PES 3-sigma under the disturbance set <= {b['pes_3sigma_max']:.4g} (without the DO "
            f"{b['pes_3sigma_without']:.4g})"
        )
    for x in b["rejection"]:
        bl.append(f"|S / S_0| <= {x['max_db']:.1f} dB at {x['freq_hz']:g} Hz")
    if b.get("uncertainty_hf") is not None:
        bl.append(
            f"robust Ms for a multiplicative uncertainty |delta| from {b['uncertainty']:g} to "
            f"{b['uncertainty_hf']:g} (corner {b['uncertainty_corner_hz']:g} Hz) (|S| + Ms "
            "|delta| |T| <= Ms)"
        )
    elif b["uncertainty"]:
        bl.append(
            f"robust Ms for a multiplicative uncertainty |delta| = {b['uncertainty']:g} "
            "(|S| + Ms |delta| |T| <= Ms)"
        )
    if b["variant_ms_db"]:
        bl.append(
            f"Ms on each of {len(b['variant_ms_db'])} population members <= its own Ms without "
            "the DO "
            f"{cs.variant_ms_delta_db:+.2f} dB"
        )
    return bl


def report_lines(d) -> list[str]:
    """The convex synthesis and its certificate (report.md) for a convex design."""
    r: ConvexResult = d.convex
    c = r.certificate
    cs = d.spec.convex
    bl = _bound_lines(r, cs)
    ob = r.objective
    out = [
        "## Convex synthesis (Youla parameter of the loop that runs)",
        "",
        "Every add-on DO that keeps the loop that runs stable is K = Q (1 + G Q)^-1 with Q stable "
        "and G the "
        "map from the DO's output to the measurement in the closed outer loop (full ZOH plant, "
        "delay); every "
        "closed-loop map is affine in Q, so the problem below is convex and its optimum is the "
        "best DO in the "
        f"basis ({r.basis}, {r.n_params} coefficients).",
        "",
        f'- objective (`convex.objective = "{ob["name"]}"`): {ob["description"]} (exact discrete '
        "H2 of the "
        "affine maps)",
        "- hard bounds, in the loop that runs: " + "; ".join(bl),
        f"- solver {r.solver}: status `{r.status}`, {r.rounds} round(s) of grid refinement / "
        "re-linearization, "
        f"{r.grid_points} grid points; bounds tightened by {cs.margin_db:g} dB in the solve (room "
        "for the order "
        "reduction); solve time printed by the CLI",
        "- residuals at the full-order optimum (worst excess over the dense grid, dB; negative: "
        "inside): "
        + ", ".join(
            f"{k} {v:+.3f}"
            for k, v in r.residuals.items()
            if isinstance(v, float) and not k.endswith("_cap")
        )
        + "".join(
            f", {k} {100 * v:+.3f} %"
            for k, v in r.residuals.items()
            if isinstance(v, float) and k.endswith("_cap")
        )
        + f"; solver iterations per round {r.residuals.get('solver_iterations')}",
        f"- full-order optimum: PES {r.optimum['pes_change_pct']:+.2f} %, output noise "
        f"{r.optimum['noise_change_pct']:+.2f} %"
        + (
            f", disturbance-set PES 3-sigma {ob['pes_3sigma_optimum']:.4g}"
            if "pes_3sigma_optimum" in ob
            else ""
        )
        + " (affine maps)",
        "",
        f"### From Q to C_DO: order {r.K_full.n} -> **{r.order}**",
        "",
        "Balanced truncation of K, lowest order first; accepted when the DO and the loop are "
        "stable, Ms is "
        f"at most {REDUCE_MS_DB} dB and PES at most {100 * REDUCE_PES:g} % above the full "
        "order's, and every bound "
        f"holds on the dense grid (to {CHECK_TOL_DB} dB). Orders rejected by the screen show the "
        "peak of |S| on "
        "the grid; the others the exact loop figures.",
        "",
        "| order | dropped HSV | Ms (dB) | Ms loss (dB) | PES loss | accepted | reason |",
        "|---:|---:|---:|---:|---:|---|---|",
    ]
    for s in r.reduction:
        out.append(
            f"| {s['order']} | {s['hsv_dropped']:.3g} | {s['ms_db']:.3f} | {s['ms_loss_db']:+.3f} "
            "| "
            f"{s['pes_loss_pct']:+.2f} % | {_yn(s['accepted'])} | {s['reason']} |"
        )
    return out + _certificate_lines(c, d.certificate.hinf_norm)


def _certificate_lines(c: dict, weighted_cost: float) -> list[str]:
    """The certificate of the realized convex DO, check by check, and the members' Ms."""
    out = ["", "### Certificate of the realized DO", ""]
    for name, ok, detail in certificate_checks(c):
        out.append(f"- {name}: **{_yn(ok)}** ({detail})")
    out += [
        f"- PES {c['pes_change_pct']:+.2f} %, output noise {c['noise_change_pct']:+.2f} %, Ms "
        f"{c['ms_db']:.3f} dB "
        "(realized DO, loop that runs)"
        + (
            f"; disturbance-set PES 3-sigma {c['pes_3sigma']:.4g} (without the DO "
            f"{c['pes_3sigma_without']:.4g}, "
            f"variance {c['dset_var_change_pct']:+.2f} %)"
            if "pes_3sigma" in c
            else ""
        )
        + (
            f"; runout error peak-to-peak {c['rro_pp']:.4g} (without the DO "
            f"{c['rro_pp_without']:.4g})"
            if "rro_pp" in c
            else ""
        )
        + (
            f"; NRPE 3-sigma {c['nrpe_3sigma']:.4g} (without the DO {c['nrpe_3sigma_without']:.4g})"
            if "nrpe_3sigma" in c
            else ""
        ),
        f"- the paper's weighted cost ||W (w - u_DO)||inf of this DO: {weighted_cost:.4f} "
        "(evaluated; "
        "the convex design does not minimize it)",
        f"- all checks passed: **{_yn(c['all_met'])}**",
        "",
    ]
    if c.get("variants"):
        out += [
            "| member | stable | Ms with DO (dB) | bound (dB) | met |",
            "|---|---|---:|---:|---|",
        ]
        for v in c["variants"]:
            bd = "-" if v["bound_db"] is None else f"{v['bound_db']:.3f}"
            out.append(
                f"| {v['name']} | {_yn(v['stable'])} | {v['ms_db']:.3f} | {bd} | {_yn(v['met'])} |"
            )
        out.append("")
    return out


def limit_lines(d) -> list[str]:
    """'Limit of performance' (report.md) for any design."""
    out = ["## Limit of performance", ""]
    if getattr(d, "fast", False):
        return out + [
            "Not computed: skipped by --fast (the convex limit-of-performance solve).",
            "",
        ]
    progress.stage("limit of performance (convex optimum of any DO in the loop that runs)")
    try:
        lp = limit_of_performance(d.sampled, d.spec)
    except Exception as e:  # an informational section: it never stops a report
        return out + [f"Not computed: {type(e).__name__}: {e}", ""]
    if "error" in lp:
        return out + [f"Not computed: {lp['error']}.", ""]
    out += [
        f"At the shipped DO's own Ms ({lp['ms_db']:.2f} dB, {lp['ms_change_db']:+.2f} dB against "
        "the loop without "
        f"the DO) and output noise ({lp['noise_change_pct']:+.1f} %), the best "
        f"{lp.get('figure', 'PES')} any DO "
        "in the basis "
        f"({lp['basis']}) reaches in the loop that runs is **{lp['optimum_pes_change_pct']:+.1f} "
        "%** (convex "
        f"optimum, `{lp['status']}`); the shipped DO gives {lp['shipped_pes_change_pct']:+.1f} %: "
        f"**{lp['fraction_pct']:.0f} %** of the attainable improvement.",
        "",
    ]
    return out


def cli_summary(d) -> str:
    """One line for ``dobgen design --out`` of a convex design (wall times: not in files)."""
    r = d.convex
    o = r.objective
    if o.get("pes_3sigma_without") and o.get("pes_3sigma_realized") is not None:
        # the objective's own figure: the headline PES above is the plant-input PES only
        w, x = o["pes_3sigma_without"], o["pes_3sigma_realized"]
        dset = (
            f"dobgen: disturbance set (objective {o.get('name')}): PES 3-sigma {x:.4g}, without "
            f"the DO {w:.4g} "
            f"({100 * (x / w - 1):+.1f} %)\n"
        )
    else:
        dset = ""
    return dset + (
        f"dobgen: convex synthesis {r.synthesis_time_s:.2f} s ({r.solver}, objective "
        f"{r.objective.get('name')}, "
        f"{r.rounds} round(s), "
        f"{r.grid_points} grid points), DO order {r.order} of {r.K_full.n}; certificate: "
        + (
            "all checks passed"
            if r.certificate["all_met"]
            else f"FAILED ({r.certificate['failed']})"
        )
    )
