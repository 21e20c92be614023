"""The population section of report.md, the text ``dobgen verify`` prints, and its plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dobgen.loop.population import PopulationReport
from dobgen.pipeline.design_json import _clean

__all__ = ["PNG_META", "figure", "headline", "make_plots", "render", "write_outputs"]


def _g(x, fmt="{:.3g}"):
    return fmt.format(x) if isinstance(x, (int, float)) and np.isfinite(x) else "-"


def _uncertainty_lines(u: dict | None) -> list[str]:
    """The robust-stability test of the uncertainty fitted from the members."""
    if u is None:
        return []
    verdict = {True: "holds", False: "does not hold"}
    return [
        "",
        f"Multiplicative uncertainty fitted from the members, |delta(w)| = max_i |P_i / P - 1| "
        f"(largest {u['max_delta']:.3g} at {u['max_delta_hz']:.0f} Hz), robust-stability test "
        f"max |delta T| < 1 on a {u['grid_points']}-point grid: with the DO "
        f"{u['with']['max_delta_T']:.3f} at {u['with']['at_hz']:.0f} Hz "
        f"({verdict[u['with']['robustly_stable']]}), outer loop alone "
        f"{u['without']['max_delta_T']:.3f} "
        f"({verdict[u['without']['robustly_stable']]}). Where it holds, stability is guaranteed "
        "for every "
        "plant inside that envelope (not only the members), on the grid"
        + (
            ""
            if u["same_unstable_poles"]
            else "; not applicable: the members differ in unstable poles"
        )
        + ".",
    ]


def render(rep: PopulationReport) -> str:
    """The population section of report.md (and the text ``dobgen verify`` prints)."""
    s = rep.summary()
    n = s["members"]
    w0, w1 = s["without"], s["with"]
    chans = ", ".join(rep.channels) + (", repeatable runout" if rep.has_runout else "")
    out = [
        "## Population verification (the loop that runs on every member)",
        "",
        f"{n} plants (nominal first); the discrete outer loop and DO are the nominal design's, "
        "the plant of "
        f"each member is its ZOH model; disturbances: {chans}. Figures are evaluated on these "
        "members only "
        "(sampled, not guaranteed between them).",
        "",
        f"Stable: **{w1['stable']} / {n}** with the DO, {w0['stable']} / {n} with the outer loop "
        "alone.",
    ]
    if w1["unstable_members"]:
        out.append(f"Unstable with the DO: {', '.join(w1['unstable_members'])}.")
    out += ["", "| figure (over stable members) | | without DO | with DO |", "|---|---|---:|---:|"]
    rows = (
        ("ms_db", "M_S (dB)", "{:.2f}"),
        ("gm_db", "GM (dB)", "{:.2f}"),
        ("pm_deg", "PM at the worst crossing (deg)", "{:.1f}"),
        ("pes_var", "PES variance (plant-input noise)", "{:.4e}"),
        ("pes_3sigma_exact", "PES 3-sigma, exact", "{:.4e}"),
        ("pes_3sigma_sim", "PES 3-sigma, simulated", "{:.4e}"),
    )
    if rep.sectors_per_rev:
        rows += (
            (
                "nrpe_3sigma_exact",
                f"NRPE 3-sigma, exact (expected over {rep.revolutions} rev)",
                "{:.4e}",
            ),
            ("nrpe_3sigma_sim", f"NRPE 3-sigma, simulated ({rep.revolutions} rev)", "{:.4e}"),
            ("rpe_pp_sim", "RPE peak-to-peak, simulated", "{:.4e}"),
        )
    if rep.has_runout:
        rows += (("rro_pp_exact", "RRO error peak-to-peak, exact", "{:.4e}"),)
    worse_is_low = {"gm_db", "pm_deg"}
    for key, label, fmt in rows:
        a, b = w0[key], w1[key]
        wk = "min" if key in worse_is_low else "max"
        out.append(f"| {label} | worst | {_g(a.get(wk), fmt)} | {_g(b.get(wk), fmt)} |")
        out.append(f"| | mean | {_g(a.get('mean'), fmt)} | {_g(b.get('mean'), fmt)} |")
        out.append(
            f"| | p50 / p95 | {_g(a.get('p50'), fmt)} / {_g(a.get('p95'), fmt)} | "
            f"{_g(b.get('p50'), fmt)} / {_g(b.get('p95'), fmt)} |"
        )
    out += _uncertainty_lines(rep.uncertainty)
    out += [
        "",
        "Worst-case Ms with the DO minus worst-case Ms without: "
        f"**{_g(s['worst_ms_increase_db'], '{:+.2f}')} dB**"
        f" (worst members: {w1['worst_ms_member']} with, {w0['worst_ms_member']} without). "
        f"Worst-case PES variance change: **{_g(s['worst_pes_change_pct'], '{:+.1f}')} %**; per "
        "member: "
        f"mean {_g(s['per_member_pes_change_pct'].get('mean'), '{:+.1f}')} %, worst "
        f"{_g(s['per_member_pes_change_pct'].get('max'), '{:+.1f}')} %.",
        "",
        "| member | stable w/o / with | Ms w/o | Ms with | PES change % | parameters |",
        "|---|---|---:|---:|---:|---|",
    ]
    for r in rep.results:
        out.append(
            f"| {r.name} | {r.without.stable} / {r.with_do.stable} | "
            f"{_g(r.without.ms_db, '{:.2f}')} | "
            f"{_g(r.with_do.ms_db, '{:.2f}')} | {_g(r.pes_change_pct, '{:+.1f}')} | "
            f"{', '.join(f'{k} {v:.4g}' for k, v in r.params) or '-'} |"
        )
    out += [
        "",
        "Plots (with --out): population_members.png (Ms and PES per member), "
        "population_sensitivity.png "
        "(envelope of |S| with and without the DO).",
    ]
    return "\n".join(out) + "\n"


def headline(rep: PopulationReport) -> str:
    """The one-line summary the CLI prints on stderr."""
    s = rep.summary()
    n = s["members"]
    head = (
        f"dobgen: population of {n}: stable with the DO {s['with']['stable']}/{n} (outer loop "
        "alone "
        f"{s['without']['stable']}/{n})"
    )
    if not s["all_stable_with_do"] or s["without"]["stable"] != n:
        # no worst case over the population: Ms of an unstable loop is unbounded (the report's
        # tables
        # give the figures over the stable members, labelled as such)
        bad = s["with"]["unstable_members"]
        return (
            head
            + (
                f"; unstable with the DO: {', '.join(bad[:5])}{' ...' if len(bad) > 5 else ''}"
                if bad
                else ""
            )
            + "; no worst-case figures (an unstable member's Ms is unbounded)"
        )
    return (
        head + f"; worst-case Ms {_g(s['with']['ms_db'].get('max'), '{:.2f}')} dB vs "
        f"{_g(s['without']['ms_db'].get('max'), '{:.2f}')} dB alone "
        f"({_g(s['worst_ms_increase_db'], '{:+.2f}')} dB); "
        f"worst-case PES variance {_g(s['worst_pes_change_pct'], '{:+.1f}')} %"
    )


def figure(rows: int = 1, cols: int = 1, **kw):
    """A matplotlib Figure and its axes (no pyplot, no backend switch), or None without
    matplotlib."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return None
    fig = Figure(figsize=kw.pop("figsize", (9, 5)))
    return fig, fig.subplots(rows, cols, **kw)


PNG_META = {"Software": None}  # byte-identical PNGs


def make_plots(rep: PopulationReport, outdir: Path) -> list[Path]:
    """Ms and PES per member, and the |S| envelope (PNG); nothing without matplotlib."""
    if figure() is None:
        return []
    outdir = Path(outdir)
    res = rep.results
    x = np.arange(len(res))
    files = []
    fig, ax = figure(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(x, [r.without.ms_db for r in res], "o", label="outer loop alone")
    ax[0].plot(
        x, [r.with_do.ms_db if r.with_do.stable else np.nan for r in res], "s", label="with DO"
    )
    ax[0].set_ylabel("Ms (dB)")
    ax[0].legend()
    ax[1].plot(x, [r.without.pes_var for r in res], "o", label="outer loop alone")
    ax[1].plot(
        x, [r.with_do.pes_var if r.with_do.stable else np.nan for r in res], "s", label="with DO"
    )
    ax[1].set_ylabel("PES variance")
    ax[1].set_xlabel("member (0 = nominal)")
    unst = [i for i, r in enumerate(res) if not r.with_do.stable]
    for i in unst:
        ax[0].axvline(i, color="r", alpha=0.3)
    fig.tight_layout()
    files.append(outdir / "population_members.png")
    fig.savefig(files[-1], dpi=90, metadata=PNG_META)
    e = rep.envelope
    fig, ax = figure(figsize=(9, 4.5))
    ax.fill_between(
        e.freq_hz, e.s_min_without, e.s_max_without, alpha=0.3, label="outer loop alone"
    )
    ax.fill_between(e.freq_hz, e.s_min_with, e.s_max_with, alpha=0.3, label="with DO")
    ax.semilogx(e.freq_hz, e.s_nominal_with, "k", lw=0.8, label="nominal, with DO")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|S| (dB)")
    ax.set_title("envelope of |S| over the population")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    files.append(outdir / "population_sensitivity.png")
    fig.savefig(files[-1], dpi=90, metadata=PNG_META)
    return files


def write_outputs(rep: PopulationReport, outdir: Path) -> None:
    """Write population.json, population.md and the plots into ``outdir`` (a staging directory)."""
    outdir = Path(outdir)
    (outdir / "population.json").write_text(
        json.dumps(_clean(rep.as_dict()), indent=1, sort_keys=True) + "\n"
    )
    (outdir / "population.md").write_text(render(rep))
    make_plots(rep, outdir)
