"""``dobgen verify``: a design (a spec designed here, or a design.json) on a plant population.

The evaluation of the loop that runs on every member is :mod:`dobgen.loop.population`; this
module finds the controllers (a design, or the matrices of a design.json checked against the
spec it was made from) and the population (the spec's, a population file, more samples).
"""

from __future__ import annotations

import os
import stat
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np

from dobgen.errors import CodegenError, SpecError
from dobgen.loop.population import (
    Envelope,
    MemberResult,
    PopulationReport,
    evaluate_member,
    s_envelope,
    summarize,
    uncertainty_check,
    verify_population,
)
from dobgen.loop.running import disturbance_shaping
from dobgen.lti import StateSpace, siso
from dobgen.pipeline.design import Design, design
from dobgen.pipeline.design_json import load_design_json, system
from dobgen.plant.build import build_plant
from dobgen.plant.population import members
from dobgen.spec.checks import check_variations
from dobgen.spec.parse import load_spec
from dobgen.spec.population import parse_population_tables, resolve_population_frd
from dobgen.spec.reader import MAX_SPEC_BYTES, read_regular
from dobgen.spec.schema import PopulationSpec, Spec

__all__ = [
    "Envelope",
    "MemberResult",
    "PopulationReport",
    "controllers_from_json",
    "evaluate_member",
    "is_design_json",
    "run_verify",
    "s_envelope",
    "summarize",
    "uncertainty_check",
    "verify_design",
    "verify_json",
    "verify_population",
    "with_population_file",
    "with_samples",
]


def verify_design(
    d, spec: Spec | None = None, limit: int | None = None, simulate: bool = True
) -> PopulationReport:
    """Verify a :class:`dobgen.design.Design` on the population of ``spec`` (default: its own).

    Parameters
    ----------
    d : dobgen.design.Design
    spec : dobgen.spec.parse.Spec, optional
        A spec with a ``[population]`` (default: the design's own spec; without one, the
        nominal member only).
    limit : int, optional
        Verify only the first ``limit`` members.
    simulate : bool
        Also run the time-domain simulations of the disturbance set.

    Returns
    -------
    PopulationReport
    """
    if not isinstance(d, Design):
        raise TypeError(
            f"verify_population: expected a Design (dobgen.design), got {type(d).__name__}"
        )
    spec = spec or d.spec
    s = d.sampled
    lp = s.loop
    return verify_population(
        members(spec, limit), lp.C_d, s.K_d, lp.delay, spec, lp.shaping, simulate
    )


def with_population_file(spec: Spec, path: str | Path) -> Spec:
    """``spec`` with the ``[population]`` / ``[disturbance_set]`` tables of the TOML file
    ``path``."""
    raw = read_regular(path, "<population file>", MAX_SPEC_BYTES)  # a FIFO: refused at once
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise SpecError(
            "<population file>", f"{path} is not a UTF-8 text file (TOML is UTF-8)"
        ) from None
    except RecursionError:
        raise SpecError("<population file>", f"{path} is nested too deeply") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError("<population file>", f"{path} is not valid TOML: {e}") from None
    # measured variants (frd = "drive17.csv") are found next to the population file, like a spec's
    out = resolve_population_frd(parse_population_tables(data, spec), Path(path).resolve().parent)
    check_variations(out)
    return out


def controllers_from_json(
    data: dict, spec: Spec
) -> tuple[StateSpace, StateSpace, int, StateSpace | None]:
    """C_d, C_DO_d, delay and the disturbance shaping of a design.json, after checking that
    ``spec`` describes the plant the design was made for (same sample rate and nominal P)."""
    if abs(float(data["sample_rate_hz"]) - spec.sample_rate_hz) > 1e-9 * spec.sample_rate_hz:
        raise SpecError(
            "sample_rate_hz",
            f"the spec's sample rate {spec.sample_rate_hz:g} Hz is not the design's "
            f"{data['sample_rate_hz']:g} Hz",
        )
    if "P" not in data["systems"]:
        raise CodegenError(
            "design.json: systems.P (the continuous plant the design was made for) is missing"
        )
    if "delay_samples" not in data:  # never guessed: the loop's figures depend on it
        raise CodegenError(
            "design.json: delay_samples (the computation delay of the loop that runs) is missing"
        )
    P_json = system(data, "P")
    P_spec = build_plant(spec).P
    w = 2 * np.pi * np.geomspace(1.0, spec.sample_rate_hz, 200)
    a, b = siso(P_json, w), siso(P_spec, w)
    err = float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300)))
    if err > 1e-6:
        raise SpecError(
            "plant",
            f"the spec's plant is not the plant of this design.json (frequency responses "
            f"differ by up to {100 * err:.3g} %): give the spec the design was made from",
        )
    return (
        system(data, "C_d"),
        system(data, "C_DO_d"),
        int(data["delay_samples"]),
        disturbance_shaping(spec),
    )


def verify_json(
    path: str | Path, spec: Spec, limit: int | None = None, simulate: bool = True
) -> PopulationReport:
    """Verify the controllers of a design.json on the population of ``spec`` (the spec it was
    designed from)."""
    data = load_design_json(path)
    C_d, K_d, delay, sh = controllers_from_json(data, spec)
    return verify_population(members(spec, limit), C_d, K_d, delay, spec, sh, simulate)


def with_samples(spec: Spec, samples: int | None) -> Spec:
    """Override the population's number of random samples (adds an empty population if none)."""
    if samples is None:
        return spec
    pop = spec.population or PopulationSpec()
    if samples and not (pop.loop_gain != (0.0, 0.0) or pop.sections or pop.modes):
        raise SpecError(
            "population", "--samples needs ranges to sample: the spec's [population] has none"
        )
    return replace(spec, population=replace(pop, samples=int(samples)))


def is_design_json(path: str | Path) -> bool:
    """Whether ``path`` names a JSON file (a design.json) rather than a TOML spec.

    Only a regular file is looked into (opened non-blocking): a FIFO, device or directory
    raises :class:`dobgen.errors.SpecError` at once instead of blocking the read.
    """
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as e:
        raise SpecError("TARGET", f"cannot read {p}: {e.strerror}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise SpecError("TARGET", f"{p} is not a regular file (a directory, FIFO or device)")
        if p.suffix.lower() == ".json":
            return True
        return os.read(fd, 64).lstrip().startswith(b"{")
    except OSError as e:
        raise SpecError("TARGET", f"cannot read {p}: {e.strerror}") from None
    finally:
        os.close(fd)


def run_verify(
    target: str,
    spec_path: str | None = None,
    population: str | None = None,
    samples: int | None = None,
    limit: int | None = None,
    simulate: bool = True,
) -> PopulationReport:
    """``dobgen verify``: TARGET is a spec (designed here) or a design.json (with ``spec_path``,
    the spec it was made from, for the plant sections and the population)."""
    as_json = is_design_json(target)
    if as_json:
        if spec_path is None:
            raise SpecError(
                "--spec",
                "a design.json holds the plant matrices but not the plant's sections: "
                "give --spec SPEC.toml, the spec it was designed from (with its [population])",
            )
        sp = load_spec(spec_path)
    else:
        if spec_path is not None:
            raise SpecError(
                "--spec", "--spec is for a design.json target; TARGET is already a spec"
            )
        sp = load_spec(target)
    if population is not None:
        sp = with_population_file(sp, population)
    sp = with_samples(sp, samples)
    if sp.population is None:
        raise SpecError(
            "population", "the spec has no [population] table: add one, or give --population FILE"
        )
    if as_json:
        return verify_json(target, sp, limit, simulate)
    d = design(sp, population_check=False)  # robust search if population.design = "robust"
    return verify_design(d, sp, limit, simulate)
