"""codegen.md: the figures of a generated controller (loop, candidates, errors, size), Markdown."""

from __future__ import annotations

from dobgen.codegen.realization import pes_loss_pp

__all__ = ["render_codegen_report"]


def _fmt_loop(x: dict) -> str:
    w = x["with"]
    return (
        f"{w['stable']} | {w['spectral_radius']:.6f} | {w['ms_db']:.2f} | {w['gm_db']:.2f} | "
        f"{w['pm_deg']:.1f} | {-x['pes_improvement_pct']:+.2f} %"
    )


def _loop_section(prefix: str, f: dict) -> list[str]:
    s = f["sampled_float64"]
    lines = [
        f"# {prefix}: generated controller",
        "",
        f"Format {f['format']}, realization **{f['realization']}** (requested: "
        f"{f['realization_requested']}), "
        f"discretization {f['discretization']}, orders C {f['order_C']} / DO {f['order_DO']}; "
        "input full "
        f"scale {f['y_full_scale']:g}, output full scale {f['u_full_scale']:.6g}; DO switch ramp "
        f"{f['do_ramp_samples']} samples.",
        "",
        "## Sampled-data loop that runs (plant ZOH at fs, these discrete controllers in "
        "float64, delay "
        f'{f["delay_samples"]}, disturbance model "{f["disturbance"]}")',
        "",
        "| | without DO | with DO |",
        "|---|---:|---:|",
        f"| stable | {s['without']['stable']} | {s['with']['stable']} |",
        f"| spectral radius | {s['without']['spectral_radius']:.6f} | "
        f"{s['with']['spectral_radius']:.6f} |",
        f"| Ms (dB) | {s['without']['ms_db']:.2f} | {s['with']['ms_db']:.2f} |",
        f"| GM (dB) | {s['without']['gm_db']:.2f} | {s['with']['gm_db']:.2f} |",
        f"| PM (deg) | {s['without']['pm_deg']:.1f} | {s['with']['pm_deg']:.1f} |",
        f"| PES variance | {s['without']['pes_var']:.5e} | {s['with']['pes_var']:.5e} |",
        "",
        f"PES variance change with the DO: {-s['pes_improvement_pct']:+.2f} %.",
    ]
    if s["pes_improvement_pct"] < 0:
        lines += [
            "",
            "**Warning:** the discretized DO makes the sampled loop *worse* than the outer loop "
            "alone. The continuous design does not survive this discretization at this rate; try "
            "`--discretization tustin`.",
        ]
    return lines


def _order_section(f: dict) -> list[str]:
    s = f["sampled_float64"]
    if not f.get("sampled_full_DO"):
        return ["", f"Note: {f['order_note']}."] if f.get("order_note") else []
    lines = [
        "",
        "### DO order reduction (the loop that runs, with the DO)",
        "",
        "| DO | stable | spectral radius | Ms (dB) | GM (dB) | PM (deg) | PES variance |",
        "|---|---|---:|---:|---:|---:|---:|",
        f"| full | {_fmt_loop(f['sampled_full_DO'])} |",
        f"| reduced to order {f['order_DO']} | {_fmt_loop(s)} |",
        "",
        f"A-posteriori H-inf error of the truncation {f['truncation_error_hinf']:.4g}.",
    ]
    st = f.get("settings", {})
    if "max_pes_loss_pct" in st:
        full, red = f["sampled_full_DO"], s
        lines += [
            "",
            f"Accepted: Ms change {red['with']['ms_db'] - full['with']['ms_db']:+.2f} dB "
            "(allowed "
            f"{st['max_ms_loss_db']['value']:g}, {st['max_ms_loss_db']['source']}); PES "
            "improvement lost "
            f"{pes_loss_pp(full, red):.2f} percentage points (allowed "
            f"{st['max_pes_loss_pct']['value']:g}, {st['max_pes_loss_pct']['source']}; the "
            "full loop's "
            f"{full['pes_improvement_pct']:.2f} % reduction minus the reduced loop's "
            f"{red['pes_improvement_pct']:.2f} %).",
        ]
    return lines


def _settings_section(f: dict) -> list[str]:
    st = f.get("settings", {})
    if not st:
        return []
    lines = [
        "",
        "## Codegen settings",
        "",
        "Each value and where it came from: `cli` (a command-line option), `argument` (the "
        "Python "
        "API), `spec` (the spec's `[codegen]` table, carried in design.json) or `default`.",
        "",
        "| setting | value | from |",
        "|---|---|---|",
    ]
    lines += [
        f"| {k} | {'-' if v['value'] is None else v['value']} | {v['source']} |"
        for k, v in st.items()
    ]
    return lines


def _candidates_section(f: dict) -> list[str]:
    fixed = f["format"] != "float32"
    unit = "LSB" if fixed else "output units"
    lines = [
        "",
        "Hankel singular values of the discrete DO: "
        + ", ".join(f"{v:.4g}" for v in f["hankel_singular_values_DO"]),
        "",
        "## Realization candidates",
        "",
        "Worst-case output error bound against the exact controller for |y| <= full scale "
        f"({unit}; "
        + (
            "rounding + coefficient quantization"
            if fixed
            else "float32 rounding incl. coefficients"
        )
        + "), and instructions per step predicted by the model calibrated on `dobgen pil`. "
        + (
            f"Error budget {f['error_budget']:.4g} {unit} ({f['error_budget_text']})."
            if f["realization_requested"] == "auto"
            else f"No error budget: realization {f['realization_requested']} was requested."
        ),
        "",
        "| realization | error bound | rounding | coefficients | MACs | rows | states | M4F "
        "instr | M0 instr | |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for c in f["candidates"]:
        if not c["available"]:
            lines.append(
                f"| {c['structure']} | - | - | - | - | - | - | - | - | not possible: {c['why']} |"
            )
            continue
        mark = (
            "**chosen**"
            if c["structure"] == f["realization"]
            else ("over budget" if c["bound"] > f["error_budget"] * (1 + 1e-12) else "")
        )
        pi = c["predicted_instructions"]
        lines.append(
            f"| {c['structure']} | {c['bound']:.4g} | {c['rounding_bound']:.4g} | "
            f"{c['coefficient_bound']:.4g} | {c['macs']} | {c['rows']} | {c['states']} | "
            f"{pi['m4f']:.0f} | "
            f"{pi['m0']:.0f} | {mark} |"
        )
    lines.append("")
    return lines


def _determined_section(f: dict) -> list[str]:
    """Which coefficients of the chosen realization another machine may round differently."""
    chosen = [
        c for c in f["candidates"] if c.get("available") and c["structure"] == f["realization"]
    ]
    if not chosen or "undetermined_coefficients" not in chosen[0]:
        return []
    und = chosen[0]["undetermined_coefficients"]
    fmt = f["format"]
    lines = ["## Reproducibility", ""]
    if not und:
        lines.append(
            f"Every coefficient of the {f['realization']} realization is determined to {fmt} "
            "precision: a 1e-10 relative change of the design rounds none of them differently."
        )
    else:
        lines.append(
            f"{len(und)} coefficient(s) of the {f['realization']} realization are not determined "
            f"by the design to {fmt} precision (a 1e-10 relative change of the design, such as "
            "another machine's roundoff, may round them differently):"
        )
        lines.append("")
        lines += [f"- {u}" for u in und[:10]]
        if len(und) > 10:
            lines.append(f"- ... and {len(und) - 10} more (codegen.json lists them all)")
    lines.append("")
    return lines


def _float32_errors(f: dict) -> list[str]:
    return [
        f"Float32 against float64 (the operation-order model over the test vectors): max "
        f"{f['err_vs_float64_max_abs']:.3g}, RMS {f['err_vs_float64_rms_abs']:.3g} (relative "
        "to max |u|: "
        f"{f['err_vs_float64_max_rel']:.3g}); asserted bound {f['f32_bound_abs']:.3g} + "
        f"{f['f32_bound_rel']:.3g} |u|"
        + ("" if f["bounded"] else " (a part is marginal: over the test horizon only)")
        + "."
    ]


def _fixed_errors(f: dict) -> list[str]:
    per = ", ".join(f"{k} {v:.2f}" for k, v in f["err_vs_float64_max_lsb_by_scenario"].items())
    return [
        f"Against the exact float64 controller: max {f['err_vs_float64_max_lsb']:.2f} LSB "
        f"({per}), RMS "
        f"{f['err_vs_float64_rms_lsb']:.3f} LSB; bound {f['predicted_error_lsb']:.2f} LSB = "
        f"{f['rounding_bound_lsb']:.2f} rounding + {f['coefficient_bound_lsb']:.2f} "
        "coefficient "
        "quantization + 0.5 DO ramp.",
        "Error-maximizing input (a search: the full-scale sign sequence of the "
        "coefficient-error "
        f"impulse response, then {f['err_search']['evaluations'] - 2} single sign flips kept "
        "when "
        f"they raise the error, over {f['err_search']['length']} samples): max "
        f"{f['err_search']['max_lsb']:.2f} LSB found, bound {f['predicted_error_lsb']:.2f} LSB "
        f"({100 * f['err_search']['max_lsb'] / f['predicted_error_lsb']:.0f} % of it). The "
        '"worst" test vector is the l1-worst sign sequence of u itself (it drives |u| to its '
        "bound), not of the error.",
        f"Rounding alone (against float64 with the quantized coefficients): max "
        f"{f['rounding_err_max_lsb']:.2f} LSB (bound {f['rounding_bound_lsb'] + 0.5:.2f}).",
        "Largest node magnitude (analytic, quantized coefficients and rounding included, "
        "|y| <= full "
        f"scale): {f['node_peak']:.9f} of full scale, so no state saturates.",
        "Quantized coefficients: controller spectral radius "
        f"{f['controller_spectral_radius']:.6f}, "
        f"frequency-response error {f['coef_freq_error_rel']:.3g} (relative), PES change "
        "against the "
        f"float64 discrete design {f['pes_degradation_pct']:+.4f} %.",
    ]


def _size_section(f: dict) -> list[str]:
    cs = f["code_size"]
    if not cs.get("measured"):
        return ["", f"Code size not measured: {cs['why']}."]
    return [
        "",
        "| code size (bytes, -Os) | text | data | bss |",
        "|---|---:|---:|---:|",
        f"| Cortex-M4F | {cs['m4f']['text']} | {cs['m4f']['data']} | {cs['m4f']['bss']} |",
        f"| Cortex-M0 | {cs['m0']['text']} | {cs['m0']['data']} | {cs['m0']['bss']} |",
    ]


def render_codegen_report(prefix: str, f: dict) -> str:
    """codegen.md of the controller ``prefix`` from its figures ``f`` (codegen.json)."""
    errors = _float32_errors(f) if f["format"] == "float32" else _fixed_errors(f)
    lines = (
        _loop_section(prefix, f)
        + _order_section(f)
        + _settings_section(f)
        + _candidates_section(f)
        + _determined_section(f)
        + errors
        + _size_section(f)
    )
    return "\n".join(lines) + "\n"
