"""What ``dobgen design --out`` writes, for the CLI and the API alike.

:func:`write_outputs` writes design.json (:mod:`dobgen.pipeline.design_json`), report.md,
the plots of the design and, with a population, the population plots into a directory
(the caller's staging directory: nothing else is touched).  :func:`summary_lines` are the
lines ``dobgen design --out`` prints after writing (wall times included: not in files).
"""

from __future__ import annotations

from pathlib import Path

from dobgen.errors import MissingExtra
from dobgen.pipeline.design import Design
from dobgen.pipeline.design_json import write_json
from dobgen.report.convex import cli_summary
from dobgen.report.design import render_report
from dobgen.report.plots import make_plots
from dobgen.report.population import make_plots as population_plots

__all__ = ["summary_lines", "write_outputs"]


def write_outputs(
    d: Design, out_dir: str | Path, baselines: list[dict] | None = None, relaxed: tuple = ()
) -> list[str]:
    """Write design.json, report.md and the plots of ``d`` into ``out_dir``.

    Parameters
    ----------
    d : Design
    out_dir : str or pathlib.Path
        An existing directory (a staging directory of :mod:`dobgen.app.outdir`).
    baselines : list of dict, optional
        The rows of :func:`dobgen.pipeline.design.compare_baselines` (``--compare``).
    relaxed : tuple of str
        The outer-loop targets ``--relax`` changed (``PM 75 deg -> 85.5 deg``), for the report.

    Returns
    -------
    list of str
        Notes for the user (plots skipped without matplotlib); empty when everything was written.
    """
    out = Path(out_dir)
    write_json(d, out / "design.json", baselines)
    notes: list[str] = []
    plots: list[str] | None = None
    try:
        plots = make_plots(d, out)
        if d.population is not None:  # Ms / PES per member, |S| envelope
            population_plots(d.population, out)
    except MissingExtra as e:  # the design and report stand without the figures
        notes.append(f"plots skipped: {e}")
    (out / "report.md").write_text(
        render_report(d, baselines, plots, relaxed)
    )  # the plots it lists exist
    return notes


def summary_lines(d: Design, out: str | Path) -> list[str]:
    """The lines ``dobgen design --out OUT`` prints: the headline figures and the method's times."""
    m = d.metrics()
    pes = m["pes_improvement_pct"]
    cont = d.continuous_pes_improvement_pct
    head = (
        f"dobgen: {d.spec.name}: {d.domain} design, gamma {m['gamma']:.4f} (opt "
        f"{m['gamma_opt']:.4f}), "
        + (
            f"PES variance {-pes:+.1f} %"
            if pes == pes
            else "PES variance not established (two computations disagree)"
        )
        + f" in the loop that runs (delay {d.loop.delay})"
        + (f"; idealized continuous loop {-cont:+.1f} %" if cont is not None else "")
        + f", wrote {out}/"
    )
    if d.convex is not None:
        return [head, cli_summary(d)]
    c = d.certificate
    if d.G is not None:
        return [
            head,
            f"dobgen: LMI solve {c.solve_time_s:.2f} s (both stages, {c.solver}); "
            f"Riccati cross-check {c.riccati_time_s:.2f} s: {c.riccati_note}",
        ]
    return [head]
