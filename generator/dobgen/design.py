"""The design pipeline: spec -> plant and outer loop -> weight -> generalized plant ->
synthesis -> certificate -> analysis.  ``design(spec)`` returns one immutable result."""
from __future__ import annotations

from dataclasses import dataclass

from .analysis import LoopMetrics, analyse
from .certificate import Certificate, certify
from .errors import DesignError
from .genplant import GeneralizedPlant, generalized_plant
from .lti import StateSpace
from .outer_loop import OuterLoop, design_outer_loop
from .plant import PlantModels, build_plant
from .spec import Spec
from .synthesis import Synthesis, synthesize
from .weights import build_weight

FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class Design:
    spec: Spec
    plant: PlantModels
    outer: OuterLoop
    W: StateSpace
    G: GeneralizedPlant
    synthesis: Synthesis
    certificate: Certificate
    without: LoopMetrics
    with_do: LoopMetrics
    with_do_opt: LoopMetrics | None  # the stage-1 (near-optimal) DO, for the report

    @property
    def pes_improvement_pct(self) -> float:
        return 100.0 * (1.0 - self.with_do.pes_var / self.without.pes_var)

    def metrics(self) -> dict:
        return {
            "gamma": self.synthesis.gamma,
            "gamma_opt": self.synthesis.gamma_opt,
            "stable": bool(self.certificate.closed_loop_stable and self.with_do.figures.stable),
            "without": self.without.as_dict(),
            "with": self.with_do.as_dict(),
            "pes_improvement_pct": self.pes_improvement_pct,
        }


def design(spec: Spec) -> Design:
    pm = build_plant(spec)
    ol = design_outer_loop(pm.P, pm.Pn, spec.outer_loop)
    W = build_weight(spec.weight)
    G = generalized_plant(pm.P, ol.C, W)
    sy = spec.synthesis
    syn = synthesize(G, sy.solver, sy.regularize, sy.gamma_relax, sy.xy_margin)
    cert = certify(G, syn, sy.noise_for_riccati)
    if not cert.closed_loop_stable:
        raise DesignError(f"the DO loop is unstable (spectral abscissa {cert.spectral_abscissa:.3g})")
    fs = spec.sample_rate_hz
    without = analyse(pm.P, ol.C, None, fs)
    with_do = analyse(pm.P, ol.C, syn.K, fs)
    if not with_do.figures.stable:
        raise DesignError("the combined loop P with C and the DO is unstable")
    opt = None
    if syn.regularized and syn.K_opt is not None:
        try:
            opt = analyse(pm.P, ol.C, syn.K_opt, fs)
        except (ValueError, ArithmeticError):
            opt = None
    return Design(spec, pm, ol, W, G, syn, cert, without, with_do, opt)
