"""Command line: ``dobgen design|codegen|test|pil|sil``.

Every command runs through :func:`run`: options are validated before any work, the
progress reporter (stage lines and bars on a terminal; ``--quiet`` silences them,
``--verbose`` adds solver detail) is installed, BLAS/OpenMP threads are pinned (one by
default; ``--threads N`` or ``DOBGEN_THREADS``), warnings are caught and summarized in one
line, and every error maps to one exit code (see :mod:`dobgen.errors` and the README's
"Exit codes" table).  No input produces a Python traceback; an unexpected exception is
reported as an internal error (exit 1; ``--verbose`` shows the traceback).
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import click

from dobgen._version import __version__
from dobgen.errors import EXIT_INTERNAL, DobgenError, MissingExtra, UsageError

SETTINGS = ("quiet", "verbose", "threads")


def _remember(key):
    def cb(ctx, param, value):
        root = ctx.find_root()
        if root.obj is None:
            root.obj = {}
        if value not in (None, False):
            root.obj[key] = value
        return value
    return cb


def common_options(f):
    """--quiet, --verbose and --threads, accepted before or after the command name."""
    f = click.option("--threads", type=str, default=None, expose_value=False, callback=_remember("threads"),
                     help="BLAS/OpenMP threads for the solves (default 1, or $DOBGEN_THREADS; 0 or 'auto': "
                          "library default)")(f)
    f = click.option("-v", "--verbose", is_flag=True, default=False, expose_value=False,
                     callback=_remember("verbose"), help="solver detail and caught warnings on stderr")(f)
    f = click.option("-q", "--quiet", is_flag=True, default=False, expose_value=False,
                     callback=_remember("quiet"), help="no progress, notes or summary lines (errors only)")(f)
    return f


def _settings() -> dict:
    ctx = click.get_current_context()
    return dict(ctx.find_root().obj or {})


def echo(text: str = "", err: bool = False) -> None:
    """Result lines (stdout) and notes (stderr); notes are silenced by --quiet."""
    if err and _settings().get("quiet"):
        return
    click.echo(text, err=err)


def _fail(e: DobgenError):
    click.echo(f"dobgen: error: {e}", err=True)
    sys.exit(e.exit_code)


def run(body):
    """Run a command body with progress, thread pinning, caught warnings and exit-code mapping.

    ``body`` returns an exit code (or None for 0).
    """
    from dobgen.app.progress import ConsoleReporter, collect_warnings, reporting
    from dobgen.app.threads import limited_threads, thread_count
    s = _settings()
    quiet, verbose = bool(s.get("quiet")), bool(s.get("verbose"))
    code = 0
    try:
        if quiet and verbose:
            raise UsageError("--quiet/--verbose", "give one of them, not both")
        threads = thread_count(s.get("threads"))
        os.environ["DOBGEN_THREADS"] = "auto" if threads is None else str(threads)  # library calls see it too
        if threads is not None:
            for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ[v] = str(threads)  # libraries loaded later and child processes
        forced = os.environ.get("DOBGEN_PROGRESS", "").lower()
        show = not quiet and (forced in ("1", "on", "yes") or (forced not in ("0", "off", "no")
                                                                and sys.stderr.isatty()))
        rep = ConsoleReporter(show, verbose)
        with reporting(rep), collect_warnings() as caught, limited_threads(threads if threads else 0):
            code = body() or 0
        if caught.count and not quiet:
            click.echo(f"dobgen: note: {caught.summary()}" + ("" if verbose else "; --verbose lists them"),
                       err=True)
    except DobgenError as e:
        _fail(e)
    except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit):
        raise
    except KeyboardInterrupt:
        click.echo("dobgen: interrupted", err=True)
        sys.exit(130)
    except MemoryError:
        click.echo("dobgen: error: out of memory (the problem is too large for this machine; see the size "
                   "limits in the spec error messages)", err=True)
        sys.exit(EXIT_INTERNAL)
    except Exception as e:  # noqa: BLE001  (the one place that turns a bug into a clear message)
        if verbose:
            import traceback
            traceback.print_exc()
        click.echo(f"dobgen: internal error: {type(e).__name__}: {e}\n"
                   f"dobgen: this is a bug in dobgen {__version__}; "
                   f"{'please report it with the traceback above' if verbose else 're-run with --verbose for the traceback and report it'}",
                   err=True)
        sys.exit(EXIT_INTERNAL)
    sys.exit(code)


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
@click.option("--out", "out", type=click.Path(file_okay=False), help="write design.json, report.md, plots")
@click.option("--force", is_flag=True, help="also write into a non-empty directory dobgen did not write "
              "(files dobgen did not write are never overwritten or deleted)")
@click.option("--json", "as_json", is_flag=True, help="print the metrics object")
@click.option("--compare", is_flag=True, help="add the baselines table (no DO, conventional DO, "
              "continuous DO with Tustin/ZOH, discrete DO)")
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
            from dobgen.report.plots import make_plots
            from dobgen.report.design import render_report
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
            echo(f"dobgen: {d.spec.name}: {d.domain} design, gamma {m['gamma']:.4f} (opt {m['gamma_opt']:.4f}), "
                 + (f"PES variance {-m['pes_improvement_pct']:+.1f} %" if m["pes_improvement_pct"] == m["pes_improvement_pct"]
                    else "PES variance not established (two computations disagree)")
                 + f" in the loop that runs (delay {d.sampled.delay})"
                 + (f"; idealized continuous loop {-d.continuous_pes_improvement_pct:+.1f} %"
                    if d.continuous_pes_improvement_pct is not None else "") + f", wrote {out}/")
            c = d.certificate
            if d.convex is not None:
                from dobgen.convex.convex import cli_summary
                echo(cli_summary(d))
            else:
                echo(f"dobgen: LMI solve {c.solve_time_s:.2f} s (both stages, {c.solver}); "
                     f"Riccati cross-check {c.riccati_time_s:.2f} s: {c.riccati_note}")
        else:
            from dobgen.report.design import render_report
            echo(render_report(d, rows))

    run(body)


@main.command()
@click.argument("design_json", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["float32", "q31", "q15"]), default=None,
              help="number format (default: the spec's [codegen] format; required if the spec has none)")
@click.option("--order", type=click.IntRange(min=1), default=None, help="balanced truncation of the DO to this order")
@click.option("--discretization", type=click.Choice(["zoh", "tustin"]), default=None,
              help="re-discretize a continuous DO (default: the discrete DO the design evaluated)")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True)
@click.option("--force", is_flag=True, help="also write into a non-empty directory dobgen did not write "
              "(files dobgen did not write are never overwritten or deleted)")
@click.option("--realization", type=click.Choice(["auto", "dense", "modal", "sos"]), default=None,
              help="controller structure; auto: the cheapest within the error budget (default: the spec's "
              "[codegen] realization, else auto)")
@click.option("--error-budget", type=float, default=None,
              help="worst-case output error allowed for auto (LSB; float32: output units); default: the spec's "
              "[codegen] error_budget_factor (else 4) x the dense bound")
@click.option("--do-ramp", type=int, default=None,
              help="samples (power of two) over which u_DO is ramped when the DO is switched (default: the "
              "spec's [codegen] do_ramp_samples, else 16)")
@click.option("--max-ms-loss", type=float, default=None,
              help="with --order: refuse when the reduced loop's Ms exceeds the full loop's by more (dB; "
              "default: the spec's [codegen] max_ms_loss_db, else 0.5)")
@click.option("--max-pes-loss", type=float, default=None,
              help="with --order: refuse when the reduced loop loses more percentage points of PES-variance "
              "improvement than this (full loop's 100(1 - var_with/var_without) minus the reduced loop's; "
              "default: the spec's [codegen] max_pes_loss_pct, else 2)")
@common_options
def codegen(design_json, fmt, order, discretization, out, force, realization, error_budget, do_ramp, max_ms_loss,
            max_pes_loss):
    """Generate C for DESIGN_JSON in the given number format."""

    def body():
        from dobgen.app import progress
        from dobgen.codegen.generate import generate
        from dobgen.app.outdir import prepare_output
        od = prepare_output(out, "codegen", force)
        progress.stage(f"generating {fmt} C" if fmt else "generating C in the spec's [codegen] format")
        g = generate(design_json, fmt, od, order, discretization, realization, error_budget, do_ramp, max_ms_loss,
                     given_as="cli", max_pes_loss_pct=max_pes_loss)
        f = g.figures
        s = f["sampled_float64"]["pes_improvement_pct"]
        echo(f"dobgen: wrote {g.prefix} ({g.fmt}, {f['realization']}, C order {f['order_C']}, DO order "
             f"{f['order_DO']}) to {out}/; sampled-loop PES with DO {-s:+.2f} %")
        from_spec = [f"{k} {v['value']}" for k, v in f.get("settings", {}).items() if v["source"] == "spec"]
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
@click.option("--target", "targets", multiple=True, type=click.Choice(["m4f", "m0"]),
              help="default: both (Cortex-M4F on mps2-an386, Cortex-M0 on microbit)")
@click.option("--core-mhz", type=click.FloatRange(min=0.001, max=1e5), default=100.0, show_default=True,
              help="for the CPU-load figure")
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
@click.option("--steps", type=int, default=10000, show_default=True, help="steps per phase (DO on, then off)")
@click.option("--inject", default=None, help="faults: drop=P,corrupt=P,delay=MS,kill-node")
@click.option("--transport", type=click.Choice(["auto", "native", "vm"]), default="auto", show_default=True)
@click.option("--out", "out", type=click.Path(file_okay=False), default=None)
@click.option("--candump", is_flag=True, help="record the bus with candump into OUT/<name>.candump")
@click.option("--interface", default="socketcan", show_default=True,
              help="python-can interface name (socketcan, pcan, kvaser, vector, slcan, ...)")
@click.option("--channel", default="vcan0", show_default=True, help="bus channel (vcan0, can0, PCAN_USBBUS1, ...)")
@click.option("--bitrate", type=int, default=None, help="bit/s, passed to python-can (SocketCAN: set by ip link)")
@click.option("--node", type=click.Choice(["local", "remote"]), default="local", show_default=True,
              help="local: start the generated node here; remote: it runs on the target")
@click.option("--force", is_flag=True, help="also write into a non-empty OUT dobgen did not write "
              "(files dobgen did not write are never overwritten or deleted)")
@common_options
def sil_cmd(cdirs, steps, inject, transport, out, candump, interface, channel, bitrate, node, force):
    """Software-in-the-loop: generated controller node(s) vs the Python plant over CAN (vcan0 by default)."""

    def body():
        from dobgen.verify.sil.harness import Faults
        from dobgen.verify.sil.run import MAX_STEPS, sil
        if not 1 <= steps <= MAX_STEPS:  # before any build, VM boot or output
            raise UsageError("--steps", f"expected a whole number of steps per phase, 1..{MAX_STEPS}, got {steps}")
        try:
            Faults.parse(inject)
        except ValueError as e:
            raise UsageError("--inject", str(e)) from None
        from dobgen.verify.sil.bus import BusConfig
        bus = BusConfig(interface, channel, bitrate, node).validate()
        from dobgen.app import progress
        from dobgen.app.outdir import prepare_output
        od = prepare_output(out, "sil", force) if out else None
        progress.stage(f"SIL: building {len(cdirs)} node(s), bringing up the bus ({transport}; the VM boots where "
                       f"the kernel has no CAN) and running {steps} steps per phase, DO on then off")
        code, text = sil(list(cdirs), steps, inject, transport, od, candump, bus)
        echo(text)
        return code

    run(body)


@main.command("setup")
@click.option("--check", is_flag=True, help="only report what is present or missing (no download)")
@click.option("--only", type=click.Choice(["unity", "guest"]), multiple=True,
              help="one item (default: both)")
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
        steps = setup(tuple(only) or ("unity", "guest"), fetch=not check, log=lambda m: echo(m, err=True))
        for st in steps:
            echo(f"{st.name}: {st.status} ({st.path})" + (f"; {st.note}" if st.note else ""))
        echo(f"cache: {cache_dir()}")
        return 5 if any(st.status == "missing" for st in steps) else 0

    run(body)


@main.command("verify")
@click.argument("target", type=click.Path(dir_okay=False, exists=True))
@click.option("--spec", "spec_path", type=click.Path(dir_okay=False, exists=True), default=None,
              help="for a design.json TARGET: the spec it was designed from (plant sections, population)")
@click.option("--population", "population", type=click.Path(dir_okay=False, exists=True), default=None,
              help="TOML file whose [population] / [disturbance_set] tables replace the spec's")
@click.option("--samples", type=click.IntRange(min=0, max=100000), default=None,
              help="number of seeded random members (overrides population.samples)")
@click.option("--limit", type=click.IntRange(min=1), default=None, help="verify only the first N members")
@click.option("--no-sim", is_flag=True, help="skip the time-domain simulations (exact figures only)")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="write population.json, population.md and plots")
@click.option("--force", is_flag=True, help="also write into a non-empty directory dobgen did not write")
@click.option("--json", "as_json", is_flag=True, help="print the population summary as JSON")
@common_options
def verify_cmd(target, spec_path, population, samples, limit, no_sim, out, force, as_json):
    """Verify a design on a plant population: TARGET is a spec (designed first) or a design.json.

    Exit code 5 when the DO is unstable on any member."""

    def body():
        from dobgen.errors import EXIT_VERIFICATION
        from dobgen.app.outdir import prepare_output
        from dobgen.pipeline.design_json import _clean
        from dobgen.verify.population import headline, render, run_verify, write_outputs
        od = prepare_output(out, "verify", force) if out else None
        rep = run_verify(target, spec_path, population, samples, limit, not no_sim)
        if od is not None:
            with od.staging() as tmp:
                write_outputs(rep, tmp)
        echo(json.dumps(_clean(rep.summary()), indent=1, sort_keys=True) if as_json else render(rep))
        echo(headline(rep), err=True)
        return 0 if rep.summary()["all_stable_with_do"] else EXIT_VERIFICATION

    run(body)


@main.command("tradeoff")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="write tradeoff.md, tradeoff.json and tradeoff.png")
@click.option("--force", is_flag=True, help="also write into a non-empty directory dobgen did not write")
@click.option("--json", "as_json", is_flag=True, help="print the curves as JSON")
@common_options
def tradeoff_cmd(spec, out, force, as_json):
    """Limit of performance of SPEC's loop: convex-optimal PES vs Ms allowance and vs output-noise cap."""

    def body():
        from dobgen.app.outdir import prepare_output
        from dobgen.pipeline.design_json import _clean
        from dobgen.spec.parse import load_spec
        from dobgen.convex.tradeoff import render, tradeoff, write_outputs
        od = prepare_output(out, "tradeoff", force) if out else None
        t = tradeoff(load_spec(spec))
        if od is not None:
            with od.staging() as tmp:
                write_outputs(t, tmp)
        echo(json.dumps(_clean(t.as_dict()), indent=1, sort_keys=True) if as_json else render(t))

    run(body)


@main.command("sweep")
@click.argument("spec", type=click.Path(dir_okay=False, exists=True))
@click.option("--grid", "grid", multiple=True, help="KEY=V1,V2,...: a dotted spec key and its values (repeatable; "
              "the grid is their product), e.g. weight.base.bandwidth_hz=50,100,200")
@click.option("--population", "population", type=click.IntRange(min=1), default=None,
              help="N members: the nominal plant and N-1 seeded random members of the spec's ranges, "
                   "instead of its corners and variants (default: the spec's own population)")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="local worker processes (default: cores)")
@click.option("--scheduler", default=None, help="address of an existing Dask scheduler (tcp://host:port)")
@click.option("--chunk", type=click.IntRange(min=1), default=4, show_default=True, help="members per task")
@click.option("--batch", type=click.IntRange(min=1), default=None, help="tasks in flight (default 4 x workers)")
@click.option("--sim", is_flag=True, help="also simulate the disturbance set (PES 3-sigma, RPE, NRPE)")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="write sweep.csv, sweep_summary.csv, sweep.md and sweep.png")
@click.option("--force", is_flag=True, help="also write into a non-empty directory dobgen did not write")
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
        echo(f"dobgen: {res.tasks} tasks on {res.workers} worker(s) in {res.wall_s:.1f} s; scheduler and idle "
             f"share {100 * res.overhead_share:.1f} %; {len(res.failed)} failed member evaluation(s); "
             f"{res.warnings} numerical warning(s) caught in the tasks", err=True)

    run(body)


if __name__ == "__main__":
    main()
