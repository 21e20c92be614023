"""Design specification: TOML in, validated immutable :class:`~dobgen.spec.schema.Spec` out.

Every error names the key path (``plant.sections[2].zeta``) and what was expected.  Unknown
keys are rejected.  Frequencies carry their unit in the key name: ``*_hz`` or ``*_rad_s``;
giving both, or neither, is an error.
"""

from __future__ import annotations

import dataclasses
import hashlib
import tomllib
from pathlib import Path

from dobgen.errors import SpecError
from dobgen.spec.checks import (
    check_name,
    check_proper,
    check_sampling,
    check_sizes,
    check_tables,
    check_variations,
    sampling_notes,
)
from dobgen.spec.population import (
    parse_disturbance_set,
    parse_population,
    parse_population_tables,
    resolve_population_frd,
)
from dobgen.spec.reader import MAX_DATA_BYTES, MAX_SPEC_BYTES, Table, read_regular
from dobgen.spec.schema import (
    CODEGEN_FORMATS,
    CODEGEN_REALIZATIONS,
    FS_MAX_HZ,
    FS_MIN_HZ,
    CodegenSpec,
    ConvexSpec,
    DisturbanceSetSpec,
    DisturbanceSpec,
    OuterLoopSpec,
    PeakSpec,
    PlantVariant,
    PolePair,
    PopulationSpec,
    RealPole,
    RejectionSpec,
    Section,
    Spec,
    WeightSpec,
)
from dobgen.spec.sections import parse_plant
from dobgen.spec.tables import (
    parse_baselines,
    parse_can,
    parse_codegen_table,
    parse_convex,
    parse_disturbance,
    parse_implementation,
    parse_outer_loop,
    parse_synthesis,
    parse_weight,
)

__all__ = ["parse_spec", "load_spec", "resolve_frd"]
# Names other modules still import from here; their home is dobgen.spec (the package) or the
# module named in the import above.
__all__ += [
    "CODEGEN_FORMATS",
    "CODEGEN_REALIZATIONS",
    "CodegenSpec",
    "ConvexSpec",
    "DisturbanceSetSpec",
    "DisturbanceSpec",
    "OuterLoopSpec",
    "PeakSpec",
    "PlantVariant",
    "PolePair",
    "PopulationSpec",
    "RealPole",
    "RejectionSpec",
    "Section",
    "Spec",
    "WeightSpec",
    "check_name",
    "sampling_notes",
    "parse_codegen_table",
    "parse_population_tables",
    "_resolve_population_frd",
]
_resolve_population_frd = resolve_population_frd


def parse_spec(data: dict, sha256: str = "") -> Spec:
    """Validate a parsed TOML document and return a :class:`~dobgen.spec.schema.Spec`.

    Parameters
    ----------
    data : dict
        The TOML document (``tomllib.loads``).
    sha256 : str, optional
        Hash of the file it came from (kept in the spec, reported in design.json).

    Raises
    ------
    dobgen.errors.SpecError
        Naming the key path of every problem found in the tables (``errors``; ``path`` and
        ``message`` are the first); checks across tables run once every table is valid.
    """
    t = Table(data, "")
    found: list[SpecError] = []

    def attempt(parse, *args):
        try:
            return parse(*args)
        except SpecError as e:  # keep going: every table is checked in this one pass
            found.append(e)
            return None

    name = attempt(lambda: check_name(t.string("name")))
    desc = attempt(t.string, "description", "")
    fs = attempt(lambda: t.number("sample_rate_hz", positive=True, lo=FS_MIN_HZ, hi=FS_MAX_HZ))
    plant = attempt(lambda: parse_plant(t.get("plant")))
    order = plant.nominal_order if plant is not None else None
    outer = attempt(lambda: parse_outer_loop(t.get("outer_loop"), order))
    weight = attempt(lambda: parse_weight(t.get("weight")))
    synth = attempt(lambda: parse_synthesis(t.get("synthesis", {})))
    impl = attempt(lambda: parse_implementation(t.get("implementation", {})))
    dist = attempt(lambda: parse_disturbance(t.get("disturbance", {})))
    base = attempt(lambda: parse_baselines(t.get("baselines", {})))
    can = attempt(lambda: parse_can(t.get("can", {})))
    notes = attempt(t.string, "notes", "")
    names = tuple(x.name for x in plant.sections) if plant is not None else None
    modes = plant.plant_modes if plant is not None else None
    pop = attempt(
        lambda: parse_population(t.get("population"), names, modes) if t.has("population") else None
    )
    dset = attempt(
        lambda: (
            parse_disturbance_set(t.get("disturbance_set")) if t.has("disturbance_set") else None
        )
    )
    cvx = attempt(lambda: parse_convex(t.get("convex", {})))
    cgen = attempt(lambda: parse_codegen_table(t.get("codegen", {})))
    attempt(t.finish)
    if found:
        raise SpecError.joined(found)
    sp = Spec(
        name, desc, fs, plant.sections, plant.nominal, plant.plant_ss, plant.nominal_ss,
        outer, weight, synth, plant.input_full_scale, impl, dist, base, can, notes, sha256,
        population=pop, disturbance_set=dset, convex=cvx, plant_frd=plant.plant_frd,
        units=plant.units, codegen=cgen, plant_modes=plant.plant_modes,
    )  # fmt: skip
    check_tables(sp)
    check_proper(sp)
    check_sizes(sp)
    check_sampling(sp)
    check_variations(sp)  # section variations that would do nothing
    return sp


def resolve_frd(spec: Spec, base: Path) -> Spec:
    """Resolve plant.frd against the spec's directory and fold the data file into the hashes."""
    if spec.plant_frd is None:
        return spec
    f = (base / spec.plant_frd.path).resolve()
    h = hashlib.sha256(read_regular(f, "plant.frd", MAX_DATA_BYTES)).hexdigest()
    frd = dataclasses.replace(spec.plant_frd, path=str(f), sha256=h)
    digest = hashlib.sha256((spec.sha256 + h).encode()).hexdigest()
    return dataclasses.replace(spec, plant_frd=frd, sha256=digest)


def load_spec(path: str | Path) -> Spec:
    """Read and validate a TOML design spec.

    Parameters
    ----------
    path : str or pathlib.Path
        The spec file; measured-data files it names are resolved against its folder.

    Returns
    -------
    dobgen.spec.schema.Spec
    """
    path = Path(path)
    raw = read_regular(path, "<file>", MAX_SPEC_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SpecError("<file>", f"{path} is not a UTF-8 text file (TOML is UTF-8): {e}") from None
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise SpecError("<file>", f"{path} is nested too deeply to be a dobgen spec") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError("<file>", f"{path} is not valid TOML: {e}") from None
    spec = parse_spec(data, hashlib.sha256(raw).hexdigest())
    return resolve_population_frd(resolve_frd(spec, path.parent), path.parent)
