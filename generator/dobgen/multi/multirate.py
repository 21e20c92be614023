"""The loop that runs, lifted exactly to one LTI system at the PES period.

Within one PES period ``ts`` (sample k):

1. the PES is sampled: ``e = -y(k ts) + rro[k]``;
2. each outer controller steps once on e, its output is held for the period; the DO's
   injection (input ``inj``) is added: ``v = Cd e + inj``;
3. each multirate filter steps ``m`` times on the held ``v``; every filter output is held
   for ``ts / m`` into the continuous plant;
4. the disturbance filters run at the fine period ``h = ts / n_fine`` driven by independent
   uniform white sequences (held over h), the plant is discretized by ZOH at h (exact for
   inputs that are constant over every fine step).

Tracking every state through the ``n_fine`` fine steps of a period gives the exact model
``z[k+1] = A z[k] + B xi[k]`` with ``xi = [w (n_fine x n_noise samples), rro, inj (n)]``:
the noise is lifted to the fine sub-steps (no approximation of its covariance).
Outputs: the PES, the head position error and every actuator displacement at each fine
instant, the held commands v and the filter outputs u.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from dobgen.lti import StateSpace, c2d
from dobgen.multi.problem import Case, Problem

__all__ = ["Lifted", "fine_plant", "lift_loop", "lift_plant", "stack"]


@dataclass(frozen=True)
class Lifted:
    """A lifted system with named input and output ranges and the noise variances."""

    sys: StateSpace
    inputs: dict
    outputs: dict
    noise_var: np.ndarray

    def block(self, out: str, inp: str) -> StateSpace:
        """The sub-system from input range ``inp`` to output range ``out``."""
        i, o = self.inputs[inp], self.outputs[out]
        g = self.sys
        return StateSpace(g.A, g.B[:, i], g.C[o], g.D[o][:, i], g.dt)


def stack(systems, dt: float = 0.0) -> StateSpace:
    """Block-diagonal (parallel, separate inputs and outputs) connection of SISO systems."""
    A = sla.block_diag(*[g.A for g in systems]) if systems else np.zeros((0, 0))
    B = sla.block_diag(*[g.B for g in systems])
    C = sla.block_diag(*[g.C for g in systems])
    D = sla.block_diag(*[g.D for g in systems])
    return StateSpace(A, B, C, D, dt or systems[0].dt)


@dataclass(frozen=True)
class FinePlant:
    """Plant and disturbance filters at the fine period: X+ = F X + Gu (u) + Gw w,
    head position y = H X + Jw w, actuator displacements ya = Ha X."""

    F: np.ndarray
    Gu: np.ndarray
    Gw: np.ndarray
    H: np.ndarray
    Jw: np.ndarray
    Ha: np.ndarray
    n_plant: int


def fine_plant(p: Problem, case: Case, with_noise: bool = True) -> FinePlant:
    """ZOH discretization at ``ts / n_fine`` of the plant (and of the noise filters)."""
    fs = p.n_fine / p.ts
    pl = [c2d(g, fs) for g in p.plants(case)]
    P = stack(pl)
    noises = p.noises if with_noise else ()
    nf = [c2d(s.filt, fs) for s in noises]
    npl, nn = P.n, sum(g.n for g in nf)
    ns = len(nf)
    F = sla.block_diag(P.A, *[g.A for g in nf]) if nf else P.A.copy()
    Gu = np.vstack([P.B, np.zeros((nn, p.n))])
    Gw, H = np.zeros((npl + nn, ns)), np.zeros((1, npl + nn))
    Jw = np.zeros((1, ns))
    H[0, :npl] = P.C.sum(axis=0)
    names = p.names
    off = npl
    for j, (s, g) in enumerate(zip(noises, nf)):
        sl = slice(off, off + g.n)
        Gw[sl, j] = g.B[:, 0]
        if s.entry == "output":
            H[0, sl] += g.C[0]
            Jw[0, j] += g.D[0, 0]
        else:
            a = names.index(s.entry)
            F[:npl, sl] += np.outer(P.B[:, a], g.C[0])
            Gw[:npl, j] += P.B[:, a] * g.D[0, 0]
        off += g.n
    Ha = np.hstack([P.C, np.zeros((p.n, nn))])
    return FinePlant(F, Gu, Gw, H, Jw, Ha, npl)


def _period(fp: FinePlant, p: Problem, z0: np.ndarray, xi_w, u_of, record) -> np.ndarray:
    """Advance the fine state over one period.  ``z0``: the fine state as a matrix over the
    lifted basis; ``xi_w(j)``: the noise of fine step j as a matrix; ``u_of(i)``: the held
    filter output of sub-period i; ``record(j, X, w)`` stores outputs.  Returns X[k+1]."""
    X = z0
    per = p.n_fine // p.m
    for i in range(p.m):
        u = u_of(i)
        for l in range(per):
            j = i * per + l
            w = xi_w(j)
            record(j, X, w)
            X = fp.F @ X + fp.Gu @ u + fp.Gw @ w
    return X


def lift_loop(p: Problem, case: Case) -> Lifted:
    """The closed loop of ``case`` with the outer controllers and the multirate filters.

    Parameters
    ----------
    p : Problem
    case : Case

    Returns
    -------
    Lifted
        One LTI system at ts (see the module docstring for its inputs and outputs).
    """
    fp = fine_plant(p, case)
    Cd = stack(list(p.controllers))
    Fm = stack(list(p.filters))
    n, nf, ns = p.n, p.n_fine, len(p.noises)
    nX, nc, nm = fp.F.shape[0], Cd.n, Fm.n
    nz, nw = nX + nc + nm, nf * ns
    nxi = nw + 1 + n
    ncol = nz + nxi
    E = np.eye(ncol)
    X0, xc, xf = E[:nX], E[nX : nX + nc], E[nX + nc : nz]
    W = [E[nz + j * ns : nz + (j + 1) * ns] for j in range(nf)]
    rro, inj = E[nz + nw : nz + nw + 1], E[nz + nw + 1 :]
    e = -(fp.H @ X0 + fp.Jw @ W[0]) + rro
    ones = np.ones((n, 1))
    v = Cd.C @ xc + Cd.D @ (ones @ e) + inj
    xc1 = Cd.A @ xc + Cd.B @ (ones @ e)
    us, xfs = [], [xf]
    for _ in range(p.m):
        us.append(Fm.C @ xfs[-1] + Fm.D @ v)
        xfs.append(Fm.A @ xfs[-1] + Fm.B @ v)
    e_f, ya_f = [None] * nf, [None] * nf

    def record(j, X, w):
        e_f[j] = -(fp.H @ X + fp.Jw @ w) + rro
        ya_f[j] = fp.Ha @ X

    X1 = _period(fp, p, X0, lambda j: W[j], lambda i: us[i], record)
    rows = [
        e,
        np.vstack(e_f),
        np.vstack([np.vstack([y[a] for y in ya_f]) for a in range(n)]),
        v,
        np.vstack(us),
    ]
    M = np.vstack([X1, xc1, xfs[-1]])
    Cout = np.vstack(rows)
    sys = StateSpace(M[:, :nz], M[:, nz:], Cout[:, :nz], Cout[:, nz:], p.ts)
    names = ["pes", "e_fine", "y_act", "v", "u"]
    sizes = [1, nf, n * nf, n, n * p.m]
    outputs, o = {}, 0
    for nm_, sz in zip(names, sizes):
        outputs[nm_] = slice(o, o + sz)
        o += sz
    for a, nme in enumerate(p.names):
        outputs[f"y_{nme}"] = slice(1 + nf + a * nf, 1 + nf + (a + 1) * nf)
    inputs = {"w": slice(0, nw), "rro": slice(nw, nw + 1), "inj": slice(nw + 1, nxi)}
    var = np.tile([s.variance for s in p.noises], nf)
    return Lifted(sys, inputs, outputs, var)


def lift_plant(p: Problem, case: Case) -> StateSpace:
    """The plant model the PES rate sees: multirate filters, hold and plant, from the held
    commands v (n) to the sampled head position y(k ts) (no disturbances).

    Parameters
    ----------
    p : Problem
    case : Case

    Returns
    -------
    StateSpace
        At ts, n inputs, one output.
    """
    fp = fine_plant(p, case, with_noise=False)
    Fm = stack(list(p.filters))
    nX, nm, n = fp.F.shape[0], Fm.n, p.n
    E = np.eye(nX + nm + n)
    X0, xf, v = E[:nX], E[nX : nX + nm], E[nX + nm :]
    us, xfs = [], [xf]
    for _ in range(p.m):
        us.append(Fm.C @ xfs[-1] + Fm.D @ v)
        xfs.append(Fm.A @ xfs[-1] + Fm.B @ v)
    zero = np.zeros((0, nX + nm + n))
    X1 = _period(fp, p, X0, lambda j: zero, lambda i: us[i], lambda j, X, w: None)
    y = fp.H @ X0
    M = np.vstack([X1, xfs[-1]])
    nz = nX + nm
    return StateSpace(M[:, :nz], M[:, nz:], y[:, :nz], y[:, nz:], p.ts)
