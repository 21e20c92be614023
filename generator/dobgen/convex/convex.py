"""Convex DO synthesis in the loop that runs: the best LTI add-on DO for hard constraints.

Every closed-loop map of the loop that runs is affine in the Youla parameter Q of
:mod:`dobgen.convex.youla`, so the DO problem is convex.  The stages, one module each:

* :mod:`dobgen.convex.maps`: the affine maps on a frequency grid and as exact H2 norms;
* :mod:`dobgen.convex.problem`: bounds, the loop without the DO, objectives, problem data;
* :mod:`dobgen.convex.solve`: cvxpy with grid refinement, the diagnosis of infeasibility;
* :mod:`dobgen.convex.realize`: the realized DO's figures, order reduction, certificate;
* :mod:`dobgen.convex.synthesis`: solve, realize, reduce and certify (``synthesize_convex``);
* :mod:`dobgen.convex.method`: the DO method ``convex``, the limit of performance of any DO.

This module gathers their public names.
"""

from __future__ import annotations

from dobgen.convex.maps import (
    DisturbanceSetMap,
    FreqMap,
    H2Map,
    db,
    disturbance_set_map,
    freq_map,
    frequency_grid,
    h2_map,
    impulse,
    nrpe_map,
)
from dobgen.convex.method import (
    ConvexCertificate,
    ConvexMethod,
    convex_baseline,
    limit_of_performance,
    shipped_noise,
)
from dobgen.convex.problem import (
    CHECK_TOL_DB,
    OBJECTIVES,
    Baseline,
    Bounds,
    DisturbanceSetObjective,
    PesObjective,
    Problem,
    bounds_from_spec,
    build_problem,
    make_basis,
    spec_disturbance_set,
    spec_variants,
    uncertainty_weight,
)
from dobgen.convex.realize import (
    REDUCE_MS_DB,
    REDUCE_PES,
    certificate_checks,
    certify_do,
    do_figures,
    reduce_order,
)
from dobgen.convex.solve import Solution, diagnose_infeasible, solve
from dobgen.convex.synthesis import ConvexResult, bounds_dict, synthesize_convex

__all__ = [
    "CHECK_TOL_DB",
    "OBJECTIVES",
    "REDUCE_MS_DB",
    "REDUCE_PES",
    "Baseline",
    "Bounds",
    "ConvexCertificate",
    "ConvexMethod",
    "ConvexResult",
    "DisturbanceSetMap",
    "DisturbanceSetObjective",
    "FreqMap",
    "H2Map",
    "PesObjective",
    "Problem",
    "Solution",
    "bounds_dict",
    "bounds_from_spec",
    "build_problem",
    "certificate_checks",
    "certify_do",
    "convex_baseline",
    "db",
    "diagnose_infeasible",
    "disturbance_set_map",
    "do_figures",
    "freq_map",
    "frequency_grid",
    "h2_map",
    "impulse",
    "limit_of_performance",
    "make_basis",
    "nrpe_map",
    "reduce_order",
    "shipped_noise",
    "solve",
    "spec_disturbance_set",
    "spec_variants",
    "synthesize_convex",
    "uncertainty_weight",
]
