"""The ``dobgen`` command group: the version option, the shared options, the exit codes."""

from __future__ import annotations

import click

from dobgen._version import __version__
from dobgen.app.command import common_options

__all__ = ["main"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "-V", "--version", prog_name="dobgen")
@common_options
@click.pass_context
def main(ctx):
    """dobgen: optimal disturbance observer design, embedded C and verification.

    Exit codes: 0 ok, 1 internal error, 2 usage, 3 design, 4 codegen, 5 verification failed,
    6/7 SIL injected faults detected/undetected, 8 spec error, 9 output directory refused,
    10 design --strict: a certificate check or an outer-loop target not met.
    """
    if ctx.obj is None:
        ctx.obj = {}
