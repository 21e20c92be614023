"""``dobgen verify`` for a multi-actuator design: the benchmark's figures of merit per case.

Per case, without and with the DO: 3 sigma of the position error in % of the track pitch, the
largest |displacement| of every actuator (nm), stability and Ms, by two independent routes:

* exact: the lifted loop (Lyapunov variance of the fine-step noise, the RRO's periodic steady
  state, Hamiltonian Ms, the spectral radius; the loops without the DO also cross-check Ms
  on a packed grid: with the DO closed that grid is too large to evaluate densely);
* time simulation with the benchmark's structure (:func:`dobgen.multi.simulate.simulate`:
  continuous plant at ts/n_fine, 1.1 s with the first 0.1 s dropped, one uniform source per
  noise, RRO per sector), for each seed set.  Seed set 0 is the benchmark's (seeds 1..N);
  set j > 0 takes its N seeds from ``numpy.random.SeedSequence([SEED_ROOT, j])``.

The target is a multi-actuator design.json with the spec it was designed from (checked by
SHA-256), or a multi-actuator spec (designed first).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dobgen.errors import SpecError, UsageError
from dobgen.lti import StateSpace
from dobgen.multi.design import baseline, figures_with_do
from dobgen.multi.design_file import do_system, figures_row, read, spec_record
from dobgen.multi.problem import Problem
from dobgen.multi.report_md import case_table
from dobgen.multi.simulate import simulate
from dobgen.multi.spec import data_files, load, read_doc

__all__ = [
    "SEED_ROOT",
    "MultiVerification",
    "seed_set",
    "sim_row",
    "problem_and_do",
    "verify_multi_design",
    "summary",
    "render",
    "headline",
]

SEED_ROOT = 2022


@dataclass
class MultiVerification:
    """Per case: exact figures rows without/with the DO, simulated rows per seed set
    (``sims[case][set] = (without, with)``), and the seed sets used."""

    problem: Problem
    names: list
    without: list
    with_do: list
    sims: list
    seed_sets: list
    design_file: str


def seed_set(p: Problem, j: int) -> list[int]:
    """The noise seeds of set ``j`` (see the module docstring)."""
    if j == 0:
        return list(range(1, len(p.noises) + 1))
    return [int(s) for s in np.random.SeedSequence([SEED_ROOT, j]).generate_state(len(p.noises))]


def sim_row(p: Problem, case_index: int, do: StateSpace | None, seeds) -> dict:
    """One simulation: 3 sigma in % Tp and max |y| per actuator in nm."""
    r = simulate(p, p.cases[case_index], do=do, seeds=seeds)
    return {
        "three_sigma_pct": float(r.three_sigma_pct),
        "max_abs_nm": {k: float(v * 1e9) for k, v in sorted(r.max_abs.items())},
    }


def problem_and_do(target, spec_path=None) -> tuple[Problem, StateSpace | None, dict | None]:
    """(problem, DO, design.json data) of a design.json + its spec, or (problem, None, None)
    for a spec (the caller designs it)."""
    if Path(target).suffix.lower() == ".json":
        data = read(target, SpecError)
        if spec_path is None:
            raise UsageError(
                "--spec",
                f"a multi-actuator design.json holds the DO but not the plant: give --spec "
                f"{data['spec']['file']}, the spec it was designed from",
            )
        rec = spec_record(spec_path, data_files(read_doc(spec_path)))
        if (
            rec["sha256"] != data["spec"]["sha256"]
            or rec["data_sha256"] != data["spec"]["data_sha256"]
        ):
            raise UsageError(
                "--spec",
                f"{spec_path} (or a data file it names) is not the spec {target} was designed "
                f"from (sha256 {rec['sha256'][:12]} vs {data['spec']['sha256'][:12]})",
            )
        return load(spec_path), do_system(data), data
    if spec_path is not None:
        raise UsageError("--spec", "--spec is for a design.json target; TARGET is already a spec")
    return load(target), None, None


def verify_multi_design(
    p: Problem,
    do: StateSpace,
    n_sets: int = 1,
    simulate_: bool = True,
    limit: int | None = None,
    stage=None,
    design_file: str = "",
) -> MultiVerification:
    """Exact figures and simulations of every case (the first ``limit``) without/with ``do``."""
    stage = stage or (lambda text: None)
    if limit is not None:
        p = replace(p, cases=p.cases[:limit], nominal=min(p.nominal, limit - 1))
    names = [c.name for c in p.cases]
    stage(f"exact figures of {len(names)} cases without and with the DO")
    loops, base = baseline(p)
    figs = figures_with_do(p, loops, do, grid=False)
    sims = []
    sets = [seed_set(p, j) for j in range(n_sets)] if simulate_ else []
    for i, n in enumerate(names):
        if sets:
            stage(f"simulating {n} ({len(sets)} seed set(s), without and with the DO)")
        per = []
        for seeds in sets:
            with_ = sim_row(p, i, do, seeds) if figs[i].stable else None
            per.append((sim_row(p, i, None, seeds), with_))
        sims.append(per)
    return MultiVerification(
        p,
        names,
        [figures_row(n, f) for n, f in zip(names, base)],
        [figures_row(n, f) for n, f in zip(names, figs)],
        sims,
        sets,
        design_file,
    )


def _worst(vals):
    vals = [v for v in vals if v is not None]
    return max(vals) if vals else None


def summary(v: MultiVerification) -> dict:
    """Plain data: per case and worst case, exact and simulated (worst over the seed sets)."""
    cases = []
    for i, n in enumerate(v.names):
        s = v.sims[i]
        row = {"case": n, "without_do": v.without[i], "with_do": v.with_do[i]}
        if s:
            row["sim_without_do"] = {
                "three_sigma_pct": _worst([a["three_sigma_pct"] for a, _ in s]),
                "max_abs_nm": {
                    k: _worst([a["max_abs_nm"][k] for a, _ in s]) for k in v.problem.names
                },
            }
            ok = all(b is not None for _, b in s)
            row["sim_with_do"] = (
                {
                    "three_sigma_pct": _worst([b["three_sigma_pct"] for _, b in s]),
                    "max_abs_nm": {
                        k: _worst([b["max_abs_nm"][k] for _, b in s]) for k in v.problem.names
                    },
                }
                if ok
                else None
            )
        cases.append(row)
    stable = [r["stable"] for r in v.with_do]
    out = {
        "kind": "dobgen-multi-verification",
        "design": v.design_file,
        "cases": cases,
        "seed_sets": v.seed_sets,
        "stable_with_do": int(sum(stable)),
        "stable_without_do": int(sum(r["stable"] for r in v.without)),
        "all_stable_with_do": bool(all(stable)),
        "worst_without_do": _worst([r["three_sigma_pct"] for r in v.without]),
        "worst_with_do": _worst([r["three_sigma_pct"] for r in v.with_do]) if all(stable) else None,
    }
    if v.seed_sets:
        out["sim_worst_without_do"] = _worst(
            [c["sim_without_do"]["three_sigma_pct"] for c in cases]
        )
        out["sim_worst_with_do"] = (
            _worst([c["sim_with_do"]["three_sigma_pct"] for c in cases]) if all(stable) else None
        )
    return out


def _f(x, fmt=".3f"):
    return "-" if x is None else format(x, fmt)


def headline(s: dict) -> str:
    """One line: stability with the DO and the worst case, exact and simulated."""
    n = len(s["cases"])
    line = (
        f"dobgen: verify: stable with the DO on {s['stable_with_do']}/{n} cases; worst-case 3 "
        f"sigma exact {_f(s['worst_with_do'])} % Tp with the DO vs {_f(s['worst_without_do'])} "
        "without"
    )
    if "sim_worst_with_do" in s:
        line += (
            f"; simulated {_f(s['sim_worst_with_do'])} vs {_f(s['sim_worst_without_do'])} "
            f"({len(s['seed_sets'])} seed set(s))"
        )
    return line


def render(s: dict, actuators) -> str:
    """verify.md: the per-case table (exact, and simulated when run) and the worst case."""
    names = [c["case"] for c in s["cases"]]
    sims = None
    if s["seed_sets"]:
        sims = [(c["sim_without_do"], c["sim_with_do"]) for c in s["cases"]]
    out = [
        "# Verification of the multi-actuator DO",
        "",
        f"Design: {s['design'] or '(designed here)'}. Exact figures: lifted loop, Lyapunov "
        "variance, RRO periodic state, Hamiltonian Ms. "
        + (
            f"Simulation: the benchmark's structure, {len(s['seed_sets'])} seed set(s) per "
            "case, the worst over the sets shown."
            if sims
            else "Simulation: not run (--no-sim)."
        ),
        "",
    ]
    out += case_table(names, [c["without_do"] for c in s["cases"]],
                      [c["with_do"] for c in s["cases"]], actuators, sims)  # fmt: skip
    line = headline(s).removeprefix("dobgen: verify: ")
    out += ["", line[:1].upper() + line[1:] + ".", ""]
    return "\n".join(out) + "\n"
