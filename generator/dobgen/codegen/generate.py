"""Code generation: design.json -> realization -> structure -> number format -> C.

The discrete controller parts (outer loop C and DO, see realization.py) are compiled
to straight-line row programs by each candidate structure (dense, modal, sos; see
structures.py) and number format (numformat.py).  For every candidate the analytic
output-error bound (rounding plus coefficient quantization) and the predicted
instruction count (a linear model calibrated against ``dobgen pil``) are computed;
``auto`` picks the cheapest candidate within the error budget.  The C has
compile-time constant shifts, lengths and coefficients (unrolled multiply-accumulate
code, ``static const`` aligned tables, no globals, no malloc).

Output directory (self-contained): the controller ``<name>_<fmt>.{h,c}``, the header
``dob_fixed.h`` it uses, Unity test vectors and runner generated from the Python
model, a Makefile, the SIL files, and ``codegen.json`` / ``codegen.md`` with the
figures of every candidate.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import jinja2
import numpy as np

from dobgen._version import __version__
from dobgen.app import progress
from dobgen.app.outdir import as_output
from dobgen.app.resources import firmware_dir, sil_dir, templates_dir
from dobgen.codegen.cmodel import ControllerModel, program_to_dict
from dobgen.codegen.contracts import float_boxes, limits_literals
from dobgen.codegen.dbc import render_dbc
from dobgen.codegen.errsearch import search_worst_error
from dobgen.codegen.numformat import EPS32, PartRun, get_format
from dobgen.codegen.program import simulate_program, slot_l1
from dobgen.codegen.realization import realize, sampled_figures
from dobgen.codegen.report_md import render_codegen_report
from dobgen.codegen.structures import STRUCTURES, StructureUnavailable
from dobgen.errors import CodegenError, SpecError
from dobgen.loop.running import disturbance_shaping as design_shaping
from dobgen.lti import StateSpace, freqresp
from dobgen.pipeline.design_json import _clean, load_design_json, system
from dobgen.spec.parse import (
    CODEGEN_FORMATS,
    CODEGEN_REALIZATIONS,
    DisturbanceSpec,
    parse_codegen_table,
)

__all__ = [
    "NVEC",
    "REALIZATIONS",
    "FORMATS",
    "DEFAULT_BUDGET_FACTOR",
    "DO_RAMP_SAMPLES",
    "MAX_PES_LOSS_PCT",
    "UFS_MARGIN",
    "RUNTIME_FILES",
    "SIL_FILES",
    "INSTR_MODEL",
    "Generated",
    "Candidate",
    "predict_instructions",
    "disturbance_shaping",
    "build_candidate",
    "Setting",
    "Settings",
    "DEFAULTS",
    "check_given",
    "resolve_settings",
    "choose",
    "generate",
    "output_files",
    "arm_sizes",
]

NVEC = 2500  # samples per scenario (5 scenarios)
REALIZATIONS = CODEGEN_REALIZATIONS  # auto | dense | modal | sos
FORMATS = CODEGEN_FORMATS
DEFAULT_BUDGET_FACTOR = 4.0
DO_RAMP_SAMPLES = 16
MAX_PES_LOSS_PCT = (
    2.0  # --order: points of PES improvement the reduced DO may lose (see realization.pes_loss_pp)
)
UFS_MARGIN = 1e-3
RUNTIME_FILES = ("dob_fixed.h", "dob_link.h", "dob_link.c")
SIL_FILES = ("dob_socketcan.h", "dob_socketcan.c", "sil_node.c")

# predicted instructions per step = a * MACs + b * rounded rows + c * states + d, per format
# and core:
# non-negative least squares on the `dobgen pil` counts (QEMU, exact) of the HDD example's dense,
# modal and sos controllers (bench/bench_cstep.py --calibrate prints the fit)
INSTR_MODEL = {
    ("q31", "m4f"): (3.00, 5.08, 2.91, 0.0),
    ("q31", "m0"): (41.60, 0.0, 5.62, 0.0),
    ("q15", "m4f"): (2.21, 5.73, 4.40, 0.0),
    ("q15", "m0"): (9.15, 5.24, 7.89, 0.0),
    # float32 refitted after the row-box checks replaced the state-sum test (hdd_discrete
    # dense / modal / sos counts of `dobgen pil`, -O2)
    ("float32", "m4f"): (2.33, 9.92, 3.87, 0.0),
    ("float32", "m0"): (192.93, 28.76, 0.0, 0.0),
}


@dataclass(frozen=True, eq=False)
class Generated:
    prefix: str
    fmt: str
    files: tuple[str, ...]
    figures: dict


@dataclass(frozen=True, eq=False)
class Candidate:
    """One structure in one format: both parts as they would run, with bound and cost."""

    structure: str
    parts: tuple[PartRun, PartRun] | None  # (C, DO); None when unavailable
    u_full_scale: float
    bound: float  # worst-case |u - u_exact|: LSB (fixed) or physical (float32)
    rounding: float
    coefficient: float
    macs: int
    rows: int
    states: int
    predicted: dict
    why: str = ""

    @property
    def available(self) -> bool:
        return self.parts is not None

    def summary(self) -> dict:
        return {
            "structure": self.structure,
            "available": self.available,
            "why": self.why,
            "bound": self.bound,
            "rounding_bound": self.rounding,
            "coefficient_bound": self.coefficient,
            "macs": self.macs,
            "rows": self.rows,
            "states": self.states,
            "predicted_instructions": self.predicted,
        }


def predict_instructions(fmt: str, macs: int, rows: int, states: int) -> dict:
    out = {}
    for tgt in ("m4f", "m0"):
        a, b, c, d = INSTR_MODEL[(fmt, tgt)]
        out[tgt] = a * macs + b * rows + c * states + d
    return out


def _c_list(vals, per_line=6):
    items = [str(v) for v in vals]
    lines = [
        "    " + ", ".join(items[i : i + per_line]) + "," for i in range(0, len(items), per_line)
    ]
    return "\n".join(lines) if lines else "    0"


def _c_float(v: float) -> str:
    return get_format("float32").literal(v)


def _rel_freq_error(g: StateSpace, h: StateSpace, dt: float) -> float:
    w = np.linspace(1e-3, np.pi, 4000) / dt
    G = freqresp(StateSpace(g.A, g.B, g.C, g.D, dt), w)[:, 0, 0]
    H = freqresp(StateSpace(h.A, h.B, h.C, h.D, dt), w)[:, 0, 0]
    return float(np.max(np.abs(G - H)) / max(np.max(np.abs(G)), 1e-300))


def _program_ss(p, y_scale: float, u_scale: float, dt: float) -> StateSpace:
    """The input-output system of a (normalized) program in physical units."""
    A, B, _, C, D, _, _, _ = p.system()
    return StateSpace(A, B / y_scale, C * u_scale, D * u_scale / y_scale, dt)


def disturbance_shaping(dist, fs: float) -> tuple[StateSpace | None, str]:
    """The spec's plant-input disturbance model as design.json records it (the design's own
    shaping filter, rebuilt from the recorded DisturbanceSpec) and its label."""

    if not isinstance(dist, dict) or dist.get("kind", "white") == "white":
        return None, "white"
    ds = DisturbanceSpec(
        str(dist["kind"]), float(dist.get("corner_rad_s", 0.0)), int(dist.get("order", 0))
    )
    sh = design_shaping(SimpleNamespace(disturbance=ds, sample_rate_hz=fs))
    return sh, f"{ds.kind} (order {ds.order}, corner {ds.corner_rad_s / (2 * np.pi):.4g} Hz)"


def _marginal_modes(g: StateSpace, fs: float) -> str:
    p = g.poles()
    m = p[np.abs(p) >= 1 - 1e-9]
    return ", ".join(
        f"z = {complex(z).real:.6f}{complex(z).imag:+.6f}j "
        f"({abs(np.angle(z)) * fs / 2 / np.pi:.1f} Hz)"
        for z in m[:4]
    )


def build_candidate(
    name: str, fmt, C: StateSpace, DO: StateSpace, fs: float, yfs: float
) -> Candidate:
    """Compile both parts with structure ``name`` in format ``fmt``; bounds and cost."""
    try:
        progs = [STRUCTURES[name].build(g, fs) for g in (C, DO)]
    except StructureUnavailable as e:
        return Candidate(
            name, None, float("nan"), float("inf"), float("inf"), float("inf"), 0, 0, 0, {}, str(e)
        )
    l1s = [slot_l1(p) for p in progs]
    finite = all(l.finite for l in l1s)
    if not finite:
        if fmt.fixed:
            which = [lab for lab, l, g in zip(("outer loop C", "DO"), l1s, (C, DO)) if not l.finite]
            g = C if which[0] == "outer loop C" else DO
            raise CodegenError(
                f"format {fmt.name}: the {which[0]} has a marginal or unstable mode "
                f"({_marginal_modes(g, fs)}): "
                "its states grow without bound for a bounded input, so no fixed-point scaling "
                "exists. "
                "Use --format float32 (it runs marginal parts; its error bound then holds over "
                "the test "
                "horizon only), or move the pole inside the unit circle in the design (a leaky "
                "integrator)"
            )
        l1s = [slot_l1(p, horizon=NVEC) for p in progs]
    ufs = (
        float(l1s[0].value[progs[0].out, 0] + l1s[1].value[progs[1].out, 0])
        * yfs
        * (1 + UFS_MARGIN)
    )
    parts = tuple(fmt.prepare(lab, p, l, yfs, ufs) for lab, p, l in zip(("C", "DO"), progs, l1s))
    if fmt.fixed:
        rc = [fmt.bound_lsb(r) for r in parts]
        rnd, coef = sum(r for r, _ in rc), sum(c for _, c in rc)
        bound = rnd + coef
    else:
        hz = None if finite else NVEC
        bound = sum(fmt.bound_abs(r, yfs, hz) for r in parts)
        rnd, coef = bound, 0.0
    macs = sum(p.macs for p in progs)
    rows = sum(len(p.rows) for p in progs)
    states = sum(p.n for p in progs)
    return Candidate(
        name,
        parts,
        ufs,
        bound,
        rnd,
        coef,
        macs,
        rows,
        states,
        predict_instructions(fmt.name, macs, rows, states),
        "" if finite else "marginal part: bounds over the test horizon only",
    )


@dataclass(frozen=True)
class Setting:
    """One codegen option as used, and where it came from: ``cli`` (or ``argument`` for the
    Python API), ``spec`` (the spec's ``[codegen]`` table, carried in design.json) or
    ``default``."""

    value: object
    source: str


@dataclass(frozen=True)
class Settings:
    """The codegen options in effect (see :func:`resolve_settings`)."""

    format: Setting
    realization: Setting
    error_budget: Setting  # absolute (LSB; float32: output units), or None: use the factor
    error_budget_factor: Setting  # auto's budget = this x the dense bound (when no absolute budget)
    do_ramp_samples: Setting
    max_ms_loss_db: Setting
    max_pes_loss_pct: Setting  # percentage points of PES improvement --order may lose

    def as_dict(self) -> dict:
        return {k: {"value": v.value, "source": v.source} for k, v in self.__dict__.items()}

    def budget_text(self) -> str:
        """How the error budget was set, for codegen.md."""
        b, f = self.error_budget, self.error_budget_factor
        if b.value is not None:
            return f"given as {b.value:.4g} ({b.source})"
        return f"{f.value:g}x the dense bound ({f.source})"


DEFAULTS = {
    "realization": "auto",
    "error_budget_factor": DEFAULT_BUDGET_FACTOR,
    "do_ramp_samples": DO_RAMP_SAMPLES,
    "max_ms_loss_db": 0.5,
    "max_pes_loss_pct": MAX_PES_LOSS_PCT,
}


def check_given(given: dict) -> None:
    """Refuse a bad explicitly given option (before any work)."""
    r, b, m = given.get("realization"), given.get("error_budget"), given.get("max_ms_loss_db")
    d, f = given.get("do_ramp_samples"), given.get("format")
    if f is not None and f not in FORMATS:
        raise CodegenError(f"unknown format {f!r}; valid: {', '.join(FORMATS)}")
    if r is not None and r not in REALIZATIONS:
        raise CodegenError(f"unknown realization {r!r}; valid: {', '.join(REALIZATIONS)}")
    if d is not None and (
        isinstance(d, bool) or not isinstance(d, int) or d < 1 or d > 4096 or d & (d - 1)
    ):
        raise CodegenError(f"--do-ramp must be a power of two in 1..4096 (got {d})")
    if b is not None and not (isinstance(b, (int, float)) and np.isfinite(b) and b > 0):
        raise CodegenError(f"--error-budget must be a positive finite number (got {b})")
    if m is not None and not (isinstance(m, (int, float)) and np.isfinite(m) and m >= 0):
        raise CodegenError(f"--max-ms-loss must be a finite number >= 0 (got {m})")
    q = given.get("max_pes_loss_pct")
    if q is not None and not (isinstance(q, (int, float)) and np.isfinite(q) and q >= 0):
        raise CodegenError(f"--max-pes-loss must be a finite number >= 0 (got {q})")


def resolve_settings(data: dict, where: str, given: dict, given_as: str = "argument") -> Settings:
    """Codegen options: a given (non-None) value wins, then design.json's ``codegen`` block (the
    spec's ``[codegen]`` table), then dobgen's default.

    Raises :class:`CodegenError` for a bad value in either place (a hand-edited design.json
    included), listing the valid choices.
    """

    check_given(given)
    block = data.get("codegen")
    block = {} if block is None else block  # design.json written before [codegen] existed
    try:
        spec = parse_codegen_table(block, "codegen").as_dict()
    except SpecError as e:
        raise CodegenError(f"{where}: {e.path}: {e.message}") from None
    b = given.get("error_budget")

    def pick(key: str) -> Setting:
        if given.get(key) is not None:
            return Setting(given[key], given_as)
        if key in spec:
            return Setting(spec[key], "spec")
        return Setting(DEFAULTS.get(key), "default")

    fmt = pick("format")
    if fmt.value is None:
        raise CodegenError(
            f"no number format: give --format ({', '.join(FORMATS)}) or set format in the "
            "spec's [codegen] table"
        )
    budget = (
        Setting(b, given_as) if b is not None else Setting(None, "not given (the factor applies)")
    )
    factor = (
        pick("error_budget_factor")
        if b is None
        else Setting(None, "unused (absolute budget given)")
    )
    return Settings(
        fmt,
        pick("realization"),
        budget,
        factor,
        pick("do_ramp_samples"),
        pick("max_ms_loss_db"),
        pick("max_pes_loss_pct"),
    )


def choose(
    cands: list[Candidate],
    requested: str,
    budget: float | None,
    factor: float = DEFAULT_BUDGET_FACTOR,
    source: str = "",
) -> tuple[Candidate, float]:
    by = {c.structure: c for c in cands}
    if requested != "auto":
        c = by[requested]
        if not c.available:
            via = {"cli": "--realization", "spec": "the spec's [codegen] realization"}.get(
                source, "realization"
            )
            raise CodegenError(f"{via} {requested} is not possible for this design: {c.why}")
        return c, budget if budget is not None else float("nan")
    dense = by["dense"]
    if budget is None:
        budget = factor * dense.bound
    ok = [c for c in cands if c.available and c.bound <= budget * (1 + 1e-12)]
    if not ok:
        raise CodegenError(
            f"no realization meets the error budget {budget:.4g}: "
            + "; ".join(f"{c.structure} {c.bound:.4g}" for c in cands if c.available)
        )
    return min(ok, key=lambda c: (c.predicted["m4f"], c.bound)), budget


def _scenarios(fmt: str, frac: int, h_u: np.ndarray, rng: np.random.Generator) -> list[dict]:
    """Five input scenarios of NVEC samples each, in Q(frac) integers (float formats scale them)."""
    top, bot = 2**frac - 1, -(2**frac)
    k = np.arange(NVEC)
    worst = np.where(h_u[::-1][np.arange(NVEC) % len(h_u)] >= 0, top, bot)
    sc = [
        ("step", "half full-scale step, DO on", np.full(NVEC, top // 2), np.ones(NVEC)),
        (
            "random",
            "uniform random over full scale, DO toggled every 700 samples",
            rng.integers(bot, top + 1, NVEC),
            (k // 700) % 2 == 0,
        ),
        (
            "fullscale",
            "square wave between the extremes of the input range, DO on",
            np.where((k // 37) % 2 == 0, top, bot),
            np.ones(NVEC),
        ),
        (
            "worst",
            "l1-worst-case sign sequence at full scale: drives |u| to its bound",
            worst,
            np.ones(NVEC),
        ),
        (
            "off",
            "random, DO off then on at sample 1250",
            rng.integers(bot // 4, top // 4, NVEC),
            k >= NVEC // 2,
        ),
    ]
    return [
        {"name": n, "doc": d, "y": np.asarray(y, np.int64), "en": np.asarray(e, bool)}
        for n, d, y, e in sc
    ]


def _c_part(key: str, r: PartRun, fmt, prefix: str) -> dict:
    """Coefficient table (one commented line per row) and the straight-line body of one part."""
    run = r.q if fmt.fixed else None
    prog = r.run
    n = prog.n
    table = f"{prefix}_{key}_k"
    names = [f"x{i}" for i in range(n)] + ["y"] + [f"t{k}" for k in range(len(prog.rows))]
    tab, body, base = [], [], 0
    for i in range(n):
        body.append(f"const {fmt.ctype} x{i} = c->x{key}[{i}];   /* {prog.state_labels[i]} */")
    for k in range(len(prog.rows)):
        body.append(f"{fmt.ctype} t{k};")
    for k, row in enumerate(prog.rows):
        if fmt.fixed:
            vals = [fmt.literal(v) for v in run.coef[k]]
            note = f"in Q{fmt.frac - run.shift[k]}, result >> {run.rshift(k)}"
        else:
            vals = [fmt.literal(c) for _, c in row.terms]
            note = "physical units"
        srcs = ", ".join(names[s] for s, _ in row.terms)
        tab.append(f"    /* row {k}: t{k} = {row.label} <- [{srcs}] ({note}) */")
        tab.append("    " + ", ".join(vals) + ",")
        for j, (src, _) in enumerate(row.terms):
            body.append(fmt.c_mac(j == 0, f"{table}[{base + j}]", names[src]))
        if fmt.fixed:
            body.append(f"t{k} = {fmt.round_fn}(acc, {run.rshift(k)}u);")
        else:
            body.append(f"t{k} = acc;")
        base += len(row.terms)
    nexts = [names[s] for s in prog.next_state]
    return {
        "key": key,
        "table": table,
        "len": max(base, 1),
        "rows": "\n".join(tab) if tab else "    0",
        "body": body,
        "next": nexts,
        "out": names[prog.out],
        "n": n,
        "macs": prog.macs,
        "nrows": len(prog.rows),
    }


def generate(
    design_json: str | Path,
    fmt: str | None,
    out: str | Path,
    order: int | None = None,
    method: str | None = None,
    realization: str | None = None,
    error_budget: float | None = None,
    do_ramp: int | None = None,
    max_ms_loss_db: float | None = None,
    given_as: str = "argument",
    max_pes_loss_pct: float | None = None,
) -> Generated:
    """Generate the C controller for ``design_json``.

    Options left ``None`` come from design.json's ``codegen`` block (the spec's ``[codegen]``
    table), else dobgen's defaults; codegen.json/codegen.md record each value and its source.

    Parameters
    ----------
    fmt : str, optional
        ``float32``, ``q31`` or ``q15`` (default: the spec's ``codegen.format``).
    order : int, optional
        Balanced truncation of the DO to this order (the reduced loop is refused when unstable,
        when its Ms exceeds the full loop's by more than ``max_ms_loss_db``, default 0.5 dB, or
        when it loses more than ``max_pes_loss_pct`` percentage points of the full loop's
        PES-variance improvement, default 2).
    max_pes_loss_pct : float, optional
        See ``order``: full loop's improvement ``100 (1 - var_with / var_without)`` minus the
        reduced loop's, in percentage points.
    realization : str, optional
        ``auto`` (cheapest within the error budget; the default), ``dense``, ``modal`` or ``sos``.
    error_budget : float, optional
        Worst-case output error allowed (LSB for fixed formats, physical units for float32);
        default: the dense realization's bound times ``codegen.error_budget_factor`` (4).
    do_ramp : int, optional
        Samples (a power of two, 1..4096; default 16) over which u_DO is ramped in or out when
        the DO is switched.
    given_as : str
        The source recorded for the values given here (the CLI passes ``cli``).
    """
    given = {
        "format": fmt,
        "realization": realization,
        "error_budget": error_budget,
        "do_ramp_samples": do_ramp,
        "max_ms_loss_db": max_ms_loss_db,
        "max_pes_loss_pct": max_pes_loss_pct,
    }
    check_given(given)  # bad options first
    out = as_output(out, "codegen")  # refuse a directory holding user files before any work
    data = load_design_json(design_json)
    st = resolve_settings(data, str(design_json), given, given_as)
    fmt, realization = st.format.value, st.realization.value
    do_ramp, max_ms_loss_db = st.do_ramp_samples.value, st.max_ms_loss_db.value
    nf = get_format(fmt)
    name = data["name"]
    fs = float(data["sample_rate_hz"])
    yfs = float(data["input_full_scale"])
    try:
        # the discrete controllers the design evaluated (the loop that runs); an explicit
        # --discretization re-discretizes a continuous DO instead
        C, P = system(data, "C_d"), system(data, "P_d")
        DO = (
            system(data, "C_DO_d")
            if method is None or data["domain"] == "discrete"
            else system(data, "C_DO")
        )
    except (KeyError, ValueError) as e:
        raise CodegenError(f"{design_json}: malformed systems block ({e})") from None
    method = method or data.get("discretization", "zoh")
    delay = int(data.get("delay_samples", 0))
    dist = data.get("disturbance", {"kind": "white"})
    shaping, dist_label = disturbance_shaping(dist, fs)
    progress.stage(
        "realizing C and the DO (discrete, minimal, balanced) and checking the sampled loop"
    )
    real = realize(
        name, C, DO, P, fs, method, order, delay, max_ms_loss_db, shaping, st.max_pes_loss_pct.value
    )
    prefix = f"{name}_{fmt}"
    rng = np.random.default_rng(20261215)
    fixed = nf.fixed
    wanted = list(STRUCTURES) if realization == "auto" else sorted({"dense", realization})
    cands = []
    for s in wanted:
        progress.stage(f"{fmt} {s} realization: scaling, quantization and error bound")
        c = build_candidate(s, nf, real.C.sys, real.DO.sys, fs, yfs)
        unit = "LSB" if nf.fixed else "output units"
        progress.detail(
            f"{s}: error bound {c.bound:.4g} {unit}, {c.macs} MACs"
            if c.available
            else f"{s}: {c.why}"
        )
        cands.append(c)
    cand, budget = choose(
        cands,
        realization,
        st.error_budget.value,
        st.error_budget_factor.value,
        st.realization.source,
    )
    pc, pd = cand.parts
    ufs = cand.u_full_scale
    fig: dict = {
        "format": fmt,
        "discretization": method if data["domain"] == "continuous" else "none (discrete design)",
        "delay_samples": delay,
        "order_C": real.C.sys.n,
        "order_DO": real.DO.sys.n,
        "hankel_singular_values_DO": list(real.DO.hsv),
        "truncation_error_hinf": real.truncation_error,
        "order_note": real.order_note,
        "sampled_full_DO": real.sampled_full,
        "sampled_float64": real.sampled,
        "y_full_scale": yfs,
        "u_full_scale": ufs,
        "realization": cand.structure,
        "realization_requested": realization,
        "error_budget": budget,
        "candidates": [c.summary() for c in cands],
        "do_ramp_samples": do_ramp,
        "settings": st.as_dict(),
        "error_budget_text": st.budget_text(),
        "disturbance": dist_label,
        "bounded": all(p.bounded for p in cand.parts),
    }
    ctx = dict(
        p=prefix,
        P=prefix.upper(),
        name=name,
        version=__version__,
        spec_sha=data["spec_sha256"],
        gamma=data["certificate"]["gamma"],
        hinf=data["certificate"]["hinf_norm"],
        pes_design=data["metrics"]["pes_improvement_pct"],
        domain=data["domain"],
        pes_sampled=real.sampled["pes_improvement_pct"],
        disturbance=dist_label,
        fs=fs,
        method=fig["discretization"],
        delay=delay,
        nc=real.C.sys.n,
        nd=real.DO.sys.n,
        fmt=fmt,
        fixed=fixed,
        yfs=yfs,
        ufs=ufs,
        t=nf.ctype,
        acc=nf.acc,
        row_acc=nf.row_acc,
        kern=nf.kern,
        structure=cand.structure,
        structure_doc=STRUCTURES[cand.structure].doc,
        ramp=do_ramp,
        ramp_log2=do_ramp.bit_length() - 1,
        macs=cand.macs,
        bounded=fig["bounded"],
    )
    ctx["parts"] = [_c_part("c", pc, nf, prefix), _c_part("d", pd, nf, prefix)]
    ctx["lim_lo"], ctx["lim_hi"] = limits_literals(fmt)
    ctx["state_box"] = []
    for part, r in zip(ctx["parts"], (pc, pd)):
        part["checks"] = []
        if not fixed:
            part["checks"], states = float_boxes(r, part["key"], yfs)
            ctx["state_box"] += states
    ctx["xc_len"], ctx["xd_len"] = max(pc.run.n, 1), max(pd.run.n, 1)
    ctx["nsc"], ctx["nsd"] = pc.run.n, pd.run.n
    progress.stage(
        f"{cand.structure} chosen; checking the {fmt} model against float64 on the test vectors"
    )
    imp = np.r_[1.0, np.zeros(NVEC - 1)]
    h = simulate_program(pc.scaled.prog, imp) - simulate_program(pd.scaled.prog, imp)
    scen = _scenarios(fmt, nf.frac or 31, h, rng)
    ramp_log2 = ctx["ramp_log2"]
    if fixed:
        frac = nf.frac
        Cq = _program_ss(pc.run, 1.0, 1.0, 1.0)
        Cq = StateSpace(Cq.A, Cq.B / yfs, Cq.C * ufs, Cq.D * ufs / yfs, 1.0 / fs)
        Dq = _program_ss(pd.run, 1.0, 1.0, 1.0)
        Dq = StateSpace(Dq.A, Dq.B / yfs, Dq.C * ufs, Dq.D * ufs / yfs, 1.0 / fs)
        after = sampled_figures(real.P_d, Cq, Dq, delay, shaping)
        rho = max(
            float(np.max(np.abs(Cq.poles()))) if Cq.n else 0.0,
            float(np.max(np.abs(Dq.poles()))) if Dq.n else 0.0,
        )
        cerr = max(
            _rel_freq_error(real.C.sys, Cq, 1 / fs), _rel_freq_error(real.DO.sys, Dq, 1 / fs)
        )
        deg = (
            100 * (after["with"]["pes_var"] / real.sampled["with"]["pes_var"] - 1)
            if after["with"]["stable"]
            else float("inf")
        )
        fig.update(
            {
                "quantized": after,
                "controller_spectral_radius": rho,
                "coef_freq_error_rel": cerr,
                "pes_degradation_pct": deg,
            }
        )
        if rho >= 1.0 or not after["with"]["stable"] or not after["without"]["stable"]:
            raise CodegenError(
                f"format {fmt} breaks the loop: controller spectral radius {rho:.6f}, sampled "
                "loop stable "
                f"with DO {after['with']['stable']} (spectral radius "
                f"{after['with']['spectral_radius']:.6f}), "
                f"coefficient frequency-response error {cerr:.3g}; use a wider format"
            )
        err_lsb = cand.bound + 0.5  # + half an LSB of the ramp product while the DO ramps
        node_peak = max(pc.node_peak, pd.node_peak)
        fig.update(
            {
                "predicted_error_lsb": err_lsb,
                "rounding_bound_lsb": cand.rounding,
                "coefficient_bound_lsb": cand.coefficient,
                "node_peak": node_peak,
            }
        )
        ctx.update(
            frac=frac,
            err_lsb=err_lsb,
            rnd_lsb=cand.rounding,
            coef_lsb=cand.coefficient,
            coef_err=cerr,
            node_peak=node_peak,
        )
        model = ControllerModel(fmt, {"C": pc.q, "DO": pd.q}, ramp_log2, yfs)
        errs, errs_q = [], []
        for s in scen:
            model.reset()
            model.ramp = do_ramp
            u, _, _ = model.run(s["y"], s["en"])
            yref = s["y"].astype(float) / 2**frac
            g = _ramp_gain(s["en"], do_ramp)
            uref = (
                simulate_program(pc.scaled.prog, yref) - g * simulate_program(pd.scaled.prog, yref)
            ) * 2**frac
            uq = (simulate_program(pc.run, yref) - g * simulate_program(pd.run, yref)) * 2**frac
            errs.append(u - uref)
            errs_q.append(u - uq)
            s["y_c"] = _c_list([nf.literal(v) for v in s["y"]], 8)
            s["u_c"] = _c_list([nf.literal(v) for v in u], 8)
        e = np.concatenate(errs)
        eq = float(np.max(np.abs(np.concatenate(errs_q))))
        per = {s["name"]: float(np.max(np.abs(x))) for s, x in zip(scen, errs)}
        fig.update(
            {
                "err_vs_float64_max_lsb": float(np.max(np.abs(e))),
                "rounding_err_max_lsb": eq,
                "err_vs_float64_rms_lsb": float(np.sqrt(np.mean(e**2))),
                "err_vs_float64_max_lsb_by_scenario": per,
                "err_vs_float64_max_rel": float(np.max(np.abs(e)) / 2**frac),
            }
        )
        progress.stage("searching the input sequence that maximizes the output error")
        fig["err_search"] = search_worst_error(
            fmt, pc, pd, ramp_log2, yfs, frac, np.random.default_rng(20261217)
        )
        if fig["err_search"]["max_lsb"] > err_lsb * (1 + 1e-9):
            raise CodegenError(
                f"internal: the error search found {fig['err_search']['max_lsb']:.2f} LSB, "
                f"above the predicted bound {err_lsb:.2f} LSB"
            )
        if eq > cand.rounding + 0.5 + 1e-9 or float(np.max(np.abs(e))) > err_lsb * (1 + 1e-9):
            raise CodegenError(
                f"internal: {fmt} error {float(np.max(np.abs(e))):.2f} LSB (rounding {eq:.2f}) "
                "exceeds "
                f"the predicted bound {err_lsb:.2f} LSB (rounding {cand.rounding:.2f})"
            )
    else:
        f32_abs = cand.bound
        f32_rel = 4 * EPS32
        ctx.update(f32_abs=f32_abs, f32_rel=f32_rel)
        model = ControllerModel(fmt, {"C": pc.run, "DO": pd.run}, ramp_log2, yfs)
        errs, mags = [], []
        for s in scen:
            y = (s["y"].astype(float) / 2**31 * yfs).astype(np.float32)
            g = _ramp_gain(s["en"], do_ramp)
            u64 = simulate_program(pc.phys, y.astype(float)) - g * simulate_program(
                pd.phys, y.astype(float)
            )
            model.reset()
            model.ramp = do_ramp
            u32, _, _ = model.run(y, s["en"])
            errs.append(u32 - u64)
            mags.append(np.abs(u64))
            s["y_c"] = _c_list([_c_float(v) for v in y], 6)
            s["u_c"] = _c_list([_c_float(v) for v in u64], 6)
            s["u32_c"] = _c_list([_c_float(v) for v in u32], 6)  # the operation-order model: exact
        e, m = np.concatenate(errs), np.concatenate(mags)
        fig.update(
            {
                "f32_bound_abs": f32_abs,
                "f32_bound_rel": f32_rel,
                "err_vs_float64_max_abs": float(np.max(np.abs(e))),
                "err_vs_float64_rms_abs": float(np.sqrt(np.mean(e**2))),
                "err_vs_float64_max_rel": float(np.max(np.abs(e)) / max(np.max(m), 1e-300)),
                "err_vs_float64_max_lsb_of_full_scale_q31": float(np.max(np.abs(e)) / ufs * 2**31),
            }
        )
        if np.any(np.abs(e) > f32_abs + f32_rel * m):
            raise CodegenError("internal: the float32 model exceeds the analytic float32 bound")
    can = data.get("can", {"sensor_id": 0x100, "command_id": 0x101, "control_id": 0x102})
    ctx["can"] = {
        "sensor": can["sensor_id"],
        "command": can["command_id"],
        "control": can["control_id"],
    }
    model_d = {
        "kind": "dobgen-controller-model",
        "format_version": 1,
        "prefix": prefix,
        "format": fmt,
        "fs": fs,
        "delay": delay,
        "y_full_scale": yfs,
        "u_full_scale": ufs,
        "can": can,
        "realization": cand.structure,
        "do_ramp_log2": ramp_log2,
        "P_d": real.P_d.to_dict(),
        "disturbance": data.get("disturbance", {"kind": "white"}),
        "units": data.get("units", {"y": "", "u": ""}),
        "predicted": real.sampled if not fixed else fig["quantized"],
    }
    if fixed:
        model_d["program"] = {
            k: program_to_dict(r.run, r.q.coef, [r.q.rshift(i) for i in range(len(r.q.coef))])
            for k, r in (("C", pc), ("DO", pd))
        }
    else:
        model_d["program"] = {k: program_to_dict(r.run) for k, r in (("C", pc), ("DO", pd))}
    ctx["model_json"] = json.dumps(_clean(model_d), indent=1, sort_keys=True) + "\n"
    ctx["dbc"] = render_dbc(
        model_d
    )  # the node's CAN frames, physical units (sil/controller.dbc.j2)
    for s in scen:
        s["en_c"] = _c_list([int(v) for v in s["en"]], 20)
    ctx["scenarios"] = [
        {
            "name": s["name"],
            "doc": s["doc"],
            "y": s["y_c"],
            "u": s["u_c"],
            "en": s["en_c"],
            "u32": s.get("u32_c"),
        }
        for s in scen
    ]
    ctx["nvec"] = NVEC
    return _write(out, prefix, fmt, ctx, fig)


def _ramp_gain(en: np.ndarray, ramp: int) -> np.ndarray:
    """The DO weight g[k] in [0, 1] the C applies (starts fully on, one step per sample)."""
    g = np.empty(len(en))
    r = ramp
    for k, e in enumerate(en):
        r = min(ramp, r + 1) if e else max(0, r - 1)
        g[k] = r / ramp
    return g


def output_files(prefix: str) -> list[str]:
    """Every file codegen writes; a design name may not make one collide with another."""
    gen = [f"{prefix}.h", f"{prefix}.c", f"{prefix}_vectors.h", f"test_{prefix}.c", f"{prefix}.dbc"]
    fixed = [
        "Makefile",
        "sil_adapter.h",
        "sil_adapter.c",
        "model.json",
        "pil_main.c",
        "prove_main.c",
        "codegen.json",
        "codegen.md",
        "cxx_link_test.cpp",
        *RUNTIME_FILES,
        *SIL_FILES,
    ]
    clash = sorted(set(gen) & set(fixed))
    if clash or len(set(gen)) != len(gen):
        raise CodegenError(
            f"the controller prefix {prefix!r} would overwrite {', '.join(clash)}: rename the "
            "design"
        )
    return gen + fixed


def _write(out, prefix, fmt, ctx, fig) -> Generated:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["cf"] = _c_float
    progress.stage("rendering C, test vectors, model.json and the CAN database")
    output_files(prefix)
    files = {
        f"{prefix}.h": env.get_template("controller.h.j2").render(ctx),
        f"{prefix}.c": env.get_template("controller.c.j2").render(ctx),
        f"{prefix}_vectors.h": env.get_template("vectors.h.j2").render(ctx),
        f"test_{prefix}.c": env.get_template("test_controller.c.j2").render(ctx),
        "Makefile": env.get_template("Makefile.j2").render(ctx),
        "sil_adapter.h": env.get_template("sil_adapter.h.j2").render(ctx),
        "sil_adapter.c": env.get_template("sil_adapter.c.j2").render(ctx),
        "model.json": ctx["model_json"],
        f"{prefix}.dbc": ctx["dbc"],
        "pil_main.c": env.get_template("pil_main.c.j2").render(ctx),
        "prove_main.c": env.get_template("prove_main.c.j2").render(ctx),
        "cxx_link_test.cpp": env.get_template("cxx_link_test.cpp.j2").render(ctx),
    }
    with as_output(out, "codegen").staging() as tmp:
        for n, text in files.items():
            (tmp / n).write_text(text)
        for n in RUNTIME_FILES:
            shutil.copyfile(firmware_dir() / n, tmp / n)
        for n in SIL_FILES:
            shutil.copyfile(sil_dir() / n, tmp / n)
        progress.stage("measuring code size (arm-none-eabi-gcc -Os, Cortex-M4F and M0)")
        fig["code_size"] = arm_sizes(tmp, prefix)
        (tmp / "codegen.json").write_text(json.dumps(_clean(fig), indent=1, sort_keys=True) + "\n")
        (tmp / "codegen.md").write_text(render_codegen_report(prefix, fig))
    return Generated(prefix, fmt, tuple(sorted(files) + ["codegen.json", "codegen.md"]), fig)


def arm_sizes(d: Path, prefix: str) -> dict:
    """text/data/bss of the controller for Cortex-M4F and Cortex-M0 (-Os), when the toolchain
    exists."""
    if shutil.which("arm-none-eabi-gcc") is None:
        return {
            "measured": False,
            "why": "arm-none-eabi-gcc not installed (scripts/setup.sh installs it)",
        }
    r = subprocess.run(["make", "-s", "-C", str(d), "arm"], capture_output=True, text=True)
    if r.returncode != 0:
        raise CodegenError(f"cross-compilation failed (-Werror):\n{r.stderr[-2000:]}")
    out = {"measured": True}
    for tgt in ("m4f", "m0"):
        objs = [str(d / "build" / f"{prefix}_{tgt}.o")]
        s = subprocess.run(
            ["arm-none-eabi-size", "-t"] + objs, capture_output=True, text=True, check=True
        )
        tot = s.stdout.strip().splitlines()[-1].split()
        out[tgt] = {"text": int(tot[0]), "data": int(tot[1]), "bss": int(tot[2])}
    shutil.rmtree(d / "build")
    return out
