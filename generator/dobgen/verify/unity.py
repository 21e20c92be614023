"""``dobgen test DIR``: build a generated controller's Unity tests with gcc and run them,
once plainly and once under ASan/UBSan.

The folder is checked first (no symbolic link, FIFO or device anywhere inside it:
:func:`dobgen.app.folders.checked_folder`) and its ``build`` directory is made afresh without
following a link, so the tests always run on binaries built from the folder's sources.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from dobgen.app.folders import checked_folder, scratch_dir
from dobgen.app.resources import ResourceError, unity_src
from dobgen.errors import VerificationError

__all__ = ["UNITY_SUMMARY", "TIMEOUT_S", "TestRun", "unity_dir", "run_make", "run_tests"]

UNITY_SUMMARY = re.compile(r"^(\d+) Tests (\d+) Failures (\d+) Ignored", re.M)
# one make target: a few seconds of gcc unloaded (the ASan build is the longest); 60 x that
# leaves room for a host five times slower and busy, while a hung test binary still ends
TIMEOUT_S = 600


@dataclass(frozen=True)
class TestRun:
    passed: int
    failed: int
    ignored: int
    output: str


def unity_dir() -> Path:

    try:
        return unity_src()
    except ResourceError as e:
        raise VerificationError(str(e)) from None


def run_make(d: Path, target: str) -> TestRun:
    if shutil.which("make") is None or shutil.which("gcc") is None:
        raise VerificationError("make and gcc are required for `dobgen test`")
    try:
        r = subprocess.run(
            ["make", "-s", "-C", str(d), target, f"UNITY_DIR={unity_dir()}"],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        raise VerificationError(f"`make {target}` in {d} timed out after {TIMEOUT_S} s") from None
    out = r.stdout + r.stderr
    m = UNITY_SUMMARY.findall(out)
    if not m:
        raise VerificationError(
            f"`make {target}` in {d} produced no Unity summary (exit {r.returncode}):\n"
            + out[-3000:]
        )
    tests, fails, ign = (int(x) for x in m[-1])
    if r.returncode != 0 and fails == 0:
        fails = 1
    return TestRun(tests - fails - ign, fails, ign, out)


def run_tests(d: str | Path) -> list[TestRun]:
    """Run ``make test`` and ``make test-san`` in the checked folder ``d`` (a fresh build)."""
    d = checked_folder(d, "the test folder")
    if not (d / "Makefile").is_file():
        raise VerificationError(f"{d} has no Makefile: is it a `dobgen codegen` output directory?")
    scratch_dir(d, "build")  # a stale or planted binary is never run
    return [run_make(d, "test"), run_make(d, "test-san")]
