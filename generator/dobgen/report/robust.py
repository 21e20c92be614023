"""The weight-bandwidth search sections of report.md (Ms limit, robust population search)."""

from __future__ import annotations

# a trial whose synthesis sat within the solver's accuracy of a rounding boundary
BOUNDARY_MARK = " (bound on a rounding boundary: may differ in the last digits on another machine)"

__all__ = ["ms_limit_lines", "report_lines"]


def report_lines(search: dict) -> list[str]:
    """The robust weight-bandwidth search, for report.md."""
    p3 = any("worst_pes_3sigma" in t for t in search["trials"])
    goal = (
        "the widest"
        if search.get("objective", "bandwidth") == "bandwidth"
        else "of the trials, the one with the least worst-case PES 3-sigma (disturbance set)"
    )
    out = [
        "## Robust weight-bandwidth search (population)",
        "",
        "W_base's bandwidth was searched (bisection on log wB) from the spec's "
        f"{search['spec_bandwidth_hz']:.1f} Hz "
        f"and set to **{search['chosen_bandwidth_hz']:.1f} Hz**: {goal} whose DO is stable on all "
        f"{search['members']} members with worst-case Ms <= {search['limit_db']:.2f} dB (outer "
        "loop alone "
        f"{search['outer_alone_worst_ms_db']:.2f} dB + {search['ms_allowance_db']:g} dB). "
        "Guaranteed: "
        f"{search['guaranteed']}; sampled: {search['sampled']}.",
        "",
        "| bandwidth (Hz) | stable members | worst Ms (dB) | worst-case PES change % |"
        + (" worst PES 3-sigma |" if p3 else "")
        + " accepted |",
        "|---:|---:|---:|---:|" + ("---:|" if p3 else "") + "---|",
    ]
    for t in search["trials"]:
        if "error" in t:
            out.append(
                f"| {t['bandwidth_hz']:.1f} | - | - | - |"
                + (" - |" if p3 else "")
                + f" no: {t['error'][:60]} |"
            )
            continue
        pes = t["worst_pes_change_pct"]
        out.append(
            f"| {t['bandwidth_hz']:.1f} | {t['stable_members']} / {search['members']} | "
            f"{t['worst_ms_db']:.3f} | {'-' if pes is None else f'{pes:+.1f}'} | "
            + (
                f"{t['worst_pes_3sigma']:.4e} | "
                if p3 and "worst_pes_3sigma" in t
                else ("- | " if p3 else "")
            )
            + f"{'yes' if t['ok'] else 'no'}{_mark(t)} |"
        )
    return out + [""]


def _mark(t: dict) -> str:
    return BOUNDARY_MARK if t.get("bound_near_rounding_boundary") else ""


def ms_limit_lines(ms: dict) -> list[str]:
    """The Ms-limit weight-bandwidth search, for report.md."""
    out = [
        "## Sensitivity limit",
        "",
        f"Ms limit {ms['limit_db']:.4f} dB on the loop that runs"
        + (
            f" (the exact Ms without the DO, {ms['baseline_ms_db']:.4f} dB, + "
            f"{ms['over_baseline_db']:g} dB)"
            if "baseline_ms_db" in ms
            else ""
        )
        + ": the W_base bandwidth was searched "
        f"(bisection on log wB) from the spec's {ms['spec_bandwidth_hz']:.1f} Hz and set to "
        f"**{ms['chosen_bandwidth_hz']:.1f} Hz**, the widest that keeps Ms within the limit.",
        "",
        "| bandwidth (Hz) | Ms (dB) | PES variance |",
        "|---:|---:|---:|",
    ]
    for t in ms["trials"]:
        if "error" in t:
            out.append(f"| {t['bandwidth_hz']:.1f} | failed | {t['error'][:60]} |")
        else:
            out.append(
                f"| {t['bandwidth_hz']:.1f} | {t['ms_db']:.3f} | {t['pes_var']:.4e}{_mark(t)} |"
            )
    out.append("")
    return out
