"""Output directories that never lose a user's file.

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
replace or remove exactly its own earlier files.  Directories get the normal
``0o777 & ~umask`` mode (0755 with the usual umask), files ``0o666 & ~umask``.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from dobgen.errors import OutputError

MARKER = ".dobgen-output"
STAGING_PREFIX = ".dobgen-staging-"
MARKER_KIND = "dobgen-output"


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def _sha256(p: Path) -> str:
    h = hashlib.sha256()
    with open(p, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _files(root: Path) -> list[str]:
    """Relative POSIX paths of the regular files under root (the marker excluded)."""
    out = []
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink() and p.name != MARKER:
            out.append(p.relative_to(root).as_posix())
    return out


def _read_marker(d: Path) -> dict[str, dict] | None:
    m = d / MARKER
    if not m.is_file():
        return None
    try:
        data = json.loads(m.read_text())
    except (OSError, ValueError) as e:
        raise OutputError(f"{d}: the dobgen marker {MARKER} is unreadable ({e}); it was not written by this "
                          f"dobgen: choose another --out directory") from None
    if not isinstance(data, dict) or data.get("kind") != MARKER_KIND or not isinstance(data.get("files"), dict):
        raise OutputError(f"{d}: {MARKER} is not a dobgen output marker; choose another --out directory")
    return {str(k): dict(v) for k, v in data["files"].items() if isinstance(v, dict)}


def _write_marker(d: Path, files: dict[str, dict]) -> None:
    text = json.dumps({"kind": MARKER_KIND, "files": files}, indent=1, sort_keys=True) + "\n"
    tmp = d / (MARKER + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, d / MARKER)


def _probe(d: Path, what: str) -> None:
    """Create and remove a directory in d: the only reliable writability check (root, ACLs, read-only fs)."""
    try:
        p = tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=d)
        os.rmdir(p)
    except OSError as e:
        raise OutputError(f"cannot write {what}: {d} is not writable ({e.strerror})") from None


@dataclass(frozen=True)
class OutputDir:
    """A checked output directory (see :func:`prepare_output`)."""

    path: Path                 # absolute target
    producer: str              # who writes: design, codegen, sil, ...
    force: bool = False
    exists: bool = False
    owned: dict = field(default_factory=dict)   # marker entries: name -> {"by", "sha256"}

    @contextlib.contextmanager
    def staging(self) -> Iterator[Path]:
        """A fresh directory to write into; published into :attr:`path` when the block ends normally.

        On an exception the staging directory is removed and the target is untouched.
        """
        base = self.path if self.path.is_dir() else self.path.parent
        created = [a for a in (base, *base.parents) if not a.exists()]  # removed again if nothing is published
        try:
            base.mkdir(parents=True, exist_ok=True, mode=0o777)
            tmp = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=base))
            os.chmod(tmp, 0o777 & ~_umask())
        except OSError as e:
            raise OutputError(f"cannot write {self.path}: {e.strerror}") from None
        done = False
        try:
            yield tmp
            publish(tmp, self)
            done = True
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
            if not done:
                for a in created:  # innermost first; only directories this call created and left empty
                    try:
                        a.rmdir()
                    except OSError:
                        break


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
    """
    p = Path(path).expanduser()
    try:
        p = p.resolve()
    except (OSError, RuntimeError) as e:
        raise OutputError(f"cannot use {path} as the output directory: {e}") from None
    if len(p.name.encode()) > 255:
        raise OutputError(f"cannot use {path} as the output directory: the name is longer than 255 bytes")
    if p.exists() and not p.is_dir():
        raise OutputError(f"--out {path} exists and is not a directory; dobgen writes a directory there")
    if p.is_dir():
        owned = _read_marker(p)
        present = [n for n in _entries(p)]
        if owned is None and present and not force:
            shown = ", ".join(present[:5]) + (", ..." if len(present) > 5 else "")
            raise OutputError(
                f"refusing to write into {path}: it is not empty and was not written by dobgen "
                f"(it holds {shown}); choose a new or empty directory, or pass --force to add dobgen's "
                f"files beside them (dobgen never overwrites or deletes a file it did not write)")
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
    """Top-level entries of d that a user could own (the marker and stale staging dirs excluded)."""
    return sorted(e.name for e in d.iterdir() if e.name != MARKER and not e.name.startswith(STAGING_PREFIX))


def as_output(out, producer: str, force: bool = False) -> OutputDir:
    """``out`` as an :class:`OutputDir`: already prepared ones pass through."""
    return out if isinstance(out, OutputDir) else prepare_output(out, producer, force)


def publish(tmp: Path, out: OutputDir | str | os.PathLike) -> None:
    """Move every file of the complete staging directory ``tmp`` into the output directory.

    Nothing is moved unless every file can be: a name that clashes with a file dobgen did not
    write (or one changed since dobgen wrote it) raises :class:`OutputError` first.
    """
    od = out if isinstance(out, OutputDir) else prepare_output(out, "output")
    target = od.path
    new = _files(tmp)
    entries = {n: {"by": od.producer, "sha256": _sha256(tmp / n)} for n in new}
    if not target.exists():
        _write_marker(tmp, entries)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            os.rename(tmp, target)
        except OSError as e:
            raise OutputError(f"cannot create {target}: {e.strerror}") from None
        return
    owned = _read_marker(target)
    if owned is None:
        if _entries(target) and not od.force:
            raise OutputError(f"refusing to write into {target}: it is no longer empty and holds files "
                              f"dobgen did not write; pass --force to add dobgen's files beside them")
        owned = {}

    def ours(name: str) -> bool:
        e = owned.get(name)
        f = target / name
        return e is not None and f.is_file() and not f.is_symlink() and _sha256(f) == e.get("sha256")

    clash = []
    for n in new:
        f = target / n
        if (f.exists() or f.is_symlink()) and not ours(n):
            clash.append(n + (" (changed since dobgen wrote it)" if n in owned else ""))
        for par in Path(n).parents:
            q = target / par
            if str(par) != "." and (q.is_symlink() or (q.exists() and not q.is_dir())):
                clash.append(f"{par.as_posix()} (not a directory)")
    if clash:
        raise OutputError(f"refusing to overwrite in {target}: {', '.join(sorted(set(clash))[:5])}: dobgen did "
                          f"not write {'it' if len(clash) == 1 else 'them'}; move "
                          f"{'it' if len(clash) == 1 else 'them'} away or choose another --out directory")
    # files this producer wrote last time and does not write now (unchanged ones only)
    stale = [n for n, e in owned.items() if e.get("by") == od.producer and n not in entries and ours(n)]
    keep = {n: e for n, e in owned.items() if n not in entries and n not in stale and (target / n).exists()}
    try:
        _write_marker(target, {**keep, **{n: owned[n] for n in stale}, **entries})
        for n in new:
            dst = target / n
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp / n, dst)
        for n in stale:
            (target / n).unlink(missing_ok=True)
        _write_marker(target, {**keep, **entries})
    except OSError as e:
        raise OutputError(f"writing {target} failed: {e.strerror}") from None
