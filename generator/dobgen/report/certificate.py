"""The H-infinity certificate section of report.md: figures, then every check with its verdict."""

from __future__ import annotations

from dobgen.hinf.certificate import Certificate
from dobgen.hinf.lmi import Synthesis
from dobgen.loop.method import YES

__all__ = ["report_lines"]


def _realization_lines(c: Certificate, discrete: bool) -> list[str]:
    """The reconstruction's conditioning and the DO's fastest pole."""
    lines = []
    k = c.conditioning
    if k:
        lines.append(
            f"- reconstruction: cond(I - X Y) = {k.get('cond_I_minus_XY', float('nan')):.3g}, "
            "cond X = "
            f"{k.get('cond_X', float('nan')):.3g}, cond Y = {k.get('cond_Y', float('nan')):.3g}; "
            "DO realization: "
            f"{k.get('realization', '?')}, {k.get('states', '?')} states"
            + (
                f" ({k['states_removed']} removed, relative error bound "
                f"{k['truncation_bound_rel']:.2g})"
                if k.get("states_removed")
                else ""
            )
        )
    if discrete and c.controller_max_pole_radius is not None:
        lines.append(
            f"- fastest DO pole: |z| = {c.controller_max_pole_radius:.6f}; natural frequency |ln "
            "z| fs / 2 pi "
            f"= {c.controller_max_pole_hz:.1f} Hz; largest pole angle arg(z) fs / 2 pi = "
            f"{c.controller_pole_angle_hz:.1f} Hz"
        )
    else:
        lines.append(f"- fastest DO pole: {c.controller_max_pole_hz:.1f} Hz")
    return lines


def report_lines(c: Certificate, syn: Synthesis, discrete: bool) -> list[str]:
    """The certificate section of report.md: figures, then every check with its verdict."""
    out = [
        "## Certificate",
        "",
        f"- solver: {c.solver}, status `{c.status}`, LMI strictness {c.lmi_tolerance:g}; "
        "solve time printed by `dobgen design` (kept out of this file so that it is reproducible)",
    ]
    for s in c.lmi_stages:
        out.append(
            f"  - {s['stage']}: status `{s['status']}`, gamma {s['gamma']:.6g}, largest constraint "
            f"violation {s['max_constraint_violation']:.2g}, {s['iterations']} iterations"
        )
    out.append(
        (
            f"- gamma: stage-1 optimum {c.gamma_opt:.4f}; returned DO bound {c.gamma:.4f} "
            f"(stage 2: gamma <= (1 + {syn.gamma_relax:g}) gamma_opt, [[X, I], [I, Y]] >= "
            f"{syn.xy_margin:g} I, "
            "X, Y bounded)"
        )
        if syn.regularized
        else f"- gamma: {c.gamma:.4f} (stage 1 only)"
    )
    if syn.route == "bilinear":
        out.append(
            "- the discrete LMIs were solved on the bilinear image z = (1 + s)/(1 - s) of the "
            "plant "
            "(same H-inf norm and stability), the DO mapped back exactly"
        )
    brl = f"{c.gamma_brl:.6f}" if c.gamma_brl is not None else "not established"
    out.append(
        f"- ||T_zw||inf recomputed from the reconstructed DO: {c.hinf_norm:.6f} at "
        f"{c.hinf_peak_hz:.1f} Hz "
        f"(Hamiltonian level sets; refined sweep {c.hinf_norm_sweep:.6f}); verified "
        "bounded-real-lemma "
        f"bound: {brl}"
    )
    if discrete:
        out.append(
            f"- closed loop T_zw stable: **{'yes' if c.closed_loop_stable else 'NO'}**, spectral "
            "radius "
            f"{c.spectral_radius:.6f} ({len(c.closed_loop_poles)} poles, listed in design.json)"
        )
    else:
        out.append(
            f"- closed loop T_zw stable: **{'yes' if c.closed_loop_stable else 'NO'}**, spectral "
            "abscissa "
            f"{c.spectral_abscissa:.4g} rad/s ({len(c.closed_loop_poles)} poles, listed in "
            "design.json)"
        )
    out.append(
        f"- min eig X = {c.min_eig_X:.3e}, min eig Y = {c.min_eig_Y:.3e}, min eig [[X, I], [I, "
        "Y]] = "
        f"{c.min_eig_XIY:.3e} (scaled problem"
        + ("" if discrete else f", time scale {syn.scaling_w0:.4g} rad/s")
        + ")"
    )
    out += _realization_lines(c, discrete)
    out.append(f"- Riccati cross-check: {c.riccati_note}")
    for e in c.extra_channels:
        out.append(
            f"- extra channel {e['label']}: norm {e['norm']:.4f} against bound {e['bound']:g}: "
            f"{'met' if e['met'] else 'NOT met'}"
        )
    out += ["", "| check | verdict | detail |", "|---|---|---|"]
    for ch in c.verdicts:
        v = ch.verdict if ch.verdict == YES else f"**{ch.verdict.upper()}**"
        out.append(f"| {ch.name} | {v} | {ch.detail} |")
    return out + [""]
