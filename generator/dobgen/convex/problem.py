"""The convex DO problem: hard bounds, the loop without the DO, objectives, the problem data.

Magnitude bounds are second-order cones on a dense frequency grid: ``|S| <= Ms``,
``|T| <= Mt``, ``|K S| <= ...``, ``|S / S_0| <= r`` at given frequencies, the robust-Ms
condition ``|S| + Ms |delta| |T| <= Ms`` for a multiplicative uncertainty ``|delta|``, and,
per listed plant variant ``P_i = P (1 + Delta_i)``, the condition
``|S| <= M_i Re(conj(u_i) (1 + T Delta_i))`` with ``u_i`` the unit phase of
``1 + T Delta_i`` at the previous iterate: an inner (safe) approximation of
``|S_i| = |S| / |1 + T Delta_i| <= M_i``, exact at the reference and refined twice.

Output noise: white noise ``n`` at the plant output (sensor noise, or any output
disturbance); its "output-noise variance" is the variance of the position error signal it
causes, ``y_m = S n`` (the PES the servo measures).  ``convex.sensor_noise`` adds it, with
its standard deviation, to the objective: the PES of the spec's whole disturbance model.

Objective (``convex.objective``, one :class:`PesObjective` / :class:`DisturbanceSetObjective`
carries what it changes: the solve, the order-reduction test, the report): ``"pes"`` is the
weighted sum above; ``"disturbance_set"`` is the exact stationary PES variance of the spec's
``[disturbance_set]`` (:mod:`dobgen.loop.disturbances`: force and sensor noise, flutter, each
``sum ||T_entry F_i||_2^2``, plus the steady-state repeatable-runout error power, ``|S|^2`` at
its harmonics by Parseval), i.e. ``(PES 3-sigma / 3)^2``.  With a disturbance set, its PES
3-sigma is also a hard cap (``convex.pes_3sigma_max`` absolute, or ``pes_3sigma_cap_pct``
against the loop without the DO), re-checked exactly on the realized DO.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dobgen.convex.maps import (
    DisturbanceSetMap,
    FreqMap,
    H2Map,
    disturbance_set_map,
    freq_map,
    frequency_grid,
    h2_map,
    socs,
)
from dobgen.convex.youla import (
    YM,
    Basis,
    N,
    U,
    W,
    Y,
    YoulaLoop,
    fir_basis,
    kautz_basis,
    laguerre_basis,
    youla_loop,
)
from dobgen.errors import DesignError
from dobgen.loop.disturbances import disturbance_set
from dobgen.loop.figures import loop_figures
from dobgen.loop.outer import loop_gain
from dobgen.loop.running import Loop
from dobgen.loop.sampled import running_controller, sampled_metrics
from dobgen.lti import StateSpace, siso
from dobgen.plant.population import members

__all__ = [
    "CHECK_TOL_DB",
    "NOISE_OUT",
    "OBJECTIVES",
    "Baseline",
    "Bounds",
    "DisturbanceSetObjective",
    "PesObjective",
    "Problem",
    "bounds_from_spec",
    "build_problem",
    "delta_on",
    "make_basis",
    "spec_disturbance_set",
    "spec_variants",
    "uncertainty_weight",
]


NOISE_OUT = YM  # output-noise variance: the measured position error S n


CHECK_TOL_DB = 0.01  # a-posteriori check: violation allowed between grid points


@dataclass(frozen=True)
class Bounds:
    """Every hard bound in absolute, linear units (None: not imposed)."""

    ms: float
    mt: float | None = None
    noise: float | None = None  # output-noise variance
    pes: float | None = None  # PES variance (the spec's plant-input disturbance)
    effort: float | None = None  # peak |u / n|
    effort_var: float | None = None  # variance of u under the plant-input disturbance
    dset_var: float | None = None  # PES variance under the disturbance set ((3-sigma cap / 3)^2)
    rro_pp: float | None = None  # peak-to-peak steady-state error of the repeatable runout
    nrpe_var: float | None = None  # expected NRPE variance ((3-sigma cap / 3)^2)
    rejection: tuple[tuple[float, float], ...] = ()  # (w rad/s, max |S / S_0|)
    delta: float = 0.0  # multiplicative uncertainty |delta| (low frequency) ...
    delta_hf: float | None = (
        None  # ... to this at high frequency, weight (d0 + d_hf s/wc) / (1 + s/wc)
    )
    delta_wc: float = 0.0
    variant_ms: tuple[float, ...] = ()

    def tightened(self, margin_db: float) -> Bounds:
        k = 10 ** (-margin_db / 20)
        kv = k * k
        return replace(
            self,
            ms=self.ms * k,
            mt=self.mt * k if self.mt else None,
            noise=self.noise * kv if self.noise else None,
            pes=self.pes * kv if self.pes else None,
            effort=self.effort * k if self.effort else None,
            effort_var=self.effort_var * kv if self.effort_var else None,
            dset_var=self.dset_var * kv if self.dset_var else None,
            rro_pp=self.rro_pp * k if self.rro_pp else None,
            nrpe_var=self.nrpe_var * kv if self.nrpe_var else None,
            rejection=tuple((w, r * k) for w, r in self.rejection),
            variant_ms=tuple(m * k for m in self.variant_ms),
        )


@dataclass(frozen=True)
class Baseline:
    """The loop that runs without the DO."""

    pes: float
    noise: float
    ms: float  # linear
    effort: float  # peak |u / n| (linear)
    variant_ms: tuple[float, ...]
    u_var: float = 0.0  # variance of u under the plant-input disturbance
    dset_var: float | None = None  # PES variance under the disturbance set (None: no set)


@dataclass(frozen=True, eq=False)
class Problem:
    loop: YoulaLoop
    basis: Basis
    shaping: StateSpace | None
    variants: tuple[StateSpace, ...]
    delta_w: np.ndarray | None  # |delta(w)| of the uncertainty fitted from the variants, or None
    pes: H2Map
    noise: H2Map
    narrow: tuple[tuple[float, FreqMap], ...]  # (w, y/w map at w) per narrowband term
    base: Baseline
    peaks_w: tuple[float, ...]
    u_var: H2Map | None = None  # u under the plant-input disturbance
    dset: DisturbanceSetMap | None = None  # the spec's [disturbance_set], or None
    objective: PesObjective | DisturbanceSetObjective | None = None


@dataclass(frozen=True)
class PesObjective:
    """``convex.objective = "pes"``: weight_pes x PES (plant-input disturbance +
    convex.sensor_noise)
    + weight_noise x output noise + narrowband_weight x the weight's peaks, each against the
    loop without the DO."""

    name: str = "pes"
    figure: str = "pes_var"  # the do_figures entry the order reduction keeps within 1 %

    def expr(self, cp, prob: Problem, cs, x, scale, ep, en):
        pes, noi = prob.pes, prob.noise
        sn2 = cs.sensor_noise**2
        J = 0
        if cs.weight_pes > 0 or sn2 > 0:
            # the spec's disturbance model at the measured output: plant-input disturbance + sensor
            # noise
            base = pes.base + sn2 * noi.base
            J = (
                J
                + (cs.weight_pes if cs.weight_pes > 0 else 1.0)
                * (cp.sum_squares(ep) + pes.rest + sn2 * (cp.sum_squares(en) + noi.rest))
                / base
            )
        if cs.weight_noise > 0:
            J = J + cs.weight_noise * (cp.sum_squares(en) + noi.rest) / noi.base
        if cs.narrowband_weight > 0:
            for _wk, fm in prob.narrow:
                a0 = abs(fm.a[0]) ** 2
                J = J + cs.narrowband_weight * cp.sum_squares(socs(cp, fm, x, scale)) / a0
        return J

    def normalized(self, prob: Problem, theta) -> float:
        return prob.pes.value(theta) / prob.base.pes

    def describe(self, cs) -> str:
        obj = [
            "PES variance of the plant-input disturbance"
            + (f" + sensor noise (std {cs.sensor_noise:g})" if cs.sensor_noise else "")
        ]
        if cs.weight_noise:
            obj.append(f"{cs.weight_noise:g} x output-noise variance")
        if cs.narrowband_weight:
            obj.append(f"{cs.narrowband_weight:g} x narrowband terms at the weight's peaks")
        return " + ".join(obj)


@dataclass(frozen=True)
class DisturbanceSetObjective:
    """``convex.objective = "disturbance_set"``: the exact PES variance of the spec's
    ``[disturbance_set]`` (stochastic channels + repeatable runout), against the loop without the
    DO."""

    name: str = "disturbance_set"
    figure: str = "dset_var"

    def expr(self, cp, prob: Problem, cs, x, scale, ep, en):
        return prob.dset.expr(cp, x, scale) / prob.dset.base

    def normalized(self, prob: Problem, theta) -> float:
        return prob.dset.value(theta) / prob.dset.base

    def describe(self, cs) -> str:
        return (
            "PES variance of the disturbance set ([disturbance_set]: force and sensor noise, "
            "flutter, runout)"
        )


OBJECTIVES = {o.name: o for o in (PesObjective(), DisturbanceSetObjective())}


def spec_disturbance_set(spec):
    """The spec's ``[disturbance_set]`` as a :class:`dobgen.loop.disturbances.DisturbanceSet`, or
    None."""
    if getattr(spec, "disturbance_set", None) is None:
        return None
    return disturbance_set(spec)


def spec_variants(spec):
    """Plant variants from the spec's population (dobgen.plant.population), nominal excluded."""
    if getattr(spec, "population", None) is None:
        return (), ()
    ms = [m for m in members(spec) if m.name != "nominal"]
    return tuple(m.P_d for m in ms), tuple(m.name for m in ms)


def make_basis(loop: YoulaLoop, cs) -> Basis:
    dt = loop.sys.dt
    if cs.basis == "fir":
        return fir_basis(cs.n_params, dt)
    if cs.basis == "laguerre":
        a = cs.laguerre_pole
        if a == 0.0:
            fc = _crossover_hz(loop)
            a = float(np.exp(-2 * np.pi * fc * dt))
        return laguerre_basis(cs.n_params, a, dt)
    return kautz_basis(loop, cs.n_params, cs.n_fir, cs.pole_repeat, max_hz=0.25 / dt)


def _crossover_hz(loop: YoulaLoop) -> float:
    f = loop_figures(loop_gain(loop.P_d, running_controller(loop.C_d, None, loop.delay)))
    return float(f.fc_hz)


def _variant_ms(P_i, C_d, delay) -> float:
    m = sampled_metrics(P_i, C_d, None, delay)
    if not m.stable:
        raise DesignError(
            f"a plant variant is unstable with the outer loop alone (spectral radius "
            f"{m.spectral_radius:.6f}): no DO can be required to keep its Ms"
        )
    return 10 ** (m.ms_db / 20)


def build_problem(
    loop: Loop | YoulaLoop,
    cs,
    variants=(),
    shaping=None,
    peaks_w=(),
    basis: Basis | None = None,
    dset=None,
) -> Problem:
    """Everything of the convex problem that does not depend on the bounds.  ``dset``: the
    spec's disturbance set (:func:`spec_disturbance_set`), needed by objective "disturbance_set"
    and the PES 3-sigma caps."""
    loop = loop if isinstance(loop, YoulaLoop) else youla_loop(loop)
    objective = OBJECTIVES[getattr(cs, "objective", "pes")]
    if dset is None and (
        objective.name == "disturbance_set"
        or any(
            getattr(cs, k, None) is not None
            for k in ("pes_3sigma_max", "pes_3sigma_cap_pct", "rro_pp_max", "nrpe_3sigma_max")
        )
    ):
        raise DesignError(
            'convex.objective = "disturbance_set", the PES 3-sigma and the runout caps need '
            "the spec's [disturbance_set]"
        )
    basis = make_basis(loop, cs) if basis is None else basis
    pes = h2_map(loop, basis, Y, W, shaping)
    noise = h2_map(loop, basis, NOISE_OUT, N)
    m0 = sampled_metrics(loop.P_d, loop.C_d, None, loop.delay)
    wd = frequency_grid(loop.P_d, 10 * cs.grid_points)
    effort0 = float(np.max(np.abs(siso(loop.map(U, N), wd))))
    vms = tuple(_variant_ms(P, loop.C_d, loop.delay) for P in variants)
    delta_w = None
    if cs.uncertainty_from_population and variants:
        delta_w = (
            wd,
            np.max([np.abs(siso(P, wd) / siso(loop.P_d, wd) - 1) for P in variants], axis=0),
        )
    narrow = tuple((w, freq_map(loop, basis, Y, W, np.array([w]))) for w in peaks_w)
    u_var = h2_map(loop, basis, U, W, shaping)
    dm = (
        disturbance_set_map(loop, basis, dset, getattr(cs, "nrpe_3sigma_max", None) is not None)
        if dset is not None
        else None
    )
    return Problem(
        loop,
        basis,
        shaping,
        tuple(variants),
        delta_w,
        pes,
        noise,
        narrow,
        Baseline(
            pes.base,
            noise.base,
            10 ** (m0.ms_db / 20),
            effort0,
            vms,
            u_var.base,
            dm.base if dm is not None else None,
        ),
        tuple(peaks_w),
        u_var,
        dm,
        objective,
    )


def bounds_from_spec(prob: Problem, cs) -> Bounds:
    b = prob.base
    ms = (
        10 ** (cs.ms_max_db / 20)
        if cs.ms_max_db is not None
        else b.ms * 10 ** (cs.ms_delta_db / 20)
    )
    vd = cs.variant_ms_delta_db
    s3 = getattr(cs, "pes_3sigma_max", None)
    if getattr(cs, "pes_3sigma_cap_pct", None) is not None:
        s3 = 3 * np.sqrt(b.dset_var) * (1 + cs.pes_3sigma_cap_pct / 100)
    return Bounds(
        ms=ms,
        mt=10 ** (cs.mt_max_db / 20) if cs.mt_max_db is not None else None,
        noise=b.noise * (1 + cs.noise_cap_pct / 100) if cs.noise_cap_pct is not None else None,
        pes=b.pes * (1 + cs.pes_cap_pct / 100) if cs.pes_cap_pct is not None else None,
        effort=b.effort * 10 ** (cs.effort_delta_db / 20)
        if cs.effort_delta_db is not None
        else None,
        effort_var=b.u_var * (1 + cs.effort_var_cap_pct / 100)
        if getattr(cs, "effort_var_cap_pct", None) is not None
        else None,
        dset_var=(s3 / 3) ** 2 if s3 is not None else None,
        rro_pp=getattr(cs, "rro_pp_max", None),
        nrpe_var=(cs.nrpe_3sigma_max / 3) ** 2
        if getattr(cs, "nrpe_3sigma_max", None) is not None
        else None,
        rejection=tuple((r.w_rad_s, 10 ** (r.max_db / 20)) for r in cs.rejection),
        delta=cs.uncertainty,
        delta_hf=cs.uncertainty_hf,
        delta_wc=cs.uncertainty_corner_rad_s,
        variant_ms=tuple(m * 10 ** (vd / 20) for m in b.variant_ms) if vd is not None else (),
    )


def uncertainty_weight(b: Bounds, w: np.ndarray) -> np.ndarray:
    """|delta(w)| of the spec's multiplicative uncertainty weight (physical frequency w, rad/s)."""
    if b.delta_hf is None:
        return np.full(len(w), b.delta)
    s = 1j * w / b.delta_wc
    return np.abs((b.delta + b.delta_hf * s) / (1 + s))


def delta_on(prob: Problem, b: Bounds, w: np.ndarray) -> np.ndarray:
    d = uncertainty_weight(b, w)
    if prob.delta_w is not None:
        wd, dv = prob.delta_w
        d = np.maximum(d, np.interp(w, wd, dv))
    return d
