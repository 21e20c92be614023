"""Plant P (eq. 7, eq. 18) and nominal model Pn (eq. 19) from the spec."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.balance import balanced
from dobgen.errors import DesignError
from dobgen.lti import StateSpace, series, tf2ss
from dobgen.plant.frd import fitted_plant
from dobgen.spec.schema import Section, Spec

__all__ = ["PlantModels", "build_plant"]


@dataclass(frozen=True, eq=False)
class PlantModels:
    P: StateSpace  # full (identified) plant, input current -> output position
    Pn: StateSpace  # nominal model used by the outer-loop design


def _section_ss(sec: Section) -> StateSpace:
    return tf2ss(sec.num, sec.den)


def _product(sections: list[Section]) -> StateSpace:
    return series(*[_section_ss(s) for s in sections])


def build_plant(spec: Spec) -> PlantModels:
    """Realize P as the series connection of all sections and Pn of the nominal ones."""
    if spec.plant_frd is not None:  # measured frequency response: fitted models (dobgen.plant.frd)
        fit, nfit = fitted_plant(spec.plant_frd)
        P = fit.model
        Pn = (
            nfit.model
            if nfit is not None
            else StateSpace(
                spec.nominal_ss.A, spec.nominal_ss.B, spec.nominal_ss.C, spec.nominal_ss.D
            )
        )
    elif spec.plant_ss is not None:
        P = StateSpace(spec.plant_ss.A, spec.plant_ss.B, spec.plant_ss.C, spec.plant_ss.D)
        Pn = StateSpace(spec.nominal_ss.A, spec.nominal_ss.B, spec.nominal_ss.C, spec.nominal_ss.D)
    else:
        P = _product(list(spec.sections))
        Pn = _product([s for s in spec.sections if s.name in spec.nominal])
    for label, g in (("plant", P), ("nominal model", Pn)):
        if not np.all(np.isfinite(g.A)):
            raise DesignError(f"the {label} realization is not finite")
        if np.any(np.abs(g.D) > 0):
            raise DesignError(
                f"the {label} must be strictly proper (D = 0) for eq. 16 (got D = {g.D.ravel()})"
            )
    if not P.is_stable():
        # eq. 16 needs no stable P, but the balanced realization does; keep P as given
        return PlantModels(P=P, Pn=Pn)
    try:
        return PlantModels(P=balanced(P), Pn=Pn)
    except (np.linalg.LinAlgError, ValueError) as e:  # overflowing gains: say so, not a traceback
        raise DesignError(
            f"the plant cannot be realized numerically ({e}): its gains or frequencies are out of "
            f"a physical range (largest |A| entry {np.max(np.abs(P.A)):.3g})"
        ) from None
