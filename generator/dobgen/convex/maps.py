"""Affine maps of the Youla parameter on a frequency grid and as exact discrete H2 norms.

Every closed-loop map of the loop that runs is affine in the Youla parameter Q of
:mod:`dobgen.convex.youla` (``T_ij(Q) = T_ij + T_iv Q T_{y_m j}``), and Q is searched in a finite
orthonormal basis, ``Q = sum_k theta_k B_k``.  So

* a frequency response is ``a + M theta`` on the grid (:class:`FreqMap`);
* a variance is the exact discrete H2 norm of an affine map, ``||h_0 + H theta||^2`` with
  ``h_0`` and the columns of ``H`` the impulse responses of the map without the DO and of the
  map through each basis function (summed until the state has decayed by 1e-12; a QR factor
  keeps the quadratic small and exact, :class:`H2Map`);
* the PES variance of a disturbance set is the sum of the H2 maps of its stochastic channels
  and the steady-state runout error power (:class:`DisturbanceSetMap`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.convex.youla import YM, Basis, N, U, V, W, Y, YoulaLoop
from dobgen.errors import DesignError
from dobgen.loop.disturbances import DisturbanceSet
from dobgen.lti import StateSpace, series, siso

__all__ = [
    "SIGNAL",
    "DisturbanceSetMap",
    "FreqMap",
    "H2Map",
    "db",
    "disturbance_set_map",
    "freq_map",
    "frequency_grid",
    "h2_map",
    "impulse",
    "impulse_matrix",
    "nrpe_map",
    "socs",
]


def db(x):
    return 20 * np.log10(np.abs(x))


def frequency_grid(P_d: StateSpace, n: int, f_lo: float = 0.5) -> np.ndarray:
    """Angular frequencies (rad/s) up to Nyquist: log and linear halves, plus points packed
    around the plant's lightly damped poles (where |S| and the variants change fastest)."""
    fs = 1.0 / P_d.dt
    nyq = fs / 2 * (1 - 1e-6)
    f = np.concatenate(
        [np.geomspace(f_lo, nyq, int(0.6 * n)), np.linspace(f_lo, nyq, int(0.4 * n))]
    )
    extra = []
    for p in P_d.poles():
        if p.imag <= 0 or abs(p) < 0.2:
            continue
        s = np.log(p) * fs
        wn = abs(s)
        zeta = -s.real / wn
        if zeta < 0.2:
            f0 = wn / (2 * np.pi)
            extra.append(f0 * (1 + max(zeta, 1e-3) * np.linspace(-8, 8, 33)))
    if extra:
        f = np.concatenate([f] + extra)
    f = np.unique(f[(f > 0) & (f < fs / 2)])
    return 2 * np.pi * f


@dataclass(frozen=True, eq=False)
class FreqMap:
    """value(theta) = a + M theta on the grid (complex)."""

    a: np.ndarray
    M: np.ndarray

    def value(self, theta):
        return self.a + self.M @ theta


def freq_map(loop: YoulaLoop, basis: Basis, i: int, j: int, w: np.ndarray, Bw=None) -> FreqMap:
    Bw = basis.freq(w) if Bw is None else Bw
    a = siso(loop.map(i, j), w)
    h = siso(loop.map(i, V), w) * siso(loop.map(YM, j), w)
    return FreqMap(a, h[:, None] * Bw)


def impulse(g: StateSpace, rel: float = 1e-12, max_steps: int = 400_000) -> np.ndarray:
    """Impulse response (steps x outputs) of a stable single-input discrete system, until the
    state has decayed by ``rel`` from its peak."""
    x = g.B[:, 0].copy()
    rows = [g.D[:, 0].copy()]
    peak = float(np.max(np.abs(x))) or 1.0
    for k in range(max_steps):
        rows.append(g.C @ x)
        x = g.A @ x
        m = float(np.max(np.abs(x)))
        peak = max(peak, m)
        if k > 20 and m < rel * peak:
            return np.array(rows)
    raise DesignError(
        "an impulse response of the convex problem does not decay (loop near instability)"
    )


@dataclass(frozen=True, eq=False)
class H2Map:
    """||h_0 + H theta||^2 = ||R theta + r||^2 + rest (exact discrete H2 of an affine map)."""

    R: np.ndarray
    r: np.ndarray
    rest: float
    base: float  # the value at theta = 0 (no DO)

    def value(self, theta):
        e = self.R @ theta + self.r
        return float(e @ e + self.rest)


def impulse_matrix(
    loop: YoulaLoop, basis: Basis, i: int, j: int, shaping: StateSpace | None = None
):
    """Impulse responses (steps x (m + 1)) of map (i, j) through each basis function, and without
    the DO."""
    t0 = loop.map(i, j)
    h = series(loop.map(YM, j), loop.map(i, V), basis.functions())
    if shaping is not None:
        t0, h = series(shaping, t0), series(shaping, h)
    # one system, one input, outputs [basis responses..., the map without DO]
    A = np.block([[h.A, np.zeros((h.n, t0.n))], [np.zeros((t0.n, h.n)), t0.A]])
    B = np.vstack([h.B, t0.B])
    C = np.block([[h.C, np.zeros((h.C.shape[0], t0.n))], [np.zeros((1, h.n)), t0.C]])
    D = np.vstack([h.D, t0.D])
    return impulse(StateSpace(A, B, C, D, h.dt))


def h2_map(
    loop: YoulaLoop, basis: Basis, i: int, j: int, shaping: StateSpace | None = None
) -> H2Map:
    Himp = impulse_matrix(loop, basis, i, j, shaping)
    Rf = np.linalg.qr(Himp, mode="r")
    m = basis.size
    R = Rf[:m, :m]
    r = Rf[:m, m]
    rest = float(Rf[m, m] ** 2) if Rf.shape[0] > m else 0.0
    return H2Map(R, r, rest, float(Himp[:, m] @ Himp[:, m]))


SIGNAL = {
    "y": Y,
    "y_m": YM,
    "u": U,
    "w": W,
    "n": N,
}  # names of dobgen.loop.disturbances' Entry.youla


def socs(cp, fm: FreqMap, x, scale, sel=None):
    """(2 x k) stacked real and imaginary parts of fm on the selected grid points."""
    a, M = (fm.a, fm.M) if sel is None else (fm.a[sel], fm.M[sel])
    Ms = M * scale[None, :]
    return cp.vstack([Ms.real @ x + a.real, Ms.imag @ x + a.imag])


@dataclass(frozen=True, eq=False)
class DisturbanceSetMap:
    """PES variance of a disturbance set, exact and quadratic in theta: the H2 maps of its
    stochastic channels (T_entry F_i) plus the runout's steady-state error power (a FreqMap of
    sqrt(c_k) S(w_k) at its harmonics, c_k the Parseval weights of one revolution)."""

    ds: DisturbanceSet
    channels: tuple[H2Map, ...]
    runout: FreqMap | None
    base: float  # the variance without the DO
    rro_e0: np.ndarray | None = (
        None  # steady-state runout error per sector: e0 + E theta (real, linear)
    )
    rro_E: np.ndarray | None = None
    nrpe: H2Map | None = None  # expected NRPE variance over the revolutions (rotating media)

    def value(self, theta) -> float:
        v = sum(m.value(theta) for m in self.channels)
        return float(
            v + (np.sum(np.abs(self.runout.value(theta)) ** 2) if self.runout is not None else 0.0)
        )

    def expr(self, cp, x, scale):
        J = sum(cp.sum_squares((m.R * scale[None, :]) @ x + m.r) + m.rest for m in self.channels)
        return J + cp.sum_squares(socs(cp, self.runout, x, scale)) if self.runout is not None else J


def nrpe_map(loop: YoulaLoop, basis: Basis, ds) -> H2Map:
    """Expected NRPE variance of ``ds.revolutions`` revolutions of ``ds.sectors_per_rev`` sectors
    as a quadratic in theta (the quadratic form of :func:`dobgen.loop.disturbances.nrpe_variance`):
    per channel, with H the impulse responses and C_k = H[:-kN]' H[kN:],
    G = C_0 - (C_0 + sum_{0<k<R} (1 - k/R) (C_k + C_k')) / R; G = L L' gives ||L' [theta; 1]||^2."""
    R, Ns = ds.revolutions, ds.sectors_per_rev
    m = basis.size
    G = np.zeros((m + 1, m + 1))
    for c in ds.channels:
        H = impulse_matrix(
            loop, basis, SIGNAL[c.entry.youla[0]], SIGNAL[c.entry.youla[1]], c.shaping
        )
        C0 = H.T @ H
        acc = np.zeros_like(C0)
        for k in range(1, R):
            if k * Ns >= len(H):
                break
            Ck = H[: len(H) - k * Ns].T @ H[k * Ns :]
            acc += (1 - k / R) * (Ck + Ck.T)
        G += C0 - (C0 + acc) / R
    lam, V = np.linalg.eigh((G + G.T) / 2)
    Lt = (V * np.sqrt(np.maximum(lam, 0.0))[None, :]).T
    return H2Map(Lt[:, :m], Lt[:, m], 0.0, float(G[m, m]))


def disturbance_set_map(loop: YoulaLoop, basis: Basis, ds, nrpe: bool = False) -> DisturbanceSetMap:
    """The :class:`DisturbanceSetMap` of ``ds`` (a
    :class:`dobgen.loop.disturbances.DisturbanceSet`);
    ``nrpe``: with its NRPE quadratic (needs ``ds.sectors_per_rev``)."""
    nm = nrpe_map(loop, basis, ds) if nrpe else None
    maps = tuple(
        h2_map(loop, basis, SIGNAL[c.entry.youla[0]], SIGNAL[c.entry.youla[1]], c.shaping)
        for c in ds.channels
    )
    base = float(sum(m.base for m in maps))
    ro = None
    if ds.runout is not None:
        n = len(ds.runout)
        X = np.fft.rfft(ds.runout)
        k = np.arange(len(X))
        c = (
            np.where((k == 0) | (2 * k == n), 1.0, 2.0) * np.abs(X) ** 2 / n**2
        )  # mean(e^2) = sum c_k |S_k|^2
        keep = c > 1e-24 * np.max(c)
        if np.any(keep):
            fm = freq_map(loop, basis, YM, N, 2 * np.pi * k[keep] / (n * loop.sys.dt))
            sq = np.sqrt(c[keep])
            ro = FreqMap(fm.a * sq, fm.M * sq[:, None])
            base += float(np.sum(np.abs(ro.a) ** 2))
            Xa = np.zeros(len(X), complex)
            XM = np.zeros((len(X), basis.size), complex)
            Xa[keep], XM[keep] = X[keep] * fm.a, X[keep, None] * fm.M
            return DisturbanceSetMap(
                ds, maps, ro, base, np.fft.irfft(Xa, n), np.fft.irfft(XM, n, axis=0), nm
            )
    return DisturbanceSetMap(ds, maps, ro, base, nrpe=nm)
