"""``dobgen test``, ``pil``, ``sil``, ``verify``, ``sweep`` and ``setup``: checks of designs and C.

Modules load inside the commands, for start-up time.
"""

from __future__ import annotations

import json

import click

from dobgen.app.command import common_options, echo, force_option, run
from dobgen.cli.group import main
from dobgen.errors import UsageError

__all__ = ["test_cmd", "pil_cmd", "sil_cmd", "setup_cmd", "verify_cmd", "sweep_cmd"]


def _probe(is_multi, path) -> bool:
    """Whether ``path`` is a multi-actuator target; a file too deeply nested to parse is not
    (the single-actuator reader then refuses it as a spec error)."""
    try:
        return is_multi(path)
    except RecursionError:
        return False


@main.command("test")
@click.argument("cdir", type=click.Path(file_okay=False, exists=True))
@common_options
def test_cmd(cdir):
    """Build and run the Unity tests of a generated controller (plain, then ASan/UBSan)."""

    def body():
        from dobgen.api.verification import run_unity
        from dobgen.app import progress

        progress.stage("building and running the Unity tests (plain, then ASan/UBSan)")
        res = run_unity(cdir)
        echo(res.report)
        return res.exit_code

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
        from dobgen.api.verification import run_pil
        from dobgen.app import progress
        from dobgen.app.folders import write_file

        progress.stage("processor-in-the-loop on emulated Cortex-M cores")
        res = run_pil(cdir, targets or ("m4f", "m0"), core_mhz)
        write_file(cdir, "pil_report.md", res.report)  # atomic, never through a link
        echo(res.report)
        echo(f"{res.passed} passed, {res.failed} failed")
        return res.exit_code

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
    help="number of seeded random members (overrides population.samples); multi-actuator "
    "targets: noise seed sets per case",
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
        from dobgen.cli.multi import is_multi_target, verify_multi
        from dobgen.errors import EXIT_VERIFICATION
        from dobgen.pipeline.design_json import _clean
        from dobgen.report.population import headline, render, write_outputs
        from dobgen.verify.population import run_verify

        if _probe(is_multi_target, target):
            if population is not None:
                raise UsageError(
                    "--population",
                    "for single-actuator targets (a multi-actuator spec's cases are its "
                    "[population] table)",
                )
            return verify_multi(target, spec_path, samples, limit, not no_sim, out, force, as_json)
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
    "instead of its corners and variants (default: the spec's own population); "
    "multi-actuator specs: noise seed sets per case",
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
        from dobgen.cli.multi import is_multi_spec, sweep_multi
        from dobgen.report.sweep import render, write_outputs
        from dobgen.verify.sweep import run_sweep

        if _probe(is_multi_spec, spec):
            return sweep_multi(spec, list(grid), population, workers, scheduler, out, force)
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
