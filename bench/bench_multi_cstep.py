"""Instructions per PES sample of the generated multirate controller on emulated Cortex-M4F
(QEMU trace, exact), and the 3-sigma of the loop with the controller as it runs.

For the IEEJ 2022 dual-stage benchmark (outer controllers Cd_vcm, Cd_pzt at Ts = 19.841 us,
multirate filters Fm_vcm, Fm_pzt stepped twice per PES sample) with a DO, in every format and
realization: ``dobgen pil``'s count per PES sample, its mismatches, and its ratio to the
budget at 100 MHz (100e6 * Ts = 1984 instructions) and to the 1000-instruction target; the same
controller without the DO in the same process (the DO's own cost); a triple-stage variant (a
third channel: a copy of the PZT channel's controller and filter at 1/2 the gain, an assumption
that only shows that n is not hard-coded).

The DO: ``--do synthetic`` (a 3-state SIMO DO from e, the default), ``--do design`` (the convex
DO of ``dobgen.multi.design``: minutes), ``--do FILE.pkl`` (a pickled ``dobgen.multi`` Design) or
``--do FILE.npz`` (A, B, C, D, dt; inputs [e, v (n)], run in residual form, or e).
``--sigma`` (with a designed DO): worst-case 3 sigma over the nine cases of the loop with the
float64 unreduced DO against the loop with the DO reduced to each of ``--orders`` with its q31
coefficients, then with every block's q31 coefficients, exact (Lyapunov + periodic RRO);
``--loops FILE.pkl`` reuses pickled lifted loops of the nine cases, ``--no-pil`` skips the
instruction counts.

    python bench/bench_multi_cstep.py [--do synthetic|design|FILE.pkl|FILE.npz] [--order 8]
        [--sigma [--orders 4,6,8] [--loops FILE.pkl] [--no-pil]]
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import scipy.linalg as sla

from dobgen.codegen.multi_blocks import spec_from_problem
from dobgen.codegen.multi_compile import block_ss, io_l1, realize_block
from dobgen.codegen.multi_generate import generate_multi
from dobgen.codegen.multi_mimo import V_HEADROOM, prepare_mimo, reduce_do
from dobgen.codegen.numformat import get_format
from dobgen.codegen.program import l1_matrix
from dobgen.lti import StateSpace
from dobgen.multi import hdd_dual_stage
from dobgen.multi.convex import Options
from dobgen.multi.design import baseline, design, figures_with_do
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
    r = comp.mimo
    if r is not None:  # the residual form: rows over [x, e, v]
        N = r.N
        M = np.zeros((n + N, N + 1 + n))
        row_scale = np.r_[r.out_scale, r.scale[:N]]
        for k, (src, cs) in enumerate(r.rows):
            for s, c in zip(src, cs):
                v = c / 2.0 ** r.rshift[k] if r.fixed else c
                M[k, s] = v * row_scale[k] / r.scale[s] if r.fixed else v
        C, D = M[:n, :N], np.hstack([M[:n, N : N + 1], np.zeros((n, n))])
        return StateSpace(M[n:, :N], M[n:, N:], C, D, comp.spec.ts)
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


def sigma(p, des, orders, fmt="q31", loops=None, everything=True):
    """Worst-case 3 sigma: the unreduced float64 DO against the DO reduced to each order with
    q31 coefficients (outer controllers and filters in float64), then, at the last order,
    every block with its q31 coefficients."""
    if loops is None:
        loops, _ = baseline(p)
    full = max(f.three_sigma_pct for f in des.figures)
    print(
        f"unreduced float64 DO (order {des.do.n}): worst-case 3 sigma {full:.4f} % Tp "
        f"(without the DO {max(f.three_sigma_pct for f in des.base):.4f} % Tp)"
    )
    spec = spec_from_problem(p, des.do, "sig")
    efs, fmt_ = spec.e_full_scale, get_format(fmt)
    lc = [io_l1(g, nu > 0) for g, _, nu in map(realize_block, p.controllers)]
    for order in orders:
        red = reduce_do(des.do, order)[0]
        vs = [
            (
                lc[j]
                + l1_matrix(red.A, red.B[:, :1], red.C[j : j + 1], red.D[j : j + 1, :1]).value[0, 0]
            )
            * efs
            * V_HEADROOM
            for j in range(p.n)
        ]
        mimo = prepare_mimo(des.do, fmt_, order, efs, vs)
        run = running_do(SimpleNamespace(mimo=mimo, spec=spec), p.n)
        worst, st = _worst(figures_with_do(p, loops, run))
        print(
            f"DO reduced to order {mimo.N} ({mimo.macs} MACs), {fmt} coefficients: worst-case "
            f"3 sigma {worst:.4f} % Tp, {100 * (worst / full - 1):+.3f} % relative to the "
            f"unreduced design, stable on {st}/{len(loops)} cases"
        )
        sys.stdout.flush()
    comp = None
    if everything and orders:
        with tempfile.TemporaryDirectory() as td:
            comp = generate_multi(
                p,
                fmt,
                Path(td) / "c",
                do=des.do,
                realization="sos",
                name="sig",
                do_order=orders[-1],
            ).compiled
    if everything and comp is not None:
        pq = running_problem(p, comp)
        lq, _ = baseline(pq)
        worst, st = _worst(figures_with_do(pq, lq, running_do(comp, p.n)))
        print(
            f"every block with its {fmt} coefficients (DO order {comp.mimo.N}): worst-case "
            f"3 sigma {worst:.4f} % Tp, {100 * (worst / full - 1):+.3f} % relative, stable on "
            f"{st}/{len(lq)} cases"
        )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--do", default="synthetic")
    ap.add_argument("--order", type=int, default=None)
    ap.add_argument("--sigma", action="store_true")
    ap.add_argument("--orders", default="4,6,8,12", help="DO orders for --sigma")
    ap.add_argument("--loops", default=None, help="pickled (loops, figures) of the nine cases")
    ap.add_argument("--no-pil", action="store_true", help="only --sigma")
    ap.add_argument("--formats", default="q31,float32")
    ap.add_argument("--realizations", default="sos,modal,auto")
    a = ap.parse_args(argv)
    p = hdd_dual_stage()
    des = None
    if a.do == "synthetic":
        do = synthetic_do(p.ts, p.n)
    elif a.do == "design":
        do, des = designed_do(p)
    elif a.do.endswith(".pkl"):  # a pickled dobgen.multi Design (its DO and figures)
        with open(a.do, "rb") as f:
            des = pickle.load(f)
        do = des.do
    else:
        do = load_do(a.do)
    spec = spec_from_problem(p, None, "hdd2")
    for fmt in [] if a.no_pil else a.formats.split(","):
        r0 = measure(spec, fmt, "sos", None, None, "hdd2")[1]
        print(
            f"{'dual-stage, no DO':<28} {fmt:<8} sos    {r0.instructions_per_step:8.1f} "
            f"instr/PES sample, mismatches {r0.mismatches}/{r0.samples}"
        )
        for real in a.realizations.split(","):
            g, r, gs = measure(p, fmt, real, do, a.order, "hdd2")
            line(f"dual-stage + DO ({a.do})", fmt, real, g, r, gs, r0.instructions_per_step)
        tri = triple(p)
        g, r, gs = measure(tri, fmt, "sos", synthetic_do(p.ts, 3), None, "hdd3")
        line("triple-stage + synthetic DO", fmt, "sos", g, r, gs)
        sys.stdout.flush()
    if a.sigma:
        if des is None:
            print("--sigma needs --do design or a Design pickle (the unreduced design's figures)")
        else:
            loops = None
            if a.loops:
                with open(a.loops, "rb") as f:
                    loops = pickle.load(f)[0]
            sigma(p, des, [int(x) for x in a.orders.split(",")], loops=loops)


if __name__ == "__main__":
    main()
