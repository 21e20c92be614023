"""C for an n-actuator multirate controller: PES e at ts in, an m x n command block out.

``generate_multi(problem_or_dict, fmt, out_dir, ...)`` compiles the blocks (multi_compile.py),
checks the Python model (multi_model.py) against float64 on the test vectors (fixed formats:
within the analytic bound; float32: within its bound), and writes a self-contained directory:
``<name>_<fmt>.{h,c}``, ``dob_fixed.h``, the test vectors and Unity runner generated from the
model, the PIL runner (``dobgen pil`` reads it), a Makefile and ``multi.json`` (the figures).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import jinja2
import numpy as np

from dobgen._version import __version__
from dobgen.app import progress
from dobgen.app.outdir import as_output
from dobgen.app.resources import firmware_dir, templates_dir
from dobgen.codegen.cmodel import program_to_dict
from dobgen.codegen.multi_blocks import MultiSpec, spec_from_dict, spec_from_problem
from dobgen.codegen.multi_compile import Compiled, check_realization, compile_spec
from dobgen.codegen.multi_emit import c_block, c_list, c_residual
from dobgen.codegen.multi_model import MultiModel
from dobgen.codegen.multi_reduce import TOLERANCE, reduce_for_codegen
from dobgen.codegen.numformat import EPS32, get_format
from dobgen.codegen.program import simulate_program
from dobgen.errors import CodegenError
from dobgen.lti import StateSpace

__all__ = ["generate_multi", "MultiGenerated", "scenarios", "float64_commands", "NVEC"]

NVEC = 1000
RAMP_SAMPLES = 16
FORMATS = ("float32", "q31")


@dataclass(frozen=True, eq=False)
class MultiGenerated:
    """What ``generate_multi`` wrote: the controller's symbol prefix (model name and
    format), the format, the output folder, the files written, the compiled integer/float
    program of every block, and the figures also written to ``multi.json``."""

    prefix: str
    fmt: str
    out: Path
    files: tuple
    compiled: Compiled
    figures: dict


def _spec(problem_or_dict, do, name, e_full_scale) -> MultiSpec:
    if isinstance(problem_or_dict, MultiSpec):
        return problem_or_dict
    if isinstance(problem_or_dict, dict):
        return spec_from_dict(problem_or_dict, do, name, e_full_scale)
    if hasattr(problem_or_dict, "controllers") and hasattr(problem_or_dict, "filters"):
        return spec_from_problem(problem_or_dict, do, name or "multi", e_full_scale)
    raise CodegenError(
        "generate_multi needs a dobgen.multi Problem, a dict or a MultiSpec "
        f"(got {type(problem_or_dict).__name__})"
    )


def scenarios(frac: int, n: int, rng: np.random.Generator) -> list[dict]:
    """Four input scenarios of ``n`` samples as Q(frac) integers (float32 scales them)."""
    top, bot = 2**frac - 1, -(2**frac)
    k = np.arange(n)
    sc = [
        (
            "random",
            "uniform random over full scale, DO toggled every 300 samples",
            rng.integers(bot, top + 1, n),
            (k // 300) % 2 == 0,
        ),
        ("step", "half full-scale step, DO on", np.full(n, top // 2), np.ones(n, bool)),
        (
            "square",
            "square wave between the extremes of the input range, DO on",
            np.where((k // 37) % 2 == 0, top, bot),
            np.ones(n, bool),
        ),
        (
            "small",
            "random at 1/1000 of full scale, DO off then on at the middle",
            rng.integers(bot // 1000, top // 1000, n),
            k >= n // 2,
        ),
    ]
    return [
        {"name": a, "doc": d, "e": np.asarray(y, np.int64), "en": np.asarray(e, bool)}
        for a, d, y, e in sc
    ]


def _gain(en: np.ndarray, ramp: int) -> np.ndarray:
    g, r = np.empty(len(en)), ramp
    for k, e in enumerate(en):
        r = min(ramp, r + 1) if e else max(0, r - 1)
        g[k] = r / ramp
    return g


def float64_commands(comp: Compiled, e: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(N, m, n) commands of the exact (float64, unquantized) blocks, physical units."""
    spec, m = comp.spec, comp.spec.m
    outer, do, filt = comp.by_role("outer"), comp.by_role("do"), comp.by_role("filter")
    out = np.zeros((len(e), m, spec.n))
    ef, gf = np.repeat(e, m), np.repeat(g, m)
    vres = _residual_commands(comp, e, g) if comp.mimo is not None else None
    for j in range(spec.n):
        v = simulate_program(outer[j].part.phys, e) if vres is None else vres[:, j]
        if j in do and not spec.do_fast:
            v = v + g * simulate_program(do[j].part.phys, e)
        vf = np.repeat(v, m)
        u = simulate_program(filt[j].part.phys, vf) if j in filt else vf
        if j in do and spec.do_fast:
            u = u + gf * simulate_program(do[j].part.phys, ef)
        out[:, :, j] = u.reshape(len(e), m)
    return out


def _residual_commands(comp: Compiled, e: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(N, n) held commands with the residual DO in float64 (v clamped at full scale)."""
    sys, vs = comp.mimo.sys, np.asarray(comp.v_scale)
    outer = comp.by_role("outer")
    c = np.column_stack([simulate_program(outer[j].part.phys, e) for j in range(comp.spec.n)])
    x = np.zeros(sys.n)
    v = np.zeros_like(c)
    for k in range(len(e)):
        d = sys.C @ x + sys.D[:, 0] * e[k]
        v[k] = np.clip(c[k] + g[k] * d, -vs, vs)
        x = sys.A @ x + sys.B @ np.r_[e[k], v[k]]
    return v


def _check_model(comp: Compiled, scen: list, ramp_log2: int) -> dict:
    """Run the model on every scenario; compare with float64 against the analytic bounds."""
    fmt, spec = comp.fmt, comp.spec
    model = MultiModel.from_compiled(comp, ramp_log2)
    worst = np.zeros(spec.n)
    ramp = 1 << ramp_log2
    frac = fmt.frac or 31
    us = np.asarray(comp.u_scale)
    for s in scen:
        model.reset()
        model.ramp = ramp
        if fmt.fixed:
            e_in = s["e"]
            e_phys = s["e"] / 2.0**frac * spec.e_full_scale
        else:
            e_in = (s["e"] / 2.0**31 * spec.e_full_scale).astype(np.float32)
            e_phys = e_in.astype(float)
        u = model.run(e_in, s["en"])
        ref = float64_commands(comp, e_phys, _gain(s["en"], ramp))
        if fmt.fixed:
            err = np.abs(u / 2.0**frac * us - ref) / (us / 2.0**frac)
            allowed = np.asarray(comp.u_bound)[None, None, :]
        else:
            err = np.abs(u.astype(float) - ref)
            allowed = np.asarray(comp.u_bound)[None, None, :] + 4 * EPS32 * np.abs(ref)
        if np.any(err > allowed * (1 + 1e-9)):
            raise CodegenError(
                f"internal: the {fmt.name} model exceeds its error bound on the {s['name']} vectors"
            )
        worst = np.maximum(worst, err.max(axis=(0, 1)))
        s["e_in"], s["u"] = e_in, u
    return {
        "max_err": worst.tolist(),
        "bound": list(comp.u_bound),
        "unit": "LSB of each channel's full scale" if fmt.fixed else "physical",
    }


def _lit(fmt, v) -> str:
    return fmt.literal(int(v)) if fmt.fixed else fmt.literal(float(v))


def _context(comp: Compiled, prefix: str, ramp_log2: int, scen: list) -> dict:
    fmt, spec = comp.fmt, comp.spec
    blocks = {}
    add = prefix + "_add({}, {})"
    ramped = prefix + "_ramped(c, {})"
    fast = "" if not fmt.fixed else f"{prefix}_rnd"
    for b in comp.blocks:
        j, steps = b.channel, range(b.steps)
        if b.role == "outer":
            io = (["e"], [f"v[{j}] = {{}};"])
        elif b.role == "do" and b.steps == 1:
            io = (["e"], [f"v[{j}] = " + add.format(f"v[{j}]", ramped.format("{}")) + ";"])
        elif b.role == "do":
            io = (
                ["e"] * b.steps,
                [
                    f"c->u[{r}][{j}] = " + add.format(f"c->u[{r}][{j}]", ramped.format("{}")) + ";"
                    for r in steps
                ],
            )
        else:
            io = ([f"v[{j}]"] * b.steps, [f"c->u[{r}][{j}] = {{}};" for r in steps])
        blocks[b.name] = c_block(b, fmt, prefix, *io, rnd_fast=fast)
    res = None
    if comp.mimo is not None:
        lim = None if fmt.fixed else [fmt.literal(x) for x in comp.v_scale]
        res = c_residual(comp.mimo, fmt, prefix, lim)
    outer = [blocks[b.name] for b in comp.blocks if b.role == "outer"]
    do = [blocks[b.name] for b in comp.blocks if b.role == "do"]
    filt = {b.channel: blocks[b.name] for b in comp.blocks if b.role == "filter"}
    for s in scen:
        s["e_c"] = c_list([_lit(fmt, v) for v in s["e_in"]])
        s["u_c"] = c_list([_lit(fmt, v) for v in s["u"].reshape(-1)])
        s["en_c"] = c_list([int(v) for v in s["en"]], 20)
    return dict(
        p=prefix,
        P=prefix.upper(),
        version=__version__,
        name=spec.name,
        fmt=fmt.name,
        fixed=fmt.fixed,
        frac=fmt.frac,
        t=fmt.ctype,
        row_acc=fmt.row_acc,
        acc=fmt.acc,
        n=spec.n,
        m=spec.m,
        ts=spec.ts,
        channels=list(spec.channels),
        efs=spec.e_full_scale,
        v_scale=list(comp.v_scale),
        u_scale=list(comp.u_scale),
        u_bound=list(comp.u_bound),
        bounded=comp.bounded,
        blocks=list(blocks.values()) + ([res] if res else []),
        res=res,
        outer=outer,
        do=do,
        do_fast=spec.do_fast,
        filt=filt,
        has_do=spec.do is not None or res is not None,
        ramp=1 << ramp_log2,
        ramp_log2=ramp_log2,
        nvec=NVEC,
        scenarios=[{k: s[k] for k in ("name", "doc", "e_c", "u_c", "en_c")} for s in scen],
    )


def _figures(comp: Compiled, check: dict, prefix: str) -> dict:
    spec = comp.spec
    return {
        "prefix": prefix,
        "format": comp.fmt.name,
        "ts": spec.ts,
        "m": spec.m,
        "channels": list(spec.channels),
        "e_full_scale": spec.e_full_scale,
        "v_full_scale": list(comp.v_scale),
        "u_full_scale": list(comp.u_scale),
        "do": "res"
        if comp.mimo is not None
        else (None if spec.do is None else ("ts/m" if spec.do_fast else "ts")),
        "bounded": comp.bounded,
        "model_vs_float64": check,
        "blocks": [
            {
                "name": b.name,
                "role": b.role,
                "channel": spec.channels[b.channel],
                "steps_per_pes_sample": b.steps,
                "structure": b.structure,
                "order": b.order,
                "macs": b.macs,
                "rows": b.rows,
                "states": b.states,
                "bounded": b.bounded,
                "rounding_bound": b.rounding,
                "coefficient_bound": b.coefficient,
                "hankel_singular_values": list(b.hsv),
                "candidates": [
                    {"structure": c[0], "available": c[1], "bound": c[2], "cost": c[3], "why": c[4]}
                    for c in b.candidates
                ],
            }
            for b in comp.blocks
        ],
        "macs_per_pes_sample": sum(b.macs * b.steps for b in comp.blocks),
    }


def _all_figures(comp: Compiled, check: dict, prefix: str, ramp_log2: int, reduction) -> dict:
    """What multi.json holds: the figures, the ramp, the DO reduction, the residual DO's
    rows and every block's program."""
    fig = _figures(comp, check, prefix)
    fig["do_ramp_log2"] = ramp_log2
    if reduction is not None:
        fig["do_reduction"] = reduction
    if comp.mimo is not None:
        r = comp.mimo
        fig["residual_do"] = {
            "N": r.N,
            "n": r.n,
            "rshift": list(r.rshift),
            "macs": r.macs,
            "hankel_singular_values": list(r.hsv),
            "rows": [
                {"src": list(a), "coef": [int(c) if r.fixed else float(c) for c in b]}
                for a, b in r.rows
            ],
        }
    progs = _programs(comp)
    for blk in fig["blocks"]:
        blk["program"] = progs[blk["name"]]
    return fig


def _programs(comp: Compiled) -> dict:
    """Every block's program as it runs (integers and shifts, or float32 coefficients)."""
    out = {}
    for b in comp.blocks:
        q = b.part.q
        if q is not None:
            shifts = [q.rshift(i) for i in range(len(q.coef))]
            out[b.name] = program_to_dict(b.part.run, q.coef, shifts)
        else:
            out[b.name] = program_to_dict(b.part.run)
    return out


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return str(x)
    if isinstance(x, (np.floating, np.integer)):
        return _clean(x.item())
    return x


def output_files(prefix: str) -> list[str]:
    return [
        f"{prefix}.h",
        f"{prefix}.c",
        f"{prefix}_vectors.h",
        f"test_{prefix}.c",
        "pil_main.c",
        "Makefile",
        "dob_fixed.h",
        "multi.json",
    ]


def _check_ramp(ramp_samples) -> None:
    if (
        isinstance(ramp_samples, bool)
        or not isinstance(ramp_samples, int)
        or not 1 <= ramp_samples <= 4096
        or ramp_samples & (ramp_samples - 1)
    ):
        raise CodegenError(f"the DO ramp must be a power of two in 1..4096 (got {ramp_samples})")


def generate_multi(
    problem_or_dict,
    fmt: str,
    out_dir,
    do: StateSpace | None = None,
    realization="auto",
    name: str | None = None,
    e_full_scale: float | None = None,
    do_order=None,
    ramp_samples: int = RAMP_SAMPLES,
    force: bool = False,
    do_reduction: str = "auto",
    do_tolerance: float = TOLERANCE,
    loops=None,
) -> MultiGenerated:
    """Generate the C of an n-actuator multirate controller (see the module docstring).

    Parameters
    ----------
    problem_or_dict : dobgen.multi.Problem, dict or MultiSpec
        The outer controllers (at ts), the multirate filters (at ts / m) and the channel names
        (see :func:`dobgen.codegen.multi_blocks.spec_from_dict` for the dict).
    fmt : str
        ``float32`` or ``q31``.
    do : StateSpace, optional
        The DO: from e to the n command channels (at ts: added to the held commands; at
        ts / m: added to the filter outputs), or with inputs ``[e, v (n)]`` at ts.
    realization : str or dict
        ``auto``, ``dense``, ``modal`` or ``sos`` for every block, or per block/channel/role.
    e_full_scale : float, optional
        The error's full scale (a Problem: one track pitch by default).
    do_order : int, list or "auto", optional
        A SIMO DO: balanced truncation of each channel to this order (a list: per
        channel).  The DO in residual form with a ``dobgen.multi`` Problem: None or
        ``"auto"`` choose the smallest order of the closed-loop balanced truncation whose
        reduced DO, with the format's coefficients, keeps every case stable and the
        worst-case 3 sigma within ``do_tolerance`` of the unreduced DO's (exact, over the
        Problem's cases; ``codegen/multi_reduce.py``); an int reduces to that order in
        the loop.  Without a Problem (a dict): open-loop balanced truncation to the order.
    ramp_samples : int
        The DO switch ramp (a power of two, 1..4096).
    do_reduction : str
        ``auto`` (in the loop when a Problem is given, else open loop), ``loop`` or
        ``open`` (the plain balanced truncation of the DO's ``[e, v] -> d`` map).
    do_tolerance : float
        The relative change of the worst-case 3 sigma the reduced DO may cause (0.02).
    loops : list, optional
        The lifted loops of the Problem's cases (``dobgen.multi.design.baseline``), to
        reuse them; computed here when needed.
    """
    if fmt not in FORMATS:
        raise CodegenError(
            f"unknown format {fmt!r} for the multirate controller; valid: " + ", ".join(FORMATS)
        )
    _check_ramp(ramp_samples)
    spec = _spec(problem_or_dict, do, name, e_full_scale)
    od = as_output(out_dir, "codegen", force)
    nf = get_format(fmt)
    check_realization(realization)
    spec, reduction = reduce_for_codegen(
        problem_or_dict, spec, nf, do_order, do_reduction, do_tolerance, loops, progress.detail
    )
    comp = compile_spec(spec, nf, realization, None if reduction else do_order)
    prefix = f"{spec.name}_{fmt}"
    ramp_log2 = ramp_samples.bit_length() - 1
    scen = scenarios(nf.frac or 31, NVEC, np.random.default_rng(20261217))
    check = _check_model(comp, scen, ramp_log2)
    ctx = _context(comp, prefix, ramp_log2, scen)
    fig = _all_figures(comp, check, prefix, ramp_log2, reduction)
    files = _render(ctx, prefix)
    files["multi.json"] = json.dumps(_clean(fig), indent=1, sort_keys=True) + "\n"
    with od.staging() as tmp:
        for fn, text in files.items():
            (tmp / fn).write_text(text)
        shutil.copyfile(firmware_dir() / "dob_fixed.h", tmp / "dob_fixed.h")
    return MultiGenerated(prefix, fmt, od.path, tuple(sorted(output_files(prefix))), comp, fig)


def _render(ctx: dict, prefix: str) -> dict:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir() / "multi")),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["cf"] = lambda v: get_format("float32").literal(v)
    tpl = {
        f"{prefix}.h": "controller.h.j2",
        f"{prefix}.c": "controller.c.j2",
        f"{prefix}_vectors.h": "vectors.h.j2",
        f"test_{prefix}.c": "test.c.j2",
        "pil_main.c": "pil_main.c.j2",
        "Makefile": "Makefile.j2",
    }
    return {fn: env.get_template(t).render(ctx) for fn, t in tpl.items()}
