"""The code style the project keeps: ruff format and ruff lint (line length 100, pyproject.toml),
and mypy on the public API (the modules a user imports)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PY_TREES = ["generator", "tests", "bench", "scripts", "examples"]
PUBLIC = [
    "generator/dobgen/__init__.py",
    "generator/dobgen/api/__init__.py",
    "generator/dobgen/api/models.py",
    "generator/dobgen/api/verification.py",
    "generator/dobgen/interop.py",
    "generator/dobgen/lti.py",
    "generator/dobgen/errors.py",
]


def _tool(name: str) -> str:
    exe = Path(sys.executable).parent / name
    if not exe.exists():
        pytest.fail(f"{name} is not installed in the venv (the dev extra installs it)")
    return str(exe)


def _run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_ruff_format():
    r = _run([_tool("ruff"), "format", "--check", *PY_TREES])
    assert r.returncode == 0, "files ruff format would change:\n" + r.stdout[-4000:]


def test_ruff_lint():
    r = _run([_tool("ruff"), "check", "--output-format", "concise", *PY_TREES])
    assert r.returncode == 0, "ruff check:\n" + r.stdout[-6000:]


def test_mypy_public_api():
    r = _run([_tool("mypy"), "--ignore-missing-imports", "--follow-imports=silent", *PUBLIC])
    assert r.returncode == 0, "mypy:\n" + r.stdout[-4000:]
