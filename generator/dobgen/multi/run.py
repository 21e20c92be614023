"""A multi-actuator spec to its design document: load, baseline, design, exact checks.

:func:`design_document` is what ``dobgen design`` runs for a spec with ``plant.actuators``:
every input check first (the spec, its data files, the [design] and [targets] tables), then
the loops with the given controllers (a case they do not stabilize is an error naming it),
the DO (``[design] method``: the convex DO of :func:`dobgen.multi.design.design`, or the
H-inf DO of :func:`dobgen.multi.hinf.design_hinf`), the exact checks of
:mod:`dobgen.multi.checks` and the design.json contents of :mod:`dobgen.multi.design_file`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dobgen.multi.checks import command_variance, exact_checks, target_rows
from dobgen.multi.convex import Options
from dobgen.multi.design import Design, baseline, closed_with_do, design
from dobgen.multi.design_file import build, spec_record
from dobgen.multi.hinf import HinfOptions, design_hinf
from dobgen.multi.problem import Problem
from dobgen.multi.spec import (
    data_files,
    design_method,
    design_options,
    hinf_options,
    load,
    read_doc,
    targets,
)

__all__ = ["Outcome", "options_for", "design_document"]

_NOT_RECORDED = ("verbose",)


@dataclass
class Outcome:
    """The problem, the design and its design.json contents."""

    problem: Problem
    design: Design
    doc: dict


def options_for(p: Problem, verbose: bool = False) -> Options:
    """The design options of the spec's [design] table."""
    return Options(**design_options(p), verbose=verbose)


def _effort(p: Problem, loops, do) -> tuple[np.ndarray, np.ndarray]:
    v0 = command_variance(loops[p.nominal], p.rro)
    v1 = np.array([command_variance(closed_with_do(L, do), p.rro) for L in loops])
    return v0, v1


def design_document(spec_path, verbose: bool = False, stage=None) -> Outcome:
    """See the module docstring; ``stage(text)`` is called at the start of each stage."""
    stage = stage or (lambda text: None)
    stage("reading the multi-actuator spec")
    p = load(spec_path)
    opts = options_for(p, verbose)
    tg = targets(p)
    rec = spec_record(spec_path, data_files(read_doc(spec_path)))
    stage(f"lifting the loops of {len(p.cases)} cases with the given controllers")
    loops, base = baseline(p)
    method = design_method(p)
    if method == "hinf":
        hopts = HinfOptions(**hinf_options(p), verbose=verbose)
        stage(f"designing the H-inf DO ({p.n} outputs, loop model {hopts.model_order} states)")
        d = design_hinf(p, hopts, loops, base)
    else:
        stage(f"designing the DO ({p.n} outputs, n_fir {opts.n_fir}, {len(p.cases)} cases)")
        d = design(p, opts, loops, base)
    stage("exact checks on every case")
    stable = all(f.stable for f in d.figures)
    effort = _effort(p, loops, d.do) if opts.effort_factor and stable else None
    checks = exact_checks(p, d.base, d.figures, opts.ms_margin_db, effort, opts.effort_factor)
    options = {k: v for k, v in dataclasses.asdict(opts).items() if k not in _NOT_RECORDED}
    options["method"] = method
    if method == "hinf":
        h = dataclasses.asdict(hopts)
        options["hinf"] = {k: v for k, v in h.items() if k not in _NOT_RECORDED}
        options["hinf"]["peaks"] = [list(pk) for pk in hopts.peaks]
    doc = build(p, d, checks, target_rows(tg, d.base, d.figures), rec, options)
    return Outcome(p, d, doc)
