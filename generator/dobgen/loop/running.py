"""The loop that runs: one frozen type every stage after the outer-loop design takes.

The loop that runs is the continuous plant (and the nominal model the outer loop was
designed on), the continuous outer-loop design, the ZOH plant at the sample rate, the
discrete outer-loop controller, the computation delay in samples and the filter that shapes
unit white noise into the spec's plant-input disturbance.  Both DO methods (H-infinity and
convex) and every evaluation (loop figures, populations, baselines, code generation) read
the same :class:`Loop`; a DO is added to it, never built into it.

The type is the single-actuator, single-rate case: one plant input, one measurement, one
sample time.  A loop with several actuators or a multirate command path is a different
loop that runs and is expected to be a separate type with the same fields and methods
(``n_actuators``, ``dt``, ``controller``, ``metrics``), so that the method interface
(:mod:`dobgen.loop.method`) can take either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.app import progress
from dobgen.loop.outer import OuterLoop, check_crossover, design_outer_loop, discrete_outer_loop
from dobgen.loop.sampled import SampledMetrics, running_controller, sampled_metrics
from dobgen.lti import StateSpace, c2d, tf2ss
from dobgen.plant.build import PlantModels, build_plant
from dobgen.spec.schema import Spec

__all__ = ["Loop", "build_loop", "disturbance_shaping"]


@dataclass(frozen=True, eq=False)
class Loop:
    """The loop that runs, without the DO.

    Attributes
    ----------
    plant : PlantModels
        The continuous plant ``P`` and the nominal model ``Pn``.
    outer : OuterLoop
        The continuous outer-loop design (``outer.C``: y -> u_C).
    P_d : StateSpace
        The plant ZOH-discretized at the sample rate (strictly proper, 1 x 1).
    C_d : StateSpace
        The discrete outer-loop controller that runs (y -> u_C).
    delay : int
        Computation delay in samples between the measurement and the plant input (0 or 1).
    fs : float
        The sample rate (Hz) as the spec gives it (``P_d.dt`` is its reciprocal).
    shaping : StateSpace or None
        Discrete filter that shapes unit white noise into the plant-input disturbance
        (None: unit white noise).
    """

    plant: PlantModels
    outer: OuterLoop
    P_d: StateSpace
    C_d: StateSpace
    delay: int
    fs: float
    shaping: StateSpace | None = None

    n_actuators = 1  # plant inputs the DO acts on (a class constant of this loop type)

    @property
    def dt(self) -> float:
        """The sample time (s)."""
        return float(self.P_d.dt)

    def controller(self, K_d: StateSpace | None = None) -> StateSpace:
        """The running controller y -> plant input: (C_d - K_d), delayed by ``delay`` samples."""
        return running_controller(self.C_d, K_d, self.delay)

    def metrics(self, K_d: StateSpace | None = None, shaped: bool = True) -> SampledMetrics:
        """Figures of the loop that runs with the discrete DO ``K_d`` (None: without a DO).

        Parameters
        ----------
        K_d : StateSpace, optional
            The discrete DO (y -> u_DO; the plant input is u_C - u_DO).
        shaped : bool
            Evaluate the PES under the shaped plant-input disturbance (else unit white noise).
        """
        return sampled_metrics(
            self.P_d, self.C_d, K_d, self.delay, self.shaping if shaped else None
        )

    def with_plant(self, P_d: StateSpace) -> Loop:
        """The same controllers and delay around another ZOH plant (a population member)."""
        return Loop(self.plant, self.outer, P_d, self.C_d, self.delay, self.fs, self.shaping)


def disturbance_shaping(spec: Spec) -> StateSpace | None:
    """Discrete filter that shapes unit white noise into the spec's plant-input disturbance."""
    d = spec.disturbance
    if d.kind == "white":
        return None
    num, den = np.array([1.0]), np.array([1.0])
    for _ in range(d.order):
        den = np.polymul(den, [1.0 / d.corner_rad_s, 1.0])
    return c2d(tf2ss(num, den), spec.sample_rate_hz, "zoh")


def build_loop(spec: Spec) -> Loop:
    """Plant, outer loop (continuous and discrete), delay and disturbance filter of ``spec``."""
    progress.stage("plant and outer loop")
    pm = build_plant(spec)
    ol = design_outer_loop(pm.P, pm.Pn, spec.outer_loop)
    check_crossover(ol, spec.sample_rate_hz)
    fs = spec.sample_rate_hz
    delay = spec.implementation.delay_samples
    P_d = c2d(pm.P, fs, "zoh")
    C_d = discrete_outer_loop(ol, pm.Pn, fs, spec.implementation.outer_loop, delay)
    return Loop(pm, ol, P_d, C_d, int(delay), float(fs), disturbance_shaping(spec))
