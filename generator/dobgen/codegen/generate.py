"""Code generation: design.json -> realization -> structure -> number format -> C.

The discrete controller parts (outer loop C and DO, see realization.py) are compiled
to straight-line row programs by each candidate structure (dense, modal, sos; see
structures.py) and number format (numformat.py).  For every candidate the analytic
output-error bound (rounding plus coefficient quantization) and the predicted
instruction count (a linear model calibrated against ``dobgen pil``) are computed;
``auto`` picks the cheapest candidate within the error budget (candidates.py).  The
chosen one is checked against its bounds on the test vectors (checks.py, vectors.py) and
written with its C text (emit.py) into a self-contained folder (output.py).  The C has
compile-time constant shifts, lengths and coefficients (unrolled multiply-accumulate
code, ``static const`` aligned tables, no globals, no malloc).
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from dobgen._version import __version__
from dobgen.app import progress
from dobgen.app.outdir import as_output
from dobgen.codegen.candidates import Candidate, build_candidate, choose
from dobgen.codegen.checks import check_fixed, check_float32, quantized_loop
from dobgen.codegen.cmodel import ControllerModel, program_to_dict
from dobgen.codegen.contracts import float_boxes, limits_literals
from dobgen.codegen.dbc import render_dbc
from dobgen.codegen.emit import c_part
from dobgen.codegen.numformat import get_format
from dobgen.codegen.output import Generated, write_outputs
from dobgen.codegen.program import simulate_program
from dobgen.codegen.realization import Realization, realize
from dobgen.codegen.settings import Settings, check_given, resolve_settings
from dobgen.codegen.structures import STRUCTURES
from dobgen.codegen.vectors import NVEC, scenario_context, scenarios
from dobgen.errors import CodegenError
from dobgen.loop.running import disturbance_shaping as design_shaping
from dobgen.lti import StateSpace
from dobgen.pipeline.design_json import _clean, load_design_json, system
from dobgen.spec.parse import DisturbanceSpec

__all__ = [
    "REALIZED_TOL",
    "check_realized_do",
    "disturbance_shaping",
    "generate",
    "refuse_unstable",
    "refuse_unsupported_bound",
]

# a part whose spectral radius exceeds this is unstable (not marginal): no bound holds over a run
UNSTABLE_RHO = 1.0 + 1e-9
# the realized DO (untruncated) must reproduce the design's DO on the unit circle to this,
# relative to the largest |DO| there
REALIZED_TOL = 1e-3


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


def _systems(data: dict, where: str, method: str | None) -> tuple:
    """(C, P, DO, discretization): the discrete controllers the design evaluated (the loop
    that runs); an explicit ``method`` re-discretizes a continuous DO instead."""
    try:
        C, P = system(data, "C_d"), system(data, "P_d")
        DO = (
            system(data, "C_DO_d")
            if method is None or data["domain"] == "discrete"
            else system(data, "C_DO")
        )
    except (KeyError, ValueError) as e:
        raise CodegenError(f"{where}: malformed systems block ({e})") from None
    return C, P, DO, method or data.get("discretization", "zoh")


def _realize(
    data: dict, st: Settings, where: str, method: str | None, order: int | None
) -> tuple[Realization, StateSpace | None, str]:
    """The realization of the loop that runs (realization.py), the disturbance shaping filter
    and its label."""
    fs = float(data["sample_rate_hz"])
    C, P, DO, method = _systems(data, where, method)
    delay = int(data.get("delay_samples", 0))
    shaping, dist_label = disturbance_shaping(data.get("disturbance", {"kind": "white"}), fs)
    progress.stage(
        "realizing C and the DO (discrete, minimal, balanced) and checking the sampled loop"
    )
    real = realize(
        data["name"],
        C,
        DO,
        P,
        fs,
        method,
        order,
        delay,
        st.max_ms_loss_db.value,
        shaping,
        st.max_pes_loss_pct.value,
    )
    return real, shaping, dist_label


def _response(g: StateSpace, z: np.ndarray) -> np.ndarray:
    eye = np.eye(g.n)
    return np.array([(g.C @ np.linalg.solve(x * eye - g.A, g.B) + g.D)[0, 0] for x in z])


def _pole_text(z: complex, fs: float) -> str:
    s = np.log(complex(z)) * fs
    return (
        f"pole at z = {complex(z).real:.6f}{complex(z).imag:+.6f}j (s = {s.real:+.4g}"
        f"{s.imag:+.4g}j rad/s, |z| = {abs(z):.6f})"
    )


def check_realized_do(DO: StateSpace, real: Realization) -> None:
    """The untruncated realized DO must be the design's discrete DO: the same response on the
    unit circle (to :data:`REALIZED_TOL`). An unstable DO whose minimal, balanced realization
    loses its unstable mode (and with it the DO's response) is refused with that pole."""
    if DO.n == 0 or not DO.dt:
        return
    f = np.geomspace(real.fs * 1e-5, 0.45 * real.fs, 200)
    z = np.exp(2j * np.pi * f / real.fs)
    h0, h1 = _response(DO, z), _response(real.DO.sys, z)
    err = float(np.max(np.abs(h1 - h0)) / max(np.max(np.abs(h0)), 1e-300))
    if err <= REALIZED_TOL:
        return
    p = np.linalg.eigvals(DO.A)
    bad = p[np.abs(p) > UNSTABLE_RHO]
    if bad.size:
        raise CodegenError(
            f"the DO is unstable: {_pole_text(bad[np.argmax(np.abs(bad))], real.fs)}; no stable "
            f"realization of it exists (the balanced one differs from it by {err:.3g} of its "
            "peak on the unit circle), and its states would grow without bound whenever its "
            "output is not fed back (switched off, ramping, saturated), so no C is generated; "
            "the design reported it (dobgen design: 'the DO itself is unstable'): redesign for a "
            "stable DO (a lower weight bandwidth, or the convex method with convex.do_stability "
            '= "enforce")'
        )
    raise CodegenError(
        f"internal: the realized DO differs from the design's DO by {err:.3g} of its peak on the "
        "unit circle; no C is generated"
    )


def refuse_unstable(real: Realization) -> None:
    """An unstable outer loop C or DO gets no C code: its states grow without bound whenever
    its output is not fed back (the DO switched off or ramping, saturation, start-up), so no
    error bound holds over a run of the controller."""
    for label, part in (("outer loop C", real.C), ("DO", real.DO)):
        g = part.sys
        if g.n == 0:
            continue
        p = np.linalg.eigvals(g.A)
        bad = p[np.abs(p) > UNSTABLE_RHO]
        if not bad.size:
            continue
        raise CodegenError(
            f"the {label} is unstable: {_pole_text(bad[np.argmax(np.abs(bad))], real.fs)}: its "
            "states grow without bound whenever its output is not fed back (switched off, "
            "ramping, saturated), so no "
            "error bound of the generated C holds over a run and no C is generated; the design "
            "reported it (dobgen design: 'the DO itself is unstable'): redesign for a stable DO "
            '(a lower weight bandwidth, or the convex method with convex.do_stability = "enforce")'
        )


def refuse_unsupported_bound(cand: Candidate, nf) -> None:
    """A chosen candidate whose own error bound is not finite or reaches the command's full
    scale cannot support its C (the error could be as large as the command itself)."""
    ufs = cand.u_full_scale
    bound = cand.bound if not nf.fixed else cand.bound * ufs / 2 ** (nf.frac or 31)
    if np.isfinite(bound) and bound < ufs:
        return
    unit = "LSB" if nf.fixed else "output units"
    raise CodegenError(
        f"format {nf.name}, {cand.structure}: the worst-case output error bound {cand.bound:.4g} "
        f"{unit} reaches the command's full scale ({ufs:.4g}): the generated C would not be "
        "accurate to any stated bound, so none is generated; a marginal part's bound over the "
        "test horizon grows with it: move the pole inside the unit circle in the design"
    )


def _candidates(nf, realization: str, real: Realization, yfs: float) -> list[Candidate]:
    """Every structure ``realization`` needs (auto: all; else it and dense), built."""
    wanted = list(STRUCTURES) if realization == "auto" else sorted({"dense", realization})
    cands = []
    for s in wanted:
        progress.stage(f"{nf.name} {s} realization: scaling, quantization and error bound")
        c = build_candidate(s, nf, real.C.sys, real.DO.sys, real.fs, yfs)
        unit = "LSB" if nf.fixed else "output units"
        progress.detail(
            f"{s}: error bound {c.bound:.4g} {unit}, {c.macs} MACs"
            if c.available
            else f"{s}: {c.why}"
        )
        if c.available and c.undetermined:
            progress.detail(
                f"{s}: {len(c.undetermined)} coefficients not determined to {nf.name} precision"
            )
        cands.append(c)
    return cands


def _figures(
    data: dict,
    st: Settings,
    real: Realization,
    cands: list[Candidate],
    cand: Candidate,
    budget: float,
    dist_label: str,
    yfs: float,
) -> dict:
    """The figures of the chosen candidate before its checks (codegen.json)."""
    return {
        "format": st.format.value,
        "discretization": real.method
        if data["domain"] == "continuous"
        else "none (discrete design)",
        "delay_samples": real.delay,
        "order_C": real.C.sys.n,
        "order_DO": real.DO.sys.n,
        "hankel_singular_values_DO": list(real.DO.hsv),
        "truncation_error_hinf": real.truncation_error,
        "order_note": real.order_note,
        "sampled_full_DO": real.sampled_full,
        "sampled_float64": real.sampled,
        "y_full_scale": yfs,
        "u_full_scale": cand.u_full_scale,
        "realization": cand.structure,
        "realization_requested": st.realization.value,
        "error_budget": budget,
        "candidates": [c.summary() for c in cands],
        "do_ramp_samples": st.do_ramp_samples.value,
        "settings": st.as_dict(),
        "error_budget_text": st.budget_text(),
        "disturbance": dist_label,
        "bounded": all(p.bounded for p in cand.parts),
    }


def _context(data: dict, real: Realization, cand: Candidate, nf, fig: dict, yfs: float) -> dict:
    """The template context of the controller (without the checks' figures and vectors)."""
    fmt, do_ramp = nf.name, fig["do_ramp_samples"]
    prefix = f"{data['name']}_{fmt}"
    pc, pd = cand.parts
    ctx = dict(
        p=prefix,
        P=prefix.upper(),
        name=data["name"],
        version=__version__,
        spec_sha=data["spec_sha256"],
        gamma=data["certificate"]["gamma"],
        hinf=data["certificate"]["hinf_norm"],
        pes_design=float(data["metrics"]["pes_improvement_pct"]),  # "nan": not established
        domain=data["domain"],
        pes_sampled=real.sampled["pes_improvement_pct"],
        disturbance=fig["disturbance"],
        fs=real.fs,
        method=fig["discretization"],
        delay=real.delay,
        nc=real.C.sys.n,
        nd=real.DO.sys.n,
        fmt=fmt,
        fixed=nf.fixed,
        yfs=yfs,
        ufs=cand.u_full_scale,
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
    ctx["parts"] = [c_part("c", pc, nf, prefix), c_part("d", pd, nf, prefix)]
    ctx["lim_lo"], ctx["lim_hi"] = limits_literals(fmt)
    ctx["state_box"] = []
    for part, r in zip(ctx["parts"], (pc, pd)):
        part["checks"] = []
        if not nf.fixed:
            part["checks"], states = float_boxes(r, part["key"], yfs)
            ctx["state_box"] += states
    ctx["xc_len"], ctx["xd_len"] = max(pc.run.n, 1), max(pd.run.n, 1)
    ctx["nsc"], ctx["nsd"] = pc.run.n, pd.run.n
    return ctx


def _model(data: dict, real: Realization, cand: Candidate, fig: dict, ctx: dict) -> dict:
    """model.json: the controller as the SIL and the prover replay it."""
    fixed = ctx["fixed"]
    pc, pd = cand.parts
    model_d = {
        "kind": "dobgen-controller-model",
        "format_version": 1,
        "prefix": ctx["p"],
        "format": ctx["fmt"],
        "fs": real.fs,
        "delay": real.delay,
        "y_full_scale": ctx["yfs"],
        "u_full_scale": cand.u_full_scale,
        "can": data.get("can", {"sensor_id": 0x100, "command_id": 0x101, "control_id": 0x102}),
        "realization": cand.structure,
        "do_ramp_log2": ctx["ramp_log2"],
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
    return model_d


def _check(
    real: Realization, cand: Candidate, nf, fig: dict, ctx: dict, shaping, rng
) -> list[dict]:
    """Check the chosen candidate (checks.py); its figures into ``fig`` and ``ctx``; the test
    vectors."""
    pc, pd = cand.parts
    yfs, ufs, do_ramp = ctx["yfs"], ctx["ufs"], ctx["ramp"]
    imp = np.r_[1.0, np.zeros(NVEC - 1)]
    h = simulate_program(pc.scaled.prog, imp) - simulate_program(pd.scaled.prog, imp)
    scen = scenarios(nf.name, nf.frac or 31, h, rng)
    if nf.fixed:
        fig.update(quantized_loop(real, pc, pd, nf.name, yfs, ufs, shaping))
        fig.update(check_fixed(scen, nf, pc, pd, cand, do_ramp, yfs))
        ctx.update(
            frac=nf.frac,
            err_lsb=fig["predicted_error_lsb"],
            rnd_lsb=cand.rounding,
            coef_lsb=cand.coefficient,
            coef_err=fig["coef_freq_error_rel"],
            node_peak=fig["node_peak"],
        )
    else:
        fig.update(check_float32(scen, pc, pd, cand, do_ramp, yfs, ufs))
        ctx.update(f32_abs=fig["f32_bound_abs"], f32_rel=fig["f32_bound_rel"])
    ctx.update(_clamp_limit(scen, nf, pc, pd, do_ramp, yfs))
    return scen


def _clamp_limit(scen: list[dict], nf, pc, pd, do_ramp: int, yfs: float) -> dict:
    """The output limit of the generated clamp test: half the largest |u| the model gives on the
    random vector from init (DO on), so that the test's vectors reach it on every design (a
    fixed fraction of full scale may never be reached)."""
    y = next(s["y"] for s in scen if s["name"] == "random")
    on = np.ones(len(y), dtype=bool)
    log2 = do_ramp.bit_length() - 1
    if nf.fixed:
        model = ControllerModel(nf.name, {"C": pc.q, "DO": pd.q}, log2, yfs)
        model.reset()
        model.ramp = do_ramp
        u = model.run(y, on)[0]
        peak = int(np.max(np.abs(np.asarray(u, dtype=np.int64))))
        hi = peak // 2
        return {"clamp_hi": nf.literal(max(hi, 1)), "clamp_expected": hi >= 1}
    model = ControllerModel("float32", {"C": pc.run, "DO": pd.run}, log2, yfs)
    model.reset()
    model.ramp = do_ramp
    u = model.run((y.astype(float) / 2**31 * yfs).astype(np.float32), on)[0]
    peak = float(np.max(np.abs(np.asarray(u, dtype=float))))
    hi = float(np.float32(0.5 * peak))
    return {"clamp_hi": nf.literal(hi if hi > 0 else 1.0), "clamp_expected": hi > 0}


def _finish(ctx: dict, model_d: dict, scen: list[dict]) -> None:
    """The rest of the template context: CAN ids, model.json, the CAN database, the vectors."""
    can = model_d["can"]
    ctx["can"] = {
        "sensor": can["sensor_id"],
        "command": can["command_id"],
        "control": can["control_id"],
    }
    ctx["model_json"] = json.dumps(_clean(model_d), indent=1, sort_keys=True) + "\n"
    ctx["dbc"] = render_dbc(
        model_d
    )  # the node's CAN frames, physical units (sil/controller.dbc.j2)
    ctx["scenarios"] = scenario_context(scen)
    ctx["nvec"] = NVEC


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
    nf = get_format(st.format.value)
    yfs = float(data["input_full_scale"])
    real, shaping, dist_label = _realize(data, st, str(design_json), method, order)
    if order is None:
        check_realized_do(_systems(data, str(design_json), method)[2], real)
    refuse_unstable(real)  # before the candidates' long work
    rng = np.random.default_rng(20261215)
    cands = _candidates(nf, st.realization.value, real, yfs)
    cand, budget = choose(
        cands,
        st.realization.value,
        st.error_budget.value,
        st.error_budget_factor.value,
        st.realization.source,
    )
    refuse_unsupported_bound(cand, nf)
    fig = _figures(data, st, real, cands, cand, budget, dist_label, yfs)
    ctx = _context(data, real, cand, nf, fig, yfs)
    progress.stage(
        f"{cand.structure} chosen; checking the {nf.name} model against float64 on the test vectors"
    )
    scen = _check(real, cand, nf, fig, ctx, shaping, rng)
    _finish(ctx, _model(data, real, cand, fig, ctx), scen)
    return write_outputs(out, ctx["p"], nf.name, ctx, fig)
