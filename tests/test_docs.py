"""The documentation: the Sphinx site built with warnings as errors, the public API's numpydoc
docstrings, and the README's shape (size, first commands, links, vocabulary).

The site build executes the quickstart notebook (a design, its C and its Unity tests), so it is
``slow``; the docstring and README checks are fast.
"""

import html
import importlib
import inspect
import os
import re
import subprocess
import sys

import pytest

import dobgen
import dobgen.api
import dobgen.errors
from conftest import ROOT

DOCS = ROOT / "docs"
README = ROOT / "README.md"
ENV = {
    **os.environ,
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "DOBGEN_PROGRESS": "0",
}

# Build warnings known today, each with the docstring change that removes it.  A warning not
# listed fails the build test; while any listed warning remains, the build test is an expected
# failure naming them (an entry whose warning is gone is named too, to be removed here; the
# files are edited by others, so a fix there must not turn this test red).
KNOWN_WARNINGS: dict[str, str] = {}  # none today

# numpydoc.validate codes every public function must pass: a docstring with a summary, every
# parameter documented with a type and none unknown, a Returns section when it returns a value.
CODES = {"GL08", "SS01", "PR01", "PR02", "PR04", "RT01"}
KNOWN_DOCSTRING_GAPS: dict[str, str] = {}  # name -> what is missing


def _public_functions() -> list[str]:
    names = [f"dobgen.{n}" for n in dobgen.__all__ if n != "__version__"]
    names += [
        f"dobgen.api.{n}"
        for n in dobgen.api.__all__
        if n not in dobgen.__all__ and not isinstance(getattr(dobgen.api, n), type)
    ]
    # the other modules the reference documents member by member (``dobgen-members``)
    for module in sorted(_member_pages() - {"dobgen", "dobgen.api"}):
        mod = importlib.import_module(module)
        names += [
            f"{module}.{n}"
            for n in mod.__all__
            if inspect.isfunction(getattr(mod, n)) and not n.startswith("_")
        ]
    return names


def _member_pages() -> set[str]:
    text = "\n".join(p.read_text() for p in sorted((DOCS / "reference").glob("*.rst")))
    return set(re.findall(r"^\.\. dobgen-members:: (\S+)", text, re.MULTILINE))


def _public_classes() -> list[str]:
    return [
        f"dobgen.api.{n}" for n in dobgen.api.__all__ if isinstance(getattr(dobgen.api, n), type)
    ]


def _known(name: str, gaps: dict) -> list:
    # not strict: the docstrings are edited by others; a fixed one shows as XPASS, to be removed
    return [pytest.mark.xfail(strict=False, reason=gaps[name])] if name in gaps else []


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=_known(n, KNOWN_DOCSTRING_GAPS)) for n in _public_functions()]
)
def test_public_function_has_a_numpydoc_docstring(name):
    from numpydoc.validate import validate

    # the package's API validated in dobgen.api: numpydoc would read ``dobgen.codegen`` as the
    # subpackage
    short = name.removeprefix("dobgen.")
    where = f"dobgen.api.{short}" if short in dobgen.__all__ else name
    errors = [(code, msg) for code, msg in validate(where)["errors"] if code in CODES]
    assert not errors, f"{name}: " + "; ".join(f"{c} {m}" for c, m in errors)


@pytest.mark.parametrize("name", _public_classes())
def test_public_class_has_a_docstring_with_a_summary(name):
    from numpydoc.validate import validate

    errors = [(c, m) for c, m in validate(name)["errors"] if c in {"GL08", "SS01"}]
    assert not errors, f"{name}: " + "; ".join(f"{c} {m}" for c, m in errors)


def test_the_docstring_check_sees_a_missing_section():
    """The check itself: a function without Parameters or Returns sections is reported."""
    from numpydoc.validate import validate

    codes = {c for c, _ in validate("test_docs._undocumented_example")["errors"]}
    assert {"PR01", "RT01"} <= codes


def _undocumented_example(x):
    """Twice x."""
    return 2 * x


def _warnings(text: str) -> list[str]:
    """Sphinx's warnings and errors (``path:line: WARNING: ...``), not the kernel's log lines."""
    return [line for line in text.splitlines() if re.search(r"\b(WARNING|ERROR|SEVERE):", line)]


@pytest.mark.slow
def test_docs_site_builds_with_warnings_as_errors(tmp_path):
    out = tmp_path / "html"
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-n", "-E", "-q", "-b", "html"]
    cmd += ["-d", str(tmp_path / "doctrees"), str(DOCS), str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=1800, cwd=ROOT)
    found = _warnings(r.stderr + r.stdout)
    unexpected = [w for w in found if not any(k in w for k in KNOWN_WARNINGS)]
    assert not unexpected, "\n".join(unexpected)
    stale = [k for k in KNOWN_WARNINGS if not any(k in w for w in found)]
    assert (r.returncode == 0) == (not found), (r.returncode, found)
    # what the generated pages hold: every API function, every command, every exit code, the
    # notebook with its outputs
    api = (out / "reference" / "api.html").read_text()
    for name in dobgen.__all__:
        if name != "__version__":
            assert f'id="dobgen.{name}"' in api, name
    cli = (out / "reference" / "cli.html").read_text()
    from dobgen.cli import main

    for name, command in main.commands.items():
        assert f'id="dobgen-{name}"' in cli, name
        for param in command.params:
            longest = max(getattr(param, "opts", []), key=len, default="")
            if longest.startswith("--"):
                assert f'id="cmdoption-dobgen-{name}-{longest[2:]}"' in cli, (name, longest)
    codes = (out / "reference" / "errors.html").read_text()
    for code, meaning in dobgen.errors.EXIT_CODES.items():
        assert html.escape(meaning, quote=False) in codes, code
    rendered = [p for p in out.rglob("*.html") if PROCESS_WORDS.search(p.read_text())]
    assert not rendered, rendered  # docstrings and command help included
    notebook = (out / "examples" / "quickstart.html").read_text()
    assert "passed, 0 failed" in notebook and notebook.count("<img") >= 3
    if found:
        remaining = sorted({v for k, v in KNOWN_WARNINGS.items() if k not in stale})
        gone = f" (gone, remove from KNOWN_WARNINGS: {stale})" if stale else ""
        pytest.xfail(f"{len(found)} known warnings remain: " + "; ".join(remaining) + gone)


# README


def test_readme_is_at_most_12_kb_and_starts_with_the_two_commands():
    text = README.read_text()
    assert len(text.encode()) <= 12 * 1024, len(text.encode())
    first = text.split("```")[1]  # the first code block
    lines = [line for line in first.splitlines()[1:] if line.strip()]
    assert len(lines) == 2, lines
    assert lines[0].startswith("bash scripts/setup.sh && .venv/bin/dobgen design examples/hdd.toml")
    assert lines[1].startswith("bash scripts/test.sh")
    assert (ROOT / "scripts" / "setup.sh").exists() and (ROOT / "scripts" / "test.sh").exists()
    assert (ROOT / "examples" / "hdd.toml").exists()


def test_readme_links_resolve_and_include_the_docs_and_the_results():
    text = README.read_text()
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [link for link in links if "://" not in link]
    missing = [link for link in local if not (ROOT / link).exists()]
    assert not missing, missing
    assert "bench/RESULTS.md" in local and "LICENSE" in local
    pages = {p.name for p in DOCS.glob("*.md") if p.name != "index.md"}
    assert pages <= {link.removeprefix("docs/") for link in local}, pages


PROCESS_WORDS = re.compile(r"\bissue\s*#?\d+|\breview findings?\b|\bsessions?\b", re.IGNORECASE)


def test_no_process_vocabulary_in_readme_and_docs():
    pages = [p for p in DOCS.rglob("*") if p.suffix in (".md", ".rst", ".py")]
    files = [README, *sorted(p for p in pages if "examples" not in p.relative_to(DOCS).parts)]
    hits = [
        f"{f.relative_to(ROOT)}:{i}: {line.strip()}"
        for f in files
        for i, line in enumerate(f.read_text().splitlines(), 1)
        if PROCESS_WORDS.search(line)
    ]
    assert not hits, "\n".join(hits)


def test_cli_page_exit_code_table_has_every_code_once():
    """docs/cli.md's exit-code table (read on GitHub) has one row per code of EXIT_CODES."""
    text = (DOCS / "cli.md").read_text()
    table = text.split("## Exit codes", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\|\s*(\d+)\s*\|", table, re.MULTILINE)
    assert sorted(map(int, rows)) == sorted(dobgen.errors.EXIT_CODES), rows


# classes of the reference pages that have no docstring of their own today
KNOWN_UNDOCUMENTED: set[str] = set()  # none today


def _reference_classes() -> list[str]:
    text = "\n".join(p.read_text() for p in sorted((DOCS / "reference").glob("*.rst")))
    return re.findall(r"^\.\. autoclass:: (\S+)", text, re.MULTILINE)


@pytest.mark.parametrize(
    "path",
    [
        pytest.param(p, marks=_known(p, dict.fromkeys(KNOWN_UNDOCUMENTED, "no docstring")))
        for p in _reference_classes()
    ],
)
def test_reference_class_has_its_own_docstring(path):
    """A dataclass without a docstring gets ``Name(field: type, ...)`` from dataclasses: that is
    the signature again, not documentation."""
    module, name = path.rsplit(".", 1)
    doc = (getattr(importlib.import_module(module), name).__doc__ or "").strip()
    assert doc and not doc.startswith(f"{name}("), path


def _figures(text: str) -> set[str]:
    """Decimal numbers with at least three significant digits (``24.14``, ``1.0033``)."""
    found = re.findall(r"(?<![\w.])\d+\.\d+(?![\w.])", text)
    return {n for n in found if len(n.replace(".", "").lstrip("0")) >= 3}


# a block a script writes into a page: ``<!-- NAME: what -->`` ... ``<!-- /NAME: what -->``
GENERATED_BLOCK = re.compile(r"<!-- ([\w-]+): [^>]*-->.*?<!-- /\1[:\s][^>]*-->", re.DOTALL)


def test_no_benchmark_figure_copied_into_readme_or_docs():
    """A figure of bench/RESULTS.md (written by bench/run_all.sh) is linked, never typed into
    the README or a docs page, where it would go stale at the next run (a block that a script
    writes between markers is that script's output, not typed)."""
    results = _figures((ROOT / "bench" / "RESULTS.md").read_text())
    assert len(results) > 20  # the check has figures to look for
    pages = [README, *sorted(DOCS.glob("*.md"))]
    typed = {p.name: GENERATED_BLOCK.sub("", p.read_text()) for p in pages}
    copied = {name: sorted(_figures(text) & results) for name, text in typed.items()}
    assert not any(copied.values()), {k: v for k, v in copied.items() if v}
