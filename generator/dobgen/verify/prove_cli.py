"""The ``dobgen prove DIR`` command (registered by the CLI): see :mod:`dobgen.verify.prove`."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from dobgen.errors import EXIT_VERIFICATION, DobgenError
from dobgen.verify.prove import prove, render

__all__ = ["prove_command"]


@click.command("prove")
@click.argument("cdir", type=click.Path(file_okay=False, exists=True))
def prove_command(cdir):
    """Prove the absence of run-time errors in a generated controller (Frama-C EVA)."""
    try:
        res = prove(Path(cdir))
    except DobgenError as e:
        click.echo(f"dobgen: error: {e}", err=True)
        sys.exit(e.exit_code)
    click.echo(render(res), nl=False)
    click.echo(f"{1 if res.passed else 0} passed, {0 if res.passed else 1} failed")
    sys.exit(0 if res.passed else EXIT_VERIFICATION)
