"""The multi-actuator, multirate track-following problem as data, validated on construction.

A problem holds n actuators (sums of modes, or continuous state spaces) with one position
measurement, the given outer controllers (one per actuator, from the error e at the PES
period ``ts``), the multirate filters (one per actuator, at ``ts / m``, stepped m times per
PES sample on the held controller output), the population cases, the disturbance sources
and the RRO profile.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dobgen.errors import SpecError
from dobgen.lti import StateSpace
from dobgen.multi.modal import ModalActuator
from dobgen.multi.ssact import StateSpaceActuator

__all__ = ["Case", "NoiseSource", "Problem", "RATE_RTOL"]

#: relative tolerance on a controller's sample time (the benchmark prints 5 significant figures)
RATE_RTOL = 1e-4


@dataclass(frozen=True)
class Case:
    """One population member: per actuator (freq factor, zeta factor, gain factor)."""

    name: str
    factors: tuple  # ((freq, zeta, gain), ...) one triple per actuator


@dataclass(frozen=True)
class NoiseSource:
    """A uniform white sequence in [-amp/2, amp/2] at the fine period through a continuous
    filter (discretized by ZOH at the fine period), entering at an actuator's input
    (``entry`` = actuator name) or at the head position (``entry`` = "output")."""

    name: str
    filt: StateSpace
    entry: str
    amp: float = 1.0

    @property
    def variance(self) -> float:
        return self.amp**2 / 12.0


@dataclass(frozen=True)
class Problem:
    """See the module docstring.  ``n_fine``: fine steps per PES period (the noise rate)."""

    actuators: tuple
    controllers: tuple
    filters: tuple
    ts: float
    m: int
    n_fine: int
    cases: tuple
    noises: tuple
    rro: np.ndarray
    track_pitch: float
    nominal: int = 0
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        validate(self)

    @property
    def n(self) -> int:
        return len(self.actuators)

    @property
    def names(self) -> list[str]:
        return [a.name for a in self.actuators]

    def plants(self, case: Case) -> list[StateSpace]:
        """Continuous plant of every actuator in ``case``."""
        return [a.realize(*f) for a, f in zip(self.actuators, case.factors)]


def _check_rate(path: str, g: StateSpace, dt: float) -> None:
    if g.shape != (1, 1):
        raise SpecError(
            path,
            f"must be single-input single-output (got {g.shape[0]} outputs, {g.shape[1]} inputs)",
        )
    if not g.dt or abs(g.dt - dt) > RATE_RTOL * dt:
        raise SpecError(
            path,
            f"sample time {g.dt:.6g} s does not match the required "
            f"{dt:.6g} s (relative tolerance {RATE_RTOL:g})",
        )
    if not np.all(np.isfinite(g.A)) or not np.all(np.isfinite(g.D)):
        raise SpecError(path, "has non-finite entries")


def validate(p: Problem) -> None:
    """Every consistency check, each a SpecError naming the key path."""
    n = len(p.actuators)
    if n < 1:
        raise SpecError("plant.actuators", "at least one actuator is needed")
    if not all(isinstance(a, (ModalActuator, StateSpaceActuator)) for a in p.actuators):
        raise SpecError(
            "plant.actuators", "every actuator must be a ModalActuator or a StateSpaceActuator"
        )
    if len(set(a.name for a in p.actuators)) != n:
        raise SpecError("plant.actuators", "actuator names must be unique")
    for what, seq in (("controllers", p.controllers), ("multirate.filters", p.filters)):
        if len(seq) != n:
            raise SpecError(
                what,
                f"{len(seq)} given for {n} actuators "
                f"({', '.join(a.name for a in p.actuators)}): one per actuator",
            )
    if not (p.ts > 0 and int(p.m) == p.m and p.m >= 1 and p.n_fine % p.m == 0):
        raise SpecError(
            "multirate",
            f"need ts > 0, integer m >= 1 and n_fine a multiple of m "
            f"(got ts={p.ts}, m={p.m}, n_fine={p.n_fine})",
        )
    for a, c, f in zip(p.actuators, p.controllers, p.filters):
        _check_rate(f"controllers.{a.name}", c, p.ts)
        _check_rate(f"multirate.filters.{a.name}", f, p.ts / p.m)
    if not p.cases:
        raise SpecError("population.cases", "at least one case is needed")
    for c in p.cases:
        if len(c.factors) != n or any(len(t) != 3 for t in c.factors):
            raise SpecError(
                f"population.cases.{c.name}",
                f"needs one (freq, zeta, gain) triple per actuator ({n})",
            )
        if not np.all(np.asarray(c.factors, float) > 0):
            raise SpecError(f"population.cases.{c.name}", "factors must be > 0")
    if not 0 <= p.nominal < len(p.cases):
        raise SpecError("population.nominal", f"index {p.nominal} outside the {len(p.cases)} cases")
    names = {a.name for a in p.actuators} | {"output"}
    for s in p.noises:
        if s.entry not in names:
            raise SpecError(
                f"disturbances.{s.name}.entry",
                f"{s.entry!r} is neither an actuator "
                f"({', '.join(sorted(names - {'output'}))}) nor 'output'",
            )
        if s.filt.dt or s.filt.shape != (1, 1):
            raise SpecError(f"disturbances.{s.name}", "the filter must be continuous and SISO")
    if np.ndim(p.rro) != 1 or not np.all(np.isfinite(p.rro)):
        raise SpecError("disturbances.rro", "must be a finite 1-D profile (one value per sector)")
    if not p.track_pitch > 0:
        raise SpecError("drive.track_pitch", "must be > 0")
