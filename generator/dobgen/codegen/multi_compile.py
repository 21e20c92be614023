"""The blocks of a multirate controller compiled to row programs in one number format.

Each SISO block (outer controller, DO channel, multirate filter; see multi_blocks.py) is made
discrete, minimal and balanced (realization.realize_part), then compiled by every candidate
structure (dense, modal, sos), scaled, quantized and bounded like a single-actuator part
(numformat.py). Signals between blocks share one full scale per channel:

* e: the given error full scale ``e_fs``;
* the held command ``v_j = c_j + d_j``: ``(l1(Cd_j) + l1(DO_j)) e_fs`` (the DO at ts);
* the output ``u_j``: ``l1(Fm_j) fs(v_j) + l1(DO_j) e_fs`` (the DO at ts / m).

l1 norms are of the block's impulse response, so no sum can overflow while |e| <= e_fs.
A block with a marginal mode (an integrator) has no l1 norm: fixed formats scale the nodes that
see it by their sum over ``HORIZON`` samples (they saturate beyond that, bit-exactly in the
model; the other nodes keep their l1 scaling, see multi_marginal.py) and its error bound holds
over that horizon only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from dobgen.codegen.multi_blocks import MultiSpec, do_channel
from dobgen.codegen.multi_marginal import node_bounds_split, slot_l1_split
from dobgen.codegen.multi_mimo import V_HEADROOM, MimoDO, prepare_mimo, reduce_do
from dobgen.codegen.numformat import EPS32, NODE_MARGIN_ITER, PartRun
from dobgen.codegen.program import (
    ScaledProgram,
    diff_l1,
    error_gains,
    l1_matrix,
    optimize_rounding,
    quantize_program,
    scale_program,
    slot_l1,
)
from dobgen.codegen.realization import realize_part
from dobgen.codegen.structures import STRUCTURES, StructureUnavailable
from dobgen.errors import CodegenError
from dobgen.lti import StateSpace

__all__ = [
    "BlockRun",
    "Compiled",
    "compile_spec",
    "residual_v_scale",
    "check_realization",
    "outer_l1",
    "HORIZON",
    "UFS_MARGIN",
    "COST",
]

HORIZON = 4096
UFS_MARGIN = 1e-3
#: ranking cost per step (instructions ~ a MACs + b rows + c states), Cortex-M4F; the PIL
#: measures the truth (bench/bench_multi_cstep.py)
COST = {"q31": (3.0, 5.1, 2.9), "q15": (2.2, 5.7, 4.4), "float32": (2.9, 1.3, 5.0)}
DEFAULT_FACTOR = 4.0


@dataclass(frozen=True, eq=False)
class BlockRun:
    """One block as it runs: its structure, part, scales, bounds and cost."""

    name: str
    role: str  # outer | do | filter
    channel: int
    steps: int  # steps per PES sample
    structure: str
    part: PartRun
    in_scale: float
    out_scale: float
    bounded: bool
    rounding: float  # output error bound: LSB of out_scale (fixed) / physical (float32)
    coefficient: float
    order: int
    hsv: tuple
    candidates: tuple  # (structure, available, bound, cost, why)

    @property
    def bound(self) -> float:
        return self.rounding + self.coefficient

    @property
    def macs(self) -> int:
        return self.part.run.macs

    @property
    def rows(self) -> int:
        return len(self.part.run.rows)

    @property
    def states(self) -> int:
        return self.part.run.n


@dataclass(frozen=True, eq=False)
class Compiled:
    spec: MultiSpec
    fmt: object
    blocks: tuple  # BlockRun in execution order: outer, slow DO, then per step filters, fast DO
    v_scale: tuple
    u_scale: tuple
    u_bound: tuple  # per channel: worst-case |u - u_exact| (LSB / physical)
    bounded: bool
    mimo: MimoDO | None = None  # the DO in residual form (one MIMO block)

    def by_role(self, role: str) -> dict:
        return {b.channel: b for b in self.blocks if b.role == role}


def _drop_hidden(g: StateSpace) -> StateSpace:
    """Remove uncontrollable and unobservable states (orthogonal projections; for the small
    marginal part that balancing leaves unbalanced)."""
    n = g.n
    if n == 0:
        return g
    tol = 1e-9

    def rank_basis(M):
        U, s, _ = np.linalg.svd(M)
        r = int(np.sum(s > tol * max(s[0], 1e-300))) if s.size else 0
        return U[:, :r]

    ctrb = np.hstack([np.linalg.matrix_power(g.A, k) @ g.B for k in range(n)])
    T = rank_basis(ctrb / max(np.max(np.abs(ctrb)), 1e-300))
    A, B, C = T.T @ g.A @ T, T.T @ g.B, g.C @ T
    k = A.shape[0]
    if k == 0:
        return StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), g.D, g.dt)
    obs = np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(k)])
    V = rank_basis((obs / max(np.max(np.abs(obs)), 1e-300)).T)
    return StateSpace(V.T @ A @ V, V.T @ B, C @ V, g.D, g.dt)


def realize_block(g: StateSpace, order: int | None = None):
    """Discrete, minimal, balanced (stable part; marginal modes kept and made minimal)."""
    part = realize_part(g, 1.0 / g.dt, "zoh", order)
    s = part.sys
    nu = part.n_unstable
    if nu:
        ns = s.n - nu
        st = StateSpace(s.A[:ns, :ns], s.B[:ns], s.C[:, :ns], s.D, s.dt)
        un = _drop_hidden(StateSpace(s.A[ns:, ns:], s.B[ns:], s.C[:, ns:], np.zeros((1, 1)), s.dt))
        if np.any(np.abs(np.linalg.eigvals(un.A)) > 1 + 1e-9) if un.n else False:
            raise CodegenError("a block has an unstable mode (|z| > 1): it cannot run open loop")
        s = StateSpace(
            sla.block_diag(st.A, un.A), np.vstack([st.B, un.B]), np.hstack([st.C, un.C]), s.D, s.dt
        )
        nu = un.n
    return s, part.hsv, nu


def io_l1(g: StateSpace, marginal: bool) -> float:
    v = l1_matrix(g.A, g.B, g.C, g.D, HORIZON if marginal else None)
    return float(v.value[0, 0])


def _prepare(fmt, label, prog, in_scale, out_scale, marginal):
    if not marginal:
        return fmt.prepare(label, prog, slot_l1(prog), in_scale, out_scale)
    if not fmt.fixed:
        return fmt.prepare(label, prog, slot_l1(prog, horizon=HORIZON), in_scale, out_scale)
    l1 = slot_l1_split(prog, HORIZON)
    sp = scale_program(prog, in_scale, out_scale, l1)
    q = optimize_rounding(sp, quantize_program(sp, fmt.frac))
    rows = np.arange(prog.n + 1, prog.nslots)
    for _ in range(NODE_MARGIN_ITER):  # bounded nodes strictly inside full scale, as numformat
        nb = node_bounds_split(q)
        over = [r for r in rows if np.isfinite(nb[r]) and nb[r] > 1 - fmt.lsb and r != prog.out]
        if not over:
            break
        sc = np.array(sp.scale, float)
        for r in over:
            sc[r] *= nb[r] / (1 - max(16 * fmt.lsb, 1e-8))
        for _k in range(prog.n + 1):
            for i, src in enumerate(prog.next_state):
                sc[i] = sc[src]
        coefs = [
            [c * sc[src] / sc[prog.n + 1 + k] for src, c in r.terms]
            for k, r in enumerate(prog.rows)
        ]
        sp = ScaledProgram(prog.with_coefficients(coefs), sc, False, l1.samples)
        q = optimize_rounding(sp, quantize_program(sp, fmt.frac))
    sp = ScaledProgram(sp.prog, sp.scale, False, sp.l1_samples)
    return PartRun(label, prog, sp, q, q.dequantized(), False, float("nan"))


def _bounds(fmt, part: PartRun, in_scale, marginal) -> tuple[float, float]:
    if fmt.fixed:
        if marginal:
            rnd = 0.5 * float(np.sum(error_gains(part.run, HORIZON).value))
            coef = float(diff_l1(part.scaled.prog, part.run, HORIZON).value[0, 0]) / fmt.lsb
            return rnd, coef
        return fmt.bound_lsb(part)
    return fmt.bound_abs(part, in_scale, HORIZON if marginal else None), 0.0


def _cost(fmt, prog, steps) -> float:
    a, b, c = COST[fmt.name]
    return steps * (a * prog.macs + b * len(prog.rows) + c * prog.n)


def check_realization(realization) -> None:
    """Refuse an unknown structure name before any long work (CodegenError)."""
    valid = ("auto", *STRUCTURES)
    items = [realization] if isinstance(realization, str) else None
    if isinstance(realization, dict):
        items = list(realization.values())
    if items is None or any(not isinstance(v, str) for v in items):
        raise CodegenError(f"realization must be a name or a dict of names (got {realization!r})")
    for v in items:
        if v not in valid:
            raise CodegenError(f"unknown realization {v!r}; valid: " + ", ".join(valid))


def _wanted(realization, name: str, role: str, channel: str) -> str:
    if isinstance(realization, str):
        return realization
    for key in (name, channel, role):
        if key in realization:
            return realization[key]
    return realization.get("default", "auto")


def compile_block(
    fmt, name, role, ch, steps, g, nu, hsv, in_scale, out_scale, want, factor=DEFAULT_FACTOR
) -> BlockRun:
    """Every structure for one block, then the requested one (or auto: the cheapest whose
    bound is within ``factor`` x the dense bound)."""
    marginal = nu > 0
    cands, built = [], {}
    for s in list(STRUCTURES) if want == "auto" else [want]:
        try:
            prog = STRUCTURES[s].build(g, 1.0 / g.dt)
            part = _prepare(fmt, f"{name}", prog, in_scale, out_scale, marginal)
        except StructureUnavailable as e:
            cands.append((s, False, float("inf"), float("inf"), str(e)))
            continue
        except CodegenError as e:
            cands.append((s, False, float("inf"), float("inf"), str(e)))
            continue
        rnd, coef = _bounds(fmt, part, in_scale, marginal)
        built[s] = (part, rnd, coef)
        cands.append((s, True, rnd + coef, _cost(fmt, prog, steps), ""))
    ok = {c[0]: c for c in cands if c[1]}
    if want != "auto":
        if want not in ok:
            why = next(c[4] for c in cands if c[0] == want)
            raise CodegenError(f"realization {want} is not possible for block {name}: {why}")
        pick = want
    else:
        if not ok:
            raise CodegenError(
                f"no realization is possible for block {name}: "
                + "; ".join(f"{c[0]}: {c[4]}" for c in cands)
            )
        ref = ok["dense"][2] if "dense" in ok else min(c[2] for c in ok.values())
        fine = [c for c in ok.values() if c[2] <= factor * ref * (1 + 1e-12)]
        pick = min(fine, key=lambda c: (c[3], c[2]))[0]
    part, rnd, coef = built[pick]
    return BlockRun(
        name,
        role,
        ch,
        steps,
        pick,
        part,
        in_scale,
        out_scale,
        not marginal,
        rnd,
        coef,
        g.n,
        tuple(hsv),
        tuple(cands),
    )


def _realized(spec: MultiSpec, do_order):
    """Realized (sys, hsv, n_marginal) of every block, keyed (role, channel)."""
    out = {}
    for j in range(spec.n):
        out[("outer", j)] = realize_block(spec.outer[j])
        if spec.filters[j] is not None:
            out[("filter", j)] = realize_block(spec.filters[j])
        if spec.do is not None:
            order = do_order[j] if isinstance(do_order, (list, tuple)) else do_order
            out[("do", j)] = realize_block(do_channel(spec.do, j), order)
    return out


def residual_v_scale(red: StateSpace, j: int, lc: float, efs: float) -> float:
    """Full scale of the held command ``v_j`` with a residual DO: ``V_HEADROOM`` times the
    open-loop bound ``(l1(Cd_j) + l1(e -> d_j)) e_fs`` (``lc``: l1 of Cd_j)."""
    de = l1_matrix(red.A, red.B[:, :1], red.C[j : j + 1], red.D[j : j + 1, :1]).value[0, 0]
    return (lc + de) * efs * V_HEADROOM


def outer_l1(outer) -> list[float]:
    """l1 norm of every outer controller (over ``HORIZON`` samples when marginal)."""
    return [_fs_l1(realize_block(g)) for g in outer]


def _fs_l1(r) -> float:
    g, _, nu = r
    return io_l1(g, nu > 0)


def compile_spec(
    spec: MultiSpec, fmt, realization="auto", do_order=None, factor: float = DEFAULT_FACTOR
) -> Compiled:
    """Compile every block of ``spec`` in ``fmt``; ``realization`` is one structure name (or
    auto) for every block, or a dict keyed by block name (``cd_vcm``, ``do_vcm``, ``fm_vcm``),
    channel name, role (``outer``, ``do``, ``filter``) or ``default``."""
    R = _realized(spec, do_order)
    efs, m = spec.e_full_scale, spec.m
    fast = spec.do_fast
    vs, us, blocks = [], [], []
    red = reduce_do(spec.do_res, do_order)[0] if spec.do_res is not None else None
    for j in range(spec.n):
        lc = _fs_l1(R[("outer", j)])
        ld = _fs_l1(R[("do", j)]) if spec.do is not None else 0.0
        sv = (lc + (0.0 if fast else ld)) * efs * (1 + UFS_MARGIN)
        if red is not None:  # the residual DO: open-loop bound of c + d(e), with headroom
            sv = residual_v_scale(red, j, lc, efs)
        lf = _fs_l1(R[("filter", j)]) if ("filter", j) in R else 1.0
        su = (lf * sv + (ld * efs if fast else 0.0)) * (1 + UFS_MARGIN)
        if ("filter", j) not in R and not fast:
            su = sv  # the C copies v_j to u_j: one scale (a margin would rescale it)
        vs.append(sv)
        us.append(su)
    plan = [("outer", "cd", 1, lambda j: (efs, vs[j]))]
    if spec.do is not None:
        plan.append(("do", "do", m if fast else 1, lambda j: (efs, us[j] if fast else vs[j])))
    plan.append(("filter", "fm", m, lambda j: (vs[j], us[j])))
    for role, tag, steps, scales in plan:
        for j, ch in enumerate(spec.channels):
            if (role, j) not in R:
                continue
            g, hsv, nu = R[(role, j)]
            name = f"{tag}_{ch}"
            want = _wanted(realization, name, role, ch)
            if want != "auto" and want not in STRUCTURES:
                raise CodegenError(
                    f"unknown realization {want!r} for {name}; valid: auto, "
                    + ", ".join(STRUCTURES)
                )
            si, so = scales(j)
            blocks.append(
                compile_block(fmt, name, role, j, steps, g, nu, hsv, si, so, want, factor)
            )
    mimo = None
    if red is not None:
        # one name for every block: sos and auto mean modal here (the MIMO block has no sos)
        want = (
            ("dense" if realization == "dense" else "modal")
            if isinstance(realization, str)
            else realization.get("do", realization.get("default", "auto"))
        )
        if want not in ("auto", "modal", "dense"):
            raise CodegenError(
                f"realization {want} is not possible for the DO in residual form "
                "(one block with n + 1 inputs): use modal, dense or auto; give the "
                "others per block, e.g. {'do': 'modal', 'default': 'sos'}"
            )
        mimo = prepare_mimo(
            spec.do_res, fmt, do_order, efs, vs, "dense" if want == "dense" else "modal"
        )
    comp = Compiled(spec, fmt, tuple(blocks), tuple(vs), tuple(us), (), True, mimo)
    return _with_bounds(comp)


def _with_bounds(c: Compiled) -> Compiled:
    """Per channel output error bound: errors at v pass through the filter's l1 gain."""
    fmt = c.fmt
    outer, do, filt = c.by_role("outer"), c.by_role("do"), c.by_role("filter")
    fast = c.spec.do_fast
    out = []
    for j in range(c.spec.n):
        ev = outer[j].bound + (do[j].bound if j in do and not fast else 0.0)
        if not fmt.fixed and j in do and not fast:
            ev += EPS32 * c.v_scale[j]  # the float32 sum c + d
        f = filt.get(j)
        if f is None:
            eu = ev
        elif fmt.fixed:
            gain = float(
                slot_l1(f.part.run, None if f.bounded else HORIZON).value[f.part.run.out, 0]
            )
            eu = ev * gain + f.bound
        else:
            eu = ev * io_l1(_prog_ss(f.part.run), not f.bounded) + f.bound
        if j in do and fast:
            eu += do[j].bound + (0.0 if fmt.fixed else EPS32 * c.u_scale[j])
        if fmt.fixed and j in do:
            eu += 0.5  # the DO ramp's product while it ramps
        out.append(eu)
    bounded = all(b.bounded for b in c.blocks) and c.mimo is None
    if c.mimo is not None:  # the loop through v has no open-loop bound
        out = [float("inf")] * c.spec.n
    return Compiled(c.spec, c.fmt, c.blocks, c.v_scale, c.u_scale, tuple(out), bounded, c.mimo)


def _prog_ss(p) -> StateSpace:
    A, B, _, C, D, _, _, _ = p.system()
    return StateSpace(A, B, C, D, 1.0)


def block_ss(b: BlockRun, dt: float, quantized: bool = True) -> StateSpace:
    """The block's input-output system in physical units (quantized: the coefficients that run;
    else the exact scaled program)."""
    fixed = b.part.q is not None
    p = b.part.run if (quantized or not fixed) else b.part.scaled.prog
    if not quantized and not fixed:
        p = b.part.phys
    A, B, _, C, D, _, _, _ = p.system()
    k = b.out_scale / b.in_scale if fixed else 1.0
    return StateSpace(A, B, C * k, D * k, dt)
