#!/usr/bin/env python3
"""Record or check the SHA-256 of every example's design.json, report.md and generated C.

    python scripts/check_identical.py record FILE [--examples a,b] [--jobs N]
    python scripts/check_identical.py check FILE
    python scripts/check_identical.py design DIR [--examples a,b] [--tree T]
    python scripts/check_identical.py codegen DIR FILE [--tree T] [--jobs N]
    python scripts/check_identical.py compare FILE_A FILE_B

Runs ``dobgen design`` on each example in examples/ (each spec in its own folder), then
``dobgen codegen`` in q31, q15 and float32 with the spec's realization, and hashes
design.json, report.md and every generated .c/.h/Makefile/model.json.  ``check`` exits 1
and names every file whose hash differs.  A refactoring that must not change behaviour
is checked by recording before and checking after, on the same machine.

A change to the code generator alone is checked on fixed designs: ``design`` designs every
example once into DIR (DIR/<name>/design/design.json); ``codegen`` generates C from each of
them in every format with every realization (auto, dense, modal, sos) and two variants (a
re-discretized DO with tustin, a balanced truncation to two states fewer), and records the
hash of every output file, and of the exit code and error message of every refusal, in FILE;
``compare`` names every entry that differs between two such files.  ``--tree T`` runs the
dobgen of another checkout T (a ``git worktree``): T/generator on PYTHONPATH, T's
templates/, firmware/, sil/ and examples/ linked as its package data, so that two trees
compared on the same designs share nothing but the Python environment.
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


REALIZATIONS = ("auto", "dense", "modal", "sos")
TREE: Path | None = None  # --tree: another checkout's dobgen


def _dobgen() -> list[str]:
    if TREE is not None:
        return [sys.executable, "-m", "dobgen"]
    exe = ROOT / ".venv" / "bin" / "dobgen"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "dobgen"]


def _env() -> dict[str, str]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    if TREE is not None:
        env["PYTHONPATH"] = str(TREE / "generator")
    return env


def _use_tree(tree: Path) -> Path:
    """``tree`` resolved, its data folders linked in as its package data."""
    tree = tree.resolve()
    if not (tree / "generator" / "dobgen" / "__init__.py").is_file():
        raise SystemExit(f"--tree {tree}: no generator/dobgen in it")
    data = tree / "generator" / "dobgen" / "_data"
    for folder in ("templates", "firmware", "sil", "examples"):
        link = data / folder
        if not link.exists():
            link.symlink_to(tree / folder, target_is_directory=True)
        if link.resolve() != (tree / folder).resolve():
            raise SystemExit(f"--tree {tree}: {link} is not {tree / folder}")
    return tree


def _run(args: list[str], log: Path) -> int:
    with log.open("a") as fh:
        return subprocess.run(
            _dobgen() + ["-q"] + args, stdout=fh, stderr=fh, env=_env()
        ).returncode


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


def design_all(names: list[str], folder: Path, jobs: int) -> None:
    """Design each example once into folder/<name>/design (a log beside it)."""
    folder.mkdir(parents=True, exist_ok=True)

    def one(name: str) -> str:
        log = folder / f"{name}.design.log"
        log.write_text("")
        spec = (TREE or ROOT) / "examples" / f"{name}.toml"
        rc = _run(["design", str(spec), "--out", str(folder / name / "design")], log)
        return f"{name}: design exit {rc}"

    with cf.ThreadPoolExecutor(max_workers=jobs) as pool:
        for line in pool.map(one, names):
            print(f"  {line}", file=sys.stderr, flush=True)


def _variants(design: Path) -> list[tuple[str, list[str]]]:
    """(label, codegen arguments) of every case compared on one design."""
    cases = [
        (f"{fmt}_{r}", ["--format", fmt, "--realization", r])
        for fmt in FORMATS
        for r in REALIZATIONS
    ]
    data = json.loads(design.read_text())
    if data.get("domain") == "continuous":
        cases.append(("q31_tustin", ["--format", "q31", "--discretization", "tustin"]))
    n_do = len(data.get("systems", {}).get("C_DO_d", {}).get("A", []))
    if n_do > 3:
        cases.append((f"q31_order{n_do - 2}", ["--format", "q31", "--order", str(n_do - 2)]))
    return cases


def _refusal(log: Path) -> str:
    """The error message of a refused codegen (its last non-empty log lines)."""
    lines = [ln for ln in log.read_text().splitlines() if ln.strip()]
    return hashlib.sha256("\n".join(lines[-3:]).encode()).hexdigest()


def _cases(
    folder: Path, names: set[str] | None, every: set[str] | None
) -> list[tuple[str, str, Path, list[str]]]:
    """(example, label, design.json, codegen arguments) of every case compared."""
    out = []
    for design in sorted(folder.glob("*/design/design.json")):
        name = design.parent.parent.name
        if names is not None and name not in names:
            continue
        for label, args in _variants(design):
            if every is not None and name not in every and not label.endswith("_auto"):
                continue
            out.append((name, label, design, args))
    return sorted(out, key=lambda c: (_rank(c[1]), c[0]))


def _rank(label: str) -> int:
    """Cases that cover most of the code first (an interrupted run has compared those)."""
    fmt, _, how = label.partition("_")
    if how == "auto":
        return {"q31": 0, "float32": 1, "q15": 4}[fmt]
    if how in REALIZATIONS:
        return 5 if fmt == "q15" else 2
    return 3  # the tustin and order variants


def codegen_all(
    folder: Path,
    trees: list[Path | None],
    names: set[str] | None,
    every: set[str] | None,
    shard: tuple[int, int] = (0, 1),
    save: Path | None = None,
) -> dict:
    """Hash every codegen case of every design in folder, case by case in each tree (None: this
    checkout), so that an interrupted run has compared the same cases in every tree."""
    global TREE
    work = Path(tempfile.mkdtemp(prefix="dobgen-codegen-"))
    print(f"  outputs in {work}", file=sys.stderr, flush=True)
    result: dict[str, dict[str, str]] = {str(t): {} for t in trees}
    k, n = shard
    for name, label, design, args in _cases(folder, names, every)[k::n]:
        seen = []
        for i, tree in enumerate(trees):
            TREE = tree
            out = work / f"tree{i}" / name / f"c_{label}"
            log = work / f"tree{i}" / name / f"c_{label}.log"
            log.parent.mkdir(parents=True, exist_ok=True)
            log.write_text("")
            rc = _run(["codegen", str(design), *args, "--out", str(out)], log)
            got = {f"{name}/c_{label}.rc": str(rc)}
            if rc == 0:
                got.update(_hash_tree(out, work / f"tree{i}"))
            else:
                got[f"{name}/c_{label}.error"] = _refusal(log)
            result[str(tree)].update(got)
            seen.append(got)
        same = all(g == seen[0] for g in seen)
        verdict = "identical" if same else "DIFFERS"
        print(f"  {name} {label}: exit {seen[0][f'{name}/c_{label}.rc']}, {verdict}", flush=True)
        if save is not None:  # after every case: an interrupted run keeps what it compared
            save.write_text(json.dumps(result, indent=1) + "\n")
    return result


def compare(want: dict[str, str], got: dict[str, str]) -> int:
    bad = sorted(k for k in set(want) | set(got) if want.get(k) != got.get(k))
    for k in bad:
        print(f"DIFFERS: {k}: {want.get(k, 'missing')} -> {got.get(k, 'missing')}")
    print(f"{len(set(want) | set(got)) - len(bad)} identical, {len(bad)} differ")
    return 1 if bad else 0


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
    ap.add_argument("mode", choices=("record", "check", "design", "codegen", "compare"))
    ap.add_argument("file", type=Path, help="hash file (design, codegen: the designs' folder)")
    ap.add_argument("file2", type=Path, nargs="?", help="codegen: hash file; compare: 2nd file")
    ap.add_argument("--examples", default="", help="comma-separated example names (default: all)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--tree",
        type=Path,
        action="append",
        default=[],
        help="run the dobgen of this checkout (design: one; codegen: one or two, compared)",
    )
    ap.add_argument(
        "--every-realization",
        help="codegen: only these examples (comma-separated) get every realization, the others "
        "auto only (default: every example gets every realization)",
    )
    ap.add_argument("--shard", default="0/1", help="codegen: run every n-th case from k (k/n)")
    a = ap.parse_args()
    if a.mode == "design" and a.tree:
        global TREE
        TREE = _use_tree(a.tree[0])
    names = [n for n in a.examples.split(",") if n] or sorted(
        p.stem for p in EXAMPLES.glob("*.toml")
    )
    if a.mode in ("codegen", "compare") and a.file2 is None:
        ap.error(f"{a.mode} needs a second file")
    if a.mode == "design":
        design_all(names, a.file, a.jobs)
        return 0
    if a.mode == "codegen":
        trees = [_use_tree(t) for t in a.tree] or [None]
        every = None if a.every_realization is None else set(a.every_realization.split(","))
        only = {n for n in a.examples.split(",") if n} or None
        k, _, n = a.shard.partition("/")
        got = codegen_all(a.file, trees, only, every, (int(k), int(n)), a.file2)
        a.file2.write_text(json.dumps(got, indent=1) + "\n")
        print(f"recorded the hashes of {len(trees)} trees in {a.file2}")
        return compare(*got.values()) if len(got) == 2 else 0
    if a.mode == "compare":
        return compare(json.loads(a.file.read_text()), json.loads(a.file2.read_text()))
    if a.mode == "check":
        want = json.loads(a.file.read_text())
        names = [n for n in a.examples.split(",") if n] or sorted({k.split("/")[0] for k in want})
        want = {k: v for k, v in want.items() if k.split("/")[0] in names}
    got = collect(names, a.jobs)
    if a.mode == "record":
        a.file.write_text(json.dumps(got, indent=1) + "\n")
        print(f"recorded {len(got)} hashes of {len(names)} examples in {a.file}")
        return 0
    return compare(want, got)


if __name__ == "__main__":
    sys.exit(main())
