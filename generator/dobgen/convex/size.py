"""The size of the convex DO problem, checked before any work.

The solve's cost grows with the number of coefficients of the Youla parameter's columns in
the constraint matrix: every basis function enters every frequency-domain bound on every
grid point, and every population member adds its Ms condition on every
``VARIANT_STRIDE``-th grid point.  :func:`check_size` estimates that count from the spec
alone (the population is counted, not built) and refuses a problem above ``MAX_COEFFICIENTS``
with a spec error naming the sizes and the limit, before the outer loop's members are built or
any convex solve starts.  The limit is 10 x the largest example (hdd_population: 20 basis
functions, a 1200-point grid and 48 members, 4.1e5 coefficients, about a minute of solves).
"""

from __future__ import annotations

from dobgen.convex.solve import VARIANT_STRIDE
from dobgen.errors import SpecError
from dobgen.plant.population import member_count
from dobgen.spec.schema import Spec

__all__ = ["MAX_COEFFICIENTS", "VARIANT_STRIDE", "check_size", "problem_size"]

MAX_COEFFICIENTS = 4_000_000


def problem_size(spec: Spec) -> tuple[int, int, int, int]:
    """(basis functions, grid points, population members besides the nominal, coefficients)."""
    cs = spec.convex
    n = int(cs.n_params)
    grid = int(cs.grid_points)
    variants = member_count(spec) - 1 if spec.population is not None else 0
    rows = grid * (1 + variants / VARIANT_STRIDE)
    return n, grid, variants, int(n * rows)


def check_size(spec: Spec) -> None:
    """Refuse a convex problem above ``MAX_COEFFICIENTS`` (a :class:`SpecError`, exit 8).

    Raises
    ------
    SpecError
        The estimated problem size is above the limit; the message names the basis size,
        the grid, the member count and the limit.
    """
    n, grid, variants, coef = problem_size(spec)
    if coef > MAX_COEFFICIENTS:
        raise SpecError(
            "convex",
            f"the convex problem size is {coef:.3g} constraint coefficients "
            f"(n_params {n} x grid_points {grid} x (1 + {variants} population members / "
            f"{VARIANT_STRIDE})), above the limit of {MAX_COEFFICIENTS:.3g}: reduce "
            "convex.n_params, convex.grid_points or the population's samples",
        )
