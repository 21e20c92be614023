"""``dobgen codegen-multi``: C for an n-actuator multirate controller (the dual-stage loop).

Modules load inside the command, for start-up time.
"""

from __future__ import annotations

from pathlib import Path

import click

from dobgen.app.command import common_options, echo, force_option, run
from dobgen.cli.group import main
from dobgen.errors import UsageError

__all__ = ["codegen_multi_cmd", "parse_realization"]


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
    """The DO from an ``.npz`` of A, B, C, D, dt (None: none)."""
    if path is None:
        return None
    import numpy as np

    from dobgen.errors import CodegenError
    from dobgen.lti import StateSpace

    try:
        with np.load(path, allow_pickle=False) as z:
            return StateSpace(z["A"], z["B"], z["C"], z["D"], float(z["dt"]))
    except (OSError, KeyError, ValueError) as e:
        raise CodegenError(f"--do {path}: expected an .npz with A, B, C, D and dt ({e})") from None


@main.command("codegen-multi")
@click.argument("problem")
@click.option("--format", "fmt", type=click.Choice(["float32", "q31"]), required=True)
@click.option("--out", "out", type=click.Path(file_okay=False), required=True)
@click.option("--do", "do_file", type=click.Path(dir_okay=False), default=None,
              help="the DO: an .npz of A, B, C, D, dt (inputs [e, v] or e at ts)")  # fmt: skip
@click.option("--realization", default="auto", show_default=True,
              help="auto|dense|modal|sos, or key=structure,... (block, channel, role)")  # fmt: skip
@click.option("--do-order", type=click.IntRange(min=1), default=None,
              help="balanced truncation of each DO channel")  # fmt: skip
@click.option("--e-full-scale", type=float, default=None, help="full scale of the error e")
@click.option("--do-ramp", type=int, default=16, show_default=True, help="u_DO switch ramp")
@click.option("--name", default=None, help="C prefix (default: the problem's name)")
@force_option()
@common_options
def codegen_multi_cmd(problem, fmt, out, do_file, realization, do_order, e_full_scale, do_ramp,
                      name, force):  # fmt: skip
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
        )  # fmt: skip
        echo(f"dobgen: wrote {g.prefix} ({g.fmt}) to {g.out}/: {len(g.files)} files")
        return 0

    run(body)
