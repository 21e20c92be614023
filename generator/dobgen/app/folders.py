"""Link-free access to dobgen's folders: nothing below a folder's root is ever followed.

Every directory below the root is opened with ``O_NOFOLLOW`` and every file is created,
hashed, replaced or removed relative to that directory's descriptor, so a symbolic link
planted in a folder (``pil -> /home/user``) makes dobgen refuse instead of writing or
deleting through it.  Files are created exclusively (``O_EXCL``) under a temporary name and
moved into place with an atomic replace; special files (FIFO, device, socket) are never
opened for reading in a way that could block.

Used by :mod:`dobgen.app.outdir` (``--out`` folders) and by the commands that build or
write in a generated folder (``dobgen test``, ``pil``, ``sil``): :func:`checked_folder`
(no link and nothing but regular files and directories anywhere inside),
:func:`scratch_dir` (a fresh build directory below it), :func:`write_file` (one file
written atomically, never through a link) and :func:`path_component` (a name taken from an
input file, checked before it becomes part of a path).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import secrets
import shutil
import stat
from collections.abc import Iterator
from pathlib import Path

from dobgen.errors import OutputError

__all__ = [
    "MAX_FOLDER_ENTRIES",
    "TEMP_PREFIX",
    "bad_name",
    "checked_folder",
    "dir_fd",
    "lookup",
    "path_component",
    "scratch_dir",
    "sha256_file",
    "split_name",
    "write_file",
    "write_new",
]

TEMP_PREFIX = ".dobgen-staging-"  # staging directories and temporary files (never a user's name)
MAX_FOLDER_ENTRIES = 20000  # entries checked in a folder a command builds in
_COMPONENT = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,127}")
_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC
FILE_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC


def split_name(name: str) -> list[str]:
    return name.split("/")


def bad_name(name: object) -> str | None:
    """Why ``name`` is not a plain relative POSIX path inside a folder (None if it is)."""
    if not isinstance(name, str) or not name:
        return "not a non-empty string"
    if len(name) > 1024 or any(len(p.encode()) > 255 for p in name.split("/")):
        return "too long"
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return "an absolute path"
    if any(not c.isprintable() or c == "\\" for c in name):
        return "a name with control characters or backslashes"
    if any(p in ("", ".", "..") for p in name.split("/")):
        return "a path that leaves or does not name a file of the folder"
    return None


@contextlib.contextmanager
def dir_fd(root: Path, parts: list[str], create: bool = False) -> Iterator[int]:
    """A descriptor of ``root/parts...`` opened without following a link at any step.

    Raises :class:`OutputError` when a component is a link or not a directory;
    FileNotFoundError when one is missing (and ``create`` is false).
    """
    fd = os.open(root, _DIR_FLAGS)
    try:
        for i, part in enumerate(parts):
            if create:
                with contextlib.suppress(FileExistsError):
                    os.mkdir(part, 0o777, dir_fd=fd)
            try:
                nfd = os.open(part, _DIR_FLAGS, dir_fd=fd)
            except OSError as e:
                if e.errno in (errno.ELOOP, errno.ENOTDIR, errno.EMLINK):
                    shown = "/".join(parts[: i + 1])
                    raise OutputError(
                        f"{root}: {shown} is a symbolic link or not a directory; dobgen never "
                        f"writes through a link in its folders: remove it or choose another folder"
                    ) from None
                raise
            os.close(fd)
            fd = nfd
        yield fd
    finally:
        os.close(fd)


def _hash_fd(fd: int) -> str:
    h = hashlib.sha256()
    while chunk := os.read(fd, 1 << 20):
        h.update(chunk)
    return h.hexdigest()


def lookup(root: Path, name: str) -> tuple[str, str | None]:
    """What ``root/name`` is, links never followed: (kind, sha256 of a regular file).

    kind: ``missing``, ``file``, ``dir``, ``link``, ``other`` (FIFO, device, socket) or
    ``blocked`` (a directory on the way is a link or not a directory).
    """
    parts = split_name(name)
    try:
        with dir_fd(root, parts[:-1]) as dfd:
            try:
                st = os.stat(parts[-1], dir_fd=dfd, follow_symlinks=False)
            except FileNotFoundError:
                return "missing", None
            if stat.S_ISLNK(st.st_mode):
                return "link", None
            if stat.S_ISDIR(st.st_mode):
                return "dir", None
            if not stat.S_ISREG(st.st_mode):
                return "other", None
            fd = os.open(parts[-1], FILE_FLAGS, dir_fd=dfd)
            try:
                if not stat.S_ISREG(os.fstat(fd).st_mode):
                    return "other", None
                return "file", _hash_fd(fd)
            finally:
                os.close(fd)
    except FileNotFoundError:
        return "missing", None
    except (OutputError, NotADirectoryError):
        return "blocked", None


def sha256_file(p: Path) -> str:
    fd = os.open(p, FILE_FLAGS)
    try:
        return _hash_fd(fd)
    finally:
        os.close(fd)


def write_new(dfd: int, name: str, data: bytes) -> None:
    """Write ``name`` in the directory ``dfd`` atomically: an exclusive temporary, then replace."""
    tmp = f"{TEMP_PREFIX}{secrets.token_hex(8)}.tmp"
    fd = os.open(
        tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666, dir_fd=dfd
    )
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
        finally:
            os.close(fd)
        os.replace(tmp, name, src_dir_fd=dfd, dst_dir_fd=dfd)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp, dir_fd=dfd)
        raise


def path_component(name: object, what: str) -> str:
    """``name`` (taken from an input file) if it is safe as one file-name component.

    Letters, digits, ``_ . + -``, at most 128 characters, not starting with a dot or a dash:
    never ``..``, a ``/`` or an absolute path.  Raises :class:`OutputError` naming ``what``.
    """
    if not isinstance(name, str) or not _COMPONENT.fullmatch(name):
        shown = repr(name)[:80]
        raise OutputError(
            f"{what} {shown} cannot be used as a file name (letters, digits, '_', '.', '+', '-'; "
            f"no path): the input file was altered, regenerate it"
        )
    return name


def checked_folder(path: str | os.PathLike, what: str = "folder") -> Path:
    """The resolved ``path`` after checking that nothing inside it is a link or special file.

    A folder that ``dobgen test``, ``pil`` or ``sil`` builds in holds only regular files and
    directories; a symbolic link, FIFO, device or socket anywhere inside it (or more than
    :data:`MAX_FOLDER_ENTRIES` entries) raises :class:`OutputError` before any work.
    """
    root = Path(path).expanduser().resolve()
    if not root.is_dir():
        raise OutputError(f"{what} {path} is not a directory")
    count = 0
    for dirpath, dirs, names in os.walk(root, followlinks=False):
        for n in dirs + names:
            count += 1
            p = Path(dirpath) / n
            mode = os.lstat(p).st_mode
            if stat.S_ISLNK(mode):
                raise OutputError(
                    f"{what} {path}: {p.relative_to(root)} is a symbolic link; dobgen writes and "
                    f"deletes only in real directories of its folders: remove the link"
                )
            if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
                raise OutputError(
                    f"{what} {path}: {p.relative_to(root)} is not a regular file or directory "
                    f"(FIFO, device or socket): remove it"
                )
        if count > MAX_FOLDER_ENTRIES:
            raise OutputError(f"{what} {path} holds more than {MAX_FOLDER_ENTRIES} entries")
    return root


def scratch_dir(root: str | os.PathLike, rel: str) -> Path:
    """``root/rel`` as a fresh, empty directory, created and emptied without following links.

    A link on the way (``root/pil -> /elsewhere``) raises :class:`OutputError`; a previous
    build directory is removed with descriptor-relative calls that never leave it.
    """
    why = bad_name(rel)
    if why is not None:
        raise OutputError(f"scratch directory {rel!r} is {why}")
    root = Path(root)
    parts = split_name(rel)
    try:
        with dir_fd(root, parts[:-1], create=True) as dfd:
            try:
                st = os.stat(parts[-1], dir_fd=dfd, follow_symlinks=False)
            except FileNotFoundError:
                st = None
            if st is not None and not stat.S_ISDIR(st.st_mode):
                raise OutputError(
                    f"{root / rel} is a symbolic link or a file, not dobgen's build directory: "
                    f"remove it"
                )
            if st is not None:
                shutil.rmtree(parts[-1], dir_fd=dfd)
            os.mkdir(parts[-1], 0o777, dir_fd=dfd)
    except OSError as e:
        raise OutputError(f"cannot create {root / rel}: {e.strerror}") from None
    return root / rel


def write_file(root: str | os.PathLike, rel: str, data: str | bytes) -> Path:
    """Write ``root/rel`` atomically (exclusive temporary, then replace), never through a link.

    A link at ``rel`` is replaced by the file (its target is never written); a link or a file
    on the way raises :class:`OutputError`.
    """
    why = bad_name(rel)
    if why is not None:
        raise OutputError(f"file name {rel!r} is {why}")
    root = Path(root)
    parts = split_name(rel)
    raw = data.encode() if isinstance(data, str) else bytes(data)
    try:
        with dir_fd(root, parts[:-1], create=True) as dfd:
            write_new(dfd, parts[-1], raw)
    except IsADirectoryError:
        raise OutputError(f"cannot write {root / rel}: it is a directory") from None
    except OSError as e:
        raise OutputError(f"cannot write {root / rel}: {e.strerror}") from None
    return root / rel
