"""``dobgen sil`` on a ``dobgen codegen-multi`` folder: the n-actuator node over the bus.

Host side of the run: check the folder, render the SIL adapter
(``templates/multi/sil_adapter.*.j2``) and build the node (``sil/sil_multi_node.c``) in the
work folder (the user's folder is not touched), write the DBC, precompute the plant's tables
(:mod:`dobgen.verify.sil.multi_plant`), run the jobs (natively or in the SIL VM, one boot for
all), then judge on the host:

* bit-exact: the PES values that crossed the bus, replayed through the folder's own model
  (:class:`dobgen.codegen.multi_model.MultiModel` from ``multi.json``, with the same resets and
  DO switches; :mod:`dobgen.verify.sil.multi_replay`), give the command values that came
  back, bit for bit, in every phase;
* the loop: the fine-instant position error recomputed from the commands applied, its
  3 sigma with and without the DO over the bus, against the model's: the benchmark's time
  simulation of the design (:func:`dobgen.multi.simulate.simulate`, float64 blocks, the same
  noise realization: only the controller's number format differs), and, when the design's DO
  is given, its exact 3 sigma (Lyapunov + periodic RRO, :mod:`dobgen.multi.figures`), which
  also differs by the statistics of a finite record.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import jinja2
import numpy as np

from dobgen.app.folders import checked_folder, path_component
from dobgen.app.resources import firmware_dir, sil_dir, templates_dir
from dobgen.codegen.dbc import MULTI_CAN, render_multi_dbc
from dobgen.errors import VerificationError
from dobgen.lti import StateSpace
from dobgen.multi.benchmark import hdd_dual_stage
from dobgen.multi.design import closed_with_do
from dobgen.multi.figures import loop_figures
from dobgen.multi.multirate import lift_loop
from dobgen.multi.problem import Problem
from dobgen.multi.simulate import simulate
from dobgen.verify.sil.harness import Faults
from dobgen.verify.sil.multi_harness import decode_u
from dobgen.verify.sil.multi_plant import DROP_FRACTION, fine_error, plant_tables, three_sigma
from dobgen.verify.sil.multi_replay import replay

__all__ = [
    "is_multi_folder",
    "checked_multi",
    "build_multi_node",
    "problem_for",
    "prepare_jobs",
    "evaluate",
    "multi_verdict",
    "multi_report",
    "run_multi",
    "SIGMA_RTOL",
]

#: the 3 sigma over the bus against the model's time simulation (same noise): relative
SIGMA_RTOL = 0.02
BUILD_S = 600
WARN = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
_KEYS = (
    "prefix",
    "format",
    "channels",
    "m",
    "ts",
    "e_full_scale",
    "u_full_scale",
    "do",
    "do_ramp_log2",
    "blocks",
)


def is_multi_folder(d) -> bool:
    """A ``dobgen codegen-multi`` output (multi.json, no model.json)."""
    d = Path(d)
    return (d / "multi.json").is_file() and not (d / "model.json").is_file()


def checked_multi(d) -> tuple[Path, dict]:
    """The folder and its multi.json, checked before any build."""
    cdir = checked_folder(d, "the SIL folder")
    try:
        fig = json.loads((cdir / "multi.json").read_text())
    except (OSError, ValueError) as e:
        raise VerificationError(f"{cdir}/multi.json cannot be read: {e}") from None
    missing = [k for k in _KEYS if not isinstance(fig, dict) or k not in fig]
    if missing:
        raise VerificationError(f"{cdir}/multi.json lacks {', '.join(missing)}: regenerate it")
    prefix = path_component(fig["prefix"], f"{cdir / 'multi.json'}: prefix")
    if fig["format"] not in ("float32", "q31"):
        raise VerificationError(f"{cdir}/multi.json: format {fig['format']!r} (float32 or q31)")
    n = len(fig["channels"])
    if not 1 <= n <= 15 or len(fig["u_full_scale"]) != n or not 1 <= int(fig["m"]) <= 16:
        raise VerificationError(
            f"{cdir}/multi.json: {n} channels, {len(fig['u_full_scale'])} full scales, "
            f"m = {fig['m']} (1..15 channels, one full scale each, m 1..16)"
        )
    for f in (f"{prefix}.c", f"{prefix}.h", "dob_fixed.h"):
        if not (cdir / f).is_file():
            raise VerificationError(f"{cdir} has no {f}: not a complete codegen-multi folder")
    return cdir, fig


def _render_adapter(fig: dict, can: dict, dest: Path) -> None:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir() / "multi")),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    ctx = {
        "p": fig["prefix"],
        "n": len(fig["channels"]),
        "m": int(fig["m"]),
        "channels": list(fig["channels"]),
        "can": can,
        "fixed": fig["format"] != "float32",
        "t": "float" if fig["format"] == "float32" else "int32_t",
    }
    for name in ("sil_adapter.h", "sil_adapter.c"):
        (dest / name).write_text(env.get_template(name + ".j2").render(ctx))


def build_multi_node(cdir: Path, fig: dict, work: Path, can: dict | None = None) -> Path:
    """Render the adapter and build the node in ``work`` (gcc, -Werror); its path."""
    can = dict(MULTI_CAN, **(can or {}))
    work.mkdir(parents=True, exist_ok=True)
    p = fig["prefix"]
    for f in (f"{p}.c", f"{p}.h", "dob_fixed.h"):
        shutil.copyfile(cdir / f, work / f)
    for src in (firmware_dir() / "dob_link.c", firmware_dir() / "dob_link.h"):
        shutil.copyfile(src, work / src.name)
    for f in ("sil_multi_node.c", "dob_socketcan.c", "dob_socketcan.h"):
        shutil.copyfile(sil_dir() / f, work / f)
    _render_adapter(fig, can, work)
    out = work / "sil_multi_node"
    srcs = [f"{p}.c", "sil_adapter.c", "sil_multi_node.c", "dob_link.c", "dob_socketcan.c"]
    try:
        r = subprocess.run(
            ["gcc", *WARN, "-I.", *srcs, "-lm", "-o", out.name],
            cwd=work,
            capture_output=True,
            text=True,
            timeout=BUILD_S,
        )
    except subprocess.TimeoutExpired:
        raise VerificationError(f"building the SIL node of {cdir}: no end in {BUILD_S} s") from None
    if r.returncode != 0:
        raise VerificationError(f"building the SIL node of {cdir} failed:\n{r.stderr[-2000:]}")
    return out


def problem_for(fig: dict, problem: Problem | None = None) -> Problem:
    """The plant the harness simulates: ``problem`` or the IEEJ benchmark, checked against the
    controller (channels, m, ts)."""
    p = problem if problem is not None else hdd_dual_stage()
    if list(fig["channels"]) != p.names or int(fig["m"]) != p.m:
        raise VerificationError(
            f"the controller ({', '.join(fig['channels'])}; m = {fig['m']}) does not match the "
            f"plant ({', '.join(p.names)}; m = {p.m}): give the problem it was generated for"
        )
    if abs(float(fig["ts"]) - p.ts) > 1e-9 * p.ts:
        raise VerificationError(
            f"the controller's ts {fig['ts']:.9g} s is not the plant's {p.ts:.9g} s"
        )
    return p


def prepare_jobs(nodes, steps: int, inject, work: Path, problem=None, case=None, can=None):
    """Build every node and its plant tables in ``work``; the jobs (host-side data aside)."""
    can = dict(MULTI_CAN, **(can or {}))
    jobs, host = [], []
    for cdir, fig in nodes:
        p = problem_for(fig, problem)
        c = p.cases[p.nominal] if case is None else case
        sub = work / fig["prefix"]
        node = build_multi_node(cdir, fig, sub / "node", can)
        tb = plant_tables(p, c, steps)
        np.savez(sub / "tables.npz", **tb.runtime())
        (work / f"{fig['prefix']}.dbc").write_text(render_multi_dbc(fig, can, {"e": "m"}))
        jobs.append(
            {
                "kind": "multi",
                "dir": str(cdir),
                "node": str(node),
                "tables": str(sub / "tables.npz"),
                "traces": str(sub / "traces.npz"),
                "format": fig["format"],
                "channels": list(fig["channels"]),
                "m": int(fig["m"]),
                "e_full_scale": float(fig["e_full_scale"]),
                "u_full_scale": list(fig["u_full_scale"]),
                "can": can,
                "steps": steps,
                "inject": inject or "",
            }
        )
        host.append({"fig": fig, "problem": p, "case": c, "tables": tb})
    return jobs, host


def _do_for_sim(do: StateSpace | None, n: int) -> StateSpace | None:
    """A DO from e only (n x 1) as the simulation's [e, v] form (zero columns for v)."""
    if do is None or do.shape[1] == n + 1:
        return do
    z = np.zeros((do.n, n))
    return StateSpace(do.A, np.hstack([do.B, z]), do.C, np.hstack([do.D, np.zeros((n, n))]), do.dt)


def _model_sigma(h: dict, do, steps: int) -> dict:
    """The model's 3 sigma per phase: the time simulation (same noise) and the exact one."""
    p, c = h["problem"], h["case"]
    T = steps * p.ts
    dsim = _do_for_sim(do, p.n)
    out = {}
    L = lift_loop(p, c)
    for name, d in (("with", dsim), ("without", None)):
        if name == "with" and h["fig"]["do"] is not None and do is None:
            out[name] = {}
            continue
        sim = simulate(p, c, d, seconds=T, drop=T * DROP_FRACTION).three_sigma_pct
        Lc = L if d is None else closed_with_do(L, d)
        ex = loop_figures(Lc, p.rro, p.track_pitch, p.names, grid=False).three_sigma_pct
        out[name] = {"sim": sim, "exact": ex}
    return out


def evaluate(result: dict, job: dict, h: dict, do=None) -> dict:
    """Bit-exactness and the 3 sigma of one job's phases (see the module docstring)."""
    if "error" in result or not Path(job["traces"]).exists():
        return result
    with np.load(job["traces"]) as z:
        traces = {k: z[k] for k in z.files}
    phases = [n for n in ("with", "without") if f"{n}_e" in traces]
    inj = Faults.parse(job.get("inject"))
    fig, p, tb = h["fig"], h["problem"], h["tables"]
    rep = {} if inj.any else replay(fig, traces, phases)
    model = {} if inj.any else _model_sigma(h, do, job["steps"])
    for name in phases:
        ph = result["phases"][name]
        u = decode_u(fig["format"], traces[f"{name}_u"], fig["u_full_scale"])
        e_fine, pes = fine_error(tb, u)
        sent = traces[f"{name}_e"].astype(float)
        if fig["format"] != "float32":
            sent = sent * fig["e_full_scale"] / 2.0**31
            lsb = np.full(sent.size, fig["e_full_scale"] / 2.0**31)
        else:  # the wire's resolution at each value: one float32 spacing
            lsb = np.spacing(np.abs(sent).astype(np.float32)).astype(float)
        # the PES sent from the VM's plant against the host's recomputation, in wire LSB
        ph["pes_max_abs_diff_lsb"] = (
            float(np.max(np.abs(pes[: sent.size] - sent) / lsb)) if sent.size else 0.0
        )
        ph["three_sigma_pct"] = three_sigma(e_fine, p.n_fine, p.track_pitch)
        ph["pes_three_sigma_pct"] = (
            300.0 * float(np.std(sent[int(round(sent.size * DROP_FRACTION)) :])) / p.track_pitch
        )
        ph.update(rep.get(name, {}))
        ph["model"] = model.get(name, {})
    return result


def multi_verdict(r: dict) -> tuple[int, list[str]]:
    """Exit code and messages: 0 ok, 5 mismatch/error, 6 injected faults detected, 7 not."""
    name = Path(r.get("dir", "?")).name
    if "error" in r:
        return 5, [f"{name}: harness error: {r['error']}"]
    inj = Faults.parse(r.get("inject"))
    phases = r.get("phases", {})
    if inj.any:
        events = [e for p in phases.values() for e in p.get("events", [])]
        injected = [e for e in events if "(injected)" in e]
        # a late reply detects an injected delay; with other faults it may be the host's load
        detected = [
            e for e in events if "(injected)" not in e and (inj.delay_ms or "arrived late" not in e)
        ]
        code = 6 if detected or "signal" in r.get("node_exit", "") else 7
        msgs = [
            f"{name}: injected {r['inject']}: {len(injected)} faults injected, "
            f"{len(detected)} detections; node {r.get('node_exit')}"
        ]
        msgs += ["  " + e for e in events[:12]]
        if code == 7:
            msgs.append("  UNDETECTED: the injected faults left no trace")
        return code, msgs
    code, msgs = 0, []
    if set(phases) != {"with", "without"} or any("error" in p for p in phases.values()):
        errs = [f"{k}: {p['error']}" for k, p in phases.items() if "error" in p]
        return 5, [f"{name}: phases run: {sorted(phases)} {errs} (node {r.get('node_exit')})"]
    for k, p in phases.items():
        if p["missing"] or not p.get("identical"):
            code = 5
            msgs.append(
                f"{name} [{k}]: {p['missing']} blocks missing, identical to the model: "
                f"{p.get('identical')} ({p.get('mismatched_steps')} steps differ)"
            )
        sim = p.get("model", {}).get("sim")
        if sim is not None and abs(p["three_sigma_pct"] / sim - 1) > SIGMA_RTOL:
            code = 5
            msgs.append(
                f"{name} [{k}]: 3 sigma over the bus {p['three_sigma_pct']:.4f} % Tp vs "
                f"the model's {sim:.4f} % Tp (> {100 * SIGMA_RTOL:g} %)"
            )
    return code, msgs


def _rel(a, b) -> str:
    return "" if b is None else f"{100 * (a / b - 1):+.3f} %"


def multi_report(results: list[dict], used: str, wall: float) -> str:
    """The markdown report of multirate jobs."""
    lines = ["# SIL report (multirate)", "", f"Bus: {used}; wall time {wall:.1f} s.", ""]
    for r in results:
        lines += [f"## {Path(r.get('dir', '?')).name} {r.get('inject') or ''}".rstrip(), ""]
        if "error" in r:
            lines += [f"Harness error: {r['error']}", ""]
            continue
        lines += [
            f"Node: {r.get('node_exit')}; {r['steps']} PES samples per phase.",
            "",
            "| phase | steps | sent | received | missing | steps/s | identical | 3 sigma bus "
            "(% Tp) | model sim | vs sim | model exact | vs exact |",
            "|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|",
        ]
        for k, p in r["phases"].items():
            if "error" in p:
                lines.append(f"| {k} | error: {p['error']} |")
                continue
            m = p.get("model", {})
            s = p.get("three_sigma_pct", float("nan"))
            sim, ex = m.get("sim"), m.get("exact")
            lines.append(
                f"| {k} DO | {p['steps_run']} | {p['sent']} | {p['received']} | {p['missing']} | "
                f"{p['throughput_steps_s']:.0f} | {p.get('identical', '-')} | {s:.4f} | "
                f"{'-' if sim is None else f'{sim:.4f}'} | {_rel(s, sim)} | "
                f"{'-' if ex is None else f'{ex:.4f}'} | {_rel(s, ex)} |"
            )
        lines.append("")
    return "\n".join(lines)


def run_multi(
    nodes,
    steps,
    inject,
    transport,
    work: Path,
    bus=None,
    problem=None,
    case=None,
    do=None,
    run_jobs=None,
):
    """Build, run and judge multirate nodes ``[(folder, multi.json), ...]`` with ``work`` as
    the work folder; returns (exit code, report text, results).  ``run_jobs``: the bus runner
    (:func:`dobgen.verify.sil.run.run_jobs`, passed in by the caller)."""
    jobs, host = prepare_jobs(nodes, steps, inject, work, problem, case)
    results, used, wall = run_jobs(jobs, transport, work, bus)
    results = [evaluate(r, j, h, do) for r, j, h in zip(results, jobs, host)]
    codes, msgs = [], []
    for r in results:
        c, m = multi_verdict(r)
        codes.append(c)
        msgs += m
    text = multi_report(results, used, wall)
    (work / "sil_report.md").write_text(text)
    (work / "sil.json").write_text(json.dumps(results, indent=1))
    code = max(codes) if codes else 5
    return code, text + ("\n" + "\n".join(msgs) if msgs else ""), results
