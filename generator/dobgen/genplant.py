"""Generalized plant of eq. 16 (with the consistent sign convention of outer_loop).

States x = [x_P, x_C, x_W]; inputs w (input disturbance) and u_DO; outputs
z = W (w - u_DO) and y (plant output).  The plant input is u_C - u_DO + w.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lti import StateSpace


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

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def as_ss(self) -> StateSpace:
        """[w; u] -> [z; y] as one system."""
        return StateSpace(self.A, np.hstack([self.B1, self.B2]), np.vstack([self.C1, self.C2]),
                          np.block([[self.D11, self.D12], [self.D21, self.D22]]), self.dt)


def generalized_plant(P: StateSpace, C: StateSpace, W: StateSpace) -> GeneralizedPlant:
    """Eq. 16 built from P (u -> y), the outer loop C (y -> u_C) and the weight W."""
    nP, nC, nW = P.n, C.n, W.n
    Z = np.zeros
    A = np.block([
        [P.A + P.B @ C.D @ P.C, P.B @ C.C, Z((nP, nW))],
        [C.B @ P.C, C.A, Z((nC, nW))],
        [Z((nW, nP)), Z((nW, nC)), W.A],
    ])
    B1 = np.vstack([P.B, Z((nC, 1)), W.B])
    B2 = -B1
    C1 = np.hstack([Z((1, nP)), Z((1, nC)), W.C])
    C2 = np.hstack([P.C, Z((1, nC)), Z((1, nW))])
    return GeneralizedPlant(A, B1, B2, C1, C2, W.D.copy(), -W.D, Z((1, 1)), Z((1, 1)), P.dt)


def close_loop(G: GeneralizedPlant, K: StateSpace) -> StateSpace:
    """T_zw of G with the controller u = K y (D22 = 0 assumed)."""
    A = np.block([[G.A + G.B2 @ K.D @ G.C2, G.B2 @ K.C], [K.B @ G.C2, K.A]])
    B = np.vstack([G.B1 + G.B2 @ K.D @ G.D21, K.B @ G.D21])
    C = np.hstack([G.C1 + G.D12 @ K.D @ G.C2, G.D12 @ K.C])
    D = G.D11 + G.D12 @ K.D @ G.D21
    return StateSpace(A, B, C, D, G.dt)
