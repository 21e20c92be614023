"""The examples shipped with dobgen: specs, the measured data they name, the quickstart notebook.

They are the repository's ``examples/`` folder, shipped as package data like the templates
(:func:`dobgen.app.resources.examples_dir`).  An example is a spec (``hdd_discrete``: the file
``hdd_discrete.toml``, with every data file it names, e.g. ``plant.frd``) or a notebook
(``quickstart``: ``quickstart.ipynb`` with every spec it opens).  ``dobgen example NAME``
copies one into a new folder.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from dobgen.app.outdir import prepare_output
from dobgen.app.resources import examples_dir
from dobgen.errors import UsageError

__all__ = ["example_names", "example_files", "describe", "write_example"]

_TOML_IN_NOTEBOOK = re.compile(r"([A-Za-z0-9_]+\.toml)")


def example_names() -> list[str]:
    """Every example shipped: the spec and notebook names, sorted."""
    d = examples_dir()
    return sorted(p.stem for p in d.iterdir() if p.suffix in (".toml", ".ipynb") and p.is_file())


def _data_files(spec: Path) -> list[str]:
    """The data files a spec names (``plant.frd``, ``population.variants[].frd``; for a
    multi-actuator spec ``controllers.*.file``, ``multirate.filters.*.file``,
    ``disturbances.rro_file`` and ``drive.notice``): plain names in the examples folder."""
    data = tomllib.loads(spec.read_text())
    names = [data.get("plant", {}).get("frd")]
    names += [v.get("frd") for v in data.get("population", {}).get("variants", [])]
    for table in (data.get("controllers"), data.get("multirate", {}).get("filters")):
        if isinstance(table, dict):
            names += [d.get("file") for d in table.values() if isinstance(d, dict)]
    names += [data.get("disturbances", {}).get("rro_file"), data.get("drive", {}).get("notice")]
    out: list[str] = []
    for n in names:
        if isinstance(n, str) and n == Path(n).name and n not in out:
            out.append(n)
    return out


def example_files(name: str) -> list[Path]:
    """The files of example ``name``, the spec or notebook first.

    Raises
    ------
    dobgen.errors.UsageError
        The name is not a shipped example (the message lists them).
    """
    d = examples_dir()
    if name not in example_names():
        raise UsageError("NAME", f"no example {name!r}; examples: {', '.join(example_names())}")
    spec, book = d / f"{name}.toml", d / f"{name}.ipynb"
    if spec.is_file():
        out = [spec] + [d / f for f in _data_files(spec)]
    else:
        specs = sorted(set(_TOML_IN_NOTEBOOK.findall(book.read_text())))
        out = [book] + [d / s for s in specs if (d / s).is_file()]
        for s in specs:
            if (d / s).is_file():
                out += [d / f for f in _data_files(d / s)]
    seen: list[Path] = []
    for p in out:
        if p not in seen:
            seen.append(p)
    return seen


def describe(name: str) -> str:
    """One line about example ``name``: its spec's ``description`` (notebooks: their title)."""
    first = example_files(name)[0]
    if first.suffix == ".toml":
        return str(tomllib.loads(first.read_text()).get("description", ""))
    return "notebook: " + ", ".join(p.name for p in example_files(name)[1:] if p.suffix == ".toml")


def write_example(name: str, out: str | Path | None = None, force: bool = False) -> list[Path]:
    """Copy example ``name`` into the folder ``out`` (default: ``./NAME``).

    The folder is checked like every ``--out`` folder (:mod:`dobgen.app.outdir`): new, empty
    or written by dobgen before; files dobgen did not write are never overwritten.

    Returns
    -------
    list of pathlib.Path
        The files written (the spec or notebook first).
    """
    files = example_files(name)
    target = Path(out) if out is not None else Path(name)
    od = prepare_output(target, "example", force)
    with od.staging() as tmp:
        for f in files:
            (tmp / f.name).write_bytes(f.read_bytes())
    return [target / f.name for f in files]
