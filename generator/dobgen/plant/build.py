"""Plant P (eq. 7, eq. 18) and nominal model Pn (eq. 19) from the spec.

A plant given in discrete time (an identified model, ``plant.state_space.dt`` = 1 /
sample_rate_hz) becomes the continuous model whose ZOH discretization at the spec's rate is
that model (the matrix logarithm of the ZOH map, :func:`zoh_inverse`): the loop that runs then
has the identified plant itself (to rounding) and every continuous figure is of that model.
Modes above the Nyquist frequency are not in an identified model: it shows them aliased.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from dobgen.balance import balanced
from dobgen.errors import DesignError, SpecError
from dobgen.lti import StateSpace, c2d, series, siso, tf2ss
from dobgen.plant.frd import fitted_plant
from dobgen.plant.modal import ModeSet, check_realization, modal_ss
from dobgen.spec.schema import Section, Spec, StateSpaceData

__all__ = [
    "SECTION_RTOL",
    "PlantModels",
    "build_plant",
    "check_sections",
    "modal_plant",
    "zoh_inverse",
]


@dataclass(frozen=True, eq=False)
class PlantModels:
    """The plant P (continuous; the identified model) and the nominal model Pn the outer loop
    is designed on."""

    P: StateSpace  # full (identified) plant, input current -> output position
    Pn: StateSpace  # nominal model used by the outer-loop design


def _section_ss(sec: Section) -> StateSpace:
    return tf2ss(sec.num, sec.den)


SECTION_RTOL = 1e-4  # a series realization against the product of its sections' polynomials (the
# broken realizations this guards against were off by 12 % to 177x; a sound one of a
# galvanometer is 1.2e-6 off at 1e7 rad/s, far in its roll-off)


def _product(sections: list[Section], label: str = "plant") -> StateSpace:
    """The series connection of the sections, checked against the product of their transfer
    functions (:func:`check_sections`)."""
    g = series(*[_section_ss(s) for s in sections])
    check_sections(g, sections, label)
    return g


def _section_points(sections) -> np.ndarray:
    """rad/s: every pole and zero frequency of the sections, a decade either side, +-1 %."""
    r = [np.abs(np.roots(p)) for s in sections for p in (s.num, s.den) if len(p) > 1]
    r = np.concatenate(r) if r else np.zeros(0)
    r = r[np.isfinite(r) & (r > 0)]
    w = np.concatenate([r, r / 10, r * 10, r * 0.99, r * 1.01, np.geomspace(1e-2, 1e7, 60)])
    return np.unique(w)


def check_sections(g: StateSpace, sections, label: str) -> None:
    """Raise :class:`DesignError` when the realization ``g`` of the sections in series is not
    the product of their transfer functions (relative error above ``SECTION_RTOL``), or is
    not finite; the message names the worst section (its own realization's error) or says the
    series connection lost it."""
    if not all(np.all(np.isfinite(a)) for a in (g.A, g.B, g.C, g.D)):
        raise DesignError(f"the {label} realization is not finite: give gains and frequencies "
                          "in a physical range")  # fmt: skip
    w = _section_points(sections)
    s = 1j * w
    parts = [np.polyval(x.num, s) / np.polyval(x.den, s) for x in sections]
    want = np.prod(parts, axis=0)
    with np.errstate(all="ignore"):
        err = np.abs(siso(g, w) - want) / np.maximum(np.abs(want), 1e-300)
    if np.all(err <= SECTION_RTOL):
        return
    k = int(np.nanargmax(np.where(np.isfinite(err), err, np.inf)))
    own = []
    for x, h in zip(sections, parts):
        with np.errstate(all="ignore"):
            e = np.abs(siso(_section_ss(x), w) - h) / np.maximum(np.abs(h), 1e-300)
        own.append(float(np.nanmax(np.where(np.isfinite(e), e, np.inf))))
    i = int(np.argmax(own))
    where = (f"section {sections[i].name!r} (its own realization is off by {own[i]:.3g})"
             if own[i] > SECTION_RTOL else "the series connection of the sections")  # fmt: skip
    raise DesignError(
        f"the {label} realization differs from the product of its sections' transfer functions "
        f"by {err[k]:.3g} (relative) at {w[k] / 2 / np.pi:.6g} Hz: {where}; give gains and "
        "frequencies in a physical range"
    )


def zoh_inverse(Ad: np.ndarray, Bd: np.ndarray, dt: float, what: str) -> tuple:
    """(A, B) of the continuous model whose ZOH discretization with sample time ``dt`` is
    (Ad, Bd): the principal matrix logarithm of [[Ad, Bd], [0, 1]], divided by dt.

    Raises
    ------
    SpecError
        A pole at z = 0 or on the negative real axis (no real logarithm: no continuous model
        has this ZOH), or a logarithm that does not map back to (Ad, Bd).
    """
    n = Ad.shape[0]
    ev = np.linalg.eigvals(Ad)
    bad = ev[(np.abs(ev) < 1e-12) | ((np.abs(ev.imag) <= 1e-12 * np.abs(ev)) & (ev.real < 0))]
    if bad.size:
        raise SpecError(
            what,
            f"the discrete model has a pole at z = {bad[0].real:.6g}: a pole at z = 0 (a pure "
            "delay) or on the negative real axis is the ZOH of no continuous model; give the "
            "plant in continuous time (a delay goes in implementation.delay_samples)",
        )
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = Ad, Bd
    M[n, n] = 1.0
    Lg = sla.logm(M)
    if np.max(np.abs(np.imag(Lg))) > 1e-9 * max(1.0, np.max(np.abs(Lg))):
        raise SpecError(what, "the discrete model's ZOH map has no real logarithm")
    Lg = np.real(Lg) / dt
    back = sla.expm(Lg * dt)
    if np.max(np.abs(back - M)) > 1e-8 * max(1.0, np.max(np.abs(M))):
        raise SpecError(what, "the discrete model could not be mapped to continuous time")
    return Lg[:n, :n], Lg[:n, n:]


def _model(ssd: StateSpaceData | None, what: str) -> StateSpace:
    """A spec's state space, continuous (a discrete one through :func:`zoh_inverse`)."""
    if ssd is None:
        raise SpecError(what, "missing")  # the spec reader requires it with the plant's
    A, B = np.array(ssd.A, float), np.array(ssd.B, float)
    if ssd.dt:
        A, B = zoh_inverse(A, B, ssd.dt, what)
    return StateSpace(A, B, np.array(ssd.C, float), np.array(ssd.D, float))


def modal_plant(spec: Spec, ms: ModeSet, label: str) -> StateSpace:
    """The modal realization of ``ms``, checked against its mode table (continuous and ZOH at
    the spec's rate)."""
    P = modal_ss(ms)
    check_realization(ms, P, c2d(P, spec.sample_rate_hz, "zoh"), spec.sample_rate_hz, label)
    return P


def build_plant(spec: Spec) -> PlantModels:
    """Realize P as the series connection of all sections and Pn of the nominal ones (a
    ``[plant.modes]`` plant: the modal form of all modes and of the nominal ones, kept as is)."""
    if spec.plant_modes is not None:
        P = modal_plant(spec, ModeSet.of(spec.plant_modes), "plant.modes")
        nm = ModeSet.of(spec.plant_modes, spec.nominal)
        return PlantModels(P=P, Pn=modal_plant(spec, nm, "plant.nominal"))
    if spec.plant_frd is not None:  # measured frequency response: fitted models (dobgen.plant.frd)
        fit, nfit = fitted_plant(spec.plant_frd)
        P = fit.model
        Pn = (
            nfit.model if nfit is not None else _model(spec.nominal_ss, "plant.nominal_state_space")
        )
    elif spec.plant_ss is not None:
        P = _model(spec.plant_ss, "plant.state_space")
        Pn = _model(spec.nominal_ss, "plant.nominal_state_space")
    else:
        P = _product(list(spec.sections))
        Pn = _product([s for s in spec.sections if s.name in spec.nominal], "nominal model")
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
