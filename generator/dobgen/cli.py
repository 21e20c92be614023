"""Command line: ``dobgen design|codegen|test|pil|sil|setup|verify|tradeoff|sweep``.

Each command body runs through :func:`dobgen.app.command.run`: options are checked before any
work, progress is shown, threads are pinned, warnings are summarized and every error maps to one
exit code (:mod:`dobgen.errors`).  Modules load inside the commands, for start-up time.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from dobgen._version import __version__
from dobgen.app.command import common_options, echo, force_option, run
from dobgen.errors import MissingExtra, UsageError

__all__ = ["main"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "-V", "--version", prog_name="dobgen")
@common_options
@click.pass_context
def main(ctx):
    """dobgen: optimal disturbance observer design, embedded C and verification.

    Exit codes: 0 ok, 1 internal error, 2 usage, 3 design, 4 codegen, 5 verification failed,
    6/7 SIL injected faults detected/undetected, 8 spec error, 9 output directory refused.
    """
    if ctx.obj is None:
        ctx.obj = {}


@main.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option(
    "--out", "out", type=click.Path(file_okay=False), help="write design.json, report.md, plots"
)
@force_option()
@click.option("--json", "as_json", is_flag=True, help="print the metrics object")
@click.option(
    "--compare",
    is_flag=True,
    help="add the baselines table (no DO, conventional DO, "
    "continuous DO with Tustin/ZOH, discrete DO)",
)
@common_options
def design(spec, out, force, as_json, compare):
    """Design the DO for SPEC (TOML) in the spec's domain (synthesis.domain)."""

    def body():
        from dobgen.app import progress
        from dobgen.app.outdir import prepare_output
        from dobgen.spec.parse import load_spec, sampling_notes

        od = prepare_output(out, "design", force) if out else None
        progress.stage("reading the spec")
        sp = load_spec(spec)
        from dobgen.pipeline.design import design as run_design
        from dobgen.pipeline.design_json import _clean, write_json

        for n in sampling_notes(sp):
            echo(f"dobgen: note: {n}", err=True)
        d = run_design(sp)
        rows = None
        if compare:
            from dobgen.pipeline.design import compare_baselines

            progress.stage("baselines")
            rows = compare_baselines(sp, d)
        if od is not None:
            from dobgen.report.design import render_report
            from dobgen.report.plots import make_plots

            progress.stage("writing the report and plots")
            with od.staging() as tmp:
                write_json(d, tmp / "design.json", rows)
                (tmp / "report.md").write_text(render_report(d, rows))
                try:
                    make_plots(d, tmp)
                    if d.population is not None:  # Ms / PES per member, |S| envelope
                        from dobgen.verify.population import make_plots as population_plots

                        population_plots(d.population, tmp)
                except MissingExtra as e:  # the design and report stand without the figures
                    echo(f"dobgen: note: plots skipped: {e}", err=True)
        if as_json:
            m = d.metrics()
            if rows is not None:
                m["baselines"] = rows
            echo(json.dumps(_clean(m), indent=1, sort_keys=True))
        elif od is not None:
            m = d.metrics()
            echo(
                f"dobgen: {d.spec.name}: {d.domain} design, gamma {m['gamma']:.4f} (opt "
                f"{m['gamma_opt']:.4f}), "
                + (
                    f"PES variance {-m['pes_improvement_pct']:+.1f} %"
                    if m["pes_improvement_pct"] == m["pes_improvement_pct"]
                    else "PES variance not established (two computations disagree)"
                )
                + f" in the loop that runs (delay {d.sampled.delay})"
                + (
                    f"; idealized continuous loop {-d.continuous_pes_improvement_pct:+.1f} %"
                    if d.continuous_pes_improvement_pct is not None
                    else ""
                )
                + f", wrote {out}/"
            )
            c = d.certificate
            if d.convex is not None:
                from dobgen.convex.convex import cli_summary

                echo(cli_summary(d))
            else:
                echo(
                    f"dobgen: LMI solve {c.solve_time_s:.2f} s (both stages, {c.solver}); "
                    f"Riccati cross-check {c.riccati_time_s:.2f} s: {c.riccati_note}"
                )
        else:
            from dobgen.report.design import render_report

            echo(render_report(d, rows))

    run(body)


@main.command()
@click.argument("design_json", type=click.Path(dir_okay=False))
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["float32", "q31", "q15"]),
    default=None,
    help="number format (default: the spec's [codegen] format; required if the spec has none)",
)
@click.option(
    "--order",
    type=click.IntRange(min=1),
    default=None,
    help="balanced truncation of the DO to this order",
)
@click.option(
    "--discretization",
    type=click.Choice(["zoh", "tustin"]),
    default=None,
    help="re-discretize a continuous DO (default: the discrete DO the design evaluated)",
)
@click.option("--out", "out", type=click.Path(file_okay=False), required=True)
@force_option()
@click.option(
    "--realization",
    type=click.Choice(["auto", "dense", "modal", "sos"]),
    default=None,
    help="controller structure; auto: the cheapest within the error budget (default: the spec's "
    "[codegen] realization, else auto)",
)
@click.option(
    "--error-budget",
    type=float,
    default=None,
    help="worst-case output error allowed for auto (LSB; float32: output units); default: the "
    "spec's "
    "[codegen] error_budget_factor (else 4) x the dense bound",
)
@click.option(
    "--do-ramp",
    type=int,
    default=None,
    help="samples (power of two) over which u_DO is ramped when the DO is switched (default: the "
    "spec's [codegen] do_ramp_samples, else 16)",
)
@click.option(
    "--max-ms-loss",
    type=float,
    default=None,
    help="with --order: refuse when the reduced loop's Ms exceeds the full loop's by more (dB; "
    "default: the spec's [codegen] max_ms_loss_db, else 0.5)",
)
@click.option(
    "--max-pes-loss",
    type=float,
    default=None,
    help="with --order: refuse when the reduced loop loses more percentage points of PES-variance "
    "improvement than this (full loop's 100(1 - var_with/var_without) minus the reduced loop's; "
    "default: the spec's [codegen] max_pes_loss_pct, else 2)",
)
@common_options
def codegen(
    design_json,
    fmt,
    order,
    discretization,
    out,
    force,
    realization,
    error_budget,
    do_ramp,
    max_ms_loss,
    max_pes_loss,
):
    """Generate C for DESIGN_JSON in the given number format."""

    def body():
        from dobgen.app import progress
        from dobgen.app.outdir import prepare_output
        from dobgen.codegen.generate import generate

        od = prepare_output(out, "codegen", force)
        progress.stage(
            f"generating {fmt} C" if fmt else "generating C in the spec's [codegen] format"
        )
        g = generate(
            design_json,
            fmt,
            od,
            order,
            discretization,
            realization,
            error_budget,
            do_ramp,
            max_ms_loss,
            given_as="cli",
            max_pes_loss_pct=max_pes_loss,
        )
        f = g.figures
        s = f["sampled_float64"]["pes_improvement_pct"]
        echo(
            f"dobgen: wrote {g.prefix} ({g.fmt}, {f['realization']}, C order {f['order_C']}, DO "
            "order "
            f"{f['order_DO']}) to {out}/; sampled-loop PES with DO {-s:+.2f} %"
        )
        from_spec = [
            f"{k} {v['value']}" for k, v in f.get("settings", {}).items() if v["source"] == "spec"
        ]
        if from_spec:
            echo(f"dobgen: from the spec's [codegen]: {', '.join(from_spec)}")
        if f.get("order_note"):
            echo(f"dobgen: --order: {f['order_note']}")

    run(body)


@main.command("test")
@click.argument("cdir", type=click.Path(file_okay=False, exists=True))
@common_options
def test_cmd(cdir):
    """Build and run the Unity tests of a generated controller (plain, then ASan/UBSan)."""

    def body():
        from dobgen.app import progress
        from dobgen.errors import EXIT_VERIFICATION
        from dobgen.verify.unity import run_tests

        progress.stage("building and running the Unity tests (plain, then ASan/UBSan)")
        runs = run_tests(cdir)
        for label, r in zip(("host", "asan+ubsan"), runs):
            summary = [ln for ln in r.output.splitlines() if "Tests" in ln and "Failures" in ln]
            echo(f"[{label}] {summary[-1] if summary else ''}")
            if r.failed:
                echo(r.output[-3000:])
        p = sum(r.passed for r in runs)
        f = sum(r.failed for r in runs)
        echo(f"{p} passed, {f} failed")
        return 0 if f == 0 else EXIT_VERIFICATION

    run(body)


@main.command("pil")
@click.argument("cdir", type=click.Path(file_okay=False, exists=True))
@click.option(
    "--target",
    "targets",
    multiple=True,
    type=click.Choice(["m4f", "m0"]),
    help="default: both (Cortex-M4F on mps2-an386, Cortex-M0 on microbit)",
)
@click.option(
    "--core-mhz",
    type=click.FloatRange(min=0.001, max=1e5),
    default=100.0,
    show_default=True,
    help="for the CPU-load figure",
)
@common_options
def pil_cmd(cdir, targets, core_mhz):
    """Processor-in-the-loop: run the generated controller on emulated Cortex-M cores."""

    def body():
        from dobgen.app import progress
        from dobgen.errors import EXIT_VERIFICATION
        from dobgen.verify.pil import render, run_pil

        progress.stage("processor-in-the-loop on emulated Cortex-M cores")
        res = run_pil(cdir, targets or ("m4f", "m0"))
        model = json.loads((Path(cdir) / "model.json").read_text())
        text = render(model["prefix"], res, model["fs"], core_mhz * 1e6)
        (Path(cdir) / "pil_report.md").write_text(text)
        echo(text)
        p = sum(1 for r in res if r.passed)
        echo(f"{p} passed, {len(res) - p} failed")
        return 0 if p == len(res) else EXIT_VERIFICATION

    run(body)


@main.command("sil")
@click.argument("cdirs", nargs=-1, required=True, type=click.Path(file_okay=False, exists=True))
@click.option(
    "--steps", type=int, default=10000, show_default=True, help="steps per phase (DO on, then off)"
)
@click.option("--inject", default=None, help="faults: drop=P,corrupt=P,delay=MS,kill-node")
@click.option(
    "--transport", type=click.Choice(["auto", "native", "vm"]), default="auto", show_default=True
)
@click.option("--out", "out", type=click.Path(file_okay=False), default=None)
@click.option("--candump", is_flag=True, help="record the bus with candump into OUT/<name>.candump")
@click.option(
    "--interface",
    default="socketcan",
    show_default=True,
    help="python-can interface name (socketcan, pcan, kvaser, vector, slcan, ...)",
)
@click.option(
    "--channel",
    default="vcan0",
    show_default=True,
    help="bus channel (vcan0, can0, PCAN_USBBUS1, ...)",
)
@click.option(
    "--bitrate",
    type=int,
    default=None,
    help="bit/s, passed to python-can (SocketCAN: set by ip link)",
)
@click.option(
    "--node",
    type=click.Choice(["local", "remote"]),
    default="local",
    show_default=True,
    help="local: start the generated node here; remote: it runs on the target",
)
@force_option("OUT")
@common_options
def sil_cmd(
    cdirs, steps, inject, transport, out, candump, interface, channel, bitrate, node, force
):
    """Software-in-the-loop: generated controller node(s) vs the Python plant over CAN (vcan0
    by default)."""

    def body():
        from dobgen.verify.sil.harness import Faults
        from dobgen.verify.sil.run import MAX_STEPS, sil

        if not 1 <= steps <= MAX_STEPS:  # before any build, VM boot or output
            raise UsageError(
                "--steps",
                f"expected a whole number of steps per phase, 1..{MAX_STEPS}, got {steps}",
            )
        try:
            Faults.parse(inject)
        except ValueError as e:
            raise UsageError("--inject", str(e)) from None
        from dobgen.verify.sil.bus import BusConfig

        bus = BusConfig(interface, channel, bitrate, node).validate()
        from dobgen.app import progress
        from dobgen.app.outdir import prepare_output

        od = prepare_output(out, "sil", force) if out else None
        progress.stage(
            f"SIL: building {len(cdirs)} node(s), bringing up the bus ({transport}; the VM boots "
            "where "
            f"the kernel has no CAN) and running {steps} steps per phase, DO on then off"
        )
        code, text = sil(list(cdirs), steps, inject, transport, od, candump, bus)
        echo(text)
        return code

    run(body)


@main.command("setup")
@click.option("--check", is_flag=True, help="only report what is present or missing (no download)")
@click.option(
    "--only", type=click.Choice(["unity", "guest"]), multiple=True, help="one item (default: both)"
)
@common_options
def setup_cmd(check, only):
    """Fetch or locate Unity and the SIL guest kernel in the per-user cache.

    The cache is $DOBGEN_CACHE_DIR, else the platform's user cache directory
    (~/.cache/dobgen on Linux).  Fetching uses Debian's archive (apt); elsewhere put
    Unity's src/ in CACHE/unity/src.  An older checkout's .cache/ is copied.
    """

    def body():
        from dobgen.app.provision import setup
        from dobgen.app.resources import cache_dir

        steps = setup(
            tuple(only) or ("unity", "guest"), fetch=not check, log=lambda m: echo(m, err=True)
        )
        for st in steps:
            echo(f"{st.name}: {st.status} ({st.path})" + (f"; {st.note}" if st.note else ""))
        echo(f"cache: {cache_dir()}")
        return 5 if any(st.status == "missing" for st in steps) else 0

    run(body)


@main.command("verify")
@click.argument("target", type=click.Path(dir_okay=False, exists=True))
@click.option(
    "--spec",
    "spec_path",
    type=click.Path(dir_okay=False, exists=True),
    default=None,
    help="for a design.json TARGET: the spec it was designed from (plant sections, population)",
)
@click.option(
    "--population",
    "population",
    type=click.Path(dir_okay=False, exists=True),
    default=None,
    help="TOML file whose [population] / [disturbance_set] tables replace the spec's",
)
@click.option(
    "--samples",
    type=click.IntRange(min=0, max=100000),
    default=None,
    help="number of seeded random members (overrides population.samples)",
)
@click.option(
    "--limit", type=click.IntRange(min=1), default=None, help="verify only the first N members"
)
@click.option(
    "--no-sim", is_flag=True, help="skip the time-domain simulations (exact figures only)"
)
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False),
    default=None,
    help="write population.json, population.md and plots",
)
@force_option()
@click.option("--json", "as_json", is_flag=True, help="print the population summary as JSON")
@common_options
def verify_cmd(target, spec_path, population, samples, limit, no_sim, out, force, as_json):
    """Verify a design on a plant population: TARGET is a spec (designed first) or a design.json.

    Exit code 5 when the DO is unstable on any member."""

    def body():
        from dobgen.app.outdir import prepare_output
        from dobgen.errors import EXIT_VERIFICATION
        from dobgen.pipeline.design_json import _clean
        from dobgen.verify.population import headline, render, run_verify, write_outputs

        od = prepare_output(out, "verify", force) if out else None
        rep = run_verify(target, spec_path, population, samples, limit, not no_sim)
        if od is not None:
            with od.staging() as tmp:
                write_outputs(rep, tmp)
        echo(
            json.dumps(_clean(rep.summary()), indent=1, sort_keys=True) if as_json else render(rep)
        )
        echo(headline(rep), err=True)
        return 0 if rep.summary()["all_stable_with_do"] else EXIT_VERIFICATION

    run(body)


@main.command("tradeoff")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False),
    default=None,
    help="write tradeoff.md, tradeoff.json and tradeoff.png",
)
@force_option()
@click.option("--json", "as_json", is_flag=True, help="print the curves as JSON")
@common_options
def tradeoff_cmd(spec, out, force, as_json):
    """Limit of performance of SPEC's loop: convex-optimal PES vs Ms allowance and noise cap."""

    def body():
        from dobgen.app.outdir import prepare_output
        from dobgen.convex.tradeoff import render, tradeoff, write_outputs
        from dobgen.pipeline.design_json import _clean
        from dobgen.spec.parse import load_spec

        od = prepare_output(out, "tradeoff", force) if out else None
        t = tradeoff(load_spec(spec))
        if od is not None:
            with od.staging() as tmp:
                write_outputs(t, tmp)
        echo(json.dumps(_clean(t.as_dict()), indent=1, sort_keys=True) if as_json else render(t))

    run(body)


@main.command("sweep")
@click.argument("spec", type=click.Path(dir_okay=False, exists=True))
@click.option(
    "--grid",
    "grid",
    multiple=True,
    help="KEY=V1,V2,...: a dotted spec key and its values (repeatable; "
    "the grid is their product), e.g. weight.base.bandwidth_hz=50,100,200",
)
@click.option(
    "--population",
    "population",
    type=click.IntRange(min=1),
    default=None,
    help="N members: the nominal plant and N-1 seeded random members of the spec's ranges, "
    "instead of its corners and variants (default: the spec's own population)",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="local worker processes (default: cores)",
)
@click.option(
    "--scheduler", default=None, help="address of an existing Dask scheduler (tcp://host:port)"
)
@click.option(
    "--chunk", type=click.IntRange(min=1), default=4, show_default=True, help="members per task"
)
@click.option(
    "--batch",
    type=click.IntRange(min=1),
    default=None,
    help="tasks in flight (default 4 x workers)",
)
@click.option(
    "--sim", is_flag=True, help="also simulate the disturbance set (PES 3-sigma, RPE, NRPE)"
)
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False),
    default=None,
    help="write sweep.csv, sweep_summary.csv, sweep.md and sweep.png",
)
@force_option()
@common_options
def sweep_cmd(spec, grid, population, workers, scheduler, chunk, batch, sim, out, force):
    """Design and verify SPEC over a parameter grid x a plant population, on Dask."""

    def body():
        from dobgen.app.outdir import prepare_output
        from dobgen.verify.sweep import render, run_sweep, write_outputs

        od = prepare_output(out, "sweep", force) if out else None
        res = run_sweep(spec, list(grid), population, workers, scheduler, chunk, batch, sim)
        if od is not None:
            with od.staging() as tmp:
                write_outputs(res, tmp)
        echo(render(res))
        echo(
            f"dobgen: {res.tasks} tasks on {res.workers} worker(s) in {res.wall_s:.1f} s; "
            "scheduler and idle "
            f"share {100 * res.overhead_share:.1f} %; {len(res.failed)} failed member "
            "evaluation(s); "
            f"{res.warnings} numerical warning(s) caught in the tasks",
            err=True,
        )

    run(body)


if __name__ == "__main__":
    main()
