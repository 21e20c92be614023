"""report.md and the terminal lines of a multi-actuator DO design (from its design.json data).

The report gives the benchmark's figures of merit per case and the worst case, without and
with the DO: 3 sigma of the position error in % of the track pitch, 3 sigma of the PES, the
peak bound of every actuator's displacement (nm), Ms (dB) and stability; then every exact
check with its verdict, the targets, and the design's notes.  Nothing is reported as met that
was not computed: an unstable case's figures are "-", its checks "not established".
"""

from __future__ import annotations

__all__ = ["case_table", "render", "summary_lines", "verdict_line", "target_lines"]


def _f(x, fmt: str = ".3f") -> str:
    return "-" if x is None else format(x, fmt)


def case_table(names, without: list, with_: list, actuators, sims=None) -> list[str]:
    """Markdown table rows: per case the figures without -> with the DO (``sims``: optional
    per case (without, with) simulated 3 sigma and max |y| dicts)."""
    head = ["case", "3σ % Tp, no DO → DO", "PES 3σ % Tp, no DO → DO"]
    head += [f"max |y_{a}| bound nm, no DO → DO" for a in actuators]
    head += ["Ms dB, no DO → DO", "stable, no DO → DO"]
    if sims is not None:
        head += ["sim 3σ % Tp, no DO → DO"] + [f"sim max |y_{a}| nm, DO" for a in actuators]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, (n, a, b) in enumerate(zip(names, without, with_)):
        cells = [
            n,
            f"{_f(a['three_sigma_pct'])} → {_f(b['three_sigma_pct'])}",
            f"{_f(a['pes_three_sigma_pct'])} → {_f(b['pes_three_sigma_pct'])}",
        ]
        for act in actuators:
            x0, x1 = a["act_peak_bound_nm"].get(act), b["act_peak_bound_nm"].get(act)
            cells.append(f"{_f(x0, '.2f')} → {_f(x1, '.2f')}")
        cells.append(f"{_f(a['ms_db'], '.2f')} → {_f(b['ms_db'], '.2f')}")
        yn = lambda s: "yes" if s else "NO"
        cells.append(f"{yn(a['stable'])} → {yn(b['stable'])}")
        if sims is not None:
            s0, s1 = sims[i]
            cells.append(f"{_f(s0 and s0['three_sigma_pct'])} → {_f(s1 and s1['three_sigma_pct'])}")
            for act in actuators:
                cells.append(_f(s1 and s1["max_abs_nm"].get(act), ".2f"))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def verdict_line(checks: list[dict]) -> str:
    """``dobgen: checks: yes N, no M, not established K; no: ...``."""
    count = {v: sum(c["verdict"] == v for c in checks) for v in ("yes", "no", "not established")}
    line = "dobgen: exact checks: " + ", ".join(f"{n} {v}" for v, n in count.items())
    for v in ("no", "not established"):
        names = [c["name"] for c in checks if c["verdict"] == v]
        if names:
            line += f"; {v}: " + ", ".join(names)
    return line


def target_lines(targets: list[dict]) -> list[str]:
    """One line for the targets: met, or each one missed / not evaluated."""
    if not targets:
        return ["dobgen: targets: none given ([targets] worst_ratio, max_ms_increase_db)"]
    missed = [t for t in targets if t["met"] is not True]
    text = ", ".join(
        f"{t['name']} {_f(t['value'], '.4g')} (target {t['target']:g}"
        + (", not evaluated)" if t["met"] is None else ")")
        for t in (missed or targets)
    )
    return [f"dobgen: targets {'missed' if missed else 'met'}: {text}"]


def _worst_line(doc: dict) -> str:
    w = doc["worst"]
    a, b = w["without_do"], w["with_do"]
    ratio = "" if w["ratio"] is None else f" ({w['ratio']:.3f} x)"
    return (
        f"worst-case 3 sigma {_f(b['three_sigma_pct'])} % Tp with the DO ({b['case'] or '-'}) "
        f"vs {_f(a['three_sigma_pct'])} % Tp without ({a['case']}){ratio}"
    )


def summary_lines(doc: dict, out=None) -> list[str]:
    """The terminal lines after a design: files, worst case, checks and targets."""
    lines = []
    if out is not None:
        lines.append(f"dobgen: wrote {out}/design.json and {out}/report.md")
    n_st = sum(r["stable"] for r in doc["with_do"])
    lines.append(
        f"dobgen: {doc['name'] or 'multi-actuator design'}: {len(doc['actuators'])} actuators, "
        f"DO order {doc['do']['order']}, stable on {n_st}/{len(doc['cases'])} cases"
    )
    lines.append("dobgen: " + _worst_line(doc))
    return lines + [verdict_line(doc["checks"])] + target_lines(doc["targets"])


def render(doc: dict) -> str:
    """report.md (see the module docstring)."""
    acts = [a["name"] for a in doc["actuators"]]
    strokes = ", ".join(
        f"{a['name']} {a['stroke_m'] * 1e9:g} nm" for a in doc["actuators"] if a["stroke_m"]
    )
    out = [
        f"# {doc['name'] or 'Multi-actuator DO design'}",
        "",
        f"{len(acts)} actuators ({', '.join(acts)}), one position measurement; PES period "
        f"{doc['ts'] * 1e6:.4f} us ({1 / doc['ts']:.1f} Hz), commands at ts/{doc['m']}, "
        f"noise and figures at ts/{doc['n_fine']}; track pitch {doc['track_pitch'] * 1e9:g} nm; "
        f"strokes: {strokes or 'none'}. Spec {doc['spec']['file']} (sha256 "
        f"{doc['spec']['sha256'][:12]}); nominal case {doc['nominal']}.",
        "",
        f"DO: {doc['do']['order']} states at {doc['do']['rate_hz']:.1f} Hz, inputs "
        f"{', '.join(doc['do']['inputs'])}, outputs {', '.join(doc['do']['outputs'])}; "
        f"{doc['rounds']} refinement round(s).",
        "",
        "## Figures per case (exact: lifted loop, Lyapunov, RRO periodic state, Hamiltonian Ms)",
        "",
    ]
    out += case_table(doc["cases"], doc["without_do"], doc["with_do"], acts)
    out += ["", f"**Worst case: {_worst_line(doc)}.**", ""]
    out += [
        "The peak bound is max |periodic part| + 5 sigma of the noise part at the worst fine "
        "instant; the time simulation (`dobgen verify`) checks it.",
        "",
        "## Checks (exact, every case)",
        "",
        "| check | verdict | detail |",
        "|---|---|---|",
    ]
    out += [f"| {c['name']} | {c['verdict']} | {c['detail']} |" for c in doc["checks"]]
    out += ["", "## Targets", ""]
    if doc["targets"]:
        out += ["| target | value | limit | met |", "|---|---|---|---|"]
        for t in doc["targets"]:
            met = "not evaluated" if t["met"] is None else ("yes" if t["met"] else "NO")
            out.append(f"| {t['detail']} | {_f(t['value'], '.4g')} | {t['target']:g} | {met} |")
    else:
        out.append("None given (`[targets]` worst_ratio, max_ms_increase_db).")
    out += ["", "## Design settings", ""]
    out += [f"- {k} = {v}" for k, v in doc["options"].items()]
    if doc["notes"]:
        out += ["", "## Notes", ""] + [f"- {n}" for n in doc["notes"]]
    return "\n".join(out) + "\n"
