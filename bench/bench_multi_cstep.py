"""Instructions per PES sample of the generated multirate controller on emulated Cortex-M4F
(QEMU trace, exact), and the 3-sigma of the loop with the controller as it runs.

For the IEEJ 2022 dual-stage benchmark (outer controllers Cd_vcm, Cd_pzt at Ts = 19.841 us,
multirate filters Fm_vcm, Fm_pzt stepped twice per PES sample) with a DO, in every format and
realization: ``dobgen pil``'s count per PES sample, its mismatches, and its ratio to the
budget at 100 MHz (100e6 * Ts = 1984 instructions) and to the 1000-instruction target; the same
controller without the DO in the same process (the DO's own cost); a triple-stage variant (a
third channel: a copy of the PZT channel's controller and filter at 1/2 the gain, an assumption
that only shows that n is not hard-coded).

The DO: ``--do synthetic`` (a 3-state SIMO DO from e, the default: instructions only),
``--do FILE.json`` (a ``dobgen-multi-design`` v1 design.json, e.g. of ``dobgen design
examples/hdd_dual_stage.toml --out DIR``), ``--do design`` (designed here: minutes),
``--do FILE.pkl`` (a pickled ``dobgen.multi`` Design) or ``--do FILE.npz`` (A, B, C, D, dt;
inputs [e, v (n)]).  A designed DO goes through ``generate_multi``'s default: reduced in the
loop to the smallest order whose worst-case 3 sigma over the nine cases (exact, with the
format's coefficients) is within ``--tolerance`` of the unreduced float64 DO's
(``--order N``: that order); printed: the order, both 3 sigmas and their relative
difference, the orders tried, then the PIL count, its ratios and mismatches.  ``--sigma``: also
every block (outer controllers and filters too) with its coefficients as it runs.
``--loops FILE.pkl`` reuses pickled lifted loops of the nine cases (``(loops, figures)`` of
``dobgen.multi.design.baseline``), ``--no-pil`` skips the instruction counts.

    python bench/bench_multi_cstep.py [--do synthetic|FILE.json|design|FILE.pkl|FILE.npz]
        [--order N] [--tolerance 0.02] [--sigma] [--loops FILE.pkl] [--no-pil]
        [--formats q31,float32] [--realizations sos]
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from dobgen.codegen.multi_blocks import spec_from_problem
from dobgen.codegen.multi_compile import block_ss
from dobgen.codegen.multi_generate import generate_multi
from dobgen.codegen.multi_mimo import mimo_system
from dobgen.errors import CodegenError
from dobgen.lti import StateSpace
from dobgen.multi import hdd_dual_stage
from dobgen.multi.convex import Options
from dobgen.multi.design import baseline, design, figures_with_do
from dobgen.multi.design_file import do_system, read
from dobgen.verify.pil import run_pil

TARGET = 1000.0


def synthetic_do(ts: float, n: int) -> StateSpace:
    A = np.diag([0.9, 0.5, 0.8])
    A[0, 1] = 0.2
    C = np.array([[0.3, 0.1, -0.2], [0.05, 0.02, 0.01], [0.02, 0.01, 0.005]])[:n]
    return StateSpace(A, [[1.0], [0.5], [0.2]], C, np.array([[0.1], [0.02], [0.01]])[:n], ts)


def designed_do(p):

    t = time.time()
    d = design(p, Options(verbose=False))
    print(f"DO designed in {time.time() - t:.0f} s: order {d.do.n}, inputs {d.do.shape[1]}")
    return d.do, d


def load_do(path: str) -> StateSpace:
    z = np.load(path)
    return StateSpace(z["A"], z["B"], z["C"], z["D"], float(z["dt"]))


def load_design(path: str):
    """A ``dobgen-multi-design`` v1 design.json: its DO and its recorded worst-case figures
    (what ``dobgen design examples/hdd_dual_stage.toml --out DIR`` writes)."""
    doc = read(path, CodegenError)
    w = doc["worst"]
    print(
        f"design.json {path}: DO order {len(doc['do']['A'])}, recorded worst-case 3 sigma "
        f"{w['with_do']['three_sigma_pct']:.4f} % Tp with the DO, "
        f"{w['without_do']['three_sigma_pct']:.4f} % Tp without"
    )
    return do_system(doc)


def triple(p):
    """The dual-stage problem with a third channel (PZT controller and filter, half gain)."""
    cd, fm = p.controllers[1], p.filters[1]
    cd3 = StateSpace(cd.A, cd.B, cd.C * 0.5, cd.D * 0.5, cd.dt)
    return {
        "ts": p.ts,
        "m": p.m,
        "channels": ["vcm", "pzt", "ma3"],
        "e_full_scale": p.track_pitch,
        "outer": [*p.controllers, cd3],
        "filters": [*p.filters, fm],
    }


def measure(src, fmt, real, do, order, name):
    with tempfile.TemporaryDirectory() as td:
        t = time.time()
        g = generate_multi(
            src, fmt, Path(td) / "c", do=do, realization=real, name=name, do_order=order
        )
        gen_s = time.time() - t
        (r,) = run_pil(g.out, targets=("m4f",))
    return g, r, gen_s


def line(label, fmt, real, g, r, gen_s, base=None):
    budget = 1984.0
    extra = "" if base is None else f", {r.instructions_per_step - base:+.0f} vs sos without DO"
    structs = ", ".join(f"{b['name']} {b['structure']}" for b in g.figures["blocks"])
    if g.compiled.mimo is not None:
        structs += f", residual DO order {g.compiled.mimo.N} ({g.compiled.mimo.macs} MACs)"
    print(
        f"{label:<28} {fmt:<8} {real:<6} {r.instructions_per_step:8.1f} instr/PES sample  "
        f"{r.instructions_per_step / budget:5.3f} of the 1984 budget  "
        f"{r.instructions_per_step / TARGET:5.3f} of the 1000 target  mismatches {r.mismatches}"
        f"/{r.samples}{extra}  (generate {gen_s:.0f} s; {structs})"
    )


def running_problem(p, comp):
    """The problem with the outer controllers and filters as they run (quantized coefficients)."""
    outer, filt = comp.by_role("outer"), comp.by_role("filter")
    return dataclasses.replace(
        p,
        controllers=tuple(block_ss(outer[j], p.ts) for j in range(p.n)),
        filters=tuple(block_ss(filt[j], p.ts / p.m) for j in range(p.n)),
    )


def running_do(comp, n: int) -> StateSpace:
    """The DO as it runs (quantized coefficients, physical units), inputs [e, v (n)]."""
    if comp.mimo is not None:  # the residual form: rows over [x, e, v]
        return mimo_system(comp.mimo, comp.spec.ts)
    do = comp.by_role("do")
    parts = [block_ss(do[j], comp.spec.ts) for j in range(n)]
    A = sla.block_diag(*[g.A for g in parts])
    B = np.vstack([g.B for g in parts])
    C = sla.block_diag(*[g.C for g in parts])
    D = np.vstack([g.D for g in parts])
    return StateSpace(
        A,
        np.hstack([B, np.zeros((B.shape[0], n))]),
        C,
        np.hstack([D, np.zeros((n, n))]),
        comp.spec.ts,
    )


def _worst(figs) -> tuple[float, int]:
    return max(f.three_sigma_pct for f in figs), sum(f.stable for f in figs)


def reduction_line(fmt: str, red: dict) -> None:
    """The DO reduction as ``generate_multi`` chose it (its ``multi.json`` record)."""
    tried = ", ".join(
        f"{t['order']}: "
        + ("-" if t["worst_three_sigma_pct"] is None else f"{t['worst_three_sigma_pct']:.3f}")
        + ("*" if t["check"] == "pre-screen" else "")
        for t in red["tried"]
    )
    print(
        f"{fmt}: DO reduced in the loop to order {red['order']} (from {red['from_order']}): "
        f"worst-case 3 sigma unreduced float64 {red['worst_three_sigma_pct_unreduced']:.4f} % Tp, "
        f"reduced with {fmt} coefficients {red['worst_three_sigma_pct_reduced']:.4f} % Tp, "
        f"relative {100 * red['relative']:+.3f} % (tolerance {100 * red['tolerance']:g} %), "
        f"stable {red['stable_cases']}/{red['cases']}"
    )
    print(
        "  orders tried (worst-case 3 sigma % Tp; '-': unstable; '*': pre-screen, float64 on "
        f"the unreduced worst case only): {tried}"
    )


def everything_quantized(p, comp, full: float) -> None:
    """Worst-case 3 sigma with every block's coefficients as they run (the outer controllers
    and filters too), against the unreduced float64 DO."""
    pq = running_problem(p, comp)
    lq, _ = baseline(pq)
    figs = figures_with_do(pq, lq, running_do(comp, p.n), grid=False)
    worst, st = _worst(figs)
    print(
        f"every block with its {comp.fmt.name} coefficients (DO order {comp.mimo.N}): "
        f"worst-case 3 sigma {worst:.4f} % Tp, {100 * (worst / full - 1):+.3f} % relative to the "
        f"unreduced design, stable on {st}/{len(lq)} cases, largest Ms "
        f"{max(f.ms_db for f in figs):.2f} dB, largest y_pzt peak bound "
        f"{1e9 * max(f.act_peak_bound.get('pzt', 0.0) for f in figs):.1f} nm"
    )


def designed(p, do, a, loops) -> None:
    """The designed DO through ``generate_multi``'s default (loop-aware order choice): the
    reduction figures, the PIL count and, with ``--sigma``, every block quantized."""
    spec0 = spec_from_problem(p, None, "hdd2")
    for fmt in a.formats.split(","):
        r0 = None if a.no_pil else measure(spec0, fmt, "sos", None, None, "hdd2")[1]
        for real in a.realizations.split(","):
            t = time.time()
            with tempfile.TemporaryDirectory() as td:
                g = generate_multi(
                    p, fmt, Path(td) / "c", do=do, realization=real, name="hdd2",
                    do_order=a.order, loops=loops, do_tolerance=a.tolerance,
                )  # fmt: skip
                gs = time.time() - t
                red = g.figures.get("do_reduction")
                if red is not None:
                    reduction_line(fmt, red)
                if not a.no_pil:
                    (r,) = run_pil(g.out, targets=("m4f",))
                    line("dual-stage + designed DO", fmt, real, g, r, gs, r0.instructions_per_step)
                    print(
                        f"  no DO {r0.instructions_per_step:.0f}, the DO block "
                        f"{r.instructions_per_step - r0.instructions_per_step:+.0f} instructions "
                        f"per PES sample; over the 1000 target by "
                        f"{max(0.0, r.instructions_per_step - TARGET):.0f}"
                    )
            if a.sigma and red is not None:
                everything_quantized(p, g.compiled, red["worst_three_sigma_pct_unreduced"])
            sys.stdout.flush()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--do", default="synthetic")
    ap.add_argument("--order", type=int, default=None, help="DO order (default: chosen)")
    ap.add_argument("--tolerance", type=float, default=0.02, help="relative 3 sigma change")
    ap.add_argument("--sigma", action="store_true", help="also every block quantized")
    ap.add_argument("--loops", default=None, help="pickled (loops, figures) of the nine cases")
    ap.add_argument("--no-pil", action="store_true", help="only the reduction figures")
    ap.add_argument("--formats", default="q31,float32")
    ap.add_argument("--realizations", default="sos")
    a = ap.parse_args(argv)
    p = hdd_dual_stage()
    if a.do == "synthetic":
        return synthetic(p, a)
    if a.do == "design":
        do = designed_do(p)[0]
    elif a.do.endswith(".json"):
        do = load_design(a.do)
    elif a.do.endswith(".pkl"):  # a pickled dobgen.multi Design
        with open(a.do, "rb") as f:
            do = pickle.load(f).do
    else:
        do = load_do(a.do)
    loops = None
    if a.loops:
        with open(a.loops, "rb") as f:
            loops = pickle.load(f)[0]
    else:
        t = time.time()
        loops = baseline(p)[0]
        print(f"lifted loops of the {len(loops)} cases in {time.time() - t:.0f} s")
    designed(p, do, a, loops)
    return 0


def synthetic(p, a) -> int:
    """The synthetic 3-state SIMO DO: instructions per PES sample per format/realization."""
    do = synthetic_do(p.ts, p.n)
    spec = spec_from_problem(p, None, "hdd2")
    for fmt in a.formats.split(","):
        r0 = measure(spec, fmt, "sos", None, None, "hdd2")[1]
        print(
            f"{'dual-stage, no DO':<28} {fmt:<8} sos    {r0.instructions_per_step:8.1f} "
            f"instr/PES sample, mismatches {r0.mismatches}/{r0.samples}"
        )
        for real in a.realizations.split(","):
            g, r, gs = measure(p, fmt, real, do, a.order, "hdd2")
            line("dual-stage + DO (synthetic)", fmt, real, g, r, gs, r0.instructions_per_step)
        tri = triple(p)
        g, r, gs = measure(tri, fmt, "sos", synthetic_do(p.ts, 3), None, "hdd3")
        line("triple-stage + synthetic DO", fmt, "sos", g, r, gs)
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
