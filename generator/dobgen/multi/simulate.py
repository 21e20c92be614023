"""Time simulation with the benchmark's own structure.

The continuous plant is discretized by ZOH at the fine period ``h = ts / n_fine``; the noise
sources are independent uniform sequences (seeds 1..14 for the benchmark's 14 sources) through
their filters discretized by ZOH at h; per PES period the PES is sampled, the controllers
(and the DO, if given) step once, each multirate filter steps ``m`` times on the held
command and its output is held for ``n_fine / m`` fine steps; RRO is one value per sector.
The first ``drop`` seconds are discarded.

Only the plant state at the filter-update instants is propagated in the Python loop (one
iteration per PES period); the fine-instant outputs within each hold are then formed for all
periods at once from those states, the held commands and the fine noise, so one second of
simulation takes about a second.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.signal as ss

from dobgen.errors import DesignError
from dobgen.lti import StateSpace, c2d
from dobgen.multi.multirate import stack
from dobgen.multi.problem import Case, Problem

__all__ = ["SimResult", "simulate", "noise_signals", "filter_signal"]


@dataclass(frozen=True)
class SimResult:
    """Evaluated part of one run: fine position error (m), actuator displacements (n x N, m),
    3 sigma in % track pitch, max |displacement| per actuator (m)."""

    e_fine: np.ndarray
    y_act: np.ndarray
    three_sigma_pct: float
    max_abs: dict


def filter_signal(g: StateSpace, w: np.ndarray) -> np.ndarray:
    """Output of the discrete SISO system ``g`` (zero initial state) driven by ``w``.

    In the eigenvector coordinates of A every mode is a first-order recursion (``lfilter``
    with one pole), so no polynomial of the whole filter is formed: a transfer-function
    form of a filter with poles and zeros near z = 1 (the benchmark's d_f has a 3 Hz pole at a
    1 MHz rate) loses most of its digits.  A defective A falls back to the state recursion."""
    y = g.D[0, 0] * w
    if g.n == 0:
        return y
    _, (sca, _) = sla.matrix_balance(g.A, permute=False, separate=True)
    A = (g.A * sca[None, :]) / sca[:, None]
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) > 1e8:
        x, out = np.zeros(g.n), np.empty_like(w)
        for k, wk in enumerate(w):
            out[k] = g.C[0] @ x
            x = g.A @ x + g.B[:, 0] * wk
        return y + out
    b = np.linalg.solve(V, g.B[:, 0] / sca)
    c = (g.C[0] * sca) @ V
    for i in range(g.n):
        y = y + (c[i] * ss.lfilter([0.0, b[i]], [1.0, -lam[i]], w.astype(complex))).real
    return y


def noise_signals(p: Problem, n_samples: int, seeds) -> tuple[np.ndarray, np.ndarray]:
    """(d_in per actuator (n x N), d_out (N)) at the fine period from the seeded sources."""
    fs = p.n_fine / p.ts
    d_in, d_out = np.zeros((p.n, n_samples)), np.zeros(n_samples)
    for s, seed in zip(p.noises, seeds):
        w = np.random.default_rng(seed).uniform(-s.amp / 2, s.amp / 2, n_samples)
        y = filter_signal(c2d(s.filt, fs), w)
        if s.entry == "output":
            d_out += y
        else:
            d_in[p.names.index(s.entry)] += y
    return d_in, d_out


def _hold_maps(Ap, Bp, Cp, per):
    """Fine-step maps over one hold of ``per`` steps: Phi^per, the input sums, the
    fine-instant output maps from the state, the held input and the fine input samples."""
    n_p, n = Bp.shape
    powers = [np.eye(n_p)]
    for _ in range(per):
        powers.append(Ap @ powers[-1])
    Gsum = sum(powers[i] @ Bp for i in range(per))
    Dseg = np.hstack([powers[per - 1 - l] @ Bp for l in range(per)])  # n_p x per*n
    Cx = np.vstack([Cp @ powers[l] for l in range(per)])  # per*n_out x n_p
    Cu = np.vstack(
        [Cp @ sum((powers[i] @ Bp for i in range(l)), np.zeros((n_p, n))) for l in range(per)]
    )
    no = Cp.shape[0]
    T = np.zeros((per * no, per * n))
    for l in range(per):
        for i in range(l):
            T[l * no : (l + 1) * no, i * n : (i + 1) * n] = Cp @ powers[l - 1 - i] @ Bp
    return powers[per], Gsum, Dseg, Cx, Cu, T


def _loop(p, Ap_per, Gsum, Dcontrib, Cy0, d0, rro_k, do):
    """The per-period loop; returns the plant states at the hold starts and the held inputs."""
    Cd, Fm = stack(list(p.controllers)), stack(list(p.filters))
    n, m, K = p.n, p.m, len(rro_k)
    xp, xc, xf = np.zeros(Ap_per.shape[0]), np.zeros(Cd.n), np.zeros(Fm.n)
    xq = np.zeros(do.n) if do is not None else None
    XP = np.empty((K * m, xp.size))
    U = np.empty((K * m, n))
    cA, cB, cC, cD = Cd.A, Cd.B[:, 0] if n == 1 else Cd.B @ np.ones(n), Cd.C, Cd.D @ np.ones(n)
    fA, fB, fC, fD = Fm.A, Fm.B, Fm.C, Fm.D
    for k in range(K):
        e = -(Cy0 @ xp + d0[k]) + rro_k[k]
        v = cC @ xc + cD * e
        xc = cA @ xc + cB * e
        if xq is not None:
            inj = do.C @ xq + do.D[:, 0] * e
            v = v + inj
            xq = do.A @ xq + do.B[:, 0] * e + do.B[:, 1:] @ v
        for i in range(m):
            j = k * m + i
            u = fC @ xf + fD @ v
            xf = fA @ xf + fB @ v
            XP[j], U[j] = xp, u
            xp = Ap_per @ xp + Gsum @ u + Dcontrib[:, j]
    return XP, U


def simulate(
    p: Problem,
    case: Case,
    do: StateSpace | None = None,
    seconds: float = 1.1,
    drop: float = 0.1,
    seeds=None,
) -> SimResult:
    """One run of ``case`` (with the DO ``do``: inputs [e, v (n)], outputs the n injections,
    at ts, no feedthrough from v); see the module docstring."""
    if do is not None and (
        do.shape != (p.n, p.n + 1) or abs(do.dt - p.ts) > 1e-9 * p.ts or np.any(do.D[:, 1:] != 0)
    ):
        raise DesignError(
            f"the DO must be a {p.n}x{p.n + 1} system at ts without "
            f"feedthrough from v (got {do.shape}, dt={do.dt})"
        )
    seeds = list(range(1, len(p.noises) + 1)) if seeds is None else list(seeds)
    per, m, n = p.n_fine // p.m, p.m, p.n
    K = int(round(seconds / p.ts))
    N = K * p.n_fine
    d_in, d_out = noise_signals(p, N, seeds)
    P = c2d(stack(p.plants(case)), p.n_fine / p.ts)
    A_per, Gsum, Dseg, Cx, Cu, T = _hold_maps(P.A, P.B, P.C, per)
    din_seg = d_in.T.reshape(K * m, per * n).T  # per*n x segments
    Dcontrib = Dseg @ din_seg
    rro_k = p.rro[np.arange(K) % p.rro.size]
    XP, U = _loop(p, A_per, Gsum, Dcontrib, P.C.sum(axis=0), d_out[:: p.n_fine], rro_k, do)
    ya = Cx @ XP.T + Cu @ U.T + T @ din_seg  # per*n x segments
    ya = ya.reshape(per, n, K * m).transpose(1, 2, 0).reshape(n, N)
    e = -(ya.sum(axis=0) + d_out) + np.repeat(rro_k, p.n_fine)
    i0 = int(round(drop / p.ts)) * p.n_fine
    e, ya = e[i0:], ya[:, i0:]
    return SimResult(
        e,
        ya,
        300 * float(np.std(e)) / p.track_pitch,
        {nm: float(np.max(np.abs(ya[a]))) for a, nm in enumerate(p.names)},
    )
