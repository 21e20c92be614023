"""``[plant.modes]``: a plant written as a sum of modes, and ``[[population.modes]]``.

A mode table is how HDD benchmarks give a drive:
``P(s) = gain * sum_i residue_i / (s^2 + 2 zeta_i w_i s + w_i^2)``, ``w_i = 2 pi f_i``; a mode
with ``f = 0`` is the rigid body ``residue / s^2`` (its ``zeta`` must be 0).  The table is kept
as data: :mod:`dobgen.plant.modal` realizes it block by block (no polynomial is formed), and a
population varies each mode's frequency, damping and residue.
"""

from __future__ import annotations

import math
from typing import Any

from dobgen.errors import SpecError
from dobgen.spec.reader import Table, read_range, read_tables
from dobgen.spec.schema import ModalPlantSpec, ModeVariation

__all__ = ["MAX_MODES", "mode_names", "parse_modes", "parse_mode_variations"]

MAX_MODES = 60  # order 120: the LMI and convex problems stay within their size limits
MAX_MODE_HZ = 1e9  # above: no motion-control plant


def _numbers(t: Table, k: str, n: int | None) -> list[float]:
    v = t.get(k)
    if (
        not isinstance(v, list)
        or not v
        or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)
    ):
        raise SpecError(t.key(k), f"expected a non-empty array of numbers, got {v!r}")
    if n is not None and len(v) != n:
        raise SpecError(t.key(k), f"expected {n} entries (one per mode of freq_hz), got {len(v)}")
    out = [float(x) for x in v]
    for i, x in enumerate(out):
        if not math.isfinite(x):
            raise SpecError(f"{t.key(k)}[{i}]", f"expected a finite number, got {x!r}")
    return out


def mode_names(f_hz) -> tuple[str, ...]:
    """Default labels: ``rigid`` for the f = 0 mode, ``mode<i>`` (1-based index) otherwise."""
    return tuple("rigid" if f == 0 else f"mode{i + 1}" for i, f in enumerate(f_hz))


def _checked(t: Table, f, z, r) -> None:
    if len(f) > MAX_MODES:
        raise SpecError(t.key("freq_hz"), f"{len(f)} modes; at most {MAX_MODES}")
    for i, (fi, zi) in enumerate(zip(f, z)):
        if not 0 <= fi <= MAX_MODE_HZ:
            raise SpecError(f"{t.key('freq_hz')}[{i}]", f"expected 0..{MAX_MODE_HZ:g} Hz, got {fi}")
        if not 0 <= zi < 1:
            raise SpecError(f"{t.key('zeta')}[{i}]", f"expected 0 <= zeta < 1, got {zi}")
        if fi == 0 and zi != 0:
            raise SpecError(
                f"{t.key('zeta')}[{i}]", "the rigid-body mode (f = 0) has no damping ratio: 0"
            )
        if fi > 0 and zi == 0:
            raise SpecError(
                f"{t.key('zeta')}[{i}]",
                "an undamped flexible mode sits on the stability boundary: give zeta > 0",
            )
    if sum(fi == 0 for fi in f) > 1:
        raise SpecError(t.key("freq_hz"), "at most one rigid-body (f = 0) mode")
    if not any(r):
        raise SpecError(t.key("residue"), "every residue is 0: the plant is zero")


def parse_modes(v: Any, nominal: Any) -> tuple[ModalPlantSpec, tuple[str, ...], int]:
    """``[plant.modes]`` and ``plant.nominal`` (mode names; default: the rigid body).

    Returns the mode table, the nominal mode names and the nominal model's order.
    """
    t = Table(v, "plant.modes")
    f = _numbers(t, "freq_hz", None)
    z = _numbers(t, "zeta", len(f))
    r = _numbers(t, "residue", len(f))
    gain = t.number("gain", 1.0)
    if gain == 0 or not math.isfinite(gain) or abs(gain) > 1e30:
        raise SpecError(t.key("gain"), f"expected a finite, non-zero gain, got {gain!r}")
    if t.has("names"):
        names = t.get("names")
        if not isinstance(names, list) or len(names) != len(f):
            raise SpecError(t.key("names"), f"expected {len(f)} names (one per mode)")
        if not all(isinstance(x, str) and x.isidentifier() and x != "*" for x in names):
            raise SpecError(t.key("names"), "expected identifiers (letters, digits, _)")
        names = tuple(names)
    else:
        names = mode_names(f)
    if len(set(names)) != len(names):
        raise SpecError(t.key("names"), "duplicate mode names")
    t.finish()
    _checked(t, f, z, r)
    if nominal is None:
        if 0.0 not in f:
            raise SpecError(
                "plant.nominal",
                "a mode table without a rigid-body mode needs plant.nominal (mode names)",
            )
        nominal = [names[f.index(0.0)]]
    if not isinstance(nominal, list) or not nominal or not all(isinstance(x, str) for x in nominal):
        raise SpecError("plant.nominal", "expected a non-empty array of mode names")
    for i, x in enumerate(nominal):
        if x not in names:
            raise SpecError(
                f"plant.nominal[{i}]", f"no mode named {x!r}; modes: {', '.join(names)}"
            )
    table = ModalPlantSpec(names, tuple(f), tuple(z), tuple(r), float(gain))
    return table, tuple(nominal), 2 * len(set(nominal))


def parse_mode_variations(t: Table, modes: ModalPlantSpec | None) -> tuple[ModeVariation, ...]:
    """``[[population.modes]]``: name (a mode, or ``"*"``: every flexible mode, each varied
    on its own) and relative frequency / damping / gain (residue) ranges.  ``"*"`` is expanded
    here, one variation per flexible mode in table order (a mode also listed by name keeps its
    own ranges)."""
    out = []
    for s in read_tables(t, "modes"):
        name = s.string("name")
        if modes is None:
            raise SpecError(
                s.path, "population.modes varies a [plant.modes] plant; this plant has no modes"
            )
        if name != "*" and name not in modes.names:
            raise SpecError(
                s.key("name"), f"no mode named {name!r}; modes: {', '.join(modes.names)}, or '*'"
            )
        var = ModeVariation(
            name,
            read_range(s, "frequency", -1.0),
            read_range(s, "damping", -1.0),
            read_range(s, "gain", -1.0),
        )
        s.finish()
        rigid = name != "*" and modes.f_hz[modes.names.index(name)] == 0
        if rigid and (var.frequency != (0.0, 0.0) or var.damping != (0.0, 0.0)):
            raise SpecError(
                s.path, "the rigid-body mode has no frequency or damping to vary: vary its gain"
            )
        if var == ModeVariation(name):
            raise SpecError(s.path, "no range given: frequency, damping or gain")
        out.append(var)
    names = [x.name for x in out]
    if len(set(names)) != len(names):
        raise SpecError("population.modes", "a mode is listed twice")
    star = next((x for x in out if x.name == "*"), None)
    if star is None:
        return tuple(out)
    own = {x.name: x for x in out if x.name != "*"}  # a mode listed by name keeps its own ranges
    return tuple(
        own.get(n, ModeVariation(n, star.frequency, star.damping, star.gain))
        for n, f in zip(modes.names, modes.f_hz)
        if f > 0 or n in own
    )
