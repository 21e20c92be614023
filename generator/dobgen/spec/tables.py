"""The loop, weight, synthesis, implementation, CAN, convex and codegen tables of a spec."""

from __future__ import annotations

from typing import Any

from dobgen.errors import SpecError
from dobgen.spec.reader import Table, read_bool, read_int, read_tables
from dobgen.spec.schema import (
    CODEGEN_FORMATS,
    CODEGEN_REALIZATIONS,
    DOMAINS,
    SOLVERS,
    BaselineSpec,
    CanSpec,
    CodegenSpec,
    ConvexSpec,
    DisturbanceSpec,
    ImplementationSpec,
    OuterLoopSpec,
    PeakSpec,
    PolePair,
    RealPole,
    RejectionSpec,
    SynthesisSpec,
    WeightSpec,
)
from dobgen.spec.sections import parse_state_space

__all__ = [
    "POLE_FORMS",
    "parse_outer_loop",
    "parse_weight",
    "parse_synthesis",
    "parse_implementation",
    "parse_disturbance",
    "parse_can",
    "parse_baselines",
    "parse_convex",
    "parse_codegen_table",
]


POLE_FORMS = (
    "{freq_hz|freq_rad_s, zeta} for a pair, {freq_hz|freq_rad_s} for a real pole at s = -2 pi f, "
    "{real_rad_s = -a} for a real pole at s = -a"
)


def _poles(v: Any, path: str, count: int | None) -> tuple[PolePair | RealPole, ...]:
    """Pole pairs and real poles whose orders add up to the nominal order ``count``.

    ``count`` None: the order is not known (the plant table has an error of its own).
    """
    if not isinstance(v, list) or len(v) == 0:
        raise SpecError(path, f"expected an array of tables: {POLE_FORMS}")
    out: list[PolePair | RealPole] = []
    for i, item in enumerate(v):
        t = Table(item, f"{path}[{i}]")
        if t.has("real_rad_s"):
            a = t.number("real_rad_s")
            if a >= 0:
                raise SpecError(
                    t.key("real_rad_s"), f"a real pole must be stable (negative), got {a:g}"
                )
            out.append(RealPole(-a))
        elif t.has("zeta"):
            w = t.freq("freq")
            out.append(PolePair(w, t.number("zeta", lo=0.0)))
            if out[-1].zeta == 0.0:
                raise SpecError(
                    t.key("zeta"), "zeta = 0 puts the poles on the imaginary axis; give zeta > 0"
                )
        else:
            out.append(RealPole(t.freq("freq")))
        t.finish()
    got = sum(p.order for p in out)
    if count is not None and got != count:
        raise SpecError(
            path,
            f"the nominal model has order {count}, these poles add up to order {got}: give "
            f"poles whose orders sum to {count} ({POLE_FORMS})",
        )
    return tuple(out)


def parse_outer_loop(v: Any, nominal_order: int | None) -> OuterLoopSpec:
    t = Table(v, "outer_loop")
    method = t.string("method", choices=("poles", "targets"))
    if method == "poles":
        cp = _poles(t.get("controller_poles"), t.key("controller_poles"), nominal_order)
        ep = _poles(t.get("estimator_poles"), t.key("estimator_poles"), nominal_order)
        t.finish()
        return OuterLoopSpec(
            "poles", controller_poles=cp, estimator_poles=ep, nominal_order=nominal_order
        )
    # targets: crossover and phase margin always; gain margin and Ms are optional targets
    # (a first-order loop may have no phase crossover at all, hence no finite gain margin)
    out = OuterLoopSpec(
        "targets",
        crossover_rad_s=t.freq("crossover"),
        gain_margin_db=t.number("gain_margin_db", positive=True)
        if t.has("gain_margin_db")
        else None,
        phase_margin_deg=t.number("phase_margin_deg", positive=True, hi=90.0),
        sensitivity_peak_db=t.number("sensitivity_peak_db", positive=True)
        if t.has("sensitivity_peak_db")
        else None,
        nominal_order=nominal_order,
    )
    t.used.update(("gain_margin_db", "sensitivity_peak_db"))
    t.finish()
    return out


def parse_weight(v: Any) -> WeightSpec:
    t = Table(v, "weight")
    b = Table(t.get("base"), "weight.base")
    upper = b.number("upper_db", lo=-300.0, hi=300.0)
    lower = b.number("lower_db", lo=-300.0, hi=300.0)
    bw = b.freq("bandwidth")
    order = b.get("order", 1)
    if isinstance(order, bool) or not isinstance(order, int) or order < 1 or order > 4:
        raise SpecError("weight.base.order", f"expected an integer 1..4, got {order!r}")
    b.finish()
    if lower >= upper:
        raise SpecError(
            "weight.base.lower_db", f"lower bound {lower} dB must be below upper_db {upper} dB"
        )
    peaks = []
    raw = t.get("peaks", [])
    if not isinstance(raw, list):
        raise SpecError("weight.peaks", "expected an array of tables")
    for i, item in enumerate(raw):
        p = Table(item, f"weight.peaks[{i}]")
        w = p.freq("freq")
        z = p.number("zeta", positive=True)
        d = p.number("depth_db", lo=-300.0)
        if d >= 0:
            raise SpecError(
                p.key("depth_db"), f"expected a negative depth of 1/W_peak in dB, got {d}"
            )
        p.finish()
        peaks.append(PeakSpec(w, z, d))
    factor = parse_state_space(t.get("factor"), "weight.factor") if t.has("factor") else None
    t.finish()
    return WeightSpec(upper, lower, bw, int(order), tuple(peaks), factor)


def parse_synthesis(v: Any) -> SynthesisSpec:
    t = Table(v, "synthesis")
    pr = t.number("pole_radius", None, positive=True, hi=1.0) if t.has("pole_radius") else None
    if pr is not None and pr >= 1.0:
        raise SpecError("synthesis.pole_radius", f"expected a radius below 1, got {pr}")
    ms = t.number("sensitivity_limit_db", positive=True) if t.has("sensitivity_limit_db") else None
    over = (
        t.number("sensitivity_limit_over_baseline_db", positive=True)
        if t.has("sensitivity_limit_over_baseline_db")
        else None
    )
    if over is not None and ms is not None:
        raise SpecError(
            "synthesis.sensitivity_limit_over_baseline_db",
            "give either sensitivity_limit_db (absolute) or sensitivity_limit_over_baseline_db, "
            "not both",
        )
    out = SynthesisSpec(
        solver=t.string("solver", "CLARABEL", choices=SOLVERS),
        domain=t.string("domain", "discrete", choices=DOMAINS),
        pole_radius=pr,
        sensitivity_limit_db=ms,
        sensitivity_limit_method=t.string(
            "sensitivity_limit_method", "bandwidth_search", choices=("bandwidth_search", "lmi")
        ),
        regularize=bool(t.get("regularize", True)),
        gamma_relax=t.number("gamma_relax", 0.02, positive=True, hi=10.0),
        xy_margin=t.number("xy_margin", 0.03, positive=True, hi=1.0),
        noise_for_riccati=t.number("noise_for_riccati", 1e-4, positive=True),
        method=t.string("method", "hinf", choices=("hinf", "convex")),
        sensitivity_limit_over_baseline_db=over,
    )
    if not isinstance(t.data.get("regularize", True), bool):
        raise SpecError("synthesis.regularize", "expected true or false")
    t.finish()
    return out


def parse_implementation(v: Any) -> ImplementationSpec:
    t = Table(v, "implementation")
    d = t.get("delay_samples", 0)
    if isinstance(d, bool) or d not in (0, 1):
        raise SpecError("implementation.delay_samples", f"expected 0 or 1, got {d!r}")
    out = ImplementationSpec(
        delay_samples=int(d),
        outer_loop=t.string("outer_loop", "current", choices=("current", "prediction", "tustin")),
        discretization=t.string("discretization", "tustin", choices=("zoh", "tustin")),
    )
    t.finish()
    return out


def parse_disturbance(v: Any) -> DisturbanceSpec:
    t = Table(v, "disturbance")
    kind = t.string("kind", "white", choices=("white", "lowpass"))
    if kind == "white":
        t.finish()
        return DisturbanceSpec()
    w = t.freq("corner")
    order = t.get("order", 2)
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 4:
        raise SpecError("disturbance.order", f"expected an integer 1..4, got {order!r}")
    t.finish()
    return DisturbanceSpec("lowpass", w, order)


def parse_can(v: Any) -> CanSpec:
    t = Table(v, "can")
    ids = []
    for k, dflt in (("sensor_id", 0x100), ("command_id", 0x101), ("control_id", 0x102)):
        x = t.get(k, dflt)
        if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x <= 0x7FF:
            raise SpecError(t.key(k), f"expected an 11-bit CAN identifier 0..0x7FF, got {x!r}")
        ids.append(x)
    t.finish()
    if len(set(ids)) != 3:
        raise SpecError(
            "can", f"the three CAN identifiers must differ, got {[hex(i) for i in ids]}"
        )
    return CanSpec(*ids)


def parse_baselines(v: Any) -> BaselineSpec:
    t = Table(v, "baselines")
    w = t.freq("conventional_q", 0.0)
    t.finish()
    return BaselineSpec(w)


def parse_convex(v: Any) -> ConvexSpec:
    """Validate the ``[convex]`` table (the convex DO problem)."""
    t = Table(v, "convex")
    basis = t.string("basis", "fir", choices=("fir", "laguerre", "kautz"))
    n = read_int(t, "n_params", 20, 2, 200)
    nf = read_int(t, "n_fir", 12, 1, 200)
    if basis == "kautz" and nf > n:
        raise SpecError("convex.n_fir", f"expected at most n_params = {n}, got {nf}")
    if t.has("ms_max_db") and t.has("ms_delta_db"):
        raise SpecError(
            "convex.ms_max_db",
            "give either ms_max_db (absolute) or ms_delta_db (relative), not both",
        )
    opt = lambda k, **kw: t.number(k, **kw) if t.has(k) else (t.get(k, None))  # noqa: E731
    ms_abs = opt("ms_max_db")
    ms_rel = (
        opt("ms_delta_db", lo=-20.0, hi=20.0)
        if not t.has("ms_max_db") and t.has("ms_delta_db")
        else None
    )
    if ms_abs is None and ms_rel is None:
        ms_rel = 0.0
    rej = []
    for r in read_tables(t, "rejection"):
        rej.append(RejectionSpec(r.freq("freq"), r.number("max_db", hi=0.0)))
        r.finish()
    lp = t.number("laguerre_pole", 0.0, nonneg=True, hi=0.999)
    out = ConvexSpec(
        basis=basis,
        n_params=n,
        n_fir=nf,
        pole_repeat=read_int(t, "pole_repeat", 2, 1, 8),
        laguerre_pole=lp,
        ms_max_db=ms_abs,
        ms_delta_db=ms_rel,
        mt_max_db=opt("mt_max_db"),
        noise_cap_pct=opt("noise_cap_pct", lo=-100.0),
        pes_cap_pct=opt("pes_cap_pct", lo=-100.0),
        effort_delta_db=opt("effort_delta_db"),
        effort_var_cap_pct=opt("effort_var_cap_pct", lo=-100.0),
        rejection=tuple(rej),
        sensor_noise=t.number("sensor_noise", 0.0, nonneg=True),
        weight_pes=t.number("weight_pes", 1.0, nonneg=True),
        weight_noise=t.number("weight_noise", 0.0, nonneg=True),
        narrowband_weight=t.number("narrowband_weight", 0.0, nonneg=True),
        uncertainty=t.number("uncertainty", 0.0, nonneg=True, hi=0.99),
        uncertainty_hf=t.number("uncertainty_hf", nonneg=True, hi=10.0)
        if t.has("uncertainty_hf")
        else None,
        uncertainty_corner_rad_s=t.freq("uncertainty_corner")
        if t.has("uncertainty_hf")
        else t.freq("uncertainty_corner", 0.0),
        uncertainty_from_population=read_bool(t, "uncertainty_from_population", False),
        variant_ms_delta_db=opt("variant_ms_delta_db", lo=0.0)
        if t.has("variant_ms_delta_db")
        else 0.5,
        do_stability=t.string("do_stability", "verify", choices=("verify", "enforce")),
        grid_points=read_int(t, "grid_points", 1200, 100, 20000),
        margin_db=t.number("margin_db", 0.02, nonneg=True, hi=1.0),
        max_order=read_int(t, "max_order", 0, 1, 200) if t.has("max_order") else None,
        objective=t.string("objective", "pes", choices=("pes", "disturbance_set")),
        pes_3sigma_max=t.number("pes_3sigma_max", positive=True)
        if t.has("pes_3sigma_max")
        else None,
        pes_3sigma_cap_pct=opt("pes_3sigma_cap_pct", lo=-100.0),
        rro_pp_max=t.number("rro_pp_max", positive=True) if t.has("rro_pp_max") else None,
        nrpe_3sigma_max=t.number("nrpe_3sigma_max", positive=True)
        if t.has("nrpe_3sigma_max")
        else None,
    )
    t.finish()
    _check_convex(out, t)
    return out


def _check_convex(out: ConvexSpec, t: Table) -> None:
    """Keys of ``[convex]`` that contradict each other."""
    if out.pes_3sigma_max is not None and out.pes_3sigma_cap_pct is not None:
        raise SpecError(
            "convex.pes_3sigma_max",
            "give either pes_3sigma_max (absolute) or pes_3sigma_cap_pct (relative), not both",
        )
    if out.objective == "disturbance_set":
        for k in ("sensor_noise", "weight_pes", "weight_noise", "narrowband_weight"):
            if t.has(k):
                raise SpecError(
                    f"convex.{k}",
                    'applies to objective = "pes" only: with objective = '
                    '"disturbance_set" the objective is the [disturbance_set]\'s PES variance '
                    "(its sensor_noise, force_noise, flutter and runout)",
                )
    if out.uncertainty_corner_rad_s and out.uncertainty_hf is None:
        raise SpecError(
            "convex.uncertainty_corner", "a corner frequency needs convex.uncertainty_hf"
        )
    if (
        out.objective == "pes"
        and out.weight_pes == 0
        and out.weight_noise == 0
        and out.narrowband_weight == 0
    ):
        raise SpecError(
            "convex.weight_pes",
            "the objective is empty: give weight_pes, weight_noise or narrowband_weight > 0",
        )


def parse_codegen_table(v: Any, path: str = "codegen") -> CodegenSpec:
    """Validate a ``[codegen]`` table (a spec's, or design.json's ``codegen`` block)."""
    t = Table(v, path)
    out = CodegenSpec(
        realization=t.string("realization", choices=CODEGEN_REALIZATIONS)
        if t.has("realization")
        else None,
        error_budget_factor=t.number("error_budget_factor", positive=True)
        if t.has("error_budget_factor")
        else None,
        do_ramp_samples=read_int(t, "do_ramp_samples", 0, 1, 4096)
        if t.has("do_ramp_samples")
        else None,
        max_ms_loss_db=t.number("max_ms_loss_db", nonneg=True) if t.has("max_ms_loss_db") else None,
        format=t.string("format", choices=CODEGEN_FORMATS) if t.has("format") else None,
        max_pes_loss_pct=t.number("max_pes_loss_pct", nonneg=True)
        if t.has("max_pes_loss_pct")
        else None,
    )
    t.used.update(CodegenSpec.__dataclass_fields__)  # every key is valid (listed when one is not)
    t.finish()
    r = out.do_ramp_samples
    if r is not None and r & (r - 1):
        raise SpecError(t.key("do_ramp_samples"), f"expected a power of two in 1..4096, got {r}")
    return out
