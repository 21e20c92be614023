"""Which nodes of a row program with a marginal mode (an integrator) are still bounded.

A node's value within a step is a fixed combination of the states and the input (the
program's slot maps); its structural dependence on the states (exact zeros of the maps) and
the states' dependence on each other give a graph. The strongly connected components whose
state matrix has a pole on (or outside) the unit circle are marginal, and so is every state that
depends on one. A node that reads no marginal state sees only the stable sub-system on the
other states (closed under the dynamics), so its l1 norm from the input, and its rounding-error
bound, exist: in a second-order-section cascade the sections before the integrator's, in a
modal form every mode but the integrator.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import connected_components

from dobgen.codegen.program import L1, Program, QProgram, l1_matrix

__all__ = ["marginal_states", "bounded_slots", "slot_l1_split", "node_bounds_split"]

MARGINAL_RADIUS = 1.0 - 1e-12


def _state_graph(p: Program) -> tuple[np.ndarray, np.ndarray]:
    L = p.maps()
    n = p.n
    G = (np.abs(L[list(p.next_state), :n]) > 0).astype(int) if n else np.zeros((0, 0), int)
    return L, G


def marginal_states(p: Program) -> np.ndarray:
    """Boolean per state: in a marginal component or depending (transitively) on one."""
    n = p.n
    if n == 0:
        return np.zeros(0, bool)
    L, G = _state_graph(p)
    A = L[list(p.next_state), :n]
    _, lab = connected_components(G, directed=True, connection="strong")
    marg = np.zeros(n, bool)
    for c in np.unique(lab):
        idx = np.flatnonzero(lab == c)
        if np.max(np.abs(np.linalg.eigvals(A[np.ix_(idx, idx)]))) >= MARGINAL_RADIUS:
            marg[idx] = True
    changed = True
    while changed:  # i depends on a marginal j -> i is marginal
        new = marg | (G @ marg.astype(int) > 0)
        changed = bool(np.any(new != marg))
        marg = new
    return marg


def bounded_slots(p: Program) -> np.ndarray:
    """Boolean per slot: the slot reads no marginal state."""
    marg = marginal_states(p)
    L = p.maps()
    return ~np.any(np.abs(L[:, : p.n][:, marg]) > 0, axis=1) if p.n else np.ones(p.nslots, bool)


def _stable_part(p: Program):
    marg = marginal_states(p)
    keep = np.flatnonzero(~marg)
    A, B, Be, _, _, _, Cn, Dn = p.system()
    L = p.maps()
    De = L[:, p.n + 1 :]
    return keep, A[np.ix_(keep, keep)], B[keep], Be[keep], Cn[:, keep], Dn, De


def slot_l1_split(p: Program, horizon: int) -> L1:
    """l1 of every slot from the input: exact (with the tail bound) for the bounded slots, the
    sum over ``horizon`` samples for the others. ``finite`` is False (a marginal part)."""
    A, B, _, _, _, _, Cn, Dn = p.system()
    val = l1_matrix(A, B, Cn, Dn, horizon).value.copy()
    ok = bounded_slots(p)
    if np.any(ok):
        keep, As, Bs, _, Cs, Ds, _ = _stable_part(p)
        exact = l1_matrix(As, Bs, Cs[ok], Ds[ok]).value
        val[ok] = np.maximum(val[ok], exact)
    return L1(val, horizon, False)


def node_bounds_split(q: QProgram) -> np.ndarray:
    """numformat.node_bounds for the bounded slots of a marginal program (inf elsewhere)."""
    p = q.dequantized()
    ok = bounded_slots(p)
    out = np.full(p.nslots, np.inf)
    if not np.any(ok):
        return out
    keep, As, Bs, Bes, Cs, Ds, De = _stable_part(p)
    lin = l1_matrix(As, Bs, Cs[ok], Ds[ok]).value[:, 0]
    err = l1_matrix(As, Bes, Cs[ok], De[ok]).value.sum(axis=1) * 0.5 * 2.0**-q.frac
    out[ok] = lin + err
    return out
