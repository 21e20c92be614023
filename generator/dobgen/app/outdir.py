"""Output directories that never lose a user's file and cannot be turned against their user.

Every command that writes a directory (``design --out``, ``codegen --out``, ``sil --out``,
...) goes through two steps:

1. :func:`prepare_output` (before any long work): the target must be new, empty, or a
   directory dobgen wrote before (it holds the marker file :data:`MARKER`); a non-empty
   directory without the marker is refused unless ``force``.  The nearest existing
   ancestor must be a writable directory (checked by creating and removing a probe).
2. :meth:`OutputDir.staging` / :func:`publish`: the files are written into a staging
   directory next to the target and moved into place only when all of them are complete.
   A new target is one atomic rename.  Into an existing target each file is moved with an
   atomic replace; files dobgen did not write (not in the marker, or changed since dobgen
   wrote them) are never overwritten or deleted, with or without ``force``: a name clash
   is refused before anything is moved.

The marker (JSON, deterministic) lists every file dobgen wrote, with its producer
(``design``, ``codegen``, ...) and SHA-256, so that a later run of the same producer may
replace or remove exactly its own earlier files.  The marker is a claim to verify, never an
instruction: it must be a regular file (not a link, not a directory) of bounded size, and
every name it lists must be a plain relative path inside the folder (no ``..``, no absolute
path, no control character); otherwise the folder is refused.  Inside the folder no symbolic
link is ever followed for writing or deleting: every directory below the target is opened
with ``O_NOFOLLOW`` and every file is moved, hashed or removed relative to that directory's
descriptor, so a link planted in the folder (``sub -> /home/user``) makes dobgen refuse,
never write through it.  The target itself (``--out``) is the user's choice and is resolved
once, links included.  Staging directories and temporary files are created with exclusive
(``O_EXCL``) semantics.  SIGTERM, SIGHUP and SIGINT while a staging directory exists clean up
like a failure (the staging directory is removed, the target untouched); while files are
being moved into place the signals wait until the move is complete.

Folders that ``dobgen test``, ``pil`` and ``sil`` build or write in use the same rules
through :func:`checked_folder`, :func:`scratch_dir`, :func:`write_file` and
:func:`path_component` (from :mod:`dobgen.app.folders`, re-exported here).

Directories get the normal ``0o777 & ~umask`` mode (0755 with the usual umask), files
``0o666 & ~umask``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from dobgen.app.folders import (
    FILE_FLAGS,
    TEMP_PREFIX,
    bad_name,
    checked_folder,
    dir_fd,
    lookup,
    path_component,
    scratch_dir,
    sha256_file,
    split_name,
    write_file,
    write_new,
)
from dobgen.errors import OutputError

__all__ = [
    "MARKER",
    "MARKER_KIND",
    "STAGING_PREFIX",
    "MAX_MARKER_BYTES",
    "OutputDir",
    "Terminated",
    "as_output",
    "checked_folder",
    "clean_on_signals",
    "forget_signals",
    "path_component",
    "published",
    "received_signal",
    "prepare_output",
    "publish",
    "scratch_dir",
    "write_file",
]

MARKER = ".dobgen-output"
STAGING_PREFIX = TEMP_PREFIX
MARKER_KIND = "dobgen-output"
MAX_MARKER_BYTES = 1 << 20  # a marker lists a few hundred files at most
_SHA = re.compile(r"[0-9a-f]{64}")
_PRODUCER = re.compile(r"[a-z][a-z0-9_-]{0,31}")
_SIGNALS = tuple(s for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT))


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived: unwinds like an interrupt so that every cleanup runs."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(f"terminated by {signal.Signals(signum).name}")


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


# ---------------------------------------------------------------------------
# signals


# Signals the handler saw, in order, and the outputs this process moved into place. A raise
# from a signal handler can be swallowed by code it interrupts (a finalizer, a library's broad
# except), and a signal can be delivered to another thread while the main thread defers it:
# the record lets staging refuse to publish and the command exit 128 + signal all the same.
_RECEIVED: list[int] = []
_PUBLISHED: list[Path] = []
_DEFER = [0]  # depth of _signals_deferred blocks: the handler records, the block's end raises


def _raise(signum: int):
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def _raise_on_signal(signum, frame):
    _RECEIVED.append(signum)
    if _DEFER[0]:
        return  # raised when the deferred block ends
    _raise(signum)


def received_signal() -> int | None:
    """The first SIGTERM/SIGHUP/SIGINT this process caught (None: none)."""
    return _RECEIVED[0] if _RECEIVED else None


def forget_signals() -> None:
    """Start a command afresh: no signal caught, nothing published (one process, many runs)."""
    _RECEIVED.clear()
    _PUBLISHED.clear()


def published() -> tuple[Path, ...]:
    """The output directories this process published (complete, with their markers)."""
    return tuple(_PUBLISHED)


def _check_signals() -> None:
    """Raise for a signal that was caught but whose exception did not reach this point."""
    if _RECEIVED:
        _raise(_RECEIVED[0])


@contextlib.contextmanager
def clean_on_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`Terminated` (SIGINT: KeyboardInterrupt) in the block.

    So that ``finally`` clauses (staging directories, temporary files) run as on a failure.
    Outside the main thread (where handlers cannot be set) the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    for s in _SIGNALS:
        cur = signal.getsignal(s)
        if cur in (signal.SIG_DFL, signal.default_int_handler):
            old[s] = signal.signal(s, _raise_on_signal)
    if old:
        # the outermost block: a signal an earlier block of this process caught (an API call
        # interrupted in a notebook) is not this block's and must not end it
        _RECEIVED.clear()
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Signals wait until the block is done (the move of complete files into place).

    The main thread blocks them; one delivered to another thread meanwhile is only recorded
    by the handler, and raised when the block ends.
    """
    main = threading.current_thread() is threading.main_thread()
    seen = len(_RECEIVED)
    if main:
        signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    _DEFER[0] += 1
    try:
        yield
    finally:
        _DEFER[0] -= 1
        if main:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)  # a blocked one raises here
    if not _DEFER[0] and len(_RECEIVED) > seen:
        _raise(_RECEIVED[seen])


# ---------------------------------------------------------------------------
# staging contents


def _files(root: Path) -> list[str]:
    """Relative POSIX paths of the regular files under root (the marker excluded)."""
    out = []
    for dirpath, dirs, names in os.walk(root, followlinks=False):
        dirs.sort()
        for n in sorted(names):
            p = Path(dirpath) / n
            if n != MARKER and stat.S_ISREG(os.lstat(p).st_mode):
                out.append(p.relative_to(root).as_posix())
    return sorted(out)


# ---------------------------------------------------------------------------
# the marker


def _refuse_marker(d: Path, why: str) -> OutputError:
    return OutputError(
        f"{d}: the dobgen marker {MARKER} {why}; it was not written by dobgen (or was altered): "
        f"choose another --out directory, or delete {d / MARKER} if you trust the folder"
    )


def _marker_text(d: Path) -> str | None:
    """The marker's text, or None without one; refused unless it is a small regular file."""
    try:
        fd = os.open(d / MARKER, FILE_FLAGS)
    except FileNotFoundError:
        return None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise _refuse_marker(d, "is a symbolic link") from None
        if os.path.isdir(d / MARKER) and not os.path.islink(d / MARKER):
            raise _refuse_marker(d, "is a directory") from None
        raise _refuse_marker(d, f"cannot be read ({e.strerror})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise _refuse_marker(d, "is a directory")
        if not stat.S_ISREG(st.st_mode):
            raise _refuse_marker(d, "is not a regular file")
        if st.st_size > MAX_MARKER_BYTES:
            raise _refuse_marker(d, f"is larger than {MAX_MARKER_BYTES} bytes")
        raw = os.read(fd, MAX_MARKER_BYTES + 1)
    finally:
        os.close(fd)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise _refuse_marker(d, "is not UTF-8 text") from None


def _read_marker(d: Path) -> dict[str, dict] | None:
    """The marker's entries (name -> {"by", "sha256"}) after checking every claim it makes."""
    text = _marker_text(d)
    if text is None:
        return None
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as e:
        raise _refuse_marker(d, f"is not valid JSON ({str(e)[:80]})") from None
    if not isinstance(data, dict) or data.get("kind") != MARKER_KIND:
        raise _refuse_marker(d, "is not a dobgen output marker")
    files = data.get("files")
    if not isinstance(files, dict):
        raise _refuse_marker(d, "has no file list")
    out = {}
    for k, v in files.items():
        why = bad_name(k)
        if why is not None:
            raise _refuse_marker(d, f"lists {k[:80]!r}, {why}")
        if k == MARKER or k.startswith(STAGING_PREFIX):
            raise _refuse_marker(d, f"lists its own name {k!r}")
        if not (
            isinstance(v, dict) and isinstance(v.get("by"), str) and _PRODUCER.fullmatch(v["by"])
        ):
            raise _refuse_marker(d, f"has no valid producer for {k!r}")
        if not (isinstance(v.get("sha256"), str) and _SHA.fullmatch(v["sha256"])):
            raise _refuse_marker(d, f"has no valid SHA-256 for {k!r}")
        out[k] = {"by": v["by"], "sha256": v["sha256"]}
    return out


def _write_marker(d: Path, files: dict[str, dict]) -> None:
    text = json.dumps({"kind": MARKER_KIND, "files": files}, indent=1, sort_keys=True) + "\n"
    with dir_fd(d, []) as dfd:
        write_new(dfd, MARKER, text.encode())


def _probe(d: Path, what: str) -> None:
    """Create and remove a directory in d: the only reliable writability check (root, ACLs)."""
    try:
        with _signals_deferred():  # an interrupt between the two calls would leave the probe
            p = tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=d)
            os.rmdir(p)
    except OSError as e:
        raise OutputError(f"cannot write {what}: {d} is not writable ({e.strerror})") from None


# ---------------------------------------------------------------------------
# the output directory


@dataclass(frozen=True)
class OutputDir:
    """A checked output directory (see :func:`prepare_output`)."""

    path: Path  # absolute target
    producer: str  # who writes: design, codegen, sil, ...
    force: bool = False
    exists: bool = False
    owned: dict = field(default_factory=dict)  # marker entries: name -> {"by", "sha256"}

    @contextlib.contextmanager
    def staging(self) -> Iterator[Path]:
        """A fresh directory to write into; published into :attr:`path` when the block ends.

        On an exception (or SIGTERM/SIGHUP/SIGINT) the staging directory is removed and the
        target is untouched.
        """
        with clean_on_signals():
            base = self.path if self.path.is_dir() else self.path.parent
            created = [a for a in (base, *base.parents) if not a.exists()]
            done = False
            tmp = None
            try:
                try:
                    base.mkdir(parents=True, exist_ok=True, mode=0o777)
                    tmp = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=base))
                    os.chmod(tmp, 0o777 & ~_umask())
                except OSError as e:
                    raise OutputError(f"cannot write {self.path}: {e.strerror}") from None
                yield tmp
                _check_signals()  # a signal whose exception was swallowed: publish nothing
                publish(tmp, self)
                done = True
            finally:
                if tmp is not None:
                    shutil.rmtree(tmp, ignore_errors=True)
                if not done:
                    for a in created:  # innermost first; only those this call created, if empty
                        try:
                            a.rmdir()
                        except OSError:
                            break


def _resolve(path: str | os.PathLike) -> Path:
    p = Path(path).expanduser()
    try:
        p = p.resolve()
    except (OSError, RuntimeError) as e:
        raise OutputError(f"cannot use {path} as the output directory: {e}") from None
    if len(p.name.encode()) > 255:
        raise OutputError(
            f"cannot use {path} as the output directory: the name is longer than 255 bytes"
        )
    return p


def prepare_output(path: str | os.PathLike, producer: str, force: bool = False) -> OutputDir:
    """Check an output directory before any long work; raise :class:`OutputError` if refused.

    Parameters
    ----------
    path : str or path-like
        The ``--out`` directory.
    producer : str
        The command writing it (``design``, ``codegen``, ...): a later run of the same
        producer replaces (and removes) exactly the files this one wrote.
    force : bool
        Also write into a non-empty directory that dobgen did not write.  Files dobgen did
        not write are still never overwritten or deleted.

    Returns
    -------
    OutputDir
    """
    p = _resolve(path)
    if p.exists() and not p.is_dir():
        raise OutputError(
            f"--out {path} exists and is not a directory; dobgen writes a directory there"
        )
    if p.is_dir():
        owned = _read_marker(p)
        present = _entries(p)
        if owned is None and present and not force:
            shown = ", ".join(present[:5]) + (", ..." if len(present) > 5 else "")
            raise OutputError(
                f"refusing to write into {path}: it is not empty and was not written by dobgen "
                f"(it holds {shown}); choose a new or empty directory, or pass --force to add "
                f"dobgen's files beside them (dobgen never overwrites or deletes a file it did "
                f"not write)"
            )
        _probe(p, str(path))
        return OutputDir(p, producer, force, True, owned or {})
    anc = p.parent
    while not anc.exists():
        if anc.parent == anc:
            break
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"cannot create --out {path}: {anc} is a file, not a directory")
    _probe(anc, str(path))
    return OutputDir(p, producer, force, False, {})


def _entries(d: Path) -> list[str]:
    """Top-level entries of d that a user could own (the marker and staging names excluded)."""
    return sorted(
        e.name for e in d.iterdir() if e.name != MARKER and not e.name.startswith(STAGING_PREFIX)
    )


def as_output(out, producer: str, force: bool = False) -> OutputDir:
    """``out`` as an :class:`OutputDir`: already prepared ones pass through."""
    return out if isinstance(out, OutputDir) else prepare_output(out, producer, force)


def _clashes(target: Path, new: list[str], owned: dict[str, dict]) -> list[str]:
    """Names among ``new`` that dobgen may not write in ``target`` (a user's file, a link)."""
    clash = []
    for n in new:
        kind, sha = lookup(target, n)
        if kind == "blocked":
            clash.append(f"{n} (a directory on its path is a link or not a directory)")
        elif kind == "link":
            clash.append(f"{n} (a symbolic link)")
        elif kind in ("dir", "other"):
            clash.append(f"{n} (not a regular file)")
        elif kind == "file" and (n not in owned or owned[n]["sha256"] != sha):
            clash.append(n + (" (changed since dobgen wrote it)" if n in owned else ""))
    return clash


def _move_into(tmp: Path, target: Path, names: list[str], stale: list[str], owned: dict) -> None:
    """Move ``names`` from staging into target and remove ``stale``, links never followed."""
    for n in names:
        parts = split_name(n)
        with dir_fd(tmp, parts[:-1]) as sfd, dir_fd(target, parts[:-1], create=True) as dfd:
            os.replace(parts[-1], parts[-1], src_dir_fd=sfd, dst_dir_fd=dfd)
    for n in stale:
        kind, sha = lookup(target, n)
        if kind != "file" or sha != owned[n]["sha256"]:
            continue  # changed, replaced by a link or gone since the check: not dobgen's any more
        parts = split_name(n)
        with dir_fd(target, parts[:-1]) as dfd:
            os.unlink(parts[-1], dir_fd=dfd)


def publish(tmp: Path, out: OutputDir | str | os.PathLike) -> None:
    """Move every file of the complete staging directory ``tmp`` into the output directory.

    Nothing is moved unless every file can be: a name that clashes with a file dobgen did
    not write (or one changed since dobgen wrote it, or a link) raises :class:`OutputError`.
    """
    od = out if isinstance(out, OutputDir) else prepare_output(out, "output")
    target = od.path
    new = _files(tmp)
    entries = {n: {"by": od.producer, "sha256": sha256_file(tmp / n)} for n in new}
    if not target.exists() and not target.is_symlink():
        _write_marker(tmp, entries)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            with _signals_deferred():
                os.rename(tmp, target)
                _PUBLISHED.append(target)
        except OSError as e:
            raise OutputError(f"cannot create {target}: {e.strerror}") from None
        return
    if target.is_symlink() or not target.is_dir():
        raise OutputError(f"refusing to write into {target}: it was replaced by a link or a file")
    owned = _read_marker(target)
    if owned is None:
        if _entries(target) and not od.force:
            raise OutputError(
                f"refusing to write into {target}: it is no longer empty and holds files dobgen "
                f"did not write; pass --force to add dobgen's files beside them"
            )
        owned = {}
    clash = _clashes(target, new, owned)
    if clash:
        it = "it" if len(clash) == 1 else "them"
        raise OutputError(
            f"refusing to overwrite in {target}: {', '.join(sorted(set(clash))[:5])}: dobgen did "
            f"not write {it}; move {it} away or choose another --out directory"
        )
    # files this producer wrote last time and does not write now (unchanged ones only)
    mine = {n: lookup(target, n) for n, e in owned.items() if n not in entries}
    stale = [
        n
        for n, (kind, sha) in mine.items()
        if owned[n]["by"] == od.producer and kind == "file" and sha == owned[n]["sha256"]
    ]
    keep = {n: owned[n] for n, (kind, _) in mine.items() if n not in stale and kind != "missing"}
    try:
        with _signals_deferred():
            _write_marker(target, {**keep, **{n: owned[n] for n in stale}, **entries})
            _move_into(tmp, target, new, stale, owned)
            _write_marker(target, {**keep, **entries})
            _PUBLISHED.append(target)
    except OSError as e:
        raise OutputError(f"writing {target} failed: {e.strerror}") from None
