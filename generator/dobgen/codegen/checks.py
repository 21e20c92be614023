"""The checks of a chosen candidate before its C is written, each against its analytic bound.

Fixed point: the sampled loop with the quantized coefficients (stable, spectral radius,
frequency-response error, PES change); the bit-exact controller model on the test vectors
against the exact float64 controller and against float64 with the quantized coefficients
(rounding alone); an error-maximizing input search.  Float32: the operation-order model on
the test vectors against float64.  A bound exceeded is an internal error (CodegenError),
never a controller written.
"""

from __future__ import annotations

import numpy as np

from dobgen.app import progress
from dobgen.canonical import round_up
from dobgen.codegen.candidates import Candidate
from dobgen.codegen.cmodel import ControllerModel
from dobgen.codegen.emit import c_float, c_list
from dobgen.codegen.errsearch import search_worst_error
from dobgen.codegen.numformat import EPS32, PartRun
from dobgen.codegen.program import simulate_program
from dobgen.codegen.realization import Realization, sampled_figures
from dobgen.codegen.vectors import ramp_gain
from dobgen.errors import CodegenError
from dobgen.lti import StateSpace, freqresp

__all__ = ["quantized_loop", "check_fixed", "check_float32"]


def _rel_freq_error(g: StateSpace, h: StateSpace, dt: float) -> float:
    w = np.linspace(1e-3, np.pi, 4000) / dt
    G = freqresp(StateSpace(g.A, g.B, g.C, g.D, dt), w)[:, 0, 0]
    H = freqresp(StateSpace(h.A, h.B, h.C, h.D, dt), w)[:, 0, 0]
    return float(np.max(np.abs(G - H)) / max(np.max(np.abs(G)), 1e-300))


def _program_ss(p, y_scale: float, u_scale: float, dt: float) -> StateSpace:
    """The input-output system of a (normalized) program in physical units."""
    A, B, _, C, D, _, _, _ = p.system()
    return StateSpace(A, B / y_scale, C * u_scale, D * u_scale / y_scale, dt)


def quantized_loop(
    real: Realization,
    pc: PartRun,
    pd: PartRun,
    fmt: str,
    yfs: float,
    ufs: float,
    shaping: StateSpace | None,
) -> dict:
    """The sampled loop with the quantized coefficients of a fixed-point candidate.

    Raises :class:`CodegenError` when the quantized controller or either loop is unstable.
    """
    fs, delay = real.fs, real.delay
    Cq = _program_ss(pc.run, 1.0, 1.0, 1.0)
    Cq = StateSpace(Cq.A, Cq.B / yfs, Cq.C * ufs, Cq.D * ufs / yfs, 1.0 / fs)
    Dq = _program_ss(pd.run, 1.0, 1.0, 1.0)
    Dq = StateSpace(Dq.A, Dq.B / yfs, Dq.C * ufs, Dq.D * ufs / yfs, 1.0 / fs)
    after = sampled_figures(real.P_d, Cq, Dq, delay, shaping)
    rho = max(
        float(np.max(np.abs(Cq.poles()))) if Cq.n else 0.0,
        float(np.max(np.abs(Dq.poles()))) if Dq.n else 0.0,
    )
    cerr = max(_rel_freq_error(real.C.sys, Cq, 1 / fs), _rel_freq_error(real.DO.sys, Dq, 1 / fs))
    cerr = round_up(cerr, 2)  # a stated upper bound: the third digit moves with roundoff
    deg = (
        100 * (after["with"]["pes_var"] / real.sampled["with"]["pes_var"] - 1)
        if after["with"]["stable"]
        else float("inf")
    )
    if rho >= 1.0 or not after["with"]["stable"] or not after["without"]["stable"]:
        raise CodegenError(
            f"format {fmt} breaks the loop: controller spectral radius {rho:.6f}, sampled "
            "loop stable "
            f"with DO {after['with']['stable']} (spectral radius "
            f"{after['with']['spectral_radius']:.6f}), "
            f"coefficient frequency-response error {cerr:.3g}; use a wider format"
        )
    return {
        "quantized": after,
        "controller_spectral_radius": rho,
        "coef_freq_error_rel": cerr,
        "pes_degradation_pct": deg,
    }


def check_fixed(
    scen: list[dict],
    nf,
    pc: PartRun,
    pd: PartRun,
    cand: Candidate,
    do_ramp: int,
    yfs: float,
) -> dict:
    """Run the bit-exact model of a fixed-point candidate on the test vectors (their C lists
    ``y_c``, ``u_c`` are set in ``scen``) and search the error-maximizing input; the figures.

    Raises :class:`CodegenError` (internal) when an error exceeds the analytic bound.
    """
    fmt, frac = nf.name, nf.frac
    ramp_log2 = do_ramp.bit_length() - 1
    err_lsb = cand.bound + 0.5  # + half an LSB of the ramp product while the DO ramps
    fig = {
        "predicted_error_lsb": err_lsb,
        "rounding_bound_lsb": cand.rounding,
        "coefficient_bound_lsb": cand.coefficient,
        "node_peak": max(pc.node_peak, pd.node_peak),
    }
    model = ControllerModel(fmt, {"C": pc.q, "DO": pd.q}, ramp_log2, yfs)
    errs, errs_q = [], []
    for s in scen:
        model.reset()
        model.ramp = do_ramp
        u, _, _ = model.run(s["y"], s["en"])
        yref = s["y"].astype(float) / 2**frac
        g = ramp_gain(s["en"], do_ramp)
        uref = (
            simulate_program(pc.scaled.prog, yref) - g * simulate_program(pd.scaled.prog, yref)
        ) * 2**frac
        uq = (simulate_program(pc.run, yref) - g * simulate_program(pd.run, yref)) * 2**frac
        errs.append(u - uref)
        errs_q.append(u - uq)
        s["y_c"] = c_list([nf.literal(v) for v in s["y"]], 8)
        s["u_c"] = c_list([nf.literal(v) for v in u], 8)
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
    return fig


def check_float32(
    scen: list[dict],
    pc: PartRun,
    pd: PartRun,
    cand: Candidate,
    do_ramp: int,
    yfs: float,
    ufs: float,
) -> dict:
    """Run the float32 operation-order model on the test vectors against float64 (their C
    lists ``y_c``, ``u_c``, ``u32_c`` are set in ``scen``); the figures.

    Raises :class:`CodegenError` (internal) when an error exceeds the analytic bound.
    """
    f32_abs = cand.bound
    f32_rel = 4 * EPS32
    model = ControllerModel("float32", {"C": pc.run, "DO": pd.run}, do_ramp.bit_length() - 1, yfs)
    errs, mags = [], []
    for s in scen:
        y = (s["y"].astype(float) / 2**31 * yfs).astype(np.float32)
        g = ramp_gain(s["en"], do_ramp)
        u64 = simulate_program(pc.phys, y.astype(float)) - g * simulate_program(
            pd.phys, y.astype(float)
        )
        model.reset()
        model.ramp = do_ramp
        u32, _, _ = model.run(y, s["en"])
        errs.append(u32 - u64)
        mags.append(np.abs(u64))
        s["y_c"] = c_list([c_float(v) for v in y], 6)
        s["u_c"] = c_list([c_float(v) for v in u64], 6)
        s["u32_c"] = c_list([c_float(v) for v in u32], 6)  # the operation-order model: exact
    e, m = np.concatenate(errs), np.concatenate(mags)
    if np.any(np.abs(e) > f32_abs + f32_rel * m):
        raise CodegenError("internal: the float32 model exceeds the analytic float32 bound")
    return {
        "f32_bound_abs": f32_abs,
        "f32_bound_rel": f32_rel,
        "err_vs_float64_max_abs": float(np.max(np.abs(e))),
        "err_vs_float64_rms_abs": float(np.sqrt(np.mean(e**2))),
        "err_vs_float64_max_rel": float(np.max(np.abs(e)) / max(np.max(m), 1e-300)),
        "err_vs_float64_max_lsb_of_full_scale_q31": float(np.max(np.abs(e)) / ufs * 2**31),
    }
