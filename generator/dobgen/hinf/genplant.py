"""Generalized plant of eq. 16 (with the consistent sign convention of outer_loop).

States x = [x_P, (d_C, d_DO), x_C, x_W]; inputs w (input disturbance) and u_DO;
outputs z = W (w - u_DO) and y (plant output).  The plant input is
u_C - u_DO + w.  For a discrete plant an optional one-sample computation
delay holds both controller outputs for one sample (states d_C, d_DO), so the
plant input is w + d_C - d_DO and the weight sees w - d_DO.

An optional second channel (``extra``) bounds the combined loop's output
sensitivity: an output disturbance n enters the measurement y, and
z2 = (y + n) / Ms_max; with its own bound 1 this keeps |S| <= Ms_max.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dobgen.balance import balanced_truncation
from dobgen.lti import StateSpace, d2c_bilinear

__all__ = [
    "minimal_plant",
    "bilinear_plant",
    "Channel",
    "GeneralizedPlant",
    "close_loop",
    "generalized_plant",
]


@dataclass(frozen=True, eq=False)
class Channel:
    """Another performance channel w_k -> z_k of the same plant (shared A, B2, C2)."""

    B1: np.ndarray
    C1: np.ndarray
    D11: np.ndarray
    D12: np.ndarray
    D21: np.ndarray
    bound: float = 1.0
    label: str = ""


@dataclass(frozen=True, eq=False)
class GeneralizedPlant:
    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    D11: np.ndarray
    D12: np.ndarray
    D21: np.ndarray
    D22: np.ndarray
    dt: float = 0.0
    extra: tuple[Channel, ...] = field(default=())
    fixed_modes: tuple[complex, ...] = field(default=())  # eigenvalues no DO can move

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def as_ss(self) -> StateSpace:
        """[w; u] -> [z; y] as one system."""
        return StateSpace(
            self.A,
            np.hstack([self.B1, self.B2]),
            np.vstack([self.C1, self.C2]),
            np.block([[self.D11, self.D12], [self.D21, self.D22]]),
            self.dt,
        )

    def channel(self, k: int) -> GeneralizedPlant:
        """The plant seen through extra channel k as its main channel."""
        c = self.extra[k]
        return GeneralizedPlant(
            self.A, c.B1, self.B2, c.C1, self.C2, c.D11, c.D12, c.D21, self.D22, self.dt
        )


def generalized_plant(
    P: StateSpace, C: StateSpace, W: StateSpace, delay: bool = False, ms_limit: float | None = None
) -> GeneralizedPlant:
    """Eq. 16 built from P (u -> y), the outer loop C (y -> u_C) and the weight W."""
    if delay and not P.dt:
        raise ValueError("a computation delay needs a discrete plant")
    nP, nC, nW = P.n, C.n, W.n
    nd = 2 if delay else 0
    n = nP + nd + nC + nW
    iP, iD, iC, iW = 0, nP, nP + nd, nP + nd + nC
    A = np.zeros((n, n))
    B1 = np.zeros((n, 1))
    B2 = np.zeros((n, 1))
    Bn = np.zeros((n, 1))  # output disturbance n (extra channel)
    sP, sC, sW = slice(iP, iP + nP), slice(iC, iC + nC), slice(iW, iW + nW)
    A[sP, sP] = P.A
    A[sC, sP] = C.B @ P.C
    A[sC, sC] = C.A
    A[sW, sW] = W.A
    Bn[sC] = C.B
    B1[sP] = P.B
    B1[sW] = W.B
    if delay:
        dC, dD = iD, iD + 1
        A[sP, dC] += P.B[:, 0]
        A[sP, dD] -= P.B[:, 0]
        A[dC, sP] = (C.D @ P.C)[0]
        A[dC, sC] = C.C[0]
        Bn[dC] = C.D[0, 0]
        B2[dD] = 1.0
        A[sW, dD] -= W.B[:, 0]
        C1 = np.zeros((1, n))
        C1[0, sW] = W.C[0]
        C1[0, dD] = -W.D[0, 0]
        D12 = np.zeros((1, 1))
    else:
        A[sP, sP] += P.B @ C.D @ P.C
        A[sP, sC] = P.B @ C.C
        Bn[sP] = P.B @ C.D
        B2[sP] = -P.B
        B2[sW] = -W.B
        C1 = np.zeros((1, n))
        C1[0, sW] = W.C[0]
        D12 = -W.D.copy()
    C2 = np.zeros((1, n))
    C2[0, sP] = P.C[0]
    extra = ()
    if ms_limit is not None:
        extra = (
            Channel(
                Bn,
                C2 / ms_limit,
                np.array([[1.0 / ms_limit]]),
                np.zeros((1, 1)),
                np.ones((1, 1)),
                1.0,
                f"|S| <= {20 * np.log10(ms_limit):.2f} dB",
            ),
        )
    fixed = tuple(complex(v) for v in np.linalg.eigvals(W.A)) if W.n else ()
    return GeneralizedPlant(
        A, B1, B2, C1, C2, W.D.copy(), D12, np.zeros((1, 1)), np.zeros((1, 1)), P.dt, extra, fixed
    )


def close_loop(G: GeneralizedPlant, K: StateSpace) -> StateSpace:
    """T_zw of G with the controller u = K y (D22 = 0 assumed)."""
    A = np.block([[G.A + G.B2 @ K.D @ G.C2, G.B2 @ K.C], [K.B @ G.C2, K.A]])
    B = np.vstack([G.B1 + G.B2 @ K.D @ G.D21, K.B @ G.D21])
    C = np.hstack([G.C1 + G.D12 @ K.D @ G.C2, G.D12 @ K.C])
    D = G.D11 + G.D12 @ K.D @ G.D21
    return StateSpace(A, B, C, D, G.dt)


def minimal_plant(G: GeneralizedPlant, tol: float = 1e-9) -> GeneralizedPlant:
    """The generalized plant without its states that neither [w; u] reaches nor [z; y] sees
    (square-root balanced truncation of [w; u] -> [z; y] at ``tol`` times the largest Hankel
    singular value): the LMIs shrink with n^2 variables.  Unchanged when the plant carries extra
    channels or is not stable (then its gramians are not defined)."""
    if G.extra or not G.as_ss().is_stable():
        return G
    try:
        g, _ = balanced_truncation(G.as_ss(), tol, min_keep=1)
    except (np.linalg.LinAlgError, ValueError):
        return G
    if g.n >= G.n or not np.all(np.isfinite(g.A)) or not g.is_stable():
        return G
    nw, nz = G.B1.shape[1], G.C1.shape[0]
    return GeneralizedPlant(
        g.A,
        g.B[:, :nw],
        g.B[:, nw:],
        g.C[:nz],
        g.C[nz:],
        g.D[:nz, :nw],
        g.D[:nz, nw:],
        g.D[nz:, :nw],
        g.D[nz:, nw:],
        G.dt,
        (),
        G.fixed_modes,
    )


def bilinear_plant(G: GeneralizedPlant) -> tuple[GeneralizedPlant, np.ndarray]:
    """Continuous plant with the same H-inf problem (z = (1 + s)/(1 - s)); returns it with D22 set
    to 0 and the D22 that the controller must absorb."""
    nw = [G.B1.shape[1]] + [c.B1.shape[1] for c in G.extra]
    nz = [G.C1.shape[0]] + [c.C1.shape[0] for c in G.extra]
    B = np.hstack([G.B1] + [c.B1 for c in G.extra] + [G.B2])
    C = np.vstack([G.C1] + [c.C1 for c in G.extra] + [G.C2])
    nu, ny = G.B2.shape[1], G.C2.shape[0]
    D = np.zeros((sum(nz) + ny, sum(nw) + nu))
    blocks = [(G.D11, G.D12, G.D21)] + [(c.D11, c.D12, c.D21) for c in G.extra]
    r0 = c0 = 0
    for (d11, d12, d21), a, b in zip(blocks, nz, nw):
        D[r0 : r0 + a, c0 : c0 + b] = d11
        D[r0 : r0 + a, -nu:] = d12
        D[-ny:, c0 : c0 + b] = d21
        r0, c0 = r0 + a, c0 + b
    D[-ny:, -nu:] = G.D22
    g = d2c_bilinear(StateSpace(G.A, B, C, D, G.dt))
    cw = np.cumsum([0] + nw)
    cz = np.cumsum([0] + nz)
    part = [
        (
            g.B[:, cw[k] : cw[k + 1]],
            g.C[cz[k] : cz[k + 1]],
            g.D[cz[k] : cz[k + 1], cw[k] : cw[k + 1]],
            g.D[cz[k] : cz[k + 1], -nu:],
            g.D[-ny:, cw[k] : cw[k + 1]],
        )
        for k in range(len(nw))
    ]
    extra = tuple(Channel(*part[k + 1], c.bound, c.label) for k, c in enumerate(G.extra))
    Gc = GeneralizedPlant(
        g.A,
        part[0][0],
        g.B[:, -nu:],
        part[0][1],
        g.C[-ny:],
        part[0][2],
        part[0][3],
        part[0][4],
        np.zeros((ny, nu)),
        0.0,
        extra,
        (),
    )
    return Gc, g.D[-ny:, -nu:]
