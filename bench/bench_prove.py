"""The `dobgen prove` table over every example x format x realization, and the C cost table.

Designs each example once (``dobgen design``; a design.json already in ``--designs`` is
reused), generates every format (q31, q15, float32) in every realization the example allows
(dense, modal, sos; a structure codegen refuses is listed with its reason), proves each
directory and prints one Markdown row per directory: alarms, ACSL properties proven, the
EVA time, the saturation certificate (fixed point: worst node bound / full scale, exact
partial-sum horizon, time) and the result.  ``--cost`` instead prints the instructions per
step of ``dobgen pil`` at -O2 and -Os on both cores for every format x realization of the
examples given, with the -Os / -O2 ratio (two builds of the same code in this process).

    python bench/bench_prove.py --designs out/designs --work out/prove [EXAMPLE ...]
    python bench/bench_prove.py --designs out/designs --work out/prove --cost hdd_discrete

A generated directory in ``--work`` is reused only when a stamp beside it shows that this
code generator (codegen/, templates, runtime: a hash) and this design.json wrote it.
Exit status 1 when a proof fails (the table is printed all the same).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from dobgen.codegen.generate import generate
from dobgen.errors import DobgenError
from dobgen.verify.pil import run_pil
from dobgen.verify.prove import prove

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = (
    "hdd",
    "hdd_discrete",
    "hdd_convex",
    "hdd_mslimit",
    "hdd_peak",
    "hdd_frd",
    "hdd_population",
    "hdd_population_hinf",
    "ois",
    "ois_convex",
)
FORMATS = ("q31", "q15", "float32")
REALIZATIONS = ("sos", "modal", "dense")


def _design(name: str, designs: Path) -> Path:
    out = designs / name
    if not (out / "design.json").exists():
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        cmd = [sys.executable, "-m", "dobgen", "design", str(ROOT / "examples" / f"{name}.toml")]
        r = subprocess.run([*cmd, "--out", str(out), "-q"], env=env, capture_output=True, text=True)
        if r.returncode != 0 or not (out / "design.json").exists():
            raise SystemExit(f"dobgen design {name} failed (exit {r.returncode}):\n{r.stderr}")
    return out / "design.json"


def tree_stamp() -> str:
    """A hash of the files that write the generated C (the code generator, its templates and
    the runtime): a generated directory is reused only when these were the same."""
    h = hashlib.sha256()
    for sub in ("generator/dobgen/codegen", "templates", "firmware"):
        for f in sorted((ROOT / sub).rglob("*")):
            if f.is_file() and "__pycache__" not in f.parts:
                h.update(str(f.relative_to(ROOT)).encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def _generated(dj: Path, work: Path, name: str, fmt: str, real: str) -> Path | str:
    d = work / f"{name}-{fmt}-{real}"
    stamp = work / f"{d.name}.stamp"
    key = f"{tree_stamp()} {hashlib.sha256(dj.read_bytes()).hexdigest()}"
    if (d / "model.json").exists() and stamp.exists() and stamp.read_text() == key:
        return d
    if d.exists():
        shutil.rmtree(d)
    try:
        generate(dj, fmt, d, realization=real)
    except DobgenError as e:  # a structure this DO does not admit, stated in the table
        return str(e).splitlines()[0]
    stamp.write_text(key)
    return d


def prove_table(names, designs: Path, work: Path) -> tuple[list[str], bool]:
    rows = [
        "| example | format | realization | alarms | proven | EVA s | certificate "
        "(worst node / full scale, horizon, s) | result |",
        "|---|---|---|---:|---:|---:|---|---|",
    ]
    ok = True
    for name in names:
        dj = _design(name, designs)
        for fmt in FORMATS:
            for real in REALIZATIONS:
                d = _generated(dj, work, name, fmt, real)
                if isinstance(d, str):
                    rows.append(f"| {name} | {fmt} | {real} | - | - | - | not generated: {d} | - |")
                    continue
                t0 = time.perf_counter()
                r = prove(d)
                dt = time.perf_counter() - t0
                b = r.saturation
                cert = (
                    "- (float32)"
                    if b is None
                    else f"{'certified' if b.certified else '**not certified**'} "
                    f"{b.worst_bound:.10f}, N = {b.horizon}, {dt - r.eva_seconds:.1f}"
                )
                ok &= r.passed
                rows.append(
                    f"| {name} | {fmt} | {real} | {len(r.alarms)} | {r.proven}/{r.total} | "
                    f"{r.eva_seconds:.1f} | {cert} | {'PROVEN' if r.passed else '**NOT PROVEN**'} |"
                )
                print(rows[-1], file=sys.stderr, flush=True)
    return rows, ok


def cost_table(names, designs: Path, work: Path) -> list[str]:
    rows = [
        "| example | controller | M4F -O2 | M4F -Os | Os/O2 | M0 -O2 | M0 -Os | Os/O2 | "
        "worst M4F -O2 / -Os | worst M0 -O2 / -Os |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name in names:
        dj = _design(name, designs)
        for fmt in FORMATS:
            for real in REALIZATIONS:
                d = _generated(dj, work, name, fmt, real)
                if isinstance(d, str):
                    continue
                o2 = {r.target: r for r in run_pil(d, ("m4f", "m0"), opt="-O2")}
                os_ = {r.target: r for r in run_pil(d, ("m4f", "m0"), opt="-Os")}
                if not all(r.passed for r in (*o2.values(), *os_.values())):
                    raise SystemExit(f"PIL mismatch in {d}")
                cells = []
                for t in ("m4f", "m0"):
                    a, b = o2[t].instructions_per_step, os_[t].instructions_per_step
                    cells += [f"{a:.1f}", f"{b:.1f}", f"{b / a:.3f}"]
                worst = [
                    f"{o2[t].worst_instructions} / {os_[t].worst_instructions}"
                    for t in ("m4f", "m0")
                ]
                rows.append(f"| {name} | {fmt} {real} | " + " | ".join(cells + worst) + " |")
                print(rows[-1], file=sys.stderr, flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("examples", nargs="*", default=list(EXAMPLES))
    ap.add_argument("--designs", type=Path, required=True, help="design.json cache (per example)")
    ap.add_argument("--work", type=Path, required=True, help="generated directories")
    ap.add_argument("--cost", action="store_true", help="PIL -O2 / -Os table instead")
    a = ap.parse_args(argv)
    a.designs.mkdir(parents=True, exist_ok=True)
    a.work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if a.cost:
        rows, ok = cost_table(a.examples, a.designs, a.work), True
    else:
        rows, ok = prove_table(a.examples, a.designs, a.work)
    print("\n".join(rows))
    print(f"\n({len(rows) - 2} rows, {time.perf_counter() - t0:.0f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
