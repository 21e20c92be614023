"""Candidate realizations: each structure compiled in one number format, with its bound and cost.

Both discrete parts (outer loop C and DO) are compiled to row programs by a structure
(dense, modal, sos; structures.py) and scaled and quantized by a number format
(numformat.py).  Each candidate carries the analytic output-error bound (rounding plus
coefficient quantization) and the instruction count per step predicted by a linear model
calibrated against ``dobgen pil``; ``auto`` picks the cheapest candidate within the error
budget (:func:`choose`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.codegen.determined import undetermined
from dobgen.codegen.numformat import PartRun
from dobgen.codegen.program import slot_l1
from dobgen.codegen.settings import DEFAULT_BUDGET_FACTOR
from dobgen.codegen.structures import (
    ORDER_TIE_LSB,
    STRUCTURES,
    TIE_REL,
    StructureUnavailable,
)
from dobgen.codegen.vectors import NVEC
from dobgen.errors import CodegenError
from dobgen.lti import StateSpace

__all__ = [
    "UFS_MARGIN",
    "COEF_GRID_LSB",
    "INSTR_MODEL",
    "Candidate",
    "predict_instructions",
    "build_candidate",
    "choose",
]

UFS_MARGIN = 1e-3
COEF_GRID_LSB = 0.125  # the coefficient-quantization bound is stated in these steps

# predicted instructions per step = a * MACs + b * rounded rows + c * states + d, per format
# and core:
# non-negative least squares on the `dobgen pil` counts (QEMU, exact) of the HDD example's dense,
# modal and sos controllers (bench/bench_cstep.py --calibrate prints the fit)
INSTR_MODEL = {
    ("q31", "m4f"): (3.00, 5.08, 2.91, 0.0),
    ("q31", "m0"): (41.60, 0.0, 5.62, 0.0),
    ("q15", "m4f"): (2.21, 5.73, 4.40, 0.0),
    ("q15", "m0"): (9.15, 5.24, 7.89, 0.0),
    # float32 refitted after the row-box checks replaced the state-sum test (hdd_discrete
    # dense / modal / sos counts of `dobgen pil`, -O2)
    ("float32", "m4f"): (2.33, 9.92, 3.87, 0.0),
    ("float32", "m0"): (192.93, 28.76, 0.0, 0.0),
}


@dataclass(frozen=True, eq=False)
class Candidate:
    """One structure in one format: both parts as they would run, with bound and cost."""

    structure: str
    parts: tuple[PartRun, PartRun] | None  # (C, DO); None when unavailable
    u_full_scale: float
    bound: float  # worst-case |u - u_exact|: LSB (fixed) or physical (float32)
    rounding: float
    coefficient: float
    macs: int
    rows: int
    states: int
    predicted: dict
    why: str = ""
    undetermined: tuple[str, ...] = ()  # coefficients another machine may round differently

    @property
    def available(self) -> bool:
        return self.parts is not None

    def summary(self) -> dict:
        return {
            "structure": self.structure,
            "available": self.available,
            "why": self.why,
            "bound": self.bound,
            "rounding_bound": self.rounding,
            "coefficient_bound": self.coefficient,
            "macs": self.macs,
            "rows": self.rows,
            "states": self.states,
            "predicted_instructions": self.predicted,
            "undetermined_coefficients": list(self.undetermined),
        }


def predict_instructions(fmt: str, macs: int, rows: int, states: int) -> dict:
    out = {}
    for tgt in ("m4f", "m0"):
        a, b, c, d = INSTR_MODEL[(fmt, tgt)]
        out[tgt] = a * macs + b * rows + c * states + d
    return out


def _marginal_modes(g: StateSpace, fs: float) -> str:
    p = g.poles()
    m = p[np.abs(p) >= 1 - 1e-9]
    return ", ".join(
        f"z = {complex(z).real:.6f}{complex(z).imag:+.6f}j "
        f"({abs(np.angle(z)) * fs / 2 / np.pi:.1f} Hz)"
        for z in m[:4]
    )


def build_candidate(
    name: str, fmt, C: StateSpace, DO: StateSpace, fs: float, yfs: float
) -> Candidate:
    """Compile both parts with structure ``name`` in format ``fmt``; bounds and cost."""
    try:
        progs = [STRUCTURES[name].build(g, fs) for g in (C, DO)]
    except StructureUnavailable as e:
        return Candidate(
            name, None, float("nan"), float("inf"), float("inf"), float("inf"), 0, 0, 0, {}, str(e)
        )
    l1s = [slot_l1(p) for p in progs]
    finite = all(l.finite for l in l1s)
    if not finite:
        if fmt.fixed:
            which = [lab for lab, l, g in zip(("outer loop C", "DO"), l1s, (C, DO)) if not l.finite]
            g = C if which[0] == "outer loop C" else DO
            raise CodegenError(
                f"format {fmt.name}: the {which[0]} has a marginal or unstable mode "
                f"({_marginal_modes(g, fs)}): "
                "its states grow without bound for a bounded input, so no fixed-point scaling "
                "exists. "
                "Use --format float32 (it runs marginal parts; its error bound then holds over "
                "the test "
                "horizon only), or move the pole inside the unit circle in the design (a leaky "
                "integrator)"
            )
        l1s = [slot_l1(p, horizon=NVEC) for p in progs]
    ufs = (
        float(l1s[0].value[progs[0].out, 0] + l1s[1].value[progs[1].out, 0])
        * yfs
        * (1 + UFS_MARGIN)
    )
    parts = tuple(fmt.prepare(lab, p, l, yfs, ufs) for lab, p, l in zip(("C", "DO"), progs, l1s))
    if fmt.fixed:
        rc = [fmt.bound_lsb(r) for r in parts]
        wide = fmt.u_full_scale(ufs, UFS_MARGIN, rc)
        if wide > ufs:  # u = u_C - u_DO plus the parts' errors must stay below full scale
            ufs = wide
            parts = tuple(
                fmt.prepare(lab, p, l, yfs, ufs) for lab, p, l in zip(("C", "DO"), progs, l1s)
            )
            rc = [fmt.bound_lsb(r) for r in parts]
        rnd, coef = sum(r for r, _ in rc), sum(c for _, c in rc)
        # the coefficient part moves with the last bits of the exact coefficients (1e-12 of
        # them is 2e-3 LSB of q31): stated rounded up to COEF_GRID_LSB, still a bound
        coef = float(np.ceil(coef / COEF_GRID_LSB - 1e-9) * COEF_GRID_LSB)
        bound = rnd + coef
    else:
        hz = None if finite else NVEC
        bound = sum(fmt.bound_abs(r, yfs, hz) for r in parts)
        rnd, coef = bound, 0.0
    undet = tuple(
        line
        for part, g in zip(parts, (C, DO))
        for line in undetermined(name, part, g, fs, fmt.frac if fmt.fixed else None)
    )
    macs = sum(p.macs for p in progs)
    rows = sum(len(p.rows) for p in progs)
    states = sum(p.n for p in progs)
    return Candidate(
        name,
        parts,
        ufs,
        bound,
        rnd,
        coef,
        macs,
        rows,
        states,
        predict_instructions(fmt.name, macs, rows, states),
        "" if finite else "marginal part: bounds over the test horizon only",
        undet,
    )


def choose(
    cands: list[Candidate],
    requested: str,
    budget: float | None,
    factor: float = DEFAULT_BUDGET_FACTOR,
    source: str = "",
) -> tuple[Candidate, float]:
    by = {c.structure: c for c in cands}
    if requested != "auto":
        c = by[requested]
        if not c.available:
            via = {"cli": "--realization", "spec": "the spec's [codegen] realization"}.get(
                source, "realization"
            )
            raise CodegenError(f"{via} {requested} is not possible for this design: {c.why}")
        return c, budget if budget is not None else float("nan")
    dense = by["dense"]
    if budget is None:
        budget = factor * dense.bound
    ok = [c for c in cands if c.available and c.bound <= budget * (1 + TIE_REL)]
    if not ok:
        raise CodegenError(
            f"no realization meets the error budget {budget:.4g}: "
            + "; ".join(f"{c.structure} {c.bound:.4g}" for c in cands if c.available)
        )
    return _cheapest(ok), budget


def _cheapest(ok: list[Candidate]) -> Candidate:
    """The candidate with the fewest predicted M4F instructions, then the lowest bound, each
    compared with a tolerance (predicted counts within TIE_REL, bounds within one LSB for the
    fixed formats, whose coefficient part moves by up to an LSB when a coefficient crosses a
    rounding boundary on another machine, else TIE_REL), then the canonical structure order
    (dense, modal, sos): roundoff never decides between two structures."""
    rank = {name: i for i, name in enumerate(STRUCTURES)}
    cost = min(c.predicted["m4f"] for c in ok)
    cheap = [c for c in ok if c.predicted["m4f"] <= cost + TIE_REL * abs(cost)]
    low = min(c.bound for c in cheap)
    tol = max(TIE_REL * low, ORDER_TIE_LSB if _fixed(cheap[0]) else 0.0)
    tied = [c for c in cheap if c.bound <= low + tol]
    return min(tied, key=lambda c: rank.get(c.structure, len(rank)))


def _fixed(c: Candidate) -> bool:
    return c.parts is not None and getattr(c.parts[0], "q", None) is not None
