"""Multi-actuator specs on the command line: ``dobgen codegen-multi`` (C for an n-actuator
multirate controller), and the bodies that ``dobgen design`` and ``dobgen verify`` run for a
spec with ``plant.actuators`` (:func:`is_multi_spec`, :func:`design_multi`,
:func:`verify_multi`).

Modules load inside the commands, for start-up time.
"""

from __future__ import annotations

from pathlib import Path

import click

from dobgen.app.command import common_options, echo, force_option, run, settings
from dobgen.cli.group import main
from dobgen.errors import EXIT_STRICT, UsageError

__all__ = [
    "codegen_multi_cmd",
    "parse_realization",
    "is_multi_spec",
    "design_multi",
    "design_multi_cmd",
    "is_multi_target",
    "verify_multi",
    "verify_multi_cmd",
    "sweep_multi",
]


def is_multi_spec(path) -> bool:
    """True if ``path`` is a multi-actuator spec: a ``.toml`` file with a ``plant.actuators``
    table (False for anything else, which the single-actuator reader then reports on)."""
    import tomllib

    from dobgen.errors import SpecError
    from dobgen.multi.spec import is_multi, read_doc

    if Path(path).suffix.lower() != ".toml":
        return False
    try:
        return is_multi(read_doc(path))
    except (SpecError, tomllib.TOMLDecodeError):
        return False


def is_multi_target(path) -> bool:
    """True for a multi-actuator spec or a multi-actuator design.json (``kind``)."""
    import json

    from dobgen.errors import SpecError
    from dobgen.multi.design_file import KIND, MAX_BYTES
    from dobgen.spec.reader import read_regular

    if Path(path).suffix.lower() != ".json":
        return is_multi_spec(path)
    try:
        data = json.loads(read_regular(path, str(path), MAX_BYTES).decode("utf-8"))
    except (SpecError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(data, dict) and data.get("kind") == KIND


def design_multi(spec, out=None, force=False, as_json=False, strict=False) -> int:
    """``dobgen design SPEC`` for a multi-actuator SPEC: design.json and report.md in ``out``,
    the summary, the exact checks' verdicts and the targets on the terminal; returns the exit
    code (``strict``: EXIT_STRICT when a check is not "yes" or a target is not met)."""
    import json

    from dobgen.app import progress
    from dobgen.app.outdir import prepare_output
    from dobgen.multi.design_file import dumps
    from dobgen.multi.report_md import render, summary_lines
    from dobgen.multi.run import design_document

    od = prepare_output(out, "design", force) if out else None
    res = design_document(spec, bool(settings().get("verbose")), progress.stage)
    doc = res.doc
    if od is not None:
        progress.stage("writing design.json and report.md")
        with od.staging() as tmp:
            (tmp / "design.json").write_text(dumps(doc))
            (tmp / "report.md").write_text(render(doc))
    lines = summary_lines(doc, out)
    if as_json:
        metrics = {k: v for k, v in doc.items() if k != "do"}
        echo(json.dumps(metrics, indent=1, sort_keys=True))
        for line in lines:
            echo(line, err=True)
    else:
        if od is None:
            echo(render(doc))
        for line in lines:
            echo(line)
    doubtful = [c["name"] for c in doc["checks"] if c["verdict"] != "yes"]
    doubtful += [t["name"] for t in doc["targets"] if t["met"] is not True]
    if strict and doubtful:
        echo(f"dobgen: --strict: not met: {', '.join(doubtful)} (exit {EXIT_STRICT})", err=True)
        return EXIT_STRICT
    return 0


def parse_realization(text: str) -> str | dict:
    """``auto`` / ``dense`` / ``modal`` / ``sos``, or ``key=structure,...`` as a dict (key: a
    block, a channel, a role or ``default``)."""
    if "=" not in text:
        return text
    out = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise UsageError("--realization", f"expected key=structure, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def _problem(source: str):
    """The benchmark ``hdd_dual_stage`` or a JSON file of the multirate controller's spec."""
    if source == "hdd_dual_stage":
        from dobgen.multi import hdd_dual_stage

        return hdd_dual_stage()
    from dobgen.errors import CodegenError
    from dobgen.pipeline.schema import read_json

    return read_json(Path(source), CodegenError)


def _do(path: str | None):
    """The DO from a multi-actuator design.json or an ``.npz`` of A, B, C, D, dt (None: none)."""
    if path is None:
        return None
    import numpy as np

    from dobgen.errors import CodegenError
    from dobgen.lti import StateSpace

    if Path(path).suffix.lower() == ".json":
        from dobgen.multi.design_file import do_system, read

        return do_system(read(path, CodegenError))

    import io

    from dobgen.errors import SpecError
    from dobgen.multi.design_file import MAX_BYTES, check_system
    from dobgen.spec.reader import read_regular

    try:
        raw = read_regular(path, "--do", MAX_BYTES)  # a FIFO or device is refused at once
    except SpecError as e:
        raise CodegenError(f"--do {path}: {e.message}") from None
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as z:
            g = StateSpace(z["A"], z["B"], z["C"], z["D"], float(z["dt"]))
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise CodegenError(f"--do {path}: expected an .npz with A, B, C, D and dt ({e})") from None
    return check_system(g, f"--do {path}", CodegenError)


@main.command("codegen-multi")
@click.argument("problem")
@click.option("--format", "fmt", type=click.Choice(["float32", "q31"]), required=True)
@click.option("--out", "out", type=click.Path(file_okay=False), required=True)
@click.option("--do", "do_file", type=click.Path(dir_okay=False), default=None,
              help="the DO: a multi-actuator design.json, or an .npz of A, B, C, D, dt "
                   "(inputs [e, v] or e at ts)")  # fmt: skip
@click.option("--realization", default="auto", show_default=True,
              help="auto|dense|modal|sos, or key=structure,... (block, channel, role)")  # fmt: skip
@click.option("--do-order", type=click.IntRange(min=1), default=None,
              help="DO order (default: the smallest within --do-tolerance, chosen in the "
                   "loop for a residual DO with hdd_dual_stage)")  # fmt: skip
@click.option("--do-reduction", type=click.Choice(["auto", "loop", "open"]), default="auto",
              show_default=True, help="residual DO: reduced in the loop or open loop")  # fmt: skip
@click.option("--do-tolerance", type=float, default=0.02, show_default=True,
              help="allowed relative change of the worst 3 sigma by the reduction")  # fmt: skip
@click.option("--e-full-scale", type=float, default=None, help="full scale of the error e")
@click.option("--do-ramp", type=int, default=16, show_default=True, help="u_DO switch ramp")
@click.option("--name", default=None, help="C prefix (default: the problem's name)")
@force_option()
@common_options
def codegen_multi_cmd(problem, fmt, out, do_file, realization, do_order, do_reduction,
                      do_tolerance, e_full_scale, do_ramp, name, force):  # fmt: skip
    """C for an n-actuator multirate controller: PROBLEM is ``hdd_dual_stage`` (the benchmark)
    or a JSON file of the controller's blocks."""

    def body():
        from dobgen.app import progress
        from dobgen.codegen.multi_generate import generate_multi

        progress.stage(f"generating the multirate controller's {fmt} C")
        g = generate_multi(
            _problem(problem), fmt, out, do=_do(do_file),
            realization=parse_realization(realization), name=name, e_full_scale=e_full_scale,
            do_order=do_order, ramp_samples=do_ramp, force=force,
            do_reduction=do_reduction, do_tolerance=do_tolerance,
        )  # fmt: skip
        echo(f"dobgen: wrote {g.prefix} ({g.fmt}) to {g.out}/: {len(g.files)} files")
        return 0

    run(body)


@click.command("design")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), help="write design.json, report.md")
@force_option()
@click.option("--json", "as_json", is_flag=True, help="print the figures and checks as JSON")
@click.option("--strict", is_flag=True, help=f"exit {EXIT_STRICT} when a check or target fails")
@common_options
def design_multi_cmd(spec, out, force, as_json, strict):
    """``dobgen design`` for multi-actuator specs alone (what ``dobgen design`` dispatches to;
    not registered on the group)."""
    run(lambda: design_multi(spec, out, force, as_json, strict))


def verify_multi(
    target, spec_path=None, samples=None, limit=None, sim=True, out=None, force=False,
    as_json=False,
) -> int:  # fmt: skip
    """``dobgen verify TARGET`` for a multi-actuator design.json (with ``--spec``) or spec
    (designed first): the figures per case without/with the DO, exact and simulated
    (``samples`` seed sets, default 1: the benchmark's seeds); exit 5 when a case is unstable
    with the DO."""
    import json

    from dobgen.app import progress
    from dobgen.app.outdir import prepare_output
    from dobgen.errors import EXIT_VERIFICATION
    from dobgen.multi.design_file import dumps
    from dobgen.multi.run import design_document
    from dobgen.verify.multi_verify import (
        headline,
        problem_and_do,
        render,
        summary,
        verify_multi_design,
    )

    if limit is not None and limit < 1:
        raise UsageError("--limit", "must be >= 1")
    od = prepare_output(out, "verify", force) if out else None
    p, do, _ = problem_and_do(target, spec_path)
    if do is None:
        res = design_document(target, bool(settings().get("verbose")), progress.stage)
        p, do = res.problem, res.design.do
    n_sets = 1 if samples is None else samples
    v = verify_multi_design(
        p, do, n_sets, sim and n_sets > 0, limit, progress.stage, Path(target).name
    )
    s = summary(v)
    text = render(s, v.problem.names)
    if od is not None:
        with od.staging() as tmp:
            (tmp / "verify.json").write_text(dumps(s))
            (tmp / "verify.md").write_text(text)
    echo(json.dumps(s, indent=1, sort_keys=True) if as_json else text)
    echo(headline(s), err=True)
    return 0 if s["all_stable_with_do"] else EXIT_VERIFICATION


@click.command("verify")
@click.argument("target", type=click.Path(dir_okay=False, exists=True))
@click.option("--spec", "spec_path", type=click.Path(dir_okay=False, exists=True), default=None)
@click.option(
    "--samples",
    type=click.IntRange(min=0, max=1000),
    default=None,
    help="noise seed sets per case (default 1: the benchmark's seeds; 0: no simulation)",
)
@click.option("--limit", type=click.IntRange(min=1), default=None, help="the first N cases")
@click.option("--no-sim", is_flag=True, help="exact figures only")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None)
@force_option()
@click.option("--json", "as_json", is_flag=True)
@common_options
def verify_multi_cmd(target, spec_path, samples, limit, no_sim, out, force, as_json):
    """``dobgen verify`` for multi-actuator targets alone (what ``dobgen verify`` dispatches
    to; not registered on the group)."""
    run(lambda: verify_multi(target, spec_path, samples, limit, not no_sim, out, force, as_json))


def sweep_multi(spec, grid=(), population=None, workers=None, scheduler=None, out=None,
                force=False) -> int:  # fmt: skip
    """``dobgen sweep SPEC`` for a multi-actuator SPEC on Dask: the grid points' designs x the
    cases x ``population`` noise seed sets (default 1); sweep.json and sweep.md in ``out``."""
    import json

    from dobgen.app.outdir import prepare_output
    from dobgen.verify.multi_sweep import render, run_multi_sweep

    od = prepare_output(out, "sweep", force) if out else None
    res = run_multi_sweep(spec, list(grid), population or 1, workers, scheduler)
    text = render(res)
    if od is not None:
        data = {"points": list(res.points), "designs": list(res.designs), "rows": list(res.rows)}
        with od.staging() as tmp:
            (tmp / "sweep.json").write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
            (tmp / "sweep.md").write_text("# Multi-actuator sweep\n\n" + text)
    echo(text)
    echo(f"dobgen: {res.tasks} tasks on {res.workers} worker(s) in {res.wall_s:.1f} s", err=True)
    return 0
