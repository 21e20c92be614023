"""Where dobgen finds its run-time files and its caches: the only module that knows.

Package data
    The repository's top-level ``templates/``, ``firmware/``, ``sil/`` and ``examples/``
    folders are mapped into the package at build time as ``dobgen/_data/<folder>`` (setuptools
    ``package-dir``, see pyproject.toml).  A wheel install finds them there through
    :mod:`importlib.resources`; an editable install (``pip install -e``) has no copy and
    finds the checkout through its PEP 610 ``direct_url.json``.

Caches
    Unity (the C test framework) and the SIL guest kernel are not redistributed: ``dobgen
    setup`` fetches them into a per-user cache directory, ``$DOBGEN_CACHE_DIR`` if set,
    else :func:`platformdirs.user_cache_dir` (``~/.cache/dobgen`` on Linux).
"""

from __future__ import annotations

import json
import os
from functools import cache
from importlib import metadata, resources
from pathlib import Path
from urllib.parse import unquote, urlparse

from dobgen.errors import DobgenError

__all__ = [
    "DATA_FOLDERS",
    "CACHE_ENV",
    "ResourceError",
    "data_dir",
    "templates_dir",
    "firmware_dir",
    "sil_dir",
    "examples_dir",
    "checkout_root",
    "cache_dir",
    "unity_src",
    "guest_dir",
]

DATA_FOLDERS = ("templates", "firmware", "sil", "examples")
CACHE_ENV = "DOBGEN_CACHE_DIR"


class ResourceError(DobgenError):
    """A run-time file or cache dobgen needs is missing.

    Exit code 5, like other host-tool failures.
    """

    exit_code = 5


def _editable_checkout() -> Path | None:
    """The source tree of an editable install (PEP 610 direct_url.json), or None."""
    try:
        raw = metadata.distribution("dobgen").read_text("direct_url.json")
    except metadata.PackageNotFoundError:
        return None
    if not raw:
        return None
    info = json.loads(raw)
    if not info.get("dir_info", {}).get("editable"):
        return None
    url = urlparse(info.get("url", ""))
    return Path(unquote(url.path)) if url.scheme == "file" else None


@cache
def data_dir(folder: str) -> Path:
    """The directory of one shipped folder: ``templates``, ``firmware``, ``sil`` or ``examples``.

    Parameters
    ----------
    folder : str
        One of :data:`DATA_FOLDERS`.

    Returns
    -------
    pathlib.Path
        A real directory (dobgen is not zip-safe: gcc and make read these files).
    """
    if folder not in DATA_FOLDERS:
        raise ValueError(f"unknown data folder {folder!r}; valid: {', '.join(DATA_FOLDERS)}")
    shipped = resources.files("dobgen") / "_data" / folder
    if shipped.is_dir():
        if not isinstance(shipped, Path):
            raise ResourceError(
                "dobgen is installed in a zip archive; install it as files (pip install dobgen)"
            )
        return shipped
    root = _editable_checkout()
    if root is not None and (root / folder).is_dir():
        return root / folder
    raise ResourceError(
        f"dobgen's {folder}/ files are missing from this installation "
        f"(looked in {shipped}{' and ' + str(root / folder) if root else ''}): reinstall dobgen"
    )


def templates_dir() -> Path:
    """Jinja2 templates of the generated C (``templates/``)."""
    return data_dir("templates")


def firmware_dir() -> Path:
    """What runs on the target beside the generated controller: fixed-point helpers, CAN link
    framing, PIL startup."""
    return data_dir("firmware")


def sil_dir() -> Path:
    """The SIL's C and guest files: Linux node, SocketCAN driver, VM init script, DBC template."""
    return data_dir("sil")


def examples_dir() -> Path:
    """The shipped examples: specs, measured data, the quickstart notebook."""
    return data_dir("examples")


def checkout_root() -> Path | None:
    """The source checkout of an editable install (for migrating its old ``.cache/``), or None."""
    return _editable_checkout()


def cache_dir() -> Path:
    """The per-user cache (``$DOBGEN_CACHE_DIR``, else platformdirs' user cache dir for dobgen)."""
    env = os.environ.get(CACHE_ENV)
    if env:  # absolute: make and the SIL VM run in other directories
        return Path(env).expanduser().absolute()
    import platformdirs

    return Path(platformdirs.user_cache_dir("dobgen", appauthor=False))


def unity_src() -> Path:
    """Unity's ``src/`` (unity.c, unity.h) in the cache; fetched by ``dobgen setup``."""
    d = cache_dir() / "unity" / "src"
    if not (d / "unity.c").exists():
        raise ResourceError(f"Unity not found in {d}: run `dobgen setup` (or scripts/setup.sh)")
    return d


def guest_dir() -> Path:
    """The SIL guest kernel and its modules (``vmlinuz``, ``kver``, ``modroot/``).

    Fetched by ``dobgen setup``.
    """
    return cache_dir() / "guest"
