"""``dobgen design``, ``codegen``, ``tradeoff``, ``example`` and ``schema``: specs to designs to C.

Modules load inside the commands, for start-up time.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from dobgen.app.command import common_options, echo, force_option, run
from dobgen.cli.group import main
from dobgen.errors import EXIT_STRICT, UsageError

__all__ = ["design", "codegen", "tradeoff_cmd", "example_cmd", "schema_cmd"]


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
@click.option(
    "--strict",
    is_flag=True,
    help=f"exit {EXIT_STRICT} on any warning the summary prints: a certificate or loop check "
    "failed or not established, an outer-loop target missed on the loop that runs, an unstable "
    "DO (the outputs are written all the same)",
)
@click.option(
    "--relax",
    is_flag=True,
    help="when the outer-loop targets are not reachable, design with the nearest reachable set "
    "the search found (printed, and stated in report.md) instead of refusing",
)
@click.option(
    "--fast",
    is_flag=True,
    help="skip the limit-of-performance solve and the time-domain check of the PES variance "
    "(same DO and figures; those checks are reported as not established), for iterating",
)
@common_options
def design(spec, out, force, as_json, compare, strict, relax, fast):
    """Design the DO for SPEC (TOML) in the spec's domain (synthesis.domain)."""

    def body():
        from dobgen.app import progress
        from dobgen.app.outdir import prepare_output
        from dobgen.cli.multi import design_multi, is_multi_spec
        from dobgen.spec.parse import load_spec, sampling_notes

        if is_multi_spec(spec):  # plant.actuators: n actuators, one measurement
            for flag, given in (("--compare", compare), ("--fast", fast), ("--relax", relax)):
                if given:
                    raise UsageError(
                        flag,
                        "for single-actuator specs (a multi-actuator design has its own exact "
                        "checks and report of every case without and with the DO)",
                    )
            return design_multi(spec, out, force, as_json, strict)
        od = prepare_output(out, "design", force) if out else None
        progress.stage("reading the spec")
        sp = load_spec(spec)
        from dobgen.pipeline.design import design as run_design
        from dobgen.pipeline.design_json import _clean

        for n in sampling_notes(sp):
            echo(f"dobgen: note: {n}", err=True)
        d, relaxed = _design_relaxed(run_design, sp, fast, relax)
        rows = None
        if compare:
            from dobgen.pipeline.design import compare_baselines

            progress.stage("baselines")
            rows = compare_baselines(sp, d)
        if od is not None:
            from dobgen.report.outputs import write_outputs

            progress.stage("writing the report and plots")
            with od.staging() as tmp:
                for note in write_outputs(d, tmp, rows, relaxed=relaxed):
                    echo(f"dobgen: note: {note}", err=True)
        if as_json:
            m = d.metrics()
            if rows is not None:
                m["baselines"] = rows
            echo(json.dumps(_clean(m), indent=1, sort_keys=True))
        elif od is not None:
            from dobgen.report.outputs import summary_lines

            for line in summary_lines(d, out):
                echo(line)
        else:
            from dobgen.report.design import render_report

            echo(render_report(d, rows, relaxed=relaxed))
        v = d.verdicts  # the same facts as Design.warnings
        for line in v.lines:
            echo(line, err=bool(as_json))
        if strict and v.warnings:
            echo(f"dobgen: --strict: {len(v.warnings)} warning(s) (exit {EXIT_STRICT})", err=True)
            return EXIT_STRICT
        return 0

    run(body)


def _design_relaxed(run_design, sp, fast: bool, relax: bool):
    """The design of ``sp``; with ``relax``, unreachable outer-loop targets are replaced by the
    nearest reachable set the search found (the changes are returned, for the report)."""
    import dataclasses

    from dobgen.loop.outer import UnreachableTargets

    try:
        return run_design(sp, fast=fast), ()
    except UnreachableTargets as e:
        if not relax or e.proposal is None:
            raise
        echo(
            "dobgen: --relax: the outer-loop targets are not reachable; designing with the "
            f"nearest reachable set found: {'; '.join(e.changes)}",
            err=True,
        )
        sp = dataclasses.replace(sp, outer_loop=e.proposal)
        return run_design(sp, fast=fast), e.changes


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
        from dobgen.errors import CodegenError

        if Path(design_json).suffix.lower() == ".toml":  # a spec, not a design
            raise CodegenError(
                f"{design_json} is a spec: design it first (dobgen design {design_json} --out "
                "DIR), then generate the C of DIR/design.json"
            )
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
        from dobgen.convex.tradeoff import tradeoff
        from dobgen.pipeline.design_json import _clean
        from dobgen.report.tradeoff import render, write_outputs
        from dobgen.spec.parse import load_spec

        od = prepare_output(out, "tradeoff", force) if out else None
        t = tradeoff(load_spec(spec))
        if od is not None:
            with od.staging() as tmp:
                write_outputs(t, tmp)
        echo(json.dumps(_clean(t.as_dict()), indent=1, sort_keys=True) if as_json else render(t))

    run(body)


@main.command("example")
@click.argument("name", required=False)
@click.option(
    "--out", "out", type=click.Path(file_okay=False), default=None, help="folder (default: ./NAME)"
)
@force_option()
@common_options
def example_cmd(name, out, force):
    """Copy the shipped example NAME (a spec with its data, or the notebook) into a folder.

    Without NAME: list the examples.
    """

    def body():
        from dobgen.app.examples import describe, example_names, write_example

        if name is None:
            for n in example_names():
                echo(f"{n:22s} {describe(n)}")
            return 0
        files = write_example(name, out, force)
        echo(f"dobgen: wrote {', '.join(str(f) for f in files)}")
        if files[0].suffix == ".toml":
            echo(f"dobgen: next: dobgen design {files[0]} --out {files[0].parent / 'design'}")
        return 0

    run(body)


@main.command("schema")
@common_options
def schema_cmd():
    """Print the JSON Schema of the TOML spec (for an editor's completion and checks)."""

    def body():
        from dobgen.spec.json_schema import spec_schema

        echo(json.dumps(spec_schema(), indent=1, sort_keys=True))
        return 0

    run(body)
