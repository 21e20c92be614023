#!/usr/bin/env python3
"""Record or check the SHA-256 of every example's design.json, report.md and generated C.

    python scripts/check_identical.py record FILE [--examples a,b] [--jobs N]
    python scripts/check_identical.py check FILE

Runs ``dobgen design`` on each example in examples/ (each spec in its own folder), then
``dobgen codegen`` in q31, q15 and float32 with the spec's realization, and hashes
design.json, report.md and every generated .c/.h/Makefile/model.json.  ``check`` exits 1
and names every file whose hash differs.  A refactoring that must not change behaviour
is checked by recording before and checking after, on the same machine.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
FORMATS = ("q31", "q15", "float32")
HASHED = (".c", ".h", ".json", ".md", ".dbc")


def _dobgen() -> list[str]:
    exe = ROOT / ".venv" / "bin" / "dobgen"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "dobgen"]


def _run(args: list[str], log: Path) -> int:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    with log.open("a") as fh:
        return subprocess.run(_dobgen() + ["-q"] + args, stdout=fh, stderr=fh, env=env).returncode


def _hash_tree(folder: Path, rel_to: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and (p.suffix in HASHED or p.name == "Makefile"):
            if p.name == ".dobgen-output":
                continue
            out[str(p.relative_to(rel_to))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def one_example(name: str, work: Path) -> dict[str, str]:
    spec = EXAMPLES / f"{name}.toml"
    out = work / name
    log = work / f"{name}.log"
    hashes: dict[str, str] = {}
    rc = _run(["design", str(spec), "--out", str(out / "design")], log)
    hashes[f"{name}/design.rc"] = str(rc)
    if rc != 0:
        return hashes
    for f in ("design.json", "report.md"):
        p = out / "design" / f
        if p.exists():
            hashes[f"{name}/design/{f}"] = hashlib.sha256(p.read_bytes()).hexdigest()
    for fmt in FORMATS:
        c_dir = out / f"c_{fmt}"
        rc = _run(
            ["codegen", str(out / "design" / "design.json"), "--format", fmt, "--out", str(c_dir)],
            log,
        )
        hashes[f"{name}/c_{fmt}.rc"] = str(rc)
        if rc == 0:
            hashes.update(_hash_tree(c_dir, work))
    return hashes


def collect(names: list[str], jobs: int) -> dict[str, str]:
    work = Path(tempfile.mkdtemp(prefix="dobgen-identical-"))
    result: dict[str, str] = {}
    with cf.ThreadPoolExecutor(max_workers=jobs) as pool:
        futs = {pool.submit(one_example, n, work): n for n in names}
        for fut in cf.as_completed(futs):
            print(f"  {futs[fut]}: done", file=sys.stderr, flush=True)
            result.update(fut.result())
    return dict(sorted(result.items()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("record", "check"))
    ap.add_argument("file", type=Path)
    ap.add_argument("--examples", default="", help="comma-separated example names (default: all)")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    names = [n for n in a.examples.split(",") if n] or sorted(
        p.stem for p in EXAMPLES.glob("*.toml")
    )
    if a.mode == "check":
        want = json.loads(a.file.read_text())
        names = [n for n in a.examples.split(",") if n] or sorted({k.split("/")[0] for k in want})
        want = {k: v for k, v in want.items() if k.split("/")[0] in names}
    got = collect(names, a.jobs)
    if a.mode == "record":
        a.file.write_text(json.dumps(got, indent=1) + "\n")
        print(f"recorded {len(got)} hashes of {len(names)} examples in {a.file}")
        return 0
    bad = sorted(k for k in set(want) | set(got) if want.get(k) != got.get(k))
    for k in bad:
        print(f"DIFFERS: {k}: {want.get(k, 'missing')} -> {got.get(k, 'missing')}")
    print(f"{len(want) - len(bad)} identical, {len(bad)} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
