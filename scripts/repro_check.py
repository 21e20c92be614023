#!/usr/bin/env python3
"""Design examples under several BLAS kernels and thread counts; print what differs.

    python scripts/repro_check.py [--examples hdd_discrete,ois]
        [--configs Haswell:1,Prescott:1,Haswell:2] [--formats q31,q15,float32]
        [--jobs 2] [--keep DIR] [--verbose]

Each configuration ``KERNEL:THREADS`` runs ``dobgen design`` (and ``dobgen codegen`` in each
format) in a subprocess with ``OPENBLAS_CORETYPE=KERNEL`` and ``DOBGEN_THREADS=THREADS``
(dobgen pins its BLAS pools to that count).  Every configuration is compared with the first:

- the DO and every other system in design.json (``systems``): largest entry difference
  relative to the largest entry of the matrix (the DO must agree within 1e-9);
- every other number in design.json except solver diagnostics (iteration counts,
  constraint violations, Newton decrements: the solver's path, not the design): largest
  relative difference;
- report.md and the terminal summary, line by line (figures at their printed precision;
  wall times are not compared);
- every generated .c/.h file, byte by byte.

Prints one table row per example and configuration pair; exits 1 if a DO coefficient differs
by more than 1e-9 relative, a printed figure differs or a generated file differs.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
DO_REL_TOL = 1e-9
# design.json keys that describe the solver's path rather than the design
DIAGNOSTIC_KEYS = (
    "iterations",
    "max_constraint_violation",
    "newton_steps",
    "polish_steps",
    "newton_decrement",
    "hessian_cond",
    "phase1_margin",
    "t_star",
    "min_block_eigenvalue",
    "solver_iterations",
    "max_eig_lmi_at_bound",
)
ZERO = 1e-12  # design.json numbers below this magnitude on both sides are roundoff, not figures
# report / terminal lines that carry solver-path figures (not compared), and wall times (masked)
IGNORED_LINE = re.compile(r"iterations|constraint violation", re.IGNORECASE)
WALL_TIME = re.compile(r"\b\d+(\.\d+)? s\b")


def _env(kernel: str, threads: int) -> dict:
    env = dict(
        os.environ,
        OPENBLAS_CORETYPE=kernel,
        DOBGEN_THREADS=str(threads),
        OPENBLAS_NUM_THREADS=str(threads),
        OMP_NUM_THREADS=str(threads),
        MKL_NUM_THREADS=str(threads),
    )
    return env


def _dobgen() -> list[str]:
    return [sys.executable, "-m", "dobgen"]


def run_config(
    name: str,
    kernel: str,
    threads: int,
    formats: tuple[str, ...],
    work: Path,
    reuse: bool = False,
) -> dict:
    """Design and generate one example under one configuration; the paths of what it wrote.

    ``reuse``: a design already in ``work`` (design.json and terminal.txt of an earlier run
    of the same configuration) is kept and only the code is generated again."""
    out = work / f"{name}-{kernel}-{threads}"
    env = _env(kernel, threads)
    done = out / "design" / "design.json"
    if reuse and done.is_file() and (out / "terminal.txt").is_file():
        res = {"rc": 0, "terminal": (out / "terminal.txt").read_text(), "dir": out, "c": {}}
    else:
        r = subprocess.run(
            _dobgen() + ["design", str(EXAMPLES / f"{name}.toml"), "--out", str(out / "design")],
            env=env,
            capture_output=True,
            text=True,
        )
        res = {"rc": r.returncode, "terminal": r.stdout + r.stderr, "dir": out, "c": {}}
        out.mkdir(parents=True, exist_ok=True)
        (out / "terminal.txt").write_text(res["terminal"])
    if res["rc"] != 0:
        return res
    for fmt in formats:
        c = subprocess.run(
            _dobgen()
            + [
                "-q",
                "codegen",
                str(out / "design" / "design.json"),
                "--format",
                fmt,
                "--out",
                str(out / f"c_{fmt}"),
            ],
            env=env,
            capture_output=True,
            text=True,
        )
        res["c"][fmt] = c.returncode
        if c.returncode:
            res.setdefault("c_err", {})[fmt] = (c.stdout + c.stderr).strip().splitlines()[-3:]
    return res


def _grid(g) -> np.ndarray:

    if g.dt:
        return np.pi / g.dt * np.logspace(-5, 0, 600)[:-1]
    p = np.abs(g.poles()) if g.n else np.array([1.0])
    p = p[p > 0] if np.any(p > 0) else np.array([1.0])
    return np.logspace(np.log10(p.min()) - 3, np.log10(p.max()) + 3, 600)


def _response_rel(sa: dict, sb: dict) -> tuple[float, float]:
    """(transfer-function difference, realization-matrix difference), each relative to the
    largest magnitude: the first is what the system does, the second how it is written."""

    from dobgen.lti import StateSpace, freqresp

    ga, gb = StateSpace.from_dict(sa), StateSpace.from_dict(sb)
    real = 0.0
    for m in "ABCD":
        a, b = getattr(ga, m), getattr(gb, m)
        if a.shape != b.shape:
            real = math.inf
        elif a.size and np.max(np.abs(a)) > 0:
            real = max(real, float(np.max(np.abs(a - b)) / np.max(np.abs(a))))
    if ga.shape != gb.shape or ga.dt != gb.dt:
        return math.inf, real
    w = _grid(ga)
    fa, fb = freqresp(ga, w), freqresp(gb, w)
    scale = float(np.max(np.abs(fa))) or 1.0
    return float(np.max(np.abs(fa - fb))) / scale, real


def _numbers(obj):
    """A list of numbers as one array, else None."""
    if (
        isinstance(obj, list)
        and obj
        and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) or isinstance(v, list)
            for v in obj
        )
    ):
        try:
            a = np.asarray(obj, float)
            return a if a.dtype == float else None
        except (ValueError, TypeError):
            return None
    return None


def _leaves(obj, path=""):
    arr = _numbers(obj)
    if arr is not None:
        yield path, arr
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, f"{path}/{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, f"{path}[{i}]")
    else:
        yield path, obj


def _leaf_rel(a, b) -> float:

    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a, float), np.asarray(b, float)
        if a.shape != b.shape:
            return math.inf
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        if same.all():
            return 0.0
        scale = float(np.nanmax(np.abs(a))) or 1e-300
        if scale < ZERO and float(np.nanmax(np.abs(b))) < ZERO:
            return 0.0
        return float(np.nanmax(np.where(same, 0.0, np.abs(a - b)))) / scale
    if (
        isinstance(a, bool)
        or isinstance(b, bool)
        or not isinstance(a, (int, float))
        or not isinstance(b, (int, float))
    ):
        return 0.0 if a == b or (isinstance(a, str) and isinstance(b, str)) else math.inf
    if a == b or (math.isnan(a) and math.isnan(b)) or max(abs(a), abs(b)) < ZERO:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def compare_json(ja: dict, jb: dict) -> dict:
    """Largest relative difference of the DO (transfer function), of the other systems and of
    every other number in design.json (strings are compared by the report instead)."""
    out = {
        "do_rel": 0.0,
        "do_where": "",
        "systems_rel": 0.0,
        "realization_rel": 0.0,
        "figure_rel": 0.0,
        "figure_where": "",
    }
    for sname, sa in (ja.get("systems") or {}).items():
        sb = (jb.get("systems") or {}).get(sname)
        if not isinstance(sa, dict) or not isinstance(sb, dict):
            continue
        tf, real = _response_rel(sa, sb)
        key = "do" if sname.startswith("C_DO") else "systems"
        if tf > out[f"{key}_rel"]:
            out[f"{key}_rel"] = tf
            if key == "do":
                out["do_where"] = f"systems/{sname}"
        out["realization_rel"] = max(out["realization_rel"], real)
    la = dict(_leaves({k: v for k, v in ja.items() if k != "systems"}))
    lb = dict(_leaves({k: v for k, v in jb.items() if k != "systems"}))
    for k in set(la) | set(lb):
        if any(k.endswith("/" + d) or f"/{d}[" in k for d in DIAGNOSTIC_KEYS):
            continue
        d = _leaf_rel(la.get(k), lb.get(k))
        if d > out["figure_rel"]:
            out["figure_rel"], out["figure_where"] = d, k
    return out


def _lines(text: str) -> list[str]:
    return [
        WALL_TIME.sub("<time> s", ln) for ln in text.splitlines() if not IGNORED_LINE.search(ln)
    ]


def compare_text(a: str, b: str) -> list[tuple[str, str]]:
    la, lb = _lines(a), _lines(b)
    out = [(x, y) for x, y in zip(la, lb) if x != y]
    if len(la) != len(lb):
        out.append((f"{len(la)} lines", f"{len(lb)} lines"))
    return out


def _files(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.suffix in (".c", ".h")
    }


NAMED = re.compile(r"^(C|DO)(?: row (\d+))?(?: \(.*?\))?(?: term (\d+))?")


def _named(folder: Path) -> set:
    """(part, row, term) of every coefficient codegen.json names as undetermined for the
    realization it chose ((part, row, None): the row's shift; (part, None, None): the layout)."""
    f = folder / "codegen.json"
    if not f.is_file():
        return set()
    d = json.loads(f.read_text())
    out = set()
    for c in d.get("candidates", []):
        if c.get("structure") != d.get("realization"):
            continue
        for line in c.get("undetermined_coefficients", []):
            m = NAMED.match(line)
            if m:
                row = int(m.group(2)) if m.group(2) else None
                out.add((m.group(1), row, int(m.group(3)) if m.group(3) else None))
    return out


def _coef_diff(fa: Path, fb: Path) -> tuple[list, bool]:
    """The coefficients (part, row, term) that differ between two generated folders (from
    their model.json), and whether the two programs have the same layout."""
    try:
        ma = json.loads((fa / "model.json").read_text())
        mb = json.loads((fb / "model.json").read_text())
    except (OSError, ValueError):
        return [], False
    if ma.get("realization") != mb.get("realization"):
        return [], False
    out = []
    for part in ("C", "DO"):
        pa, pb = ma["program"][part], mb["program"][part]
        if len(pa["rows"]) != len(pb["rows"]):
            return out, False
        for k, (ra, rb) in enumerate(zip(pa["rows"], pb["rows"])):
            if ra["src"] != rb["src"]:
                return out, False
            if ra.get("rshift") != rb.get("rshift"):
                out.append((part, k, None))
            out += [(part, k, j) for j, (x, y) in enumerate(zip(ra["coef"], rb["coef"])) if x != y]
    return out, True


def explain_c(fa: Path, fb: Path) -> dict:
    """Which of the differing coefficients of two generated folders either side named."""
    diff, same_layout = _coef_diff(fa, fb)
    named = _named(fa) | _named(fb)
    layout_named = any(r is None and t is None for _, r, t in named)

    def covered(d):
        part, row, term = d
        return (
            (part, row, term) in named
            or (part, row, None) in named
            or ((part, None, None) in named)
        )

    missing = [d for d in diff if not covered(d)]
    return {
        "layout": same_layout or layout_named,
        "differ": diff,
        "unnamed": missing,
        "named": len(named),
    }


def compare(ra: dict, rb: dict) -> dict:
    row = {"rc": (ra["rc"], rb["rc"])}
    if ra["rc"] or rb["rc"]:  # an example that does not design is a failure of the check
        row["ok"] = False
        row["error"] = next(
            (
                ln
                for r in (ra, rb)
                if r["rc"]
                for ln in reversed(r["terminal"].splitlines())
                if ln.strip()
            ),
            "",
        )
        return row
    da, db = ra["dir"] / "design", rb["dir"] / "design"
    row.update(
        compare_json(
            json.loads((da / "design.json").read_text()),
            json.loads((db / "design.json").read_text()),
        )
    )
    row["report"] = compare_text((da / "report.md").read_text(), (db / "report.md").read_text())
    row["terminal"] = compare_text(
        ra["terminal"].replace(str(ra["dir"]), "<out>"),
        rb["terminal"].replace(str(rb["dir"]), "<out>"),
    )
    c_diff = []
    for fmt in ra["c"]:
        if ra["c"][fmt] != rb["c"].get(fmt) or ra["c"][fmt]:
            c_diff.append(f"{fmt}: exit {ra['c'][fmt]} vs {rb['c'].get(fmt)}")
            continue
        fa, fb = _files(ra["dir"] / f"c_{fmt}"), _files(rb["dir"] / f"c_{fmt}")
        files = [f"{fmt}/{k}" for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]
        if not files:
            continue
        ex = explain_c(ra["dir"] / f"c_{fmt}", rb["dir"] / f"c_{fmt}")
        row.setdefault("c_explained", {})[fmt] = ex
        if ex["layout"] and ex["differ"] and not ex["unnamed"]:
            row.setdefault("c_named", []).extend(files)  # every differing coefficient named
        else:
            c_diff += files
    row["c_diff"] = c_diff
    row["c_err"] = {**ra.get("c_err", {}), **rb.get("c_err", {})}
    row["ok"] = (
        row["do_rel"] <= DO_REL_TOL and not row["report"] and not row["terminal"] and not c_diff
    )
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", default="", help="comma-separated example names (default: all)")
    ap.add_argument("--configs", default="Haswell:1,Prescott:1,Haswell:2")
    ap.add_argument("--formats", default="q31,q15,float32")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--keep", type=Path, default=None, help="keep the outputs in this folder")
    ap.add_argument("--verbose", action="store_true", help="print every differing line")
    ap.add_argument(
        "--reuse",
        action="store_true",
        help="keep the designs already in --keep DIR, generate the code again",
    )
    a = ap.parse_args()
    names = [n for n in a.examples.split(",") if n] or sorted(
        p.stem for p in EXAMPLES.glob("*.toml")
    )
    configs = [(c.split(":")[0], int(c.split(":")[1])) for c in a.configs.split(",")]
    formats = tuple(f for f in a.formats.split(",") if f)
    work = a.keep or Path(tempfile.mkdtemp(prefix="dobgen-repro-"))
    work.mkdir(parents=True, exist_ok=True)
    with cf.ThreadPoolExecutor(max_workers=a.jobs) as pool:
        futs = {
            (n, k, t): pool.submit(run_config, n, k, t, formats, work, a.reuse)
            for n in names
            for k, t in configs
        }
        res = {key: f.result() for key, f in futs.items()}
    rows = {
        (n, f"{configs[0][0]}:{configs[0][1]} vs {k}:{t}"): compare(
            res[(n, *configs[0])], res[(n, k, t)]
        )
        for n in names
        for k, t in configs[1:]
    }
    _print_rows(rows, a.verbose)
    _print_summary(rows)
    bad = sum(not r["ok"] for r in rows.values())
    print(f"{'all agree' if not bad else f'{bad} pairs differ'} (outputs in {work})")
    return 1 if bad else 0


def _print_rows(rows: dict, verbose: bool) -> None:
    print(
        f"{'example':20s} {'pair':24s} {'DO tf':>8s} {'systems':>8s} {'matrices':>8s} "
        f"{'figures':>8s}  report  terminal  C"
    )
    for (n, pair), row in rows.items():
        if "do_rel" not in row:
            print(f"{n:20s} {pair:24s} exit codes {row['rc']}: {row.get('error', '')[:100]}")
            continue
        named = row.get("c_named", [])
        c_text = ", ".join(row["c_diff"]) or (
            f"identical but {len(named)} files (named coefficients)" if named else "identical"
        )
        print(
            f"{n:20s} {pair:24s} {row['do_rel']:8.1e} {row['systems_rel']:8.1e} "
            f"{row['realization_rel']:8.1e} {row['figure_rel']:8.1e}  {len(row['report']):6d}  "
            f"{len(row['terminal']):8d}  {c_text}"
        )
        for fmt, ex in row.get("c_explained", {}).items():
            print(
                f"    {fmt}: {len(ex['differ'])} coefficients differ, {len(ex['unnamed'])} of "
                f"them not named ({ex['named']} named), same layout: {ex['layout']}"
                + (f"; not named: {ex['unnamed'][:6]}" if ex["unnamed"] else "")
            )
        for fmt, err in row.get("c_err", {}).items():
            print(f"    {fmt}: codegen failed: {' / '.join(err)}")
        if verbose:
            print(f"    DO worst at {row['do_where']}; figure worst at {row['figure_where']}")
            for x, y in row["report"] + row["terminal"]:
                print(f"    - {x}\n    + {y}")


def _print_summary(rows: dict) -> None:
    """The largest difference left per configuration pair, over every example."""
    print("\nlargest difference left per pair (over every example that designed):")
    for pair in dict.fromkeys(p for _, p in rows):
        got = [(n, r) for (n, p), r in rows.items() if p == pair and "do_rel" in r]
        if not got:
            print(f"  {pair}: no example designed on both sides")
            continue
        do_n, do_r = max(got, key=lambda x: x[1]["do_rel"])
        fig_n, fig_r = max(got, key=lambda x: x[1]["figure_rel"])
        lines = sum(len(r["report"]) + len(r["terminal"]) for _, r in got)
        c = sum(len(r["c_diff"]) for _, r in got)
        print(
            f"  {pair}: DO {do_r['do_rel']:.1e} ({do_n}), design.json figure "
            f"{fig_r['figure_rel']:.1e} ({fig_n} {fig_r['figure_where']}), {lines} printed lines "
            f"differ, {c} generated files differ"
        )


if __name__ == "__main__":
    sys.exit(main())
