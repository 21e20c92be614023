"""``dobgen setup``: fetch or locate what dobgen does not redistribute, into the per-user cache.

* Unity 2.4.3 (C unit tests of the generated code, ``dobgen test``): taken from Debian's
  ``cjson`` source package, which vendors it, through a temporary ``deb-src`` entry.
* The SIL guest kernel (``dobgen sil`` where the host kernel has no CAN): Debian's own
  ``linux-image-6.*-amd64`` (not -cloud: that lacks CAN) and its modules.

Both need a Debian (or derivative) host with apt; elsewhere ``dobgen setup`` says what is
missing and how to provide it (``$DOBGEN_CACHE_DIR/unity/src`` holding ``unity.c``).  An
older checkout's ``.cache/`` is copied into the cache instead of fetching again.
Idempotent: a step whose result is present is skipped.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from dobgen.app import resources
from dobgen.errors import DobgenError

__all__ = [
    "DEB_SRC_LIST",
    "DEBIAN_SOURCES",
    "SetupError",
    "Step",
    "MARKER",
    "check_replaceable",
    "ITEMS",
    "setup",
    "check_writable",
]

DEB_SRC_LIST = "/etc/apt/sources.list.d/dobgen-deb-src.sources"
DEBIAN_SOURCES = "/etc/apt/sources.list.d/debian.sources"


class SetupError(DobgenError):
    """A cache item could not be fetched (exit code 5)."""

    exit_code = 5


@dataclass(frozen=True)
class Step:
    """What ``dobgen setup`` did for one cache item."""

    name: str
    status: str  # "present" | "copied" | "fetched" | "missing"
    path: Path
    note: str = ""


def _run(cmd: list[str], cwd: Path | None = None, sudo: bool = False) -> str:
    if sudo and os.geteuid() != 0:
        if shutil.which("sudo") is None:
            raise SetupError(f"`{' '.join(cmd)}` needs root and sudo is not installed")
        cmd = ["sudo", *cmd]
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SetupError(
            f"`{' '.join(cmd)}` failed (exit {r.returncode}): "
            f"{(r.stderr or r.stdout).strip()[-1500:]}"
        )
    return r.stdout


def _need(*tools: str) -> None:
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        raise SetupError(
            f"{', '.join(missing)} not found: `dobgen setup` fetches from Debian's archive (apt); "
            "on other systems place the files in the cache by hand (see `dobgen setup --help`)"
        )


def _legacy(item: str) -> Path | None:
    root = resources.checkout_root()
    p = root / ".cache" / item if root else None
    return p if p is not None and p.is_dir() else None


MARKER = ".dobgen-cache"  # in every item dobgen installed: only those are ever replaced


def check_replaceable(dest: Path) -> None:
    """Refuse (before any fetch) to replace a ``dest`` dobgen did not install."""
    if (
        dest.exists()
        and not (dest / MARKER).exists()
        and (not dest.is_dir() or any(dest.iterdir()))
    ):
        raise SetupError(
            f"{dest} exists and was not installed by dobgen setup: it is left alone; move it away "
            "or "
            f"set ${resources.CACHE_ENV} to another directory"
        )


def _install(src: Path, dest: Path) -> None:
    """Copy a fetched tree into the cache atomically (tmp sibling, then rename).

    An existing ``dest`` is replaced only if dobgen installed it (it holds :data:`MARKER`):
    ``$DOBGEN_CACHE_DIR`` may point at a folder holding the user's own files.
    """
    check_replaceable(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}-", dir=dest.parent))
    try:
        shutil.copytree(src, tmp / "x", symlinks=True)
        (tmp / "x" / MARKER).write_text(
            "installed by `dobgen setup`; the whole folder may be replaced\n"
        )
        if dest.exists():
            shutil.rmtree(dest) if dest.is_dir() else dest.unlink()
        (tmp / "x").rename(dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _fetch_unity(dest: Path) -> None:
    _need("apt-get", "tar")
    if not os.path.exists(DEBIAN_SOURCES):
        raise SetupError(f"{DEBIAN_SOURCES} not found: cannot add a deb-src entry to fetch Unity")
    text = Path(DEBIAN_SOURCES).read_text()
    src_list = "".join(
        ("Types: deb-src\n" if ln.strip() == "Types: deb" else ln + "\n")
        for ln in text.splitlines()
    )
    with tempfile.TemporaryDirectory() as td:
        t = Path(td)
        (t / "list").write_text(src_list)
        try:
            _run(["cp", str(t / "list"), DEB_SRC_LIST], sudo=True)
            _run(["apt-get", "update", "-qq"], sudo=True)
            _run(["apt-get", "source", "--download-only", "-qq", "cjson"], cwd=t)
        finally:
            subprocess.run(
                (["sudo"] if os.geteuid() != 0 and shutil.which("sudo") else [])
                + ["rm", "-f", DEB_SRC_LIST],
                capture_output=True,
            )
        tarballs = sorted(glob.glob(str(t / "cjson_*.orig.tar.*")))
        if not tarballs:
            raise SetupError("apt-get source cjson produced no orig tarball")
        (t / "x").mkdir()
        _run(["tar", "-xf", tarballs[0], "-C", str(t / "x")])
        found = [p for p in (t / "x").rglob("unity") if p.is_dir() and p.parent.name == "tests"]
        if not found or not (found[0] / "src" / "unity.c").exists():
            raise SetupError("the cjson source package holds no tests/unity/src/unity.c")
        (t / "unity").mkdir()
        for sub in ("src", "examples"):
            if (found[0] / sub).is_dir():
                shutil.copytree(found[0] / sub, t / "unity" / sub)
        _install(t / "unity", dest)


def _fetch_guest(dest: Path) -> None:
    _need("apt-cache", "apt-get", "dpkg", "depmod")
    deps = _run(["apt-cache", "depends", "linux-image-amd64"])
    pkg = next(
        (
            ln.split()[1]
            for ln in deps.splitlines()
            if ln.strip().startswith("Depends: linux-image-6")
        ),
        None,
    )
    if pkg is None:
        raise SetupError("apt-cache finds no linux-image-6.* behind linux-image-amd64")
    with tempfile.TemporaryDirectory() as td:
        t = Path(td)
        _run(["apt-get", "download", "-qq", pkg], cwd=t)
        debs = sorted(t.glob("*.deb"))
        if not debs:
            raise SetupError(f"apt-get download {pkg} produced no .deb")
        _run(["dpkg", "-x", str(debs[0]), str(t / "x")])
        kver = sorted(os.listdir(t / "x" / "lib" / "modules"))[0]
        g = t / "guest"
        (g / "modroot" / "lib" / "modules").mkdir(parents=True)
        shutil.copyfile(t / "x" / "boot" / f"vmlinuz-{kver}", g / "vmlinuz")
        shutil.copytree(
            t / "x" / "lib" / "modules" / kver, g / "modroot" / "lib" / "modules" / kver
        )
        _run(["depmod", "-b", str(g / "modroot"), kver])
        (g / "kver").write_text(kver + "\n")
        _install(g, dest)


ITEMS = {
    # name: (directory in the cache, file proving it is complete, fetcher)
    "unity": ("unity", "src/unity.c", _fetch_unity),
    "guest": ("guest", "vmlinuz", _fetch_guest),
}


def setup(items: tuple[str, ...] = ("unity", "guest"), fetch: bool = True, log=print) -> list[Step]:
    """Make every cache item present: already there, copied from a checkout's ``.cache/``, or
    fetched.

    Parameters
    ----------
    items : tuple of str
        Which items (``"unity"``, ``"guest"``).
    fetch : bool
        Fetch missing items from the network (apt) or copy them from an older checkout;
        False only reports them and writes nothing.
    log : callable
        Receives one line per action.

    Returns
    -------
    list of Step
    """
    out = []
    cache = resources.cache_dir()
    unknown = [n for n in items if n not in ITEMS]
    if unknown:
        raise SetupError(f"unknown setup item {unknown[0]!r}; valid: {', '.join(ITEMS)}")
    if fetch and not all((cache / ITEMS[n][0] / ITEMS[n][1]).exists() for n in items):
        check_writable(cache)
    try:
        return _setup(items, fetch, log, cache, out)
    except OSError as e:  # a disk filling up or a path vanishing mid-copy
        raise SetupError(
            f"cannot write the cache {cache}: {e.strerror or e} "
            f"(set ${resources.CACHE_ENV} to a writable directory)"
        ) from None


def check_writable(cache: Path) -> None:
    """Create ``cache`` if needed and prove it writable.

    Raises :class:`SetupError` before any fetch when it is not.
    """
    if cache.exists() and not cache.is_dir():
        raise SetupError(
            f"the cache directory {cache} is a file, not a directory: set ${resources.CACHE_ENV} "
            "to a writable directory"
        )
    try:
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=cache, prefix=".dobgen-probe-"):
            pass
    except OSError as e:
        raise SetupError(
            f"the cache directory {cache} cannot be written ({e.strerror or e}): set "
            f"${resources.CACHE_ENV} to a writable directory"
        ) from None


def _setup(items, fetch, log, cache: Path, out: list) -> list[Step]:
    for name in items:
        sub, proof, fetcher = ITEMS[name]
        dest = cache / sub
        if (dest / proof).exists():
            out.append(Step(name, "present", dest))
            continue
        old = _legacy(sub)
        if old is not None and (old / proof).exists() and not fetch:  # --check writes nothing
            out.append(Step(name, "missing", dest, f"`dobgen setup` copies it from {old}"))
            continue
        if old is not None and (old / proof).exists():
            check_replaceable(dest)
            log(
                f"setup: {name}: copying {old} (an older checkout's cache; it can be deleted "
                "afterwards)"
            )
            _install(old, dest)
            out.append(Step(name, "copied", dest, str(old)))
            continue
        if not fetch:
            out.append(Step(name, "missing", dest))
            continue
        check_replaceable(dest)
        log(f"setup: {name}: fetching into {dest}")
        fetcher(dest)
        out.append(Step(name, "fetched", dest))
    return out
