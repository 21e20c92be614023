"""The convex (Youla) DO method behind the DO-method interface, and what it says of any DO.

``synthesize(loop, spec)`` solves the spec's ``[convex]`` problem in the loop that runs
(:func:`dobgen.convex.synthesis.synthesize_convex`), and evaluates the paper's weighted cost
||W (w - u_DO)||inf of the DO it ships (no LMI bound: the convex design does not minimize
it).  :func:`limit_of_performance` and :func:`convex_baseline` apply the same machinery to a
DO designed by any method.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from dobgen.convex.problem import (
    Bounds,
    build_problem,
    make_basis,
    spec_disturbance_set,
    spec_variants,
)
from dobgen.convex.realize import certificate_checks
from dobgen.convex.size import check_size
from dobgen.convex.solve import solve
from dobgen.convex.synthesis import ConvexResult, synthesize_convex
from dobgen.convex.youla import q_from_do, youla_loop
from dobgen.errors import DesignError
from dobgen.hinf.genplant import close_loop, generalized_plant
from dobgen.hinf.problem import weights
from dobgen.loop.analysis import disturbance_loop
from dobgen.loop.disturbances import pes_variance
from dobgen.loop.evaluation import Sampled
from dobgen.loop.method import NO, YES, Check, DoResult, checks_ok, register
from dobgen.loop.running import Loop
from dobgen.loop.sampled import running_controller
from dobgen.lti import StateSpace, hinf_norm, output_variance, series
from dobgen.spec.schema import ConvexSpec, Spec

__all__ = [
    "ConvexCertificate",
    "ConvexMethod",
    "convex_baseline",
    "limit_of_performance",
    "shipped_noise",
]

NOT_APPLICABLE = "not applicable: convex (Youla) design, see the convex certificate"


@dataclass(frozen=True)
class ConvexCertificate:
    """The certificate of a convex DO in the terms shared with the H-infinity method: the
    paper's weighted cost of the DO, the closed loop T_zw and the DO's poles, and the
    verdicts of the convex certificate (``ConvexResult.certificate``)."""

    solver: str
    status: str
    hinf_norm: float  # ||T_zw||inf of the shipped DO (evaluated, not a bound)
    hinf_peak_hz: float
    closed_loop_stable: bool
    spectral_abscissa: float
    spectral_radius: float
    closed_loop_poles: tuple[tuple[float, float], ...]
    controller_max_pole_hz: float
    controller_max_pole_radius: float
    verdicts: tuple[Check, ...]

    @property
    def gamma(self) -> float:
        """The weighted cost of the DO (the convex method gives no bound below it)."""
        return self.hinf_norm

    @property
    def checks(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.verdicts)

    @property
    def ok(self) -> bool:
        """Every check ran and passed: True only when each verdict is "yes" (as the H-inf
        certificate's ``ok``; ``dobgen design`` prints the same count)."""
        return checks_ok(self.verdicts)

    def as_dict(self) -> dict:
        """design.json's certificate object: one key set for every method (the keys of the
        LMI synthesis, which a convex DO has no value for, say so)."""
        d = asdict(self)
        nan = float("nan")
        d.update(
            {
                "gamma": self.hinf_norm,
                "gamma_opt": self.hinf_norm,
                "hinf_norm_sweep": self.hinf_norm,
                "lmi_tolerance": 0.0,
                "gamma_brl": None,
                "gamma_agrees": False,
                "brl_verdict": "not applicable (convex design)",
                "min_eig_X": nan,
                "min_eig_Y": nan,
                "min_eig_XIY": nan,
                "controller_pole_angle_hz": None,
                "riccati_ran": False,
                "riccati_gamma": None,
                "riccati_noise": None,
                "riccati_note": NOT_APPLICABLE,
                "lmi_stages": [],
                "conditioning": {},
                "brl": {},
                "extra_channels": [],
                "closed_loop_poles": [list(p) for p in self.closed_loop_poles],
                "verdicts": [c.as_dict() for c in self.verdicts],
                "checks": list(self.checks),
            }
        )
        return d


def _certificate(loop: Loop, res: ConvexResult, K: StateSpace, W_d: StateSpace, fs: float):
    """The paper's weighted cost of the DO, its closed loop T_zw and the convex verdicts."""
    G = generalized_plant(loop.P_d, loop.C_d, W_d, bool(loop.delay))
    Tzw = close_loop(G, K)
    hn, wpk = hinf_norm(Tzw) if Tzw.is_stable() else (float("inf"), float("nan"))
    poles = Tzw.poles()
    checks = tuple(
        Check(n, YES if ok else NO, d) for n, ok, d in certificate_checks(res.certificate)
    )
    return ConvexCertificate(
        solver=f"{res.solver} (convex)",
        status=res.status,
        hinf_norm=float(hn),
        hinf_peak_hz=float(wpk / (2 * np.pi)) if np.isfinite(wpk) else float("inf"),
        closed_loop_stable=bool(res.certificate["closed_loop_stable"]),
        spectral_abscissa=float(np.max(poles.real)),
        spectral_radius=float(np.max(np.abs(poles))),
        closed_loop_poles=tuple(
            (float(p.real), float(p.imag)) for p in sorted(poles, key=lambda z: (z.real, z.imag))
        ),
        controller_max_pole_hz=float(np.max(np.abs(np.log(K.poles()))) * fs / (2 * np.pi))
        if K.n
        else 0.0,
        controller_max_pole_radius=float(np.max(np.abs(K.poles()))) if K.n else 0.0,
        verdicts=checks,
    )


@register
class ConvexMethod:
    """``synthesis.method = "convex"``: the best add-on DO in a Youla basis for hard bounds."""

    name = "convex"

    def synthesize(self, loop: Loop, spec: Spec) -> DoResult:
        check_size(spec)
        yl = youla_loop(loop)
        if yl.spectral_radius() >= 1:
            raise DesignError(
                "the sampled outer loop alone is unstable (spectral radius "
                f"{yl.spectral_radius():.6f})"
            )
        vs, names = spec_variants(spec)
        res, K = synthesize_convex(
            yl,
            spec.convex,
            vs,
            loop.shaping,
            tuple(p.w_rad_s for p in spec.weight.peaks),
            spec.synthesis.solver,
            names,
            dset=spec_disturbance_set(spec),
        )
        W, W_d = weights(spec)
        cert = _certificate(loop, res, K, W_d, spec.sample_rate_hz)
        if not res.certificate["all_met"]:
            raise DesignError(
                "the convex DO fails its certificate: "
                f"{res.certificate['failed'] or 'time-domain check disagrees'}"
            )
        return DoResult(
            method=self.name,
            K=K,
            K_d=K,
            W=W,
            W_d=W_d,
            checks=cert.verdicts,
            certificate=cert,
            figures={
                "gamma": cert.hinf_norm,
                "gamma_opt": cert.hinf_norm,
                "stable": cert.closed_loop_stable,
            },
            detail=res,
            time_domain=res.certificate["time_domain"],
            two_way_checks=False,
        )


# ---------------------------------------------------------------------------
# what the convex machinery says of any DO


def shipped_noise(P_d, C_d, K, delay) -> float:
    """Output-noise variance (S n, white n at the plant output) of the loop that runs with DO K."""
    Cu = running_controller(C_d, K, delay)
    g = series(Cu, disturbance_loop(P_d, Cu))
    return output_variance(StateSpace(g.A, g.B, g.C, g.D + 1.0, g.dt))


def _bare(cs: ConvexSpec) -> ConvexSpec:
    """The spec's basis and grid with no bound other than Ms and the output noise."""
    return replace(
        cs, margin_db=0.0, weight_pes=1.0, weight_noise=0.0, narrowband_weight=0.0,
        sensor_noise=0.0,
        mt_max_db=None, noise_cap_pct=None, pes_cap_pct=None, effort_delta_db=None,
        effort_var_cap_pct=None, pes_3sigma_max=None, pes_3sigma_cap_pct=None, rro_pp_max=None,
        nrpe_3sigma_max=None, rejection=(), uncertainty=0.0, uncertainty_hf=None,
        uncertainty_corner_rad_s=0.0, uncertainty_from_population=False, variant_ms_delta_db=None,
        do_stability="verify",
    )  # fmt: skip


def limit_of_performance(s: Sampled, spec: Spec, solver: str | None = None) -> dict:
    """The convex optimum of the PES for the shipped DO's own Ms and output noise, in the same
    loop, and the fraction of it the shipped DO achieves.

    The basis is the spec's (``[convex]``) plus the shipped DO's own Youla parameter, so the
    shipped DO is one of the candidates and the optimum is never worse than it.  With
    ``convex.objective = "disturbance_set"`` the figure is the disturbance set's PES variance
    (the objective the design minimized), else the plant-input PES.

    Parameters
    ----------
    s : Sampled
        The loop that runs with the shipped DO (``Design.sampled``).
    spec : Spec
        The design's spec.
    """
    loop = youla_loop(s.loop)
    dset = spec_disturbance_set(spec) if spec.convex.objective == "disturbance_set" else None
    cs = _bare(spec.convex)
    Qs = q_from_do(s.K_d, loop.G)
    if not Qs.is_stable():
        return {"error": "the shipped DO does not stabilize the loop that runs"}
    basis = make_basis(loop, cs).with_function(Qs, "the shipped DO's Q")
    prob = build_problem(loop, cs, (), s.shaping, basis=basis, dset=dset)
    ms = s.with_do.ms_db
    noise = shipped_noise(s.P_d, s.C_d, s.K_d, s.delay)
    b = Bounds(ms=10 ** (ms / 20), noise=noise * (1 + 1e-9))
    sol = solve(prob, cs, b, solver or spec.synthesis.solver)
    shipped = 100 * (s.with_do.pes_var / s.without.pes_var - 1)
    if dset is not None:
        var = pes_variance(s.P_d, running_controller(s.C_d, s.K_d, s.delay), dset)
        shipped = 100 * (var / prob.dset.base - 1)
    out = {
        "figure": "PES" if dset is None else "disturbance-set PES variance",
        "ms_db": ms,
        "ms_change_db": ms - s.without.ms_db,
        "noise_change_pct": 100 * (noise / prob.base.noise - 1),
        "shipped_pes_change_pct": shipped,
        "basis": basis.note,
        "status": sol.status,
    }
    if sol.theta is None:
        out["error"] = f"the convex problem at the shipped DO's Ms and noise is {sol.status}"
        return out
    opt = 100 * (sol.objective - 1)  # the objective's figure against the loop without the DO
    out["optimum_pes_change_pct"] = opt
    out["fraction_pct"] = 100 * shipped / opt if opt < 0 else float("nan")
    return out


def convex_baseline(
    s: Sampled, spec: Spec, own: ConvexResult | None = None
) -> list[tuple[str, StateSpace, str]]:
    """The convex DO as a row of ``dobgen design --compare``: the design's own (``own``) for a
    convex design, else the convex DO for the spec's ``[convex]`` bounds in the same loop
    (certified in the frequency domain; no time-domain run).  Empty when that problem fails."""
    if own is not None:
        return [
            (
                "convex DO (Youla), this design",
                s.K_d,
                f"order {own.order} of {own.K_full.n}, {own.basis}",
            )
        ]
    loop = youla_loop(s.loop)
    vs, names = spec_variants(spec)
    cs = spec.convex
    if (
        cs == ConvexSpec()
    ):  # no [convex] in the spec: the H-inf DO's own Ms and output noise as bounds
        n0 = shipped_noise(s.P_d, s.C_d, None, s.delay)
        n1 = shipped_noise(s.P_d, s.C_d, s.K_d, s.delay)
        cs = replace(
            cs, ms_max_db=s.with_do.ms_db, ms_delta_db=None, noise_cap_pct=100 * (n1 / n0 - 1)
        )
    try:
        r, K = synthesize_convex(
            loop, cs, vs, s.shaping, tuple(p.w_rad_s for p in spec.weight.peaks),
            spec.synthesis.solver, names, time_domain=False, dset=spec_disturbance_set(spec),
        )  # fmt: skip
    except DesignError:
        return []
    b = r.bounds
    cap = f", noise cap {b['noise_cap_pct']:+.1f} %" if b["noise_cap_pct"] is not None else ""
    return [("convex DO (Youla)", K, f"order {r.order}, Ms <= {b['ms_db']:.2f} dB{cap}, {r.basis}")]
