"""The sweep's files: sweep.csv, sweep_summary.csv, sweep.md, sweep.png (and sweep.parquet)."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from dobgen.report.population import PNG_META, figure
from dobgen.verify.sweep import ROW_KEYS, SweepResult, summary

__all__ = ["make_plots", "render", "rows_csv", "summary_csv", "write_outputs"]


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return "" if v is None else str(v)


def rows_csv(res: SweepResult) -> str:
    """sweep.csv: one row per grid point and member."""
    keys = [a.key for a in res.axes]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys + list(ROW_KEYS))
    for r in res.rows:
        p = res.points[r["point"]]
        w.writerow([_fmt(p[k]) for k in keys] + [_fmt(r.get(k)) for k in ROW_KEYS])
    return buf.getvalue()


def summary_csv(res: SweepResult) -> str:
    """sweep_summary.csv: one row per grid point (worst case, fraction stable)."""
    rows = summary(res)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    keys = list(rows[0].keys()) if rows else []
    w.writerow(keys)
    for r in rows:
        w.writerow([_fmt(r[k]) for k in keys])
    return buf.getvalue()


def render(res: SweepResult) -> str:
    """sweep.md: the summary table and the failed evaluations."""
    keys = [a.key for a in res.axes]
    out = [
        "# Sweep",
        "",
        f"{len(res.points)} grid point(s) x {res.members} population member(s); the design is "
        "made at each grid point on the nominal plant and verified on every member (the loop that "
        "runs).",
        "",
        "| "
        + " | ".join(
            keys
            + [
                "design",
                "stable with DO",
                "worst Ms with / without (dB)",
                "worst-case PES change %",
                "mean PES change %",
            ]
        )
        + " |",
        "|" + "---|" * (len(keys) + 5),
    ]
    for r in summary(res):
        des = "ok" if r["design_ok"] else f"failed: {r['design_error']}"
        out.append(
            "| "
            + " | ".join(
                [_fmt(r[k]) for k in keys]
                + [
                    des,
                    f"{r['stable_with']} / {r['members']}",
                    f"{r['worst_ms_db_with']:.2f} / {r['worst_ms_db_without']:.2f}",
                    f"{r['worst_pes_change_pct']:+.1f}",
                    f"{r['mean_pes_change_pct']:+.1f}",
                ]
            )
            + " |"
        )
    bad = res.failed
    if bad:
        out += ["", f"{len(bad)} member evaluation(s) failed (listed with their parameters):", ""]
        for r in bad[:50]:
            p = res.points[r["point"]]
            out.append(
                f"- {', '.join(f'{k}={p[k]}' for k in keys)} member {r['member_index']}: "
                f"{r['error']}"
            )
    return "\n".join(out) + "\n"


def make_plots(res: SweepResult, outdir: Path) -> list[Path]:
    """sweep.png (with matplotlib): the worst-case figures over the grid."""
    if figure() is None:
        return []
    rows = summary(res)
    varying = [a for a in res.axes if len(a.values) > 1]
    one = len(varying) == 1 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in varying[0].values
    )
    x = [r[varying[0].key] for r in rows] if one else list(range(len(rows)))
    fig, ax = figure(3, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(x, [r["fraction_stable_with"] for r in rows], "o-")
    ax[0].set_ylabel("fraction stable (DO)")
    ax[1].plot(x, [r["worst_ms_db_with"] for r in rows], "o-", label="with DO")
    ax[1].plot(x, [r["worst_ms_db_without"] for r in rows], "s--", label="outer loop alone")
    ax[1].set_ylabel("worst-case Ms (dB)")
    ax[1].legend()
    ax[2].plot(x, [r["worst_pes_change_pct"] for r in rows], "o-", label="worst case")
    ax[2].plot(x, [r["mean_pes_change_pct"] for r in rows], "s--", label="mean")
    ax[2].set_ylabel("PES variance change (%)")
    ax[2].legend()
    ax[2].set_xlabel(varying[0].key if one else "grid point")
    if one and all(v > 0 for v in x):
        ax[2].set_xscale("log")
    fig.tight_layout()
    f = Path(outdir) / "sweep.png"
    fig.savefig(f, dpi=90, metadata=PNG_META)
    return [f]


def write_outputs(res: SweepResult, outdir: Path) -> None:
    """Write sweep.csv, sweep_summary.csv, sweep.md and sweep.png into ``outdir``."""
    outdir = Path(outdir)
    (outdir / "sweep.csv").write_text(rows_csv(res))
    (outdir / "sweep_summary.csv").write_text(summary_csv(res))
    (outdir / "sweep.md").write_text(render(res))
    try:
        import pyarrow  # noqa: F401
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq

        pq.write_table(pcsv.read_csv(io.BytesIO(rows_csv(res).encode())), outdir / "sweep.parquet")
    except ImportError:
        pass
    make_plots(res, outdir)
