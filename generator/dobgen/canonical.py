"""Canonical forms: the same numbers whatever the BLAS kernel, thread count or LAPACK path.

A balanced or Schur realization is unique only up to the sign of each state, an eigenvalue
list only up to its order, and a scaling factor computed from gramians only to its roundoff.
These helpers fix each choice by a rule on the result itself, so that two machines whose
roundoff differs produce the same realization, the same list and the same factor:

- :func:`canonical_signs`: every state's sign chosen so that its input coupling (else its
  output coupling) is positive;
- :func:`sorted_poles`: eigenvalues ordered by real part, then imaginary part, with ties at
  roundoff level resolved by the rounded value;
- :func:`pow2`: a scaling factor replaced by the nearest power of two (exact arithmetic,
  unmoved by roundoff unless within 1e-12 of a half-power);
- :func:`round_up` / :func:`near_boundary`: a bound quantized upward to a decimal grid, and
  whether a value is close enough to a grid boundary that another machine may round it the
  other way (then it is named in the report, not silently different);
- :func:`canonical_roots` / :func:`rounded`: roots without roundoff-level parts, and ranking
  keys on which near-ties are ties (structure choices must not flip on the last digit).
"""

from __future__ import annotations

import numpy as np

from dobgen.lti import StateSpace

__all__ = [
    "canonical_signs",
    "canonical_roots",
    "sorted_poles",
    "pow2",
    "round_up",
    "near_boundary",
    "rounded",
    "SIG_DIGITS",
]

SIG_DIGITS = 4  # significant digits of a quantized bound


def canonical_signs(g: StateSpace) -> StateSpace:
    """The same realization with each state's sign fixed: the entry of largest magnitude in
    the state's row of B (or, for a state no input reaches, its column of C) is positive.

    Parameters
    ----------
    g : StateSpace
        Any realization (a balanced one is unique up to exactly these signs when its Hankel
        singular values are distinct).

    Returns
    -------
    StateSpace
        ``T^-1 A T, T^-1 B, C T, D`` with T = diag(+-1): the same transfer function, exactly.
    """
    if g.n == 0:
        return g
    s = np.ones(g.n)
    for i in range(g.n):
        row = g.B[i] if np.any(g.B[i]) else g.C[:, i]
        if row.size and np.any(row):
            k = int(np.argmax(np.abs(row)))
            s[i] = 1.0 if row[k] >= 0 else -1.0
    return StateSpace(g.A * s[:, None] * s[None, :], g.B * s[:, None], g.C * s[None, :], g.D, g.dt)


def sorted_poles(p) -> np.ndarray:
    """Eigenvalues in a canonical order: by real part, then imaginary part (rounded to 12
    significant digits of the largest magnitude for the comparison, so that values that
    differ only by roundoff keep one order)."""
    p = np.asarray(p, dtype=complex).ravel()
    if not p.size:
        return p
    scale = float(np.max(np.abs(p))) or 1.0
    q = 10.0 ** (np.floor(np.log10(scale)) - 11)
    key_re = np.round(p.real / q)
    key_im = np.round(p.imag / q)
    return p[np.lexsort((key_im, key_re))]


def canonical_roots(r, rel: float = 1e-10) -> np.ndarray:
    """Roots (poles or zeros) with their roundoff-level parts removed, in canonical order.

    A root whose magnitude is below ``rel`` times the largest (or 1) becomes exactly 0 (a pole
    at z = 0 computed as +-1e-17 otherwise decides between a 0 Hz and a Nyquist section), and an
    imaginary part below ``rel`` times the root's magnitude becomes exactly 0."""
    r = np.asarray(r, dtype=complex).ravel().copy()
    if not r.size:
        return r
    scale = max(1.0, float(np.max(np.abs(r))))
    r[np.abs(r) < rel * scale] = 0.0
    small = np.abs(r.imag) < rel * np.maximum(np.abs(r), 1e-300)
    r[small] = r[small].real
    return sorted_poles(r)


def rounded(v: float, digits: int = 9) -> float:
    """``v`` to ``digits`` significant digits: a ranking key on which values that differ only by
    roundoff tie (a stable sort then keeps their given order)."""
    return float(f"{v:.{digits}g}") if np.isfinite(v) else float(v)


def pow2(v: float) -> float:
    """The power of two nearest to ``v`` (1 for zero, negative or non-finite ``v``)."""
    if not np.isfinite(v) or v <= 0:
        return 1.0
    return float(2.0 ** np.round(np.log2(v)))


def round_up(v: float, digits: int = SIG_DIGITS) -> float:
    """``v`` rounded up to ``digits`` significant decimal digits.

    A value already on the grid (within 1e-12 relative) is kept: a bound computed as
    1.12 * (1 + 1e-16) stays 1.12.
    """
    if not np.isfinite(v) or v == 0:
        return float(v)
    e = int(np.floor(np.log10(abs(v)))) - digits + 1
    q = 10.0**e
    r = np.ceil(v / q - 1e-12 * abs(v) / q) * q
    return float(f"{r:.{digits + 1}g}")


def near_boundary(v: float, rel_uncertainty: float, digits: int = SIG_DIGITS) -> bool:
    """Whether ``v`` is within ``rel_uncertainty`` (relative) of a boundary of
    :func:`round_up`: a machine whose roundoff moves ``v`` by that much may round it to the
    neighbouring grid point."""
    lo, hi = v * (1 - rel_uncertainty), v * (1 + rel_uncertainty)
    return round_up(lo, digits) != round_up(hi, digits)
