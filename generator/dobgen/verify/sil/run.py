"""``dobgen sil``: build the nodes, bring up the bus (native vcan0 or the VM), run, report."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dobgen.app.folders import checked_folder, path_component
from dobgen.app.outdir import as_output
from dobgen.errors import UsageError, VerificationError
from dobgen.pipeline.schema import load_model_json
from dobgen.verify.sil import vm
from dobgen.verify.sil.batch import run_batch
from dobgen.verify.sil.bus import BusConfig
from dobgen.verify.sil.frames import write_dbc
from dobgen.verify.sil.harness import Faults
from dobgen.verify.sil.multi_run import checked_multi, is_multi_folder, run_multi

__all__ = [
    "SilOptionError",
    "MAX_STEPS",
    "native_bus",
    "build_node",
    "checked_node",
    "run_jobs",
    "verdict",
    "report",
    "sil",
    "time_budget",
]

VM_BASE_S = 900.0  # boot, imports and node start-up, at the slowest allowed for
VM_PER_STEP_S = 0.05  # one step over the bus: ~2 ms in the VM unloaded; 25 x that at most


def time_budget(jobs: list[dict]) -> float:
    """The longest a batch may take (both phases of every job); a stuck VM is stopped sooner,
    when it prints nothing for :data:`dobgen.verify.sil.vm.STALL_S`."""
    return VM_BASE_S + VM_PER_STEP_S * sum(2 * int(j.get("steps", 0)) for j in jobs)


class SilOptionError(UsageError, ValueError):
    """A bad SIL option (exit 2); also a ValueError, as :func:`sil` raised before."""


MAX_STEPS = 1_000_000  # per phase: ~11 h in the VM at ~25 steps/s; traces are kept in memory


def native_bus(channel: str = "vcan0") -> tuple[bool, str]:
    """Is there (or can we create) a usable vcan interface on this kernel?"""
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as e:
        return False, f"the kernel has no SocketCAN (AF_CAN: errno {e.errno})"
    try:
        try:
            s.bind((channel,))
            return True, f"native {channel}"
        except OSError:
            r = subprocess.run(
                ["ip", "link", "add", channel, "type", "vcan"], capture_output=True, text=True
            )
            if r.returncode == 0:
                r = subprocess.run(
                    ["ip", "link", "set", "up", channel], capture_output=True, text=True
                )
            if r.returncode != 0:
                return False, f"no {channel} and it cannot be created: {r.stderr.strip()}"
            return True, f"native {channel} (created)"
    finally:
        s.close()


BUILD_S = 600  # make sil: seconds of gcc unloaded; generous for a slow, busy host


def checked_node(d: str | os.PathLike) -> tuple[Path, dict]:
    """A codegen folder for a SIL node and its model.json, both checked before any build.

    The folder holds no link or special file (:func:`dobgen.app.folders.checked_folder`);
    model.json is validated by its schema and physical ranges
    (:func:`dobgen.pipeline.schema.load_model_json`), so its prefix (which names the DBC and
    candump files) is a C identifier: never a path.
    """
    cdir = checked_folder(d, "the SIL folder")
    if not (cdir / "model.json").is_file() or not (cdir / "Makefile").is_file():
        raise VerificationError(
            f"{cdir} is not a `dobgen codegen` output directory (no model.json/Makefile)"
        )
    model = load_model_json(cdir / "model.json")
    path_component(model["prefix"], f"{cdir / 'model.json'}: prefix")
    return cdir, model


def build_node(cdir: Path) -> None:
    """``make sil`` in a folder checked by :func:`checked_node`."""
    try:
        r = subprocess.run(
            ["make", "-s", "-C", str(cdir), "sil"], capture_output=True, text=True, timeout=BUILD_S
        )
    except subprocess.TimeoutExpired:
        raise VerificationError(f"building the SIL node in {cdir}: no end in {BUILD_S} s") from None
    if r.returncode != 0:
        raise VerificationError(f"building the SIL node in {cdir} failed:\n{r.stderr[-2000:]}")


def run_jobs(
    jobs: list[dict],
    transport: str,
    workdir: Path,
    bus: BusConfig | None = None,
    python: str | None = None,
) -> tuple[list[dict], str, float]:
    """Run all jobs on one bus; returns (results, path used, wall seconds).

    A virtual bus (SocketCAN ``vcan*``, the default) is created natively where the kernel
    has CAN, else in the SIL VM; any other bus (``--interface/--channel``) is used as it is.
    The harness runs in this process, or with ``python -m dobgen.verify.sil.batch`` when ``python``
    (an interpreter with dobgen installed) is given; the VM always runs it that way.
    """
    bus = bus or BusConfig()
    workdir.mkdir(parents=True, exist_ok=True)
    jobs_file = workdir / "jobs.json"
    res_file = workdir / "results.json"
    res_file.unlink(missing_ok=True)
    jobs_file.write_text(json.dumps(jobs))
    t0 = time.monotonic()
    arg = json.dumps(bus.as_dict())

    def batch_main(argv):
        if python is None:
            return run_batch(argv)
        r = subprocess.run(
            [python, "-m", "dobgen.verify.sil.batch", *argv],
            capture_output=True,
            text=True,
            timeout=time_budget(jobs),
        )
        if r.returncode != 0:
            raise VerificationError(
                f"the SIL batch ({python}) failed (exit {r.returncode}):\n{r.stderr[-3000:]}"
            )

    if not bus.virtual:
        if transport == "vm":
            raise VerificationError(
                f"--transport vm runs a virtual vcan bus; {bus.label} is used natively"
            )
        batch_main([str(jobs_file), str(res_file), arg])
        return json.loads(res_file.read_text()), bus.label, time.monotonic() - t0
    if transport in ("auto", "native"):
        ok, why = native_bus(bus.channel)
        if ok:
            batch_main([str(jobs_file), str(res_file), arg])
            return json.loads(res_file.read_text()), why, time.monotonic() - t0
        if transport == "native":
            raise VerificationError(f"--transport native: {why}")
    py = python or sys.executable
    env = {
        "PYTHONDONTWRITEBYTECODE": "1",
        "HOME": "/tmp",
        "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
    }
    rc, log = vm.run_in_vm(
        [py, "-m", "dobgen.verify.sil.batch", str(jobs_file), str(res_file), arg],
        workdir,
        workdir,
        time_budget(jobs),
        env,
        channels=(bus.channel,),
    )
    if rc != 0 or not res_file.exists():
        raise VerificationError(f"the SIL batch in the VM failed (exit {rc}):\n{log[-3000:]}")
    results = json.loads(res_file.read_text())
    _attach_guest(results, log, workdir / "vm_console.log")
    return results, f"vm (qemu, TCG, Debian kernel, {bus.channel})", time.monotonic() - t0


def _attach_guest(results: list[dict], log: str, console: Path) -> None:
    """A job whose phases did not all run carries the guest's side: its boot lines and the
    last line the guest printed (why a phase never started is then on record)."""
    boot = [
        x
        for x in (console.read_text(errors="replace") if console.exists() else "").splitlines()
        if x.startswith("dobgen-guest:")
    ]
    for r in results:
        if (
            "error" in r
            or set(r.get("phases", {})) != {"with", "without"}
            or any("error" in p for p in r.get("phases", {}).values())
        ):
            r["guest"] = {"boot": boot[-6:], "last_line": vm.last_line(log)}


def verdict(r: dict, bound_rel: float = 1e-4) -> tuple[int, list[str]]:
    """Exit code and messages for one job: 0 ok, 5 mismatch/error, 6 injected faults detected."""
    msgs = []
    if "error" in r:
        return 5, [f"{r['dir']}: harness error: {r['error']}"]
    inj = Faults.parse(r.get("inject"))
    code = 0
    if not inj.any and set(r.get("phases", {})) != {
        "with",
        "without",
    }:  # a phase that did not run never passes
        return 5, _not_run(r)
    if any("error" in p for p in r["phases"].values()):  # a phase that could not start: why
        return 5, _not_run(r)
    for name, p in r["phases"].items():
        if inj.any:
            continue
        faults = [
            e for e in p["events"] if "arrived late" not in e
        ]  # latency is reported, not a fault
        if p["missing"] or faults:
            code = 5
            msgs.append(
                f"{r['dir']} [{name}]: {p['missing']} replies missing, events: {faults[:5]}"
            )
        if r["format"] == "float32":
            if p["u_max_abs_diff"] > bound_rel * max(p["u_max_abs"], 1e-30):
                code = 5
                msgs.append(
                    f"{r['dir']} [{name}]: float32 u differs by {p['u_max_abs_diff']:.3g} "
                    f"(> {bound_rel:g} x max|u|)"
                )
        elif not p["identical"]:
            code = 5
            msgs.append(
                f"{r['dir']} [{name}]: fixed-point traces differ from the bit-exact model "
                f"(max |du| {p['u_max_abs_diff']:g} LSB, max |dy| {p['y_max_abs_diff']:g} LSB)"
            )
    if inj.any:
        events = [e for p in r["phases"].values() for e in p.get("events", [])]
        injected = [e for e in events if "(injected)" in e]
        # a late reply detects an injected delay; with other faults it may be the host's load
        detected = [
            e for e in events if "(injected)" not in e and (inj.delay_ms or "arrived late" not in e)
        ]
        msgs.append(
            f"{r['dir']}: injected {r['inject']}: {len(injected)} faults injected, {len(detected)} "
            f"detections; node {r['node_exit']}"
        )
        msgs += ["  " + e for e in events[:20]]
        code = 6 if (detected or "signal" in r["node_exit"] or "exit 3" in r["node_exit"]) else 7
        if code == 7:
            msgs.append("  UNDETECTED: the injected faults left no trace")
    return code, msgs


def _not_run(r: dict) -> list[str]:
    """Why a job's phases did not all run: their errors, the node's exit, the job's last log
    lines and (in the VM) the guest's boot lines and last line."""
    failed = [
        f"{r['dir']} [{name}]: {p['error']}"
        for name, p in r.get("phases", {}).items()
        if "error" in p
    ]
    err = (r.get("node_stderr") or "").strip()[-300:]
    ran = sorted(n for n, p in r.get("phases", {}).items() if "error" not in p)
    msgs = failed + [
        f"{r['dir']}: phases run: {ran or 'none'} "
        f"(node {r.get('node_exit')}{': ' + err if err else ''})"
    ]
    msgs += [f"  harness {line}" for line in r.get("log", [])[-4:]]
    g = r.get("guest")
    if g:
        msgs += [f"  {line}" for line in g.get("boot", [])]
        msgs.append(f"  last guest line: {g.get('last_line') or '(none)'}")
    return msgs


def report(results: list[dict], path_used: str, wall: float, out: Path) -> str:
    lines = [
        "# SIL report",
        "",
        f"Bus: {path_used}; wall time {wall:.1f} s for {len(results)} job(s).",
        "",
    ]
    for r in results:
        inj = f"(inject {r['inject']})" if r.get("inject") else ""
        lines.append(f"## {Path(r['dir']).name} {inj}")
        if "error" in r:
            lines += ["", f"Harness error: {r['error']}", ""]
            continue
        lines += [
            "",
            f"Node: {r['node_exit']}; {r['steps']} steps per phase.",
            "",
            "| phase | steps | sent | received | missing | steps/s | max latency (ms) | PES bus | "
            "PES Python | max abs du | RMS du | identical |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
        ]
        for name, p in r["phases"].items():
            if "error" in p:
                lines.append(f"| {name} | error: {p['error']} |")
                continue
            lines.append(
                f"| {name} DO | {p['steps_run']} | {p['sent']} | {p['received']} | "
                f"{p['missing']} | {p['throughput_steps_s']:.0f} | {p['latency_max_ms']:.1f} | "
                f"{p['pes_var_bus']:.4e} | "
                f"{p['pes_var_ref']:.4e} | {p['u_max_abs_diff']:.3g} | {p['u_rms_diff']:.3g} | "
                f"{p['identical']} |"
            )
        ph = r["phases"]
        if (
            "with" in ph
            and "without" in ph
            and "pes_var_bus" in ph.get("with", {})
            and "pes_var_bus" in ph["without"]
        ):
            a, b = ph["with"]["pes_var_bus"], ph["without"]["pes_var_bus"]
            lines += [
                "",
                f"PES variance with / without the DO over the bus: {a:.4e} / {b:.4e} "
                f"({100 * (a / b - 1):+.2f} %).",
            ]
            model = json.loads((Path(r["dir"]) / "model.json").read_text())
            pr = model.get("predicted", {})
            if pr:
                lines.append(
                    f"Prediction (Lyapunov, this model's loop): {pr['with']['pes_var']:.4e} / "
                    f"{pr['without']['pes_var']:.4e} ({-pr['pes_improvement_pct']:+.2f} %)."
                )
        lines.append("")
    text = "\n".join(lines)
    (out / "sil_report.md").write_text(text)
    _plot(results, out)
    return text


def _plot(results, out: Path):
    """sil.png (traces over the bus vs the model) with matplotlib (``dobgen[plots]``)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return
    ok = [
        r
        for r in results
        if "error" not in r
        and "with" in r.get("phases", {})
        and "trace_y_bus" in r["phases"]["with"]
        and not r.get("inject")
    ]
    if not ok:
        return
    fig = Figure(figsize=(8, 2.6 * len(ok)))
    axes = fig.subplots(len(ok), 1, squeeze=False)
    for ax, r in zip(axes[:, 0], ok):
        p = r["phases"]["with"]
        n = min(600, len(p["trace_y_bus"]))
        ax.plot(p["trace_y_ref"][:n], "k-", lw=2, alpha=0.4, label="Python model")
        ax.plot(p["trace_y_bus"][:n], "r--", lw=0.8, label="over the bus")
        ax.set(title=f"{Path(r['dir']).name}: y (wire units), DO on", xlabel="sample")
        ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "sil.png", dpi=90, metadata={"Software": None})


def sil(
    dirs: list[str],
    steps: int,
    inject: str | None,
    transport: str,
    out: str | None,
    candump: bool = False,
    bus: BusConfig | None = None,
) -> tuple[int, str]:
    # validate every option before any work (no build, no VM boot, no output)
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= MAX_STEPS:
        raise SilOptionError(
            "--steps", f"expected a whole number 1..{MAX_STEPS} (steps per phase), got {steps!r}"
        )
    try:
        inj = Faults.parse(inject)
    except ValueError as e:
        raise SilOptionError("--inject", str(e)) from None
    bus = (bus or BusConfig()).validate()
    if inj.kill_node and bus.node == "remote":
        raise SilOptionError(
            "--inject",
            "kill-node needs a local node (the harness cannot kill a node on the target)",
        )
    if transport not in ("auto", "native", "vm"):
        raise SilOptionError("--transport", f"expected auto, native or vm, got {transport!r}")
    if candump:
        if not out:
            raise SilOptionError(
                "--candump", "needs --out: the recording is written to OUT/<name>.candump"
            )
        if bus.interface != "socketcan":
            raise SilOptionError(
                "--candump",
                f"candump records SocketCAN buses only, not {bus.interface}: use "
                "the interface vendor's logger",
            )
        if shutil.which("candump") is None:
            raise VerificationError(
                "--candump: candump is not installed (Debian: apt install can-utils)"
            )
    od = as_output(out, "sil") if out else None  # refuses a directory holding user files
    multi = [is_multi_folder(d) for d in dirs]
    if any(multi):
        return _sil_multi(dirs, multi, steps, inject, transport, od, candump, bus)
    nodes = [checked_node(d) for d in dirs]  # every folder and model.json before any build
    prefixes = [m["prefix"] for _, m in nodes]
    if len(set(prefixes)) != len(prefixes):
        raise SilOptionError(
            "CDIRS",
            f"two folders hold the same controller ({', '.join(prefixes)}): one bus, "
            "one node per controller name",
        )
    for c, _ in nodes:
        build_node(c)
    outp = Path(tempfile.mkdtemp(prefix="dobgen-sil-"))
    try:  # the work folder (jobs, results, the VM's console) goes on success, failure, signal
        results, used, wall, text = _run_and_report(
            nodes, steps, inject, transport, outp, bus, candump, od
        )
    finally:
        shutil.rmtree(outp, ignore_errors=True)
    codes = []
    msgs = []
    for r in results:
        c, m = verdict(r)
        codes.append(c)
        msgs += m
    code = max(codes) if codes else 5
    return code, f"dobgen sil: bus: {used}\n" + text + ("\n" + "\n".join(msgs) if msgs else "")


def _run_and_report(nodes, steps, inject, transport, outp, bus, candump, od):
    """Write the DBCs, run the jobs in ``outp``, write the report; publish it into ``od``."""
    jobs = []
    for c, model in nodes:
        write_dbc(outp / f"{model['prefix']}.dbc", model)
        job = {"dir": str(c), "steps": steps, "inject": inject}
        if candump:
            job["candump"] = str(outp / f"{model['prefix']}.candump")
        jobs.append(job)
    results, used, wall = run_jobs(jobs, transport, outp, bus)
    (outp / "sil.json").write_text(json.dumps(results))
    text = report(results, used, wall, outp)
    if od is not None:  # publish the report, traces, DBC and candump files (not the job files)
        with od.staging() as tmp:
            for f in outp.iterdir():
                if f.is_file() and f.name not in ("jobs.json", "results.json"):
                    shutil.copyfile(f, tmp / f.name)
    return results, used, wall, text


def _sil_multi(dirs, multi, steps, inject, transport, od, candump, bus) -> tuple[int, str]:
    """``dobgen sil`` on ``dobgen codegen-multi`` folders (:mod:`dobgen.verify.sil.multi_run`):
    the plant is the IEEJ benchmark's nominal case."""
    if not all(multi):
        raise SilOptionError(
            "CDIRS", "codegen-multi folders and single-actuator folders cannot share one run"
        )
    if candump:
        raise SilOptionError("--candump", "not available for codegen-multi folders")
    nodes = [checked_multi(d) for d in dirs]
    prefixes = [f["prefix"] for _, f in nodes]
    if len(set(prefixes)) != len(prefixes):
        raise SilOptionError(
            "CDIRS", f"two folders hold the same controller ({', '.join(prefixes)})"
        )
    outp = Path(tempfile.mkdtemp(prefix="dobgen-sil-"))
    try:
        code, text, _ = run_multi(nodes, steps, inject, transport, outp, bus, run_jobs=run_jobs)
        if od is not None:
            with od.staging() as tmp:
                for f in outp.iterdir():
                    if (
                        f.is_file()
                        and f.suffix in (".md", ".json", ".dbc")
                        and f.name
                        not in (
                            "jobs.json",
                            "results.json",
                        )
                    ):
                        shutil.copyfile(f, tmp / f.name)
    finally:
        shutil.rmtree(outp, ignore_errors=True)
    return code, f"dobgen sil: codegen-multi\n{text}"
