"""Progress and solver detail: library code reports, the caller decides what is shown.

Library code never prints.  It calls the module functions, which forward to the
reporter installed for the current context (default: :class:`Reporter`, which does
nothing)::

    from dobgen.app import progress
    progress.stage("LMI synthesis")              # a named stage begins
    with progress.bar("weight bandwidth search", total=9) as advance:
        for ...:
            ...
            advance()                            # one step done
    progress.detail("CLARABEL: status optimal")  # solver detail (shown with --verbose)

The CLI installs a :class:`ConsoleReporter` with :func:`reporting` (stage lines and
click progress bars on stderr when it is a terminal; nothing with ``--quiet``; detail
lines with ``--verbose``).  Warnings raised inside the block can be collected with
:func:`collect_warnings` instead of being printed raw.
"""

from __future__ import annotations

import contextlib
import contextvars
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

__all__ = [
    "Reporter",
    "current",
    "reporting",
    "stage",
    "detail",
    "bar",
    "ConsoleReporter",
    "RecordingReporter",
    "CollectedWarnings",
    "collect_warnings",
    "quiet_warnings",
]


class Reporter:
    """The no-op reporter: the default for library use.  Subclass and override."""

    def stage(self, name: str) -> None:
        """A named stage begins."""

    def detail(self, message: str) -> None:
        """Solver or numerical detail (interesting with --verbose)."""

    def bar_start(self, label: str, total: int) -> None:
        """A countable piece of work of ``total`` steps begins."""

    def bar_advance(self, n: int = 1) -> None:
        """``n`` more steps of the current bar are done."""

    def bar_end(self) -> None:
        """The current bar is finished (also on error)."""


# the base Reporter holds no state: one shared default instance is safe
_current: contextvars.ContextVar[Reporter] = contextvars.ContextVar(
    "dobgen_progress",
    default=Reporter(),  # noqa: B039
)


def current() -> Reporter:
    """The reporter installed for this context.

    Returns
    -------
    Reporter
        The one :func:`reporting` installed, else the silent default.
    """
    return _current.get()


@contextlib.contextmanager
def reporting(reporter: Reporter) -> Iterator[Reporter]:
    """Install ``reporter`` for the duration of the block.

    Parameters
    ----------
    reporter : Reporter
        Receives the stages, details and bars reported inside the block.

    Yields
    ------
    Reporter
        ``reporter``.
    """
    token = _current.set(reporter)
    try:
        yield reporter
    finally:
        _current.reset(token)


def stage(name: str) -> None:
    """Report that a named stage begins.

    Parameters
    ----------
    name : str
        What the stage does, as the terminal shows it.
    """
    _current.get().stage(name)


def detail(message: str) -> None:
    """Report solver or numerical detail.

    Parameters
    ----------
    message : str
        One line (shown with ``--verbose``).
    """
    _current.get().detail(message)


@contextlib.contextmanager
def bar(label: str, total: int) -> Iterator[Callable[..., None]]:
    """A progress bar of ``total`` steps.

    Parameters
    ----------
    label : str
        Shown before the bar.
    total : int
        The number of steps.

    Yields
    ------
    collections.abc.Callable
        ``advance(n=1)``: n more steps done.
    """
    r = _current.get()
    r.bar_start(label, int(total))
    try:
        yield r.bar_advance
    finally:
        r.bar_end()


class ConsoleReporter(Reporter):
    """Stage lines and click progress bars on stderr.

    Parameters
    ----------
    show_progress : bool
        Print stage lines and bars (the CLI: stderr is a terminal and not ``--quiet``).
    verbose : bool
        Print detail lines (and stage lines, even when stderr is not a terminal).
    stream : file, optional
        Where to write (default ``sys.stderr``).
    """

    def __init__(self, show_progress: bool, verbose: bool = False, stream=None):
        self.show = show_progress or verbose
        self.verbose = verbose
        self.stream = stream
        self.t0 = time.monotonic()
        self._bar = None
        self._bar_cm = None

    def _out(self):
        return self.stream if self.stream is not None else sys.stderr

    def _echo(self, text: str) -> None:
        import click

        click.echo(text, file=self._out())

    def stage(self, name: str) -> None:
        if self.show and self._bar is None:
            self._echo(f"dobgen: [{time.monotonic() - self.t0:6.1f} s] {name}")

    def detail(self, message: str) -> None:
        if self.verbose:
            self._echo(f"dobgen: detail: {message}")

    def bar_start(self, label: str, total: int) -> None:
        if not self.show or self._bar is not None:
            return
        import click

        self._bar_cm = click.progressbar(
            length=max(total, 1),
            label=f"dobgen: {label}",
            file=self._out(),
            show_eta=True,
            show_pos=True,
        )
        self._bar = self._bar_cm.__enter__()

    def bar_advance(self, n: int = 1) -> None:
        if self._bar is not None:
            self._bar.update(n)

    def bar_end(self) -> None:
        if self._bar_cm is not None:
            left = self._bar.length - self._bar.pos
            if left > 0:  # finished early (a search that met its targets at the first start)
                self._bar.update(left)
            self._bar_cm.__exit__(None, None, None)
        self._bar = self._bar_cm = None


@dataclass
class RecordingReporter(Reporter):
    """Keeps every call (for tests and for callers that render progress themselves)."""

    events: list = field(default_factory=list)

    def stage(self, name):
        self.events.append(("stage", name))

    def detail(self, message):
        self.events.append(("detail", message))

    def bar_start(self, label, total):
        self.events.append(("bar", label, total))

    def bar_advance(self, n=1):
        self.events.append(("advance", n))

    def bar_end(self):
        self.events.append(("bar_end",))


@dataclass
class CollectedWarnings:
    """Warnings caught by :func:`collect_warnings`: unique messages in first-seen order."""

    messages: list = field(default_factory=list)
    count: int = 0

    def summary(self) -> str:
        """One line: the first message and how many other kinds (not how many times: that is
        roundoff's and differs between machines; ``count`` keeps it for --verbose)."""
        if not self.count:
            return ""
        first = self.messages[0]
        more = f" and {len(self.messages) - 1} other kind(s)" if len(self.messages) > 1 else ""
        return f"numerical warnings caught: {first!r}{more}"


@contextlib.contextmanager
def collect_warnings() -> Iterator[CollectedWarnings]:
    """Catch every warning raised in the block; each unique one also goes to :func:`detail`."""
    got = CollectedWarnings()
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        for quiet in (
            DeprecationWarning,
            PendingDeprecationWarning,
            ImportWarning,
            ResourceWarning,
        ):
            warnings.simplefilter(
                "ignore", quiet
            )  # library housekeeping, not about this run's numbers

        def show(message, category, filename, lineno, file=None, line=None):
            first = str(message).strip().splitlines()[0] if str(message).strip() else ""
            text = f"{category.__name__}: {first}"
            got.count += 1
            if text not in got.messages:
                got.messages.append(text)
                detail(text)

        warnings.showwarning = show
        yield got


@contextlib.contextmanager
def quiet_warnings() -> Iterator[None]:
    """Numerical warnings stay inside the library (the certificate checks what they feed)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield
