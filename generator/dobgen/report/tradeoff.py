"""The trade-off curves of the convex DO as markdown, JSON and PNG (``dobgen tradeoff``)."""

from __future__ import annotations

import json
from pathlib import Path

from dobgen.convex.tradeoff import Tradeoff, TradeoffPoint
from dobgen.pipeline.design_json import _clean

__all__ = ["plot", "render", "write_outputs"]


def _f(v, fmt):
    return "infeasible" if v is None else fmt.format(v)


def _st(p: TradeoffPoint) -> str:
    return "-" if p.do_stable is None else ("yes" if p.do_stable else "no")


def render(t: Tradeoff) -> str:
    cap = "unconstrained" if t.fixed_noise_cap_pct is None else f"{t.fixed_noise_cap_pct:+g} %"
    out = [
        f"# Trade-off: {t.name}",
        "",
        "PES variance (plant-input disturbance) at the convex optimum of the spec's objective "
        "over all "
        f"stable Youla parameters in the basis {t.basis}, in the loop that runs; Ms without the "
        f"DO {t.ms_without_db:.2f} dB"
        + (f"; Ms bounds on {t.variants} population members as the spec asks" if t.variants else "")
        + ".",
        "",
        f"## PES vs Ms allowance (output-noise cap {cap}"
        + (", then none)" if t.fixed_noise_cap_pct is not None else ")"),
        "",
        "| Ms allowance (dB) | Ms bound (dB) | output-noise cap | PES change | output-noise "
        "change | DO stable |",
        "|---:|---:|---:|---:|---:|---|",
    ]
    for p in t.vs_ms:
        c = "none" if p.noise_cap_pct is None else f"{p.noise_cap_pct:+g} %"
        out.append(
            f"| {p.ms_delta_db:+.2f} | {p.ms_db:.2f} | {c} | {_f(p.pes_change_pct, '{:+.2f} %')} | "
            f"{_f(p.noise_change_pct, '{:+.2f} %')} | {_st(p)} |"
        )
    out += [
        "",
        f"## PES vs output-noise cap (Ms allowance {t.fixed_ms_delta_db:+.2f} dB)",
        "",
        "| output-noise cap | PES change | output-noise change | DO stable |",
        "|---:|---:|---:|---|",
    ]
    for p in t.vs_noise:
        c = "none" if p.noise_cap_pct is None else f"{p.noise_cap_pct:+g} %"
        out.append(
            f"| {c} | {_f(p.pes_change_pct, '{:+.2f} %')} | {_f(p.noise_change_pct, '{:+.2f} %')} "
            "| "
            f"{_st(p)} |"
        )
    out += [
        "",
        "Full-order optima of the basis (no solve margin, no order reduction). Every stabilizing "
        "DO is "
        "a candidate, also those that are unstable themselves (DO stable: no); a shipped DO must "
        "be stable "
        "(convex.do_stability).",
    ]
    return "\n".join(out) + "\n"


def plot(t: Tradeoff, path: Path) -> None:
    """PES against the Ms allowance and against the output-noise cap (PNG)."""
    from matplotlib.figure import Figure  # no pyplot: no global backend switch, no open figures

    fig = Figure(figsize=(10, 4))
    ax = fig.subplots(1, 2)
    for c in dict.fromkeys(p.noise_cap_pct for p in t.vs_ms):
        pts = [p for p in t.vs_ms if p.noise_cap_pct == c and p.pes_change_pct is not None]
        ax[0].plot(
            [p.ms_delta_db for p in pts],
            [p.pes_change_pct for p in pts],
            "o-",
            label="no noise cap" if c is None else f"noise cap {c:+g} %",
        )
    ax[0].legend()
    ax[0].set(
        xlabel="Ms allowance over the loop without DO (dB)",
        ylabel="PES variance change (%)",
        title="PES vs Ms allowance",
    )
    pts = [p for p in t.vs_noise if p.pes_change_pct is not None]
    finite = [p for p in pts if p.noise_cap_pct is not None]
    ax[1].plot(
        [p.noise_cap_pct for p in finite], [p.pes_change_pct for p in finite], "o-", label="capped"
    )
    free = [p for p in pts if p.noise_cap_pct is None]
    for p in free:
        ax[1].axhline(
            p.pes_change_pct,
            color="gray",
            ls="--",
            label=f"no cap (noise {p.noise_change_pct:+.0f} %)",
        )
    ax[1].set(
        xlabel="output-noise variance cap (%)",
        ylabel="PES variance change (%)",
        title="PES vs output-noise cap",
    )
    ax[1].legend()
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})


def write_outputs(t: Tradeoff, out: Path) -> list[str]:
    """Write tradeoff.md, tradeoff.json and tradeoff.png into ``out``."""
    (out / "tradeoff.md").write_text(render(t))
    (out / "tradeoff.json").write_text(
        json.dumps(_clean(t.as_dict()), indent=1, sort_keys=True) + "\n"
    )
    plot(t, out / "tradeoff.png")
    return ["tradeoff.md", "tradeoff.json", "tradeoff.png"]
