"""Coefficients that the design does not determine to the precision of the number format.

The same spec designed on two machines (another BLAS kernel, another thread count) gives a DO
whose transfer function agrees to about 1e-11 relative; its realization, and the poles and
zeros of a lightly damped or nearly cancelling pair, agree less well. A generated coefficient
is an integer (q31, q15) or a float32 rounded from such a value: when the value another
machine computes lies on the other side of a rounding decision, the C differs in that
coefficient. Such coefficients are found here and named, instead of differing silently.

Method: the part's realization is perturbed (every entry of A, B and C by a relative
``PROBE_REL``, random signs, two fixed seeds), the same structure is built from it in the
same layout (the same section order for a cascade) and scaled exactly like the part that
runs; a coefficient's *movement* is the largest change of its scaled value, in LSB (fixed
formats) or in float32 ulps, scaled linearly to a perturbation of ``PERTURB_REL`` (measured
between two BLAS kernels: transfer function 1.5e-11, realization entries up to 1.6e-9) and
times ``SAFETY``. It is a model of the spread, not a bound: scripts/repro_check.py reports
every coefficient that differs between two machines and whether it was named.
The probe is small so that roundoff-level structure (a pole at z = 0, which
:func:`~dobgen.canonical.canonical_roots` makes exact below 1e-10) stays what it is.

A coefficient is named when its movement reaches the nearest rounding decision: the nearest
half-integer (round to nearest) or the nearest integer (the floor/ceil choice of the
rounding optimizer), so another machine may pick a different integer; for a fixed format,
the optimizer's rounding of every row from the first such row on is named too (its choices
are joint). A row whose shift (its integer bits, set by the row's l1 norm) could change is
named as a whole; a layout that changes under the perturbation (another section order,
another number of terms) is named as the structure not being determined.
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.program import Program
from dobgen.codegen.structures import STRUCTURES, StructureUnavailable
from dobgen.lti import StateSpace

__all__ = ["PERTURB_REL", "PROBE_REL", "SAFETY", "SEEDS", "perturbed", "undetermined"]

PERTURB_REL = 1e-10  # 7x the spread of the DO between BLAS kernels (measured: <= 1.5e-11)
PROBE_REL = 1e-12  # the perturbation applied (movements are linear in it: scaled up from here)
SAFETY = 4.0
SEEDS = (1, 2)


def perturbed(g: StateSpace, seed: int, rel: float = PROBE_REL) -> StateSpace:
    """``g`` with every entry of A, B and C moved by ``rel`` (relative, random sign)."""
    rng = np.random.default_rng(seed)

    def move(m):
        return m * (1 + rel * rng.choice([-1.0, 1.0], m.shape))

    return StateSpace(move(g.A), move(g.B), move(g.C), g.D.copy(), g.dt)


def _same_layout(structure: str, g: StateSpace, fs: float, like: Program) -> Program | None:
    """The part rebuilt from ``g`` in the layout of ``like`` (None: another layout)."""
    try:
        if structure == "sos" and like.origin:
            sos = STRUCTURES["sos"].sections(g)
            if len(sos) != len(like.origin):
                return None
            p = STRUCTURES["sos"].in_order(sos, like.origin, fs)
        else:
            p = STRUCTURES[structure].build(g, fs)
    except (StructureUnavailable, np.linalg.LinAlgError, ValueError):
        return None
    if len(p.rows) != len(like.rows) or any(
        tuple(s for s, _ in a.terms) != tuple(s for s, _ in b.terms)
        for a, b in zip(p.rows, like.rows)
    ):
        return None
    return p


def _grid(c: np.ndarray, frac: int | None, shift: int) -> np.ndarray:
    """Values in units of the rounding grid: LSB of Q(frac - shift), or float32 ulps."""
    if frac is not None:
        return c * 2.0 ** (frac - shift)
    e = np.floor(np.log2(np.maximum(np.abs(c), 1e-38)))
    return c / 2.0 ** (e - 23)


def undetermined(structure: str, part, g: StateSpace, fs: float, frac: int | None) -> list[str]:
    """The coefficients of ``part`` (a prepared PartRun) that another machine may round
    differently, each as one line naming the row, the term, its value and its movement.

    Parameters
    ----------
    structure : str
        The structure the part was built with.
    part : PartRun
        The part as it runs (its scaled program and, for fixed formats, its shifts).
    g : StateSpace
        The realization the part was built from.
    fs : float
        Sample rate (Hz).
    frac : int or None
        Fractional bits of the fixed format (None: float32).
    """
    sc = part.scaled
    fixed = frac is not None
    base = sc.prog if fixed else part.phys  # float32 runs the physical coefficients
    moves = []
    for seed in SEEDS:
        p = _same_layout(structure, perturbed(g, seed), fs, part.phys)
        if p is None:
            return [f"{part.label}: the {structure} layout itself (section order, terms)"]
        n = p.n
        moves.append(
            [
                [c * sc.scale[src] / sc.scale[n + 1 + k] if fixed else c for src, c in r.terms]
                for k, r in enumerate(p.rows)
            ]
        )
    out = []
    for k, r in enumerate(base.rows):
        c0 = np.array([c for _, c in r.terms])
        shift = part.q.shift[k] if part.q is not None else 0
        v0 = _grid(c0, frac, shift)
        mv = np.zeros(c0.size)
        for m in moves:
            mv = np.maximum(mv, np.abs(_grid(np.array(m[k]), frac, shift) - v0))
        mv *= SAFETY * PERTURB_REL / PROBE_REL
        if fixed:
            l1 = float(np.sum(np.abs(c0)))
            d = max(abs(float(np.sum(np.abs(np.array(m[k])))) - l1) for m in moves)
            d *= SAFETY * PERTURB_REL / PROBE_REL
            if l1 > d and np.ceil(np.log2(l1 - d) - 1e-12) != np.ceil(np.log2(l1 + d) - 1e-12):
                out.append(f"{part.label} row {k} ({r.label}): its shift (l1 norm {l1:.9g})")
                continue
        half = np.abs(v0 - np.floor(v0) - 0.5)
        whole = np.abs(v0 - np.round(v0))
        for j in np.flatnonzero((half <= mv) | (whole <= mv)):
            unit = "LSB" if fixed else "ulp"
            out.append(
                f"{part.label} row {k} ({r.label}) term {j}: {v0[j]:.4f} {unit}, moves by "
                f"{mv[j]:.2g} {unit}"
            )
    return out + _optimizer_rows(part, base, out) if fixed else out


def _optimizer_rows(part, base: Program, named: list[str]) -> list[str]:
    """The rows whose rounding the optimizer chooses after (or jointly with) the first row
    with a named coefficient: its floor/ceil choices minimize one error over the whole part,
    so a coefficient of row k that rounds differently can change the choices of every row
    from k on."""
    rows = [int(line.split(" row ")[1].split()[0]) for line in named if " row " in line]
    if not rows:
        return []
    return [
        f"{part.label} row {k} ({r.label}): rounding chosen jointly with an undetermined one"
        for k, r in enumerate(base.rows)
        if k >= min(rows)
    ]
