"""Running a command: shared options, progress, thread pinning, warnings and exit codes.

:func:`run` is the one place a command body runs: options are validated before any work, the
progress reporter (stage lines and bars on a terminal; ``--quiet`` silences them,
``--verbose`` adds solver detail) is installed, BLAS/OpenMP threads are pinned (one by
default; ``--threads N`` or ``DOBGEN_THREADS``), warnings are caught and summarized in one
line, and every error maps to one exit code (:mod:`dobgen.errors`).  No input produces a
Python traceback; an unexpected exception is reported as an internal error (exit 1;
``--verbose`` shows the traceback).
"""

from __future__ import annotations

import os
import signal
import sys
import traceback

import click

from dobgen._version import __version__
from dobgen.app.outdir import (
    Terminated,
    clean_on_signals,
    forget_signals,
    published,
    received_signal,
)
from dobgen.app.progress import ConsoleReporter, collect_warnings, reporting
from dobgen.app.threads import limited_threads, thread_count
from dobgen.errors import EXIT_INTERNAL, DobgenError, UsageError

__all__ = ["SETTINGS", "common_options", "force_option", "settings", "echo", "run"]

SETTINGS = ("quiet", "verbose", "threads")


def _exit_now(code: int) -> None:
    """Exit at once after a signal, once every cleanup has run.

    A signal can arrive while a native library (BLAS, a solver) holds threads or locks; letting
    the interpreter finalize then can abort (SIGABRT) after dobgen's own cleanup is done. The
    output folders are already removed, so the process flushes its streams and leaves.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def _signalled(signum: int) -> None:
    """Exit 128 + signal (130 for SIGINT) saying what was written: nothing, or complete outputs
    (a signal that arrived while they were moved into place waits until the move is done)."""
    name = signal.Signals(signum).name
    done = published()
    if done:
        where = ", ".join(f"{p}/" for p in done)
        what = f"after writing {where} (complete: every file and its marker)"
    else:
        what = "nothing was written"
    words = "interrupted" if signum == signal.SIGINT else f"terminated by {name}"
    click.echo(f"dobgen: {words}; {what}", err=True)
    _exit_now(128 + int(signum))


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
    f = click.option(
        "--threads",
        type=str,
        default=None,
        expose_value=False,
        callback=_remember("threads"),
        help="BLAS/OpenMP threads for the solves (default 1, or $DOBGEN_THREADS; 0 or 'auto': "
        "library default)",
    )(f)
    f = click.option(
        "-v",
        "--verbose",
        is_flag=True,
        default=False,
        expose_value=False,
        callback=_remember("verbose"),
        help="solver detail and caught warnings on stderr",
    )(f)
    f = click.option(
        "-q",
        "--quiet",
        is_flag=True,
        default=False,
        expose_value=False,
        callback=_remember("quiet"),
        help="no progress, notes or summary lines (errors only)",
    )(f)
    return f


def force_option(what: str = "directory"):
    """``--force``: also write into a non-empty ``what`` holding files dobgen did not write."""
    return click.option(
        "--force",
        is_flag=True,
        help=f"also write into a non-empty {what} dobgen did not write "
        "(files dobgen did not write are never overwritten or deleted)",
    )


def settings() -> dict:
    ctx = click.get_current_context()
    return dict(ctx.find_root().obj or {})


def echo(text: str = "", err: bool = False) -> None:
    """Result lines (stdout) and notes (stderr); notes are silenced by --quiet."""
    if err and settings().get("quiet"):
        return
    click.echo(text, err=err)


def _fail(e: DobgenError):
    click.echo(f"dobgen: error: {e}", err=True)
    sys.exit(e.exit_code)


def run(body):
    """Run a command body with progress, thread pinning, caught warnings and exit-code mapping.

    ``body`` returns an exit code (or None for 0).
    """
    s = settings()
    quiet, verbose = bool(s.get("quiet")), bool(s.get("verbose"))
    code = 0
    forget_signals()
    try:
        if quiet and verbose:
            raise UsageError("--quiet/--verbose", "give one of them, not both")
        threads = thread_count(s.get("threads"))
        os.environ["DOBGEN_THREADS"] = (
            "auto" if threads is None else str(threads)
        )  # library calls see it too
        if threads is not None:
            for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ[v] = str(threads)  # libraries loaded later and child processes
        forced = os.environ.get("DOBGEN_PROGRESS", "").lower()
        show = not quiet and (
            forced in ("1", "on", "yes")
            or (forced not in ("0", "off", "no") and sys.stderr.isatty())
        )
        rep = ConsoleReporter(show, verbose)
        with (
            clean_on_signals(),
            reporting(rep),
            collect_warnings() as caught,
            limited_threads(threads if threads else 0),
        ):
            code = body() or 0
        if received_signal() is not None:  # caught, its exception swallowed on the way
            _signalled(received_signal())
        if caught.count and not quiet:
            click.echo(
                f"dobgen: note: {caught.summary()}" + ("" if verbose else "; --verbose lists them"),
                err=True,
            )
    except DobgenError as e:
        _fail(e)
    except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit):
        raise
    except Terminated as e:  # SIGTERM / SIGHUP: staging folders are already removed
        _signalled(e.signum)
    except KeyboardInterrupt:
        _signalled(signal.SIGINT)
    except MemoryError:
        click.echo(
            "dobgen: error: out of memory (the problem is too large for this machine; see the size "
            "limits in the spec error messages)",
            err=True,
        )
        sys.exit(EXIT_INTERNAL)
    except Exception as e:  # noqa: BLE001  (the one place that turns a bug into a clear message)
        if verbose:
            traceback.print_exc()
        click.echo(
            f"dobgen: internal error: {type(e).__name__}: {e}\n"
            f"dobgen: this is a bug in dobgen {__version__}; "
            + (
                "please report it with the traceback above"
                if verbose
                else "re-run with --verbose for the traceback and report it"
            ),
            err=True,
        )
        sys.exit(EXIT_INTERNAL)
    sys.exit(code)
