"""The plant table: sections (eq. 18's factors), state spaces, measured data, signal units."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from dobgen.errors import SpecError
from dobgen.spec.modes import parse_modes
from dobgen.spec.reader import Table, read_matrix, read_poly
from dobgen.spec.schema import (
    SECTION_KINDS,
    FrdSpec,
    ModalPlantSpec,
    Section,
    StateSpaceData,
    UnitsSpec,
)

__all__ = ["MAX_COEF", "PlantTable", "parse_plant", "parse_section", "parse_state_space"]


def parse_section(t: Table) -> Section:
    name = t.string("name")
    kind = t.string("kind", choices=SECTION_KINDS)
    if kind == "gain":
        num, den = (t.number("value"),), (1.0,)
        if num[0] == 0:
            raise SpecError(t.key("value"), "gain must be non-zero")
    elif kind == "mass_spring_damper":
        # gain / (mass s^2 + damping s + stiffness): eq. 18's first term.
        g = t.number("gain")
        m = t.number("mass", positive=True)
        b = t.number("damping", nonneg=True)
        k = t.number("stiffness", nonneg=True)
        num, den = (g / m,), (1.0, b / m, k / m)
    elif kind in ("poles2", "zeros2"):
        w = t.freq("freq")
        z = t.number("zeta", lo=0.0)
        q = (1.0, 2 * z * w, w * w)
        num, den = ((w * w,), q) if kind == "poles2" else (q, (w * w,))
    elif kind == "zeros_poles2":
        wz, zz = t.freq("zero_freq"), t.number("zero_zeta", lo=0.0)
        wp, zp = t.freq("pole_freq"), t.number("pole_zeta", lo=0.0)
        if wz * wz == 0.0:
            raise SpecError(
                t.key("zero_freq"),
                f"the zero frequency {wz:g} rad/s underflows; give a physical value",
            )
        s = wp * wp / (wz * wz)
        num = (s, s * 2 * zz * wz, s * wz * wz)
        den = (1.0, 2 * zp * wp, wp * wp)
    else:  # tf
        num = read_poly(t.get("num"), t.key("num"))
        den = read_poly(t.get("den"), t.key("den"))
        if len(num) > len(den):
            raise SpecError(
                t.path, f"improper section: num degree {len(num) - 1} > den degree {len(den) - 1}"
            )
    t.finish()
    _check_coefficients(t.path, num, den)
    return Section(name=name, kind=kind, num=tuple(num), den=tuple(den))


# polynomial coefficients beyond this overflow the realizations (a 10th-order 1 MHz mode: 6e67)
MAX_COEF = 1e100


def _check_coefficients(path: str, num, den) -> None:
    """The section's polynomials are finite, in range and not degenerate (over- or underflow)."""
    for label, c in (("numerator", num), ("denominator", den)):
        ok = den[0] != 0 and all(
            math.isfinite(x) and math.isfinite(x / den[0]) and abs(x / den[0]) <= MAX_COEF
            for x in c
        )
        if not ok:
            raise SpecError(
                path,
                f"the section's {label} coefficients overflow ({', '.join(f'{x:.3g}' for x in c)}):"
                f" give gains and frequencies in a physical range (|coefficient / leading "
                f"denominator coefficient| <= {MAX_COEF:g})",
            )
    if not any(num):
        raise SpecError(
            path,
            f"the section degenerates (numerator {', '.join(f'{x:.3g}' for x in num)}, "
            f"denominator {', '.join(f'{x:.3g}' for x in den)}): a gain or frequency underflows "
            "to 0",
        )


def parse_state_space(v: Any, path: str) -> StateSpaceData:
    t = Table(v, path)
    A = read_matrix(t.get("A"), t.key("A"))
    B = read_matrix(t.get("B"), t.key("B"))
    C = read_matrix(t.get("C"), t.key("C"))
    D = read_matrix(t.get("D", [[0.0]]), t.key("D"))
    dt = t.get("dt", 0.0)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (0 <= dt < 1e3):
        raise SpecError(
            t.key("dt"),
            f"expected the sample time in seconds of a discrete model (0 or absent: continuous), "
            f"got {dt!r}",
        )
    t.finish()
    n = len(A)
    if any(len(r) != n for r in A):
        raise SpecError(t.key("A"), f"expected a square matrix, got {n}x{len(A[0])}")
    if len(B) != n or len(B[0]) != 1:
        raise SpecError(t.key("B"), f"expected {n}x1 (single input), got {len(B)}x{len(B[0])}")
    if len(C) != 1 or len(C[0]) != n:
        raise SpecError(t.key("C"), f"expected 1x{n} (single output), got {len(C)}x{len(C[0])}")
    if len(D) != 1 or len(D[0]) != 1:
        raise SpecError(t.key("D"), "expected 1x1")
    return StateSpaceData(A, B, C, D, float(dt))


def _units(p: Table) -> UnitsSpec:
    out = UnitsSpec(p.string("u_unit", ""), p.string("y_unit", ""))
    for k, v in (
        ("u_unit", out.input),
        ("y_unit", out.output),
    ):  # written into the DBC and C comments
        if len(v) > 32 or not all(" " <= c <= "~" and c not in '"\\' for c in v) or "*/" in v:
            raise SpecError(
                p.key(k),
                f"expected a unit of at most 32 printable ASCII characters without quotes, "
                "backslashes or '*/' (it is written into the DBC and the C; e.g. 'um' for "
                f"micrometres), got {v!r}",
            )
    return out


def _frd(p: Table) -> FrdSpec:
    path = p.get("frd")
    if not isinstance(path, str) or not path.lower().endswith((".csv", ".npz", ".mat")):
        raise SpecError("plant.frd", f"expected a .csv, .npz or .mat file name, got {path!r}")
    f = Table(p.get("fit", {}), "plant.fit")

    def count(k, dflt, lo, hi):
        x = f.get(k, dflt)
        if isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi:
            raise SpecError(f.key(k), f"expected an integer {lo}..{hi}, got {x!r}")
        return x

    out = FrdSpec(
        path,
        order=count("order", 0, 0, 40),
        max_order=count("max_order", 16, 1, 40),
        nominal_order=count("nominal_order", 0, 0, 8),
        nominal_max_rad_s=f.freq("nominal_max", 0.0),
        max_error=f.number("max_error", 0.05, positive=True, hi=1.0),
    )
    f.finish()
    return out


@dataclass(frozen=True)
class PlantTable:
    """The ``[plant]`` table: one of sections, a state space or measured data, and its units."""

    sections: tuple[Section, ...]
    nominal: tuple[str, ...]
    plant_ss: StateSpaceData | None
    nominal_ss: StateSpaceData | None
    plant_frd: FrdSpec | None
    nominal_order: int
    input_full_scale: float
    units: UnitsSpec
    plant_modes: ModalPlantSpec | None = None


def _sections(p: Table) -> tuple[tuple[Section, ...], tuple[str, ...], int]:
    """``plant.sections`` and ``plant.nominal``: the sections, the nominal names and order."""
    sections: list[Section] = []
    raw = p.get("sections")
    if not isinstance(raw, list) or not raw:
        raise SpecError("plant.sections", "expected a non-empty array of tables")
    for i, item in enumerate(raw):
        sections.append(parse_section(Table(item, f"plant.sections[{i}]")))
    names = [s.name for s in sections]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise SpecError("plant.sections", f"duplicate section name(s): {', '.join(sorted(dup))}")
    nom = p.get("nominal")
    if not isinstance(nom, list) or not nom or not all(isinstance(x, str) for x in nom):
        raise SpecError("plant.nominal", "expected a non-empty array of section names")
    for i, x in enumerate(nom):
        if x not in names:
            raise SpecError(
                f"plant.nominal[{i}]", f"no section named {x!r}; sections: {', '.join(names)}"
            )
    nominal = tuple(nom)
    nominal_order = sum(len(s.den) - 1 for s in sections if s.name in nominal)
    return tuple(sections), nominal, nominal_order


def parse_plant(v: Any) -> PlantTable:
    """Validate the ``[plant]`` table."""
    p = Table(v, "plant")
    sections: tuple[Section, ...] = ()
    plant_ss = nominal_ss = None
    plant_frd = None
    nominal: tuple[str, ...] = ()
    plant_modes = None
    if sum(p.has(k) for k in ("sections", "state_space", "frd", "modes")) > 1:
        raise SpecError(
            "plant", "give one of plant.sections, plant.state_space, plant.frd or plant.modes"
        )
    if p.has("modes"):
        plant_modes, nominal, nominal_order = parse_modes(
            p.get("modes"), p.get("nominal") if p.has("nominal") else None
        )
    elif p.has("sections"):
        sections, nominal, nominal_order = _sections(p)
    elif p.has("state_space"):
        plant_ss = parse_state_space(p.get("state_space"), "plant.state_space")
        nominal_ss = parse_state_space(p.get("nominal_state_space"), "plant.nominal_state_space")
        nominal_order = len(nominal_ss.A)
    elif p.has("frd"):
        plant_frd = _frd(p)
        if plant_frd.nominal_order:
            if p.has("nominal_state_space"):
                raise SpecError(
                    "plant.fit.nominal_order",
                    "give plant.fit.nominal_order or plant.nominal_state_space, not both",
                )
            nominal_order = plant_frd.nominal_order
        else:
            nominal_ss = parse_state_space(
                p.get("nominal_state_space"), "plant.nominal_state_space"
            )
            nominal_order = len(nominal_ss.A)
    else:
        raise SpecError(
            "plant",
            "required: plant.sections (with plant.nominal), plant.state_space (with "
            "plant.nominal_state_space), plant.frd (a measured frequency response) or "
            "plant.modes (a sum of modes)",
        )
    full_scale = p.number("input_full_scale", 1.0, positive=True)
    units = _units(p)
    try:
        p.finish()
    except SpecError as e:  # name every plant form, not only the keys of the one in use
        raise SpecError(
            e.path,
            e.message + "; a plant is given as plant.sections (with plant.nominal), "
            "plant.state_space (with plant.nominal_state_space), plant.frd (with plant.fit) "
            "or plant.modes (with plant.nominal)",
        ) from None
    return PlantTable(
        sections, nominal, plant_ss, nominal_ss, plant_frd, nominal_order, full_scale, units,
        plant_modes,
    )  # fmt: skip
