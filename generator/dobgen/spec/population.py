"""The ``[population]`` and ``[disturbance_set]`` tables: plant variations, explicit variants,
the disturbances of the loop that runs."""

from __future__ import annotations

import hashlib
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from dobgen.errors import SpecError
from dobgen.spec.modes import parse_mode_variations
from dobgen.spec.reader import (
    MAX_DATA_BYTES,
    Table,
    read_bool,
    read_int,
    read_range,
    read_regular,
    read_tables,
)
from dobgen.spec.schema import (
    DisturbanceSetSpec,
    FlutterSpec,
    ModalPlantSpec,
    PlantVariant,
    PopulationSpec,
    SectionVariation,
    Spec,
)
from dobgen.spec.sections import parse_section, parse_state_space

__all__ = [
    "parse_population",
    "parse_disturbance_set",
    "parse_population_tables",
    "resolve_population_frd",
]


def _variants(t: Table) -> list[PlantVariant]:
    """``[[population.variants]]``: explicit plants (sections, a state space or measured data)."""
    variants = []
    for vt in read_tables(t, "variants"):
        name = vt.string("name")
        if sum(vt.has(k) for k in ("sections", "state_space", "frd")) != 1:
            raise SpecError(
                vt.path, "give one of sections (in series, like plant.sections), state_space or frd"
            )
        if vt.has("frd"):
            f = vt.get("frd")
            if not isinstance(f, str) or not f.lower().endswith((".csv", ".npz", ".mat")):
                raise SpecError(
                    vt.key("frd"), f"expected a .csv, .npz or .mat file name, got {f!r}"
                )
            variants.append(
                PlantVariant(
                    name,
                    frd=f,
                    frd_order=read_int(vt, "order", 0, 0, 40),
                    frd_max_error=vt.number("max_error", 0.05, positive=True, hi=1.0),
                )
            )
        elif vt.has("sections"):
            rs = vt.get("sections")
            if not isinstance(rs, list) or not rs:
                raise SpecError(vt.key("sections"), "expected a non-empty array of tables")
            ss_ = tuple(
                parse_section(Table(x, f"{vt.key('sections')}[{j}]")) for j, x in enumerate(rs)
            )
            variants.append(PlantVariant(name, sections=ss_))
        else:
            ssd = parse_state_space(vt.get("state_space"), vt.key("state_space"))
            if ssd.dt:
                raise SpecError(
                    vt.key("state_space") + ".dt",
                    "a population member is given in continuous time (no dt); only "
                    "plant.state_space and plant.nominal_state_space may be discrete",
                )
            variants.append(PlantVariant(name, state_space=ssd))
        vt.finish()
    return variants


def parse_population(
    v: Any, section_names: tuple[str, ...] | None, modes: ModalPlantSpec | None = None
) -> PopulationSpec:
    """Validate ``[population]`` (``section_names`` None: not known, not checked; ``modes``:
    the ``[plant.modes]`` table the ``[[population.modes]]`` refer to)."""
    t = Table(v, "population")
    mode_vars = parse_mode_variations(t, modes)
    secs = []
    for s in read_tables(t, "sections"):
        name = s.string("name")
        if section_names is not None and name not in section_names:
            have = (
                ", ".join(section_names) if section_names else "none (the plant is a state space)"
            )
            raise SpecError(s.key("name"), f"no plant section named {name!r}; sections: {have}")
        secs.append(
            SectionVariation(
                name,
                read_range(s, "frequency", -1.0),
                read_range(s, "damping", -1.0),
                read_range(s, "gain", -1.0),
                read_bool(s, "sign_flip", False),
            )
        )
        s.finish()
    names = [s.name for s in secs]
    if len(set(names)) != len(names):
        raise SpecError("population.sections", "a section is listed twice")
    variants = _variants(t)
    vn = [x.name for x in variants]
    if len(set(vn)) != len(vn):
        raise SpecError("population.variants", "duplicate variant name")
    out = PopulationSpec(
        loop_gain=read_range(t, "loop_gain", -1.0),
        corners=read_bool(t, "corners", True),
        samples=read_int(t, "samples", 0, 0, 100000),
        seed=read_int(t, "seed", 1, 0, 2**31 - 1),
        max_corners=read_int(t, "max_corners", 4096, 1, 1 << 20),
        sections=tuple(secs),
        variants=tuple(variants),
        modes=mode_vars,
        design=t.string("design", "nominal", choices=("nominal", "robust")),
        ms_allowance_db=t.number("ms_allowance_db", 0.5, nonneg=True, hi=20.0),
        objective=t.string("objective", "bandwidth", choices=("bandwidth", "pes_3sigma")),
        pes_3sigma_max=t.number("pes_3sigma_max", positive=True)
        if t.has("pes_3sigma_max")
        else None,
    )
    t.finish()
    return out


def _harmonics(r: Table, sectors: int) -> list[tuple[int, float, float]]:
    """``disturbance_set.runout.harmonics``: [harmonic, amplitude, phase_deg] rows, all finite."""
    hr = r.get("harmonics", [])
    if not isinstance(hr, list):
        raise SpecError(r.key("harmonics"), "expected an array of [harmonic, amplitude, phase_deg]")
    harm = []
    for i, h in enumerate(hr):
        ok = (
            isinstance(h, list)
            and len(h) in (2, 3)
            and isinstance(h[0], int)
            and not isinstance(h[0], bool)
            and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                for x in h
            )
        )
        if not ok or not 1 <= h[0] <= sectors // 2 or h[1] < 0:
            raise SpecError(
                f"{r.key('harmonics')}[{i}]",
                f"expected [harmonic 1..{sectors // 2}, amplitude >= 0, phase_deg], all finite, "
                f"got {h!r}",
            )
        harm.append((int(h[0]), float(h[1]), float(h[2]) if len(h) == 3 else 0.0))
    return harm


def parse_disturbance_set(v: Any) -> DisturbanceSetSpec:
    t = Table(v, "disturbance_set")
    fl = []
    for f in read_tables(t, "flutter"):
        fl.append(
            FlutterSpec(
                f.freq("freq"),
                f.number("zeta", positive=True, hi=1.0),
                f.number("amplitude", nonneg=True),
            )
        )
        f.finish()
    sectors = read_int(t, "sectors_per_rev", 0, 0, 100000)
    harm, seq = [], ()
    if t.has("runout"):
        r = Table(t.get("runout"), "disturbance_set.runout")
        if sectors == 0:
            raise SpecError(
                "disturbance_set.sectors_per_rev", "repeatable runout needs sectors_per_rev >= 2"
            )
        harm = _harmonics(r, sectors)
        sq = r.get("sequence", [])
        if sq:
            ok = (
                isinstance(sq, list)
                and len(sq) == sectors
                and all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                    for x in sq
                )
            )
            if not ok:
                raise SpecError(
                    r.key("sequence"), f"expected {sectors} finite numbers (one per sector)"
                )
            seq = tuple(float(x) for x in sq)
        r.finish()
    out = DisturbanceSetSpec(
        force_noise=t.number("force_noise", 1.0, nonneg=True),
        sensor_noise=t.number("sensor_noise", 0.0, nonneg=True),
        flutter=tuple(fl),
        runout_harmonics=tuple(harm),
        runout_sequence=tuple(seq),
        revolutions=read_int(t, "revolutions", 50, 2, 100000),
        sectors_per_rev=sectors,
        seed=read_int(t, "seed", 1, 0, 2**31 - 1),
    )
    t.finish()
    if sectors == 1:
        raise SpecError("disturbance_set.sectors_per_rev", "expected 0 (no rotation) or >= 2")
    return out


def resolve_population_frd(spec: Spec, base: Path) -> Spec:
    """Measured population variants: paths against the spec's directory, data in the hash."""
    pop = spec.population
    if pop is None or not any(v.frd for v in pop.variants):
        return spec
    out, h = [], spec.sha256
    for i, v in enumerate(pop.variants):
        if v.frd:
            f = (base / v.frd).resolve()
            raw = read_regular(f, f"population.variants[{i}].frd", MAX_DATA_BYTES)
            h = hashlib.sha256((h + hashlib.sha256(raw).hexdigest()).encode()).hexdigest()
            v = replace(v, frd=str(f))
        out.append(v)
    return replace(spec, population=replace(pop, variants=tuple(out)), sha256=h)


def parse_population_tables(data: dict, spec: Spec) -> Spec:
    """``spec`` with the ``[population]`` and ``[disturbance_set]`` tables of ``data``: a file
    holding only those tables, or a whole spec (whose other tables are then not used)."""
    if "plant" in data:
        data = {k: data[k] for k in ("population", "disturbance_set") if k in data}
    t = Table(data, "")
    names = tuple(x.name for x in spec.sections)
    pop = (
        parse_population(t.get("population"), names, spec.plant_modes)
        if t.has("population")
        else spec.population
    )
    dset = (
        parse_disturbance_set(t.get("disturbance_set"))
        if t.has("disturbance_set")
        else spec.disturbance_set
    )
    t.finish()
    if pop is None:
        raise SpecError("population", "the population file has no [population] table")
    return replace(spec, population=pop, disturbance_set=dset)
