"""Frequency data of every case's loop for the convex DO design.

For case i the loop with the given controllers (no DO) is lifted to the PES rate; with the
residual generator R the maps needed by the design are, per frequency,

* ``T0``  (output group <- sources): the loop without the DO,
* ``Tw``  (output group <- injection, n columns),
* ``Tr``  (residual <- sources) and ``Delta`` (residual <- injection, n columns),

so that with the DO ``inj = q r`` the group's response is ``T0 + Tw q s Tr``,
``s = 1 / (1 - Delta q)`` (``Delta = 0`` on the nominal case).  Only the reductions the
quadratic forms need are stored: ``||T0||_F^2``, ``Tr T0^H Tw``, ``Tw^H Tw`` and ``||Tr||^2``,
at the quadrature frequencies (noise, weight for (1/pi) int_0^pi) and at the RRO harmonics
(weight |RRO_k|^2 / N^2 with its multiplicity), plus S0, the PES <- injection row, Tr(rro)
and Delta on the Ms grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from dobgen.lti import StateSpace, freqresp
from dobgen.multi.multirate import Lifted

__all__ = ["Group", "CaseData", "case_data", "freq_grid", "noise_factor"]

CHUNK = 400


@dataclass(frozen=True)
class Group:
    """Quadratic-form data of one output group (e.g. the fine position error)."""

    a0: np.ndarray  # (K,) ||T0||_F^2 times the group weight
    g0: np.ndarray  # (K, n) Tr T0^H Tw times the group weight
    M: np.ndarray  # (K, n, n) Tw^H Tw times the group weight
    tr2: np.ndarray  # (K,) ||Tr||^2
    wt: np.ndarray  # (K,) quadrature / harmonic weights
    delta: np.ndarray  # (K, n) Delta at the same frequencies


@dataclass(frozen=True)
class CaseData:
    """Per case: the groups, and the Ms data on the Ms grid (w_ms, rad/s)."""

    groups: dict
    w: np.ndarray  # objective frequencies (noise grid then RRO harmonics), rad/s
    w_ms: np.ndarray  # the Ms grid (the noise grid)
    s0: np.ndarray  # (Kms,) S0
    a_pes: np.ndarray  # (Kms, n) PES <- injection
    b_rro: np.ndarray  # (Kms,) residual <- rro
    delta_ms: np.ndarray  # (Kms, n)


def noise_factor(L: Lifted, rows, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Unit-variance equivalent of the fine-step noise for the state and ``rows``:
    [B_w; D_w] diag(var) [B_w; D_w]' = F F', F of minimal numerical rank."""
    g = L.sys
    i = L.inputs["w"]
    sd = np.sqrt(L.noise_var)
    Fm = np.vstack([g.B[:, i], g.D[rows][:, i]]) * sd[None, :]
    sc = np.maximum(np.max(np.abs(Fm), axis=1, keepdims=True), 1e-300)
    U, S, _ = np.linalg.svd(Fm / sc, full_matrices=False)
    r = int(np.sum(S > tol * S[0]))
    F = (U[:, :r] * S[:r]) * sc
    return F[: g.n], F[g.n :]


def freq_grid(
    ts: float, poles, n_log: int = 1500, f_lo: float = 1.0, span: float = 8.0, per: int = 33
) -> np.ndarray:
    """Frequencies (rad/s) to Nyquist: a log grid plus ``per`` points over +-``span``
    half-bandwidths around every discrete pole whose half-bandwidth is under three local
    grid steps."""
    w_hi = np.pi / ts * (1 - 1e-9)
    base = np.geomspace(2 * np.pi * f_lo, w_hi, n_log)
    step = np.log(base[1] / base[0])
    parts = [base, [0.0]]
    for z in np.asarray(poles, complex):
        if abs(z) < 1e-12 or np.imag(z) < 0:
            continue
        s = np.log(z) / ts
        wp, beta = abs(np.imag(s)), max(-np.real(s), 1e-3)
        if wp <= 0 or beta > 3 * step * wp:
            continue
        pts = wp + beta * np.linspace(-span, span, per)
        parts.append(pts[(pts > 0) & (pts < w_hi)])
    w = np.unique(np.concatenate(parts))
    keep = np.r_[True, np.diff(w) > 1e-9 * w[1:]]
    return w[keep]


def trapz_weights(w: np.ndarray, ts: float) -> np.ndarray:
    """Weights of the trapezoid rule for (1/pi) int_0^pi f dOmega on the grid (Omega = w ts)."""
    om = w * ts
    d = np.diff(om)
    wt = np.zeros_like(om)
    wt[:-1] += d / 2
    wt[1:] += d / 2
    return wt / np.pi


def _responses(g: StateSpace, B: np.ndarray, D: np.ndarray, rows, w) -> np.ndarray:
    """C (zI - A)^-1 B + D for the ``rows``: modal (batched BLAS products) when the balanced
    eigenvector matrix is well conditioned and reproduces a dense solve at probe frequencies,
    else :func:`dobgen.lti.freqresp` in chunks."""
    sub = StateSpace(g.A, B, g.C[rows], D, g.dt)
    z = np.exp(1j * np.asarray(w) * g.dt)
    _, (sca, _) = sla.matrix_balance(g.A, permute=False, separate=True)
    Ab = (g.A * sca[None, :]) / sca[:, None]
    lam, V = np.linalg.eig(Ab)
    if np.all(np.isfinite(lam)) and np.linalg.cond(V) < 1e6 and len(w):
        Bm = np.linalg.solve(V, (B / sca[:, None]).astype(complex))
        Cm = (sub.C * sca[None, :]) @ V
        out = np.empty((len(z), len(rows), B.shape[1]), complex)
        for i in range(0, len(z), CHUNK):
            R = 1.0 / (z[i : i + CHUNK, None] - lam[None, :])
            out[i : i + CHUNK] = (Cm[None] * R[:, None, :]) @ Bm + D[None]
        probe = np.unique(np.linspace(0, len(w) - 1, 8).astype(int))
        ref = freqresp(sub, np.asarray(w)[probe])
        if np.max(np.abs(out[probe] - ref)) <= 1e-8 * max(float(np.max(np.abs(ref))), 1e-300):
            return out
    res = [freqresp(sub, w[i : i + CHUNK]) for i in range(0, len(w), CHUNK)]
    return np.concatenate(res) if res else np.zeros((0, len(rows), B.shape[1]), complex)


def _group(T0, Tw, Tr, delta, wt, weight):
    a0 = weight * np.sum(np.abs(T0) ** 2, axis=(1, 2))
    c = np.einsum("km,kpm->kp", Tr, T0.conj())  # Tr T0^H  (K, p)
    g0 = weight * np.einsum("kp,kpn->kn", c, Tw)
    M = weight * np.einsum("kpa,kpb->kab", Tw.conj(), Tw)
    tr2 = np.sum(np.abs(Tr) ** 2, axis=1)
    return Group(a0, g0, M, tr2, wt, delta)


def case_data(L: Lifted, R: StateSpace, w: np.ndarray, rro: np.ndarray, groups: dict) -> CaseData:
    """See the module docstring.  ``groups``: name -> (output row indices, weight).  The Ms
    data are on the noise grid ``w``."""
    g, o = L.sys, L.outputs
    meas = list(range(*o["pes"].indices(g.shape[0]))) + list(range(*o["v"].indices(g.shape[0])))
    all_rows = sorted(set(meas).union(*[set(r) for r, _ in groups.values()]))
    pos = {r: k for k, r in enumerate(all_rows)}
    Bq, Dq = noise_factor(L, all_rows)
    ir, ii = L.inputs["rro"], L.inputs["inj"]
    Bx = np.hstack([g.B[:, ir], g.B[:, ii]])
    Dx = np.hstack([g.D[all_rows][:, ir], g.D[all_rows][:, ii]])
    N = rro.size
    k = np.arange(1, N // 2 + 1)
    w_h = 2 * np.pi * k / (N * g.dt)
    Rk = np.fft.rfft(rro)[1:]
    mult = np.where(k == N / 2, 1.0, 2.0)
    wt_h = mult * np.abs(Rk) ** 2 / N**2
    wt_n = trapz_weights(w, g.dt)
    Hn = _responses(g, Bq, Dq, all_rows, w)  # noise at the grid
    Hx = _responses(g, Bx, Dx, all_rows, np.concatenate([w, w_h]))
    Rw = freqresp(R, np.concatenate([w, w_h]))[:, 0, :]  # (K, 1 + n)
    mi = [pos[r] for r in meas]

    def resid(H, Rr):
        return np.einsum("km,kmj->kj", Rr, H[:, mi, :])

    K, Kh = len(w), len(w_h)
    Hr, Hi = Hx[:, :, :1], Hx[:, :, 1:]
    Tr_n = resid(Hn, Rw[:K])
    Tr_x = resid(Hx, Rw)  # (K + Kh, 1 + n)
    delta = Tr_x[:, 1:]
    out = {}
    for name, (rows, weight) in groups.items():
        ri = [pos[r] for r in rows]
        gn = _group(Hn[:, ri], Hi[:K][:, ri], Tr_n, delta[:K], wt_n, weight)
        gh = _group(
            Hr[K : K + Kh][:, ri],
            Hi[K : K + Kh][:, ri],
            Tr_x[K : K + Kh, :1],
            delta[K : K + Kh],
            wt_h,
            weight,
        )
        out[name] = Group(
            *[
                np.concatenate([getattr(gn, f), getattr(gh, f)])
                for f in ("a0", "g0", "M", "tr2", "wt", "delta")
            ]
        )
    pes = pos[meas[0]]
    s = slice(0, K)
    return CaseData(
        out, np.concatenate([w, w_h]), w, Hr[s][:, pes, 0], Hi[s][:, pes, :], Tr_x[s, 0], delta[s]
    )
