"""Plant P (eq. 7, eq. 18) and nominal model Pn (eq. 19) from the spec."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.balance import balanced
from dobgen.errors import DesignError
from dobgen.lti import StateSpace, series, siso, tf2ss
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
        Pb = balanced(P)
        why = _differs(P, Pb)
    except (np.linalg.LinAlgError, ValueError) as e:  # overflowing gains: say so, not a traceback
        why = str(e)
    if why:
        raise DesignError(
            f"the plant cannot be realized numerically ({why}): its gains or frequencies are out "
            f"of a physical range (largest |A| entry {np.max(np.abs(P.A)):.3g})"
        )
    return PlantModels(P=Pb, Pn=Pn)


def _differs(P: StateSpace, Pb: StateSpace, rtol: float = 1e-6) -> str:
    """Why the balanced realization ``Pb`` is not ``P`` (empty: it is, at the poles' scale).

    A badly scaled plant can come out of the balancing with a response that is not the
    plant's; the two are compared at a decade on either side of every pole frequency.
    """
    if not np.all(np.isfinite(Pb.A)):
        return "the balanced realization is not finite"
    wp = np.abs(np.linalg.eigvals(P.A))
    wp = wp[wp > 0]
    w = np.unique(np.concatenate([wp / 10, wp, wp * 10])) if wp.size else np.array([1.0])
    h, hb = siso(P, w), siso(Pb, w)
    err = np.max(np.abs(hb - h) / np.maximum(np.abs(h), 1e-300))
    if not np.isfinite(err) or err > rtol:
        return f"its balanced realization differs from it by {err:.3g} (relative)"
    return ""
