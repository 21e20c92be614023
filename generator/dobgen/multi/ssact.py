"""An actuator given as a continuous state space (``plant.actuators.<name>.state_space``).

A sum-of-modes table (:class:`dobgen.multi.modal.ModalActuator`) is how HDD benchmarks write
their actuators; a plant that is a product of sections, an identified model or the plant of
a single-actuator spec is given as continuous matrices instead.  A population case varies
such an actuator by its gain factor only: its modes are not named, so a frequency or damping
factor other than 1 is refused (a :class:`SpecError` naming the actuator).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.errors import SpecError
from dobgen.lti import StateSpace

__all__ = ["StateSpaceActuator"]


@dataclass(frozen=True, eq=False)
class StateSpaceActuator:
    """One actuator: a continuous, strictly proper, single-input single-output state space,
    and an optional stroke limit (m)."""

    name: str
    plant: StateSpace
    stroke_m: float | None = None

    def __post_init__(self):
        g, path = self.plant, f"plant.actuators.{self.name}.state_space"
        if g.dt:
            raise SpecError(path, "must be continuous (dt = 0)")
        if g.shape != (1, 1):
            raise SpecError(path, f"must be single-input single-output (got {g.shape})")
        if np.any(g.D != 0):
            raise SpecError(path, "must be strictly proper (D = 0)")
        if not all(np.all(np.isfinite(m)) for m in (g.A, g.B, g.C)):
            raise SpecError(path, "has non-finite entries")
        if self.stroke_m is not None and not self.stroke_m > 0:
            raise SpecError(f"plant.actuators.{self.name}.stroke", "must be > 0")

    def realize(self, freq: float = 1.0, zeta: float = 1.0, gain: float = 1.0) -> StateSpace:
        """The plant in one population case: the gain factor scales the output."""
        if freq != 1.0 or zeta != 1.0:
            raise SpecError(
                f"population: actuator {self.name}",
                "a state-space actuator varies by its gain factor only "
                f"(got frequency factor {freq:g}, damping factor {zeta:g}; give 1 for both)",
            )
        g = self.plant
        return StateSpace(g.A, g.B, g.C * gain, g.D, 0.0)
