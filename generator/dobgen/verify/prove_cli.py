"""The ``dobgen prove DIR`` command (registered by the CLI): see :mod:`dobgen.verify.prove`."""

from __future__ import annotations

from pathlib import Path

import click

from dobgen.app.command import common_options, echo, run
from dobgen.errors import EXIT_VERIFICATION
from dobgen.verify.prove import prove, render

__all__ = ["prove_command"]


@click.command("prove")
@click.argument("cdir", type=click.Path(file_okay=False, exists=True))
@common_options
def prove_command(cdir):
    """Prove the absence of run-time errors in a generated controller (Frama-C EVA)."""

    def body():
        res = prove(Path(cdir))
        echo(render(res).rstrip("\n"))
        echo(f"{1 if res.passed else 0} passed, {0 if res.passed else 1} failed")
        return 0 if res.passed else EXIT_VERIFICATION

    run(body)
