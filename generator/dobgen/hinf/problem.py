"""The H-infinity problem of a loop that runs: weights, generalized plant (eq. 16), LMI call.

The DO is synthesized in the spec's domain: ``continuous`` (eq. 16 on the continuous
plant and outer loop, the continuous weight) or ``discrete`` (eq. 16 on the ZOH plant, the
discrete outer loop, the shipped discrete weight of :func:`dobgen.hinf.weights.discrete_weight`
and the computation delay).  Every H-infinity synthesis of dobgen (the design, the
weight-bandwidth searches, the baselines) builds its problem here, so that the weight a
search tries is the weight the design ships.
"""

from __future__ import annotations

from dataclasses import replace

from dobgen.hinf.genplant import GeneralizedPlant, generalized_plant
from dobgen.hinf.lmi import Synthesis, synthesize
from dobgen.hinf.weights import build_weight, discrete_weight
from dobgen.loop.running import Loop
from dobgen.lti import StateSpace
from dobgen.spec.schema import Spec

__all__ = ["generalized_plant_of", "ms_limit", "synth", "weights", "with_bandwidth"]


def with_bandwidth(spec: Spec, w: float) -> Spec:
    """``spec`` with W_base's bandwidth at ``w`` rad/s."""
    return replace(spec, weight=replace(spec.weight, bandwidth_rad_s=w))


def weights(spec: Spec) -> tuple[StateSpace, StateSpace]:
    """The continuous weight W and the shipped discrete weight (each section prewarped)."""
    return build_weight(spec.weight), discrete_weight(spec.weight, spec.sample_rate_hz)


def ms_limit(spec: Spec) -> float | None:
    """The Ms bound as an LMI channel (sensitivity_limit_method = "lmi"), else None."""
    v = spec.synthesis.sensitivity_limit_db
    if v is None or spec.synthesis.sensitivity_limit_method != "lmi":
        return None
    return 10 ** (v / 20)


def generalized_plant_of(
    loop: Loop,
    domain: str,
    W: StateSpace,
    W_d: StateSpace,
    ms: float | None = None,
) -> GeneralizedPlant:
    """Eq. 16 for ``loop`` in ``domain`` (continuous: P, C, W; discrete: P_d, C_d, W_d, delay)."""
    if domain == "continuous":
        return generalized_plant(loop.plant.P, loop.outer.C, W, ms_limit=ms)
    return generalized_plant(loop.P_d, loop.C_d, W_d, bool(loop.delay), ms_limit=ms)


def synth(G: GeneralizedPlant, spec: Spec) -> Synthesis:
    """The two-stage LMI synthesis with the spec's solver settings."""
    sy = spec.synthesis
    return synthesize(
        G,
        sy.solver,
        sy.regularize,
        sy.gamma_relax,
        sy.xy_margin,
        sy.pole_radius if G.dt else None,
    )
