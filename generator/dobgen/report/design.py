"""report.md: Table 2 beside the paper's values, the loop that runs, the method's sections."""

from __future__ import annotations

from collections.abc import Callable

from dobgen.loop.data import report_lines as frd_lines
from dobgen.loop.method import YES
from dobgen.pipeline.design import Design
from dobgen.pipeline.verdicts import do_stability
from dobgen.report.certificate import report_lines as certificate_lines
from dobgen.report.convex import limit_lines
from dobgen.report.convex import report_lines as convex_lines
from dobgen.report.population import render as population_section
from dobgen.report.robust import ms_limit_lines
from dobgen.report.robust import report_lines as robust_lines
from dobgen.spec.checks import sampling_notes

__all__ = ["METHOD_SECTIONS", "PAPER_TABLE2", "checks_lines", "register_section", "render_report"]

# Table 2 of the paper (Case 1, HDD), for comparison only: nothing is tuned to it.
PAPER_TABLE2 = {
    "fc_hz": (914, 1377),
    "gm_db": (12.4, 17.2),
    "pm_deg": (52.6, 65.3),
    "fs_hz": (784, 1580),
    "ms_db": (3.48, 1.67),
    "mt_db": (17.6, 12.8),
    "pes": (0.307, 0.243),
}
ROWS = (
    ("fc_hz", "f_c (Hz)", "gain crossover of the open loop", "{:.1f}"),
    ("gm_db", "GM (dB)", "gain margin", "{:.2f}"),
    (
        "pm_deg",
        "PM at the worst crossing (deg)",
        "phase margin at the worst gain crossover",
        "{:.2f}",
    ),
    ("fs_hz", "f_s (Hz)", "first 0 dB up-crossing of abs(S)", "{:.1f}"),
    ("ms_db", "M_S (dB)", "peak of abs(S)", "{:.2f}"),
    ("mt_db", "M_T (dB)", "peak of abs(P/(1+L)), dB of output unit per input unit", "{:.2f}"),
)


def _f(fmt, v):
    if isinstance(v, float) and v != v:  # NaN: two independent computations disagreed
        return "not established"
    return fmt.format(v) if isinstance(v, (int, float)) else str(v)


def _table2(d: Design) -> list[str]:
    m0, m1 = d.without.as_dict(), d.with_do.as_dict()
    opt = d.with_do_opt.as_dict() if d.with_do_opt else None
    is_hdd = d.spec.name.startswith("hdd")
    out = [
        "## Frequency characteristics (Table 2), continuous loop",
        "",
        "Continuous loop on the full plant P. The DO column is the returned (regularized) DO; "
        "the stage-1 column is the near-optimal LMI solution, shown for reference"
        + (
            "."
            if opt or not getattr(d.synthesis, "regularized", False)
            else " (not shown here: its reconstruction does not stabilize the loop, as near the "
            "optimum "
            "I - X Y is nearly singular)."
        ),
        "",
    ]
    hdr = "| figure | without C_DO | with C_DO | stage-1 C_DO |"
    sep = "|---|---:|---:|---:|"
    if is_hdd:
        hdr += " paper without | paper with |"
        sep += "---:|---:|"
    out += [hdr + " definition |", sep + "---|"]
    for key, label, defin, fmt in ROWS:
        o = _f(fmt, opt[key]) if opt else "-"
        row = f"| {label} | {_f(fmt, m0[key])} | {_f(fmt, m1[key])} | {o} |"
        if is_hdd:
            row += f" {PAPER_TABLE2[key][0]} | {PAPER_TABLE2[key][1]} |"
        out.append(row + f" {defin} |")
    row = f"| PES variance | {m0['pes_var']:.4e} | {m1['pes_var']:.4e} | " + (
        f"{opt['pes_var']:.4e} |" if opt else "- |"
    )
    if is_hdd:
        row += f" {PAPER_TABLE2['pes'][0]} | {PAPER_TABLE2['pes'][1]} |"
    out.append(row + " unit white noise at the plant input, continuous closed loop ZOH at fs |")
    pes_opt = (100 * (1 - opt["pes_var"] / m0["pes_var"])) if opt else None
    out += [
        "",
        f"PES variance improvement on this idealized continuous loop: "
        f"**{d.continuous_pes_improvement_pct:.1f} %** with the returned DO"
        + (f", {pes_opt:.1f} % with the stage-1 DO" if opt else "")
        + (" (paper: 20.9 %, accumulated-PES ratio 0.243/0.307)." if is_hdd else "."),
        "",
    ]
    if is_hdd:
        out += [
            "The paper's *with C_DO* column (fc 1377 Hz, PM 65 deg, Ms 1.67 dB) does not follow "
            "from the "
            "stated problem: the optimal DO shapes S like 1/W at low frequency and leaves the "
            "crossover "
            "nearly alone. Its M_T values are in units the paper does not state; ours are in the "
            "model's "
            "units. Nothing here is tuned to the paper's numbers.",
            "",
        ]
    return out


SAMPLED_ROWS = (
    ("stable", "stable", "{}"),
    ("spectral_radius", "spectral radius", "{:.6f}"),
    ("fc_hz", "f_c (Hz)", "{:.1f}"),
    ("gm_db", "GM (dB)", "{:.2f}"),
    ("pm_deg", "PM at the worst crossing (deg)", "{:.2f}"),
    ("fs_hz", "f_s (Hz)", "{:.1f}"),
    ("ms_db", "M_S (dB)", "{:.2f}"),
    ("mt_db", "M_T (dB)", "{:.2f}"),
    ("pes_var", "PES variance", "{:.4e}"),
    ("pes_rms", "PES RMS", "{:.4e}"),
)


def _form(s: dict, impl) -> str:
    """The outer-loop form by what runs (a delayed current estimator is the prediction
    estimator)."""
    f = s.get("checks", {}).get("outer_loop_form")
    if f and f["running"] != f["requested"]:
        return f"`{f['running']}` (spec: `{f['requested']}`; {f['detail']})"
    return f"`{impl.outer_loop}`"


def _sampled(d: Design) -> list[str]:
    s = d.sampled.as_dict()
    impl = d.spec.implementation
    dist = d.spec.disturbance
    dtxt = (
        "unit white noise"
        if dist.kind == "white"
        else f"unit white noise through a {dist.order}-pole low-pass at "
        f"{dist.corner_rad_s / 2 / 3.141592653589793:g} Hz"
    )
    how = (
        "the DO designed in discrete time"
        if d.domain == "discrete"
        else f"the continuous DO discretized with {impl.discretization.upper()}"
    )
    out = [
        "## The loop that runs (sampled data)",
        "",
        f"Plant ZOH at {d.spec.sample_rate_hz:g} Hz, outer loop {_form(s, impl)} in discrete "
        f"time, {how}, "
        f"computation delay {s['delay_samples']} sample(s); disturbance at the plant input: "
        f"{dtxt}.",
        "",
        "| figure | without DO | with DO |",
        "|---|---:|---:|",
    ]
    for k, label, fmt in SAMPLED_ROWS:
        out.append(f"| {label} | {_f(fmt, s['without'][k])} | {_f(fmt, s['with'][k])} |")
    pes_txt = _f("{:+.2f} %", -s["pes_improvement_pct"])
    out += [
        "",
        f"PES variance change with the DO: **{pes_txt}**; Ms change "
        f"{_f('{:+.2f} dB', s['ms_increase_db'])}.",
        "",
    ]
    for w in s.get("warnings", []) + do_stability(d.sampled.K_d):
        out += [f"**Warning:** {w}.", ""]
    for key, label in (
        ("ms_without", "Ms without the DO, two ways"),
        ("ms_with", "Ms with the DO, two ways"),
        ("pes", "PES variance, two ways"),
        ("outer_targets", "outer-loop targets on the loop that runs"),
    ):
        chk = s.get("checks", {}).get(key)
        if chk:
            out.append(f"- {label}: {chk['verdict']} ({chk.get('detail', '')})")
    out += [
        "",
        "|S_with / S_without|: "
        + ", ".join(f"{k} Hz: {v:+.2f} dB" for k, v in s["s_ratio_db"].items())
        + ".",
        "",
        _time_domain_line(d, s),
        "",
    ]
    for nb in s["narrowband"]:
        out.append(
            f"Narrowband: a sinusoidal input disturbance at {nb['freq_hz']:g} Hz (W_peak depth "
            f"{nb['weight_depth_db']:g} dB) is changed by {nb['s_ratio_db']:+.2f} dB by the DO "
            f"(frequency response) and {nb['time_domain_db']:+.2f} dB (time-domain simulation)"
            + (
                f"; the bound gamma / abs(W) at {nb['freq_hz']:g} Hz is {nb['target_db']:+.2f} dB: "
                f"**{'met' if nb['met'] else 'NOT met'}**."
                if "target_db" in nb
                else "."
            )
            + " The weight is discretized section by section, each prewarped at its own frequency."
        )
    if s["narrowband"]:
        out.append("")
    return out


def _time_domain_line(d: Design, s: dict) -> str:
    td = s["time_domain"]
    if td.get("skipped"):
        return (
            f"Time-domain check: not run ({td['skipped']}); the PES variance is the closed "
            "loop's impulse-response energy alone (not established two ways)."
        )
    return (
        f"Time-domain check: a sample-by-sample simulation of the loop, {td['samples']} samples "
        "of a "
        f"random-phase multisine (flat spectrum, period {td['period']}; variance over the last "
        "period) "
        "gives a PES variance ratio "
        f"{td['ratio']:.4f} against {d.sampled.with_do.pes_var / d.sampled.without.pes_var:.4f} "
        "from the closed "
        f"loop's impulse-response energy ({s['time_vs_frequency_ratio_error_pct']:+.2f} %)."
    )


def _baselines(rows) -> list[str]:
    out = [
        "## Baselines in the same sampled loop",
        "",
        "| DO | stable | GM (dB) | PM at the worst crossing (deg) | M_S (dB) | PES variance "
        "| change | note |",
        "|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['label']} | {r['stable']} | {r['gm_db']:.2f} | {r['pm_deg']:.2f} | "
            f"{r['ms_db']:.2f} | "
            f"{r['pes_var']:.4e} | {r['pes_change_pct']:+.2f} % | {r['note']} |"
        )
    return out + [""]


def _hinf_lines(d: Design) -> list[str]:
    return certificate_lines(d.certificate, d.synthesis, bool(d.G.dt))


def checks_lines(d: Design) -> list[str]:
    """The checks of a method without a section of its own: every check and its verdict."""
    out = [f"## Certificate ({d.do.method})", "", "| check | verdict | detail |", "|---|---|---|"]
    for ch in d.do.checks:
        v = ch.verdict if ch.verdict == YES else f"**{ch.verdict.upper()}**"
        out.append(f"| {ch.name} | {v} | {ch.detail} |")
    return out + [""]


METHOD_SECTIONS: dict[str, Callable[[Design], list[str]]] = {
    "hinf": _hinf_lines,
    "convex": convex_lines,
}


def register_section(method: str, lines: Callable[[Design], list[str]]) -> None:
    """The report section of a DO method (default: :func:`checks_lines`)."""
    METHOD_SECTIONS[method] = lines


PLOT_NAMES = ("weights.png", "open_loops.png", "nyquist.png", "sensitivity.png", "torque.png",
              "pes.png")  # fmt: skip


def render_report(
    d: Design, baselines=None, plots: list[str] | None = None, relaxed: tuple = ()
) -> str:
    """report.md of a design.

    Parameters
    ----------
    d : Design
    baselines : list of dict, optional
        The rows of ``compare_baselines`` (``--compare``).
    plots : list of str, optional
        The plot files written beside the report (None: none were written, e.g. the report
        printed to the terminal, or a core install without matplotlib; the section says so).
    relaxed : tuple of str
        The outer-loop targets ``dobgen design --relax`` changed (stated in their own section).
    """
    sp = d.spec
    out = [
        f"# dobgen design report: {sp.name}",
        "",
        sp.description,
        "",
        f"Spec SHA-256: `{sp.sha256}`  ",
        f"Sample rate: {sp.sample_rate_hz:g} Hz; synthesis domain: **{d.domain}**",
        "",
    ]
    out += [f"Note: {n}." for n in sampling_notes(sp)] + ([""] if sampling_notes(sp) else [])
    if getattr(d, "fast", False):
        out += [
            f"**Designed with --fast:** skipped {' and '.join(d.skipped)} (reported below as not "
            "established or not computed); the DO and every figure are those of a full run.",
            "",
        ]
    if relaxed:
        out += [
            "## Outer-loop targets relaxed",
            "",
            "The spec's outer-loop targets are not reachable; designed with `--relax` on the "
            "nearest reachable set the target search found: " + "; ".join(relaxed) + ".",
            "",
        ]
    if sp.notes:
        out += ["## Model and assumptions", "", sp.notes.strip(), ""]
    if d.with_do is not None:
        out += _table2(d)
    out += _sampled(d)
    if d.ms_search and d.ms_search.get("kind") == "robust":
        out += robust_lines(d.ms_search)
    elif d.ms_search:
        out += ms_limit_lines(d.ms_search)
    if d.frd_check:
        out += frd_lines(d.frd_check)
    if baselines:
        out += _baselines(baselines)
    out += METHOD_SECTIONS.get(d.do.method, checks_lines)(d)
    out += limit_lines(d)
    if d.population is not None:
        out += population_section(d.population).splitlines() + [""]
    shown = (
        ", ".join(plots)
        if plots
        else (
            "none written (`dobgen design --out DIR` writes "
            + ", ".join(PLOT_NAMES)
            + " with matplotlib, `pip install dobgen[plots]`)"
        )
    )
    out += ["## Plots", "", shown, ""]
    return "\n".join(out)
