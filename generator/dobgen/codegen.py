"""Code generation: design.json -> realization -> number format -> C from Jinja2 templates.

Output directory (self-contained): the controller ``<name>_<fmt>.{h,c}``, the
runtime files it uses (copied from ``firmware/``), Unity test vectors and
runner generated from the Python model, a Makefile, and ``codegen.json`` /
``codegen.md`` with the figures.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import jinja2
import numpy as np

from . import __version__
from .errors import CodegenError
from .fixedpoint import (FORMATS, FRAC, ScaledPart, dequantized, l1_state_norms, quantize_part, scale,
                         simulate_fixed, simulate_float)
from .lti import StateSpace, freqresp
from .realization import realize, sampled_figures
from .serialize import _clean, load_design_json, system

ROOT = Path(__file__).resolve().parents[2]
TEMPLATES = ROOT / "templates"
FIRMWARE = ROOT / "firmware"
NVEC = 2500  # samples per scenario (5 scenarios)
EPS32 = float(np.finfo(np.float32).eps)


@dataclass(frozen=True, eq=False)
class Generated:
    prefix: str
    fmt: str
    files: tuple[str, ...]
    figures: dict


def _c_list(vals, per_line=6, fmt="{}"):
    items = [fmt.format(v) for v in vals]
    lines = ["    " + ", ".join(items[i:i + per_line]) + "," for i in range(0, len(items), per_line)]
    return "\n".join(lines) if lines else "    0"


def _c_float(v: float) -> str:
    s = f"{np.float32(v).item():.9g}"
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + "f"


def _c_int(t: str):
    def f(v: int) -> str:
        v = int(v)
        lo = {"int32_t": -(2 ** 31), "int16_t": -(2 ** 15)}[t]
        if v == lo:
            return f"({t})({v + 1} - 1)"
        return f"({t}){v}" if t == "int16_t" else str(v)
    return f


def _physical(q, frac: int, yfs: float, ufs: float) -> StateSpace:
    g = dequantized(q, frac)
    return StateSpace(g.A, g.B / yfs, g.C * ufs, g.D * ufs / yfs, 1.0)


def _rel_freq_error(g: StateSpace, h: StateSpace, dt: float) -> float:
    w = np.linspace(1e-3, np.pi, 4000) / dt
    G = freqresp(StateSpace(g.A, g.B, g.C, g.D, dt), w)[:, 0, 0]
    H = freqresp(StateSpace(h.A, h.B, h.C, h.D, dt), w)[:, 0, 0]
    return float(np.max(np.abs(G - H)) / max(np.max(np.abs(G)), 1e-300))


def _state_to_output_l1(p: ScaledPart) -> np.ndarray:
    """l1 norm of the response from a unit error injected in state i to the output, for each i."""
    n = p.A.shape[0]
    out = np.zeros(n)
    for i in range(n):
        e = np.zeros((n, 1))
        e[i] = 1.0
        out[i] = l1_state_norms(StateSpace(p.A, e, p.C, np.zeros((1, 1)), 1.0))[1][0]
    return out


def _rounding_gain(p: ScaledPart) -> float:
    """sum_i l1 of the response from a unit error in state i to the output."""
    return float(np.sum(_state_to_output_l1(p)))


def _f32_bound(p: ScaledPart, yfs: float) -> float:
    """Analytic bound of |u_f32 - u_f64| for one part in physical units.

    Per step the float32 row sum of state i errs by at most (cols + 1) eps sum_j |M_ij| |v_j|
    (coefficient rounding included); those errors propagate through the l1 norm of the
    response from state i to the output; the output row adds its own rounding.
    """
    n = p.A.shape[0]
    nx, _ = l1_state_norms(StateSpace(p.A, p.B * yfs, p.C, p.D * yfs, 1.0))
    vmax = np.append(nx, yfs)
    g = (n + 2) * EPS32
    per_state = g * (np.abs(np.hstack([p.A, p.B])) @ vmax)
    out = g * float((np.abs(np.hstack([p.C, p.D])) @ vmax)[0])
    return out + float(_state_to_output_l1(p) @ per_state)


def _scenarios(fmt: str, frac: int, h_u: np.ndarray, rng: np.random.Generator) -> list[dict]:
    """Five input scenarios of NVEC samples each, in Q(frac) integers (float formats scale them)."""
    top, bot = 2 ** frac - 1, -(2 ** frac)
    k = np.arange(NVEC)
    worst = np.where(h_u[::-1][np.arange(NVEC) % len(h_u)] >= 0, top, bot)
    sc = [
        ("step", "half full-scale step, DO on", np.full(NVEC, top // 2), np.ones(NVEC)),
        ("random", "uniform random over full scale, DO toggled every 700 samples",
         rng.integers(bot, top + 1, NVEC), (k // 700) % 2 == 0),
        ("fullscale", "square wave between the extremes of the input range, DO on",
         np.where((k // 37) % 2 == 0, top, bot), np.ones(NVEC)),
        ("worst", "l1-worst-case sign sequence at full scale: drives |u| to its bound", worst, np.ones(NVEC)),
        ("off", "random, DO off then on at sample 1250", rng.integers(bot // 4, top // 4, NVEC), k >= NVEC // 2),
    ]
    return [{"name": n, "doc": d, "y": np.asarray(y, np.int64), "en": np.asarray(e, bool)} for n, d, y, e in sc]


def generate(design_json: str | Path, fmt: str, out: str | Path, order: int | None = None,
             method: str | None = None) -> Generated:
    if fmt not in FORMATS:
        raise CodegenError(f"unknown format {fmt!r}; valid: {', '.join(FORMATS)}")
    data = load_design_json(design_json)
    name = data["name"]
    fs = float(data["sample_rate_hz"])
    yfs = float(data["input_full_scale"])
    try:
        # the discrete controllers the design evaluated (the loop that runs); an explicit
        # --discretization re-discretizes a continuous DO instead
        C, P = system(data, "C_d"), system(data, "P_d")
        DO = system(data, "C_DO_d") if method is None or data["domain"] == "discrete" else system(data, "C_DO")
    except (KeyError, ValueError) as e:
        raise CodegenError(f"{design_json}: malformed systems block ({e})") from None
    method = method or data.get("discretization", "zoh")
    delay = int(data.get("delay_samples", 0))
    real = realize(name, C, DO, P, fs, method, order, delay)
    prefix = f"{name}_{fmt}"
    rng = np.random.default_rng(20261215)
    fixed = fmt != "float32"
    sc = scale(real.C.sys, real.DO.sys, yfs)
    fig: dict = {"format": fmt, "discretization": method if data["domain"] == "continuous" else "none (discrete design)",
                 "delay_samples": int(data.get("delay_samples", 0)), "order_C": real.C.sys.n, "order_DO": real.DO.sys.n,
                 "hankel_singular_values_DO": list(real.DO.hsv), "truncation_error_hinf": real.truncation_error,
                 "sampled_float64": real.sampled, "y_full_scale": yfs, "u_full_scale": sc.u_full_scale}
    ctx = dict(p=prefix, P=prefix.upper(), name=name, version=__version__, spec_sha=data["spec_sha256"],
               gamma=data["certificate"]["gamma"], hinf=data["certificate"]["hinf_norm"],
               pes_cont=data["metrics"]["pes_improvement_pct"], pes_sampled=real.sampled["pes_improvement_pct"],
               fs=fs, method=fig["discretization"], delay=delay, nc=real.C.sys.n, nd=real.DO.sys.n, fmt=fmt, fixed=fixed,
               yfs=yfs, ufs=sc.u_full_scale)
    # impulse response of y~ -> u~ for the worst-case scenario
    h = simulate_float(sc.C, sc.DO, np.r_[1.0, np.zeros(NVEC - 1)])
    scen = _scenarios(fmt, FRAC.get(fmt, 31), h, rng)
    if fixed:
        frac = FRAC[fmt]
        t = "int32_t" if fmt == "q31" else "int16_t"
        qc, qd = quantize_part(sc.C, frac), quantize_part(sc.DO, frac)
        Cq, Dq = _physical(qc, frac, yfs, sc.u_full_scale), _physical(qd, frac, yfs, sc.u_full_scale)
        after = sampled_figures(real.P_d, Cq, Dq, delay)
        rho = max(float(np.max(np.abs(Cq.poles()))) if Cq.n else 0.0, float(np.max(np.abs(Dq.poles()))))
        cerr = max(_rel_freq_error(real.C.sys, Cq, 1 / fs), _rel_freq_error(real.DO.sys, Dq, 1 / fs))
        deg = 100 * (after["with"]["pes_var"] / real.sampled["with"]["pes_var"] - 1) \
            if after["with"]["stable"] else float("inf")
        fig.update({"quantized": after, "controller_spectral_radius": rho, "coef_freq_error_rel": cerr,
                    "pes_degradation_pct": deg})
        if rho >= 1.0 or not after["with"]["stable"] or not after["without"]["stable"]:
            raise CodegenError(
                f"format {fmt} breaks the loop: controller spectral radius {rho:.6f}, sampled loop stable "
                f"with DO {after['with']['stable']} (spectral radius {after['with']['spectral_radius']:.6f}), "
                f"coefficient frequency-response error {cerr:.3g}; use a wider format")
        err_lsb = 0.5 * (_rounding_gain(sc.C) + _rounding_gain(sc.DO)) + 1.0
        fig["predicted_error_lsb"] = err_lsb
        ctx.update(t=t, kern=fmt, frac=frac, acc="int64" if fmt == "q31" else "int32",
                   err_lsb=err_lsb, coef_err=cerr)
        ci = _c_int(t)
        for part, q in (("c", qc), ("d", qd)):
            ctx[f"{part}_ab"] = _c_list([ci(v) for v in q.AB.coef.ravel()], 6)
            ctx[f"{part}_cd"] = _c_list([ci(v) for v in q.CD.coef.ravel()], 6)
            ctx[f"{part}_ab_shift"] = ", ".join(str(int(s)) for s in q.AB.shift)
            ctx[f"{part}_cd_shift"] = ", ".join(str(int(s)) for s in q.CD.shift)
        # test vectors from the bit-exact model; also the float64 comparison for the report
        errs, errs_q = [], []
        deq = [ScaledPart(g.A, g.B, g.C, g.D, np.ones(g.n)) for g in (dequantized(qc, frac), dequantized(qd, frac))]
        for s in scen:
            u, _, _ = simulate_fixed(qc, qd, s["y"], frac, s["en"])
            yref = s["y"].astype(float) / 2 ** frac
            uref = simulate_float(sc.C, sc.DO, yref, np.float64, s["en"]) * 2 ** frac
            uq = simulate_float(deq[0], deq[1], yref, np.float64, s["en"]) * 2 ** frac
            errs.append(u - uref)
            errs_q.append(u - uq)
            s["y_c"] = _c_list([ci(v) for v in s["y"]], 8)
            s["u_c"] = _c_list([ci(v) for v in u], 8)
        e = np.concatenate(errs)
        eq = float(np.max(np.abs(np.concatenate(errs_q))))
        fig.update({"err_vs_float64_max_lsb": float(np.max(np.abs(e))), "rounding_err_max_lsb": eq,
                    "err_vs_float64_rms_lsb": float(np.sqrt(np.mean(e ** 2))),
                    "err_vs_float64_max_rel": float(np.max(np.abs(e)) / 2 ** frac)})
        if eq > err_lsb * (1 + 1e-9):
            raise CodegenError(f"internal: {fmt} rounding error {eq:.2f} LSB exceeds the predicted bound "
                               f"{err_lsb:.2f} LSB")
    else:
        t = "float"
        phys_c = ScaledPart(real.C.sys.A, real.C.sys.B, real.C.sys.C, real.C.sys.D, np.ones(real.C.sys.n))
        phys_d = ScaledPart(real.DO.sys.A, real.DO.sys.B, real.DO.sys.C, real.DO.sys.D, np.ones(real.DO.sys.n))
        f32_abs = _f32_bound(phys_c, yfs) + _f32_bound(phys_d, yfs)
        f32_rel = 4 * EPS32
        ctx.update(t=t, kern="f32", f32_abs=f32_abs, f32_rel=f32_rel)
        for part, g in (("c", real.C.sys), ("d", real.DO.sys)):
            ctx[f"{part}_ab"] = _c_list([_c_float(v) for v in np.hstack([g.A, g.B]).ravel()], 5)
            ctx[f"{part}_cd"] = _c_list([_c_float(v) for v in np.hstack([g.C, g.D]).ravel()], 5)
        errs, mags = [], []
        for s in scen:
            y = (s["y"].astype(float) / 2 ** 31 * yfs).astype(np.float32)
            u64 = simulate_float(phys_c, phys_d, y.astype(np.float64), np.float64, s["en"])
            u32 = simulate_float(phys_c, phys_d, y, np.float32, s["en"])
            errs.append(u32.astype(float) - u64)
            mags.append(np.abs(u64))
            s["y_c"] = _c_list([_c_float(v) for v in y], 6)
            s["u_c"] = _c_list([_c_float(v) for v in u64], 6)
        e, m = np.concatenate(errs), np.concatenate(mags)
        fig.update({"f32_bound_abs": f32_abs, "f32_bound_rel": f32_rel,
                    "err_vs_float64_max_abs": float(np.max(np.abs(e))),
                    "err_vs_float64_rms_abs": float(np.sqrt(np.mean(e ** 2))),
                    "err_vs_float64_max_rel": float(np.max(np.abs(e)) / max(np.max(m), 1e-300)),
                    "err_vs_float64_max_lsb_of_full_scale_q31": float(np.max(np.abs(e)) / sc.u_full_scale * 2 ** 31)})
        if np.any(np.abs(e) > f32_abs + f32_rel * m):
            raise CodegenError("internal: numpy float32 emulation exceeds the analytic float32 bound")
    can = data.get("can", {"sensor_id": 0x100, "command_id": 0x101, "control_id": 0x102})
    ctx["can"] = {"sensor": can["sensor_id"], "command": can["command_id"], "control": can["control_id"]}
    model = {"kind": "dobgen-controller-model", "prefix": prefix, "format": fmt, "fs": fs, "delay": delay,
             "y_full_scale": yfs, "u_full_scale": sc.u_full_scale, "can": can,
             "P_d": real.P_d.to_dict(), "disturbance": data.get("disturbance", {"kind": "white"}),
             "predicted": real.sampled if not fixed else fig["quantized"]}
    if fixed:
        model["parts"] = {k: {"n": q.n, "ab": q.AB.coef.tolist(), "ab_shift": q.AB.shift.tolist(),
                              "cd": q.CD.coef.tolist(), "cd_shift": q.CD.shift.tolist()}
                          for k, q in (("C", qc), ("DO", qd))}
    else:
        model["parts"] = {k: {"n": g.n, "ab": np.hstack([g.A, g.B]).astype(np.float32).astype(float).tolist(),
                              "cd": np.hstack([g.C, g.D]).astype(np.float32).astype(float).tolist()}
                          for k, g in (("C", real.C.sys), ("DO", real.DO.sys))}
    ctx["model_json"] = json.dumps(_clean(model), indent=1, sort_keys=True) + "\n"
    for s in scen:
        s["en_c"] = _c_list([int(v) for v in s["en"]], 20)
    ctx["scenarios"] = [{"name": s["name"], "doc": s["doc"], "y": s["y_c"], "u": s["u_c"], "en": s["en_c"]}
                        for s in scen]
    ctx["nvec"] = NVEC
    return _write(out, prefix, fmt, ctx, fig)


def _write(out, prefix, fmt, ctx, fig) -> Generated:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), undefined=jinja2.StrictUndefined,
                             keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True)
    kern = ctx["kern"]
    files = {
        f"{prefix}.h": env.get_template("controller.h.j2").render(ctx),
        f"{prefix}.c": env.get_template("controller.c.j2").render(ctx),
        f"{prefix}_vectors.h": env.get_template("vectors.h.j2").render(ctx),
        f"test_{prefix}.c": env.get_template("test_controller.c.j2").render(ctx),
        "Makefile": env.get_template("Makefile.j2").render(ctx),
        "sil_adapter.h": env.get_template("sil_adapter.h.j2").render(ctx),
        "sil_adapter.c": env.get_template("sil_adapter.c.j2").render(ctx),
        "model.json": ctx["model_json"],
        "pil_main.c": env.get_template("pil_main.c.j2").render(ctx),
    }
    outp = Path(out)
    outp.resolve().parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".dobgen-c-", dir=outp.resolve().parent))
    try:
        for n, text in files.items():
            (tmp / n).write_text(text)
        for n in ("dob_fixed.h", "dob_rows.h", f"dob_rows_{kern}.c", "dob_link.h", "dob_link.c",
                  "dob_socketcan.h", "dob_socketcan.c", "sil_node.c"):
            shutil.copyfile(FIRMWARE / n, tmp / n)
        fig["code_size"] = arm_sizes(tmp, prefix, kern)
        (tmp / "codegen.json").write_text(json.dumps(_clean(fig), indent=1, sort_keys=True) + "\n")
        (tmp / "codegen.md").write_text(render_codegen_report(prefix, fig))
        from .cli import publish
        publish(tmp, outp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Generated(prefix, fmt, tuple(sorted(files) + ["codegen.json", "codegen.md"]), fig)


def arm_sizes(d: Path, prefix: str, kern: str) -> dict:
    """text/data/bss of controller + kernel for Cortex-M4F and Cortex-M0 (-Os), when the toolchain exists."""
    if shutil.which("arm-none-eabi-gcc") is None:
        return {"measured": False, "why": "arm-none-eabi-gcc not installed (scripts/setup.sh installs it)"}
    r = subprocess.run(["make", "-s", "-C", str(d), "arm"], capture_output=True, text=True)
    if r.returncode != 0:
        raise CodegenError(f"cross-compilation failed (-Werror):\n{r.stderr[-2000:]}")
    out = {"measured": True}
    for tgt in ("m4f", "m0"):
        objs = [str(d / "build" / f"{prefix}_{tgt}.o"), str(d / "build" / f"dob_rows_{tgt}.o")]
        s = subprocess.run(["arm-none-eabi-size", "-t"] + objs, capture_output=True, text=True, check=True)
        tot = s.stdout.strip().splitlines()[-1].split()
        out[tgt] = {"text": int(tot[0]), "data": int(tot[1]), "bss": int(tot[2])}
    shutil.rmtree(d / "build")
    return out


def render_codegen_report(prefix: str, f: dict) -> str:
    s = f["sampled_float64"]
    lines = [f"# {prefix}: generated controller", "",
             f"Format {f['format']}, discretization {f['discretization']}, orders C {f['order_C']} / "
             f"DO {f['order_DO']}; input full scale {f['y_full_scale']:g}, output full scale "
             f"{f['u_full_scale']:.6g}.", "",
             f"## Sampled-data loop that runs (plant ZOH at fs, these discrete controllers, delay {f['delay_samples']})", "",
             "| | without DO | with DO |", "|---|---:|---:|",
             f"| stable | {s['without']['stable']} | {s['with']['stable']} |",
             f"| spectral radius | {s['without']['spectral_radius']:.6f} | {s['with']['spectral_radius']:.6f} |",
             f"| PES variance | {s['without']['pes_var']:.5e} | {s['with']['pes_var']:.5e} |", "",
             f"PES variance change with the DO: {-s['pes_improvement_pct']:+.2f} %."]
    if s["pes_improvement_pct"] < 0:
        lines += ["", "**Warning:** the discretized DO makes the sampled loop *worse* than the outer loop "
                  "alone. The continuous design does not survive this discretization at this rate; try "
                  "`--discretization tustin`."]
    if f["truncation_error_hinf"]:
        lines += ["", f"DO truncated to order {f['order_DO']}: a-posteriori H-inf error "
                  f"{f['truncation_error_hinf']:.4g}."]
    lines += ["", "Hankel singular values of the discrete DO: "
              + ", ".join(f"{v:.4g}" for v in f["hankel_singular_values_DO"]), ""]
    if f["format"] == "float32":
        lines += [f"Float32 against float64 (numpy emulation over the test vectors): max {f['err_vs_float64_max_abs']:.3g}, "
                  f"RMS {f['err_vs_float64_rms_abs']:.3g} (relative to max |u|: {f['err_vs_float64_max_rel']:.3g}); "
                  f"asserted bound {f['f32_bound_abs']:.3g} + {f['f32_bound_rel']:.3g} |u|."]
    else:
        lines += [f"Against float64: max {f['err_vs_float64_max_lsb']:.2f} LSB, RMS {f['err_vs_float64_rms_lsb']:.3f} LSB "
                  f"(relative to full scale {f['err_vs_float64_max_rel']:.3g}). Rounding alone (against float64 "
                  f"with the quantized coefficients): max {f['rounding_err_max_lsb']:.2f} LSB, predicted bound "
                  f"{f['predicted_error_lsb']:.2f} LSB.",
                  f"Quantized coefficients: controller spectral radius {f['controller_spectral_radius']:.6f}, "
                  f"frequency-response error {f['coef_freq_error_rel']:.3g} (relative), PES change against the "
                  f"float64 discrete design {f['pes_degradation_pct']:+.4f} %."]
    cs = f["code_size"]
    if cs.get("measured"):
        lines += ["", "| code size (bytes, -Os) | text | data | bss |", "|---|---:|---:|---:|",
                  f"| Cortex-M4F | {cs['m4f']['text']} | {cs['m4f']['data']} | {cs['m4f']['bss']} |",
                  f"| Cortex-M0 | {cs['m0']['text']} | {cs['m0']['data']} | {cs['m0']['bss']} |"]
    else:
        lines += ["", f"Code size not measured: {cs['why']}."]
    return "\n".join(lines) + "\n"
