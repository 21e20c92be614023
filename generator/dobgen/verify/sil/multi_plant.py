"""The plant side of a multirate SIL run, with the IEEJ benchmark's own structure.

The harness simulates what :func:`dobgen.multi.simulate.simulate` simulates, with the
controller replaced by the node on the bus: the continuous plants discretized by ZOH at the
fine period ``h = ts / n_fine``, the 14 uniform noise sources through their ZOH filters at h,
the RRO one value per sector, and per PES period the m command sub-steps each held for
``n_fine / m`` fine steps.  The noise does not depend on the commands, so its contribution
over every hold is computed before the run (:func:`plant_tables`, on the host, in bulk);
during the run one hold is ``x <- A_h x + G_h u_i + d_j`` (:class:`BusPlant`).  After the run
the fine-instant position error is formed from the commands that were applied
(:func:`fine_error`), as the benchmark evaluates it: 3 sigma over the record without its
first 1/11 (0.1 s of the benchmark's 1.1 s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.lti import c2d
from dobgen.multi.multirate import stack
from dobgen.multi.problem import Case, Problem
from dobgen.multi.simulate import noise_signals

__all__ = ["PlantTables", "plant_tables", "BusPlant", "fine_error", "three_sigma", "DROP_FRACTION"]

#: the part of a record dropped before the 3 sigma (the benchmark: 0.1 s of 1.1 s)
DROP_FRACTION = 1.0 / 11.0


@dataclass(frozen=True)
class PlantTables:
    """Per-hold maps and the precomputed noise of one run of ``steps`` PES samples.

    ``A_h``, ``G_h``: state and held-command maps over one hold; ``d_hold[:, j]``: the noise's
    contribution over hold j; ``c_y``, ``d_pes[k]``, ``rro[k]``: the PES at sample k is
    ``-(c_y x + d_pes[k]) + rro[k]``; ``Cx``, ``Cu``, ``T``, ``din_seg``, ``d_out``: the
    fine-instant displacements within every hold (for :func:`fine_error`)."""

    A_h: np.ndarray
    G_h: np.ndarray
    d_hold: np.ndarray
    c_y: np.ndarray
    d_pes: np.ndarray
    rro: np.ndarray
    Cx: np.ndarray
    Cu: np.ndarray
    T: np.ndarray
    din_seg: np.ndarray
    d_out: np.ndarray
    n: int
    m: int
    n_fine: int
    steps: int

    def runtime(self) -> dict:
        """The arrays the run needs (the rest is for :func:`fine_error`)."""
        return {
            "A_h": self.A_h,
            "G_h": self.G_h,
            "d_hold": self.d_hold,
            "c_y": self.c_y,
            "d_pes": self.d_pes,
            "rro": self.rro,
            "m": np.array(self.m),
        }


def _hold_maps(Ap, Bp, Cp, per):
    """Maps over one hold of ``per`` fine steps (see :func:`dobgen.multi.simulate.simulate`)."""
    n_p, n = Bp.shape
    powers = [np.eye(n_p)]
    for _ in range(per):
        powers.append(Ap @ powers[-1])
    G = sum(powers[i] @ Bp for i in range(per))
    Dseg = np.hstack([powers[per - 1 - j] @ Bp for j in range(per)])
    Cx = np.vstack([Cp @ powers[j] for j in range(per)])
    Cu = np.vstack(
        [Cp @ sum((powers[i] @ Bp for i in range(j)), np.zeros((n_p, n))) for j in range(per)]
    )
    no = Cp.shape[0]
    T = np.zeros((per * no, per * n))
    for j in range(per):
        for i in range(j):
            T[j * no : (j + 1) * no, i * n : (i + 1) * n] = Cp @ powers[j - 1 - i] @ Bp
    return powers[per], G, Dseg, Cx, Cu, T


def plant_tables(p: Problem, case: Case, steps: int, seeds=None) -> PlantTables:
    """The tables of a run of ``steps`` PES samples of ``case`` (noise seeds 1..14 by default,
    as the benchmark seeds its 14 sources)."""
    seeds = list(range(1, len(p.noises) + 1)) if seeds is None else list(seeds)
    per, m, n = p.n_fine // p.m, p.m, p.n
    N = steps * p.n_fine
    d_in, d_out = noise_signals(p, N, seeds)
    P = c2d(stack(p.plants(case)), p.n_fine / p.ts)
    A_h, G_h, Dseg, Cx, Cu, T = _hold_maps(P.A, P.B, P.C, per)
    din_seg = d_in.T.reshape(steps * m, per * n).T
    rro = p.rro[np.arange(steps) % p.rro.size]
    return PlantTables(
        A_h,
        G_h,
        Dseg @ din_seg,
        P.C.sum(axis=0),
        d_out[:: p.n_fine].copy(),
        rro,
        Cx,
        Cu,
        T,
        din_seg,
        d_out,
        n,
        m,
        p.n_fine,
        steps,
    )


class BusPlant:
    """The plant during a run: ``pes()`` at the present sample, ``apply(u)`` the m x n command
    block of the sample (physical units) over its m holds.

    Parameters
    ----------
    tables : dict
        :meth:`PlantTables.runtime` (also as loaded from an ``.npz``).
    """

    def __init__(self, tables):
        self.A, self.G = np.asarray(tables["A_h"]), np.asarray(tables["G_h"])
        self.d_hold = np.asarray(tables["d_hold"])
        self.c_y = np.asarray(tables["c_y"])
        self.d_pes, self.rro = np.asarray(tables["d_pes"]), np.asarray(tables["rro"])
        self.m = int(tables["m"])
        self.reset()

    def reset(self) -> None:
        """State zero, sample 0."""
        self.x = np.zeros(self.A.shape[0])
        self.k = 0

    def pes(self) -> float:
        """The PES of the present sample (m)."""
        k = self.k
        return float(-(self.c_y @ self.x + self.d_pes[k]) + self.rro[k])

    def apply(self, u) -> None:
        """Hold each sub-step's commands ``u[i]`` (n values) for its part of the period."""
        A, G, d, x = self.A, self.G, self.d_hold, self.x
        j = self.k * self.m
        for i in range(self.m):
            x = A @ x + G @ u[i] + d[:, j + i]
        self.x = x
        self.k += 1


def fine_error(t: PlantTables, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(fine position error (N), the PES at every sample (K)) of a run whose applied commands
    were ``u`` (K x m x n, physical units), recomputed from the tables."""
    K = u.shape[0]
    U = np.asarray(u, float).reshape(K * t.m, t.n)
    X = np.empty((K * t.m, t.A_h.shape[0]))
    x = np.zeros(t.A_h.shape[0])
    for j in range(K * t.m):
        X[j] = x
        x = t.A_h @ x + t.G_h @ U[j] + t.d_hold[:, j]
    per = t.n_fine // t.m
    din = t.din_seg[:, : K * t.m]
    ya = t.Cx @ X.T + t.Cu @ U.T + t.T @ din
    ya = ya.reshape(per, t.n, K * t.m).transpose(1, 2, 0).reshape(t.n, K * t.n_fine)
    e = -(ya.sum(axis=0) + t.d_out[: K * t.n_fine]) + np.repeat(t.rro[:K], t.n_fine)
    pes = -(X[:: t.m] @ t.c_y + t.d_pes[:K]) + t.rro[:K]
    return e, pes


def three_sigma(e: np.ndarray, n_fine: int, track_pitch: float) -> float:
    """3 sigma in % of the track pitch over the record without its first :data:`DROP_FRACTION`
    (whole PES periods; as :func:`dobgen.multi.simulate.simulate` with ``drop = T / 11``)."""
    K = e.size // n_fine
    i0 = int(round(K * DROP_FRACTION)) * n_fine
    return 300.0 * float(np.std(e[i0:])) / track_pitch
