"""The DO from the LMI variables: the solution record and the controller reconstruction.

Given X, Y and the transformed variables (Ah, Bh, Ch, Dh) of the change of variables in
:mod:`dobgen.hinf.lmi`, the controller is recovered by factoring M N' = I - X Y; the
condition numbers of that factorization go to the certificate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.errors import DesignError
from dobgen.hinf.conditioning import Scaling
from dobgen.hinf.genplant import GeneralizedPlant
from dobgen.lti import StateSpace

__all__ = ["LmiSolution", "reconstruct", "reconstruct_conditioned", "unscale_controller"]


@dataclass(frozen=True, eq=False)
class LmiSolution:
    X: np.ndarray
    Y: np.ndarray
    Ah: np.ndarray
    Bh: np.ndarray
    Ch: np.ndarray
    Dh: np.ndarray
    gamma: float
    status: str
    solve_time_s: float
    residual: float = 0.0  # largest constraint violation at the returned point
    iterations: int = 0
    stage: str = ""

    def record(self) -> dict:
        """What the certificate keeps of this LMI stage."""
        return {
            "stage": self.stage,
            "status": self.status,
            "gamma": self.gamma,
            "max_constraint_violation": self.residual,
            "iterations": self.iterations,
        }


def reconstruct(Gs: GeneralizedPlant, s: LmiSolution) -> StateSpace:
    """Controller (A_K, B_K, C_K, D_K) from the LMI variables (scaled coordinates)."""
    return reconstruct_conditioned(Gs, s)[0]


def reconstruct_conditioned(Gs: GeneralizedPlant, s: LmiSolution) -> tuple[StateSpace, dict]:
    """The controller and the condition numbers of its reconstruction.

    M N' = I - X Y is split by the SVD into two factors of equal conditioning
    (sqrt of cond(I - X Y) each), the best split there is; the condition numbers
    of X, Y and I - X Y are returned so that the certificate can show them.
    """
    X, Y = s.X, s.Y
    U, sig, Vt = np.linalg.svd(np.eye(Gs.n) - X @ Y)
    if sig[-1] <= 1e-14 * sig[0]:
        raise DesignError(
            "I - X Y is singular: the LMI solution cannot be turned into a full-order controller"
        )
    M = U * np.sqrt(sig)  # M N' = I - X Y
    Nt = np.sqrt(sig)[:, None] * Vt
    N = Nt.T
    DK = s.Dh
    CK = np.linalg.solve(M, (s.Ch - DK @ Gs.C2 @ X).T).T  # (Ch - DK C2 X) M'^-1
    BK = np.linalg.solve(N, s.Bh - Y @ Gs.B2 @ DK)
    # the same expression holds in continuous and discrete time
    core = s.Ah - N @ BK @ Gs.C2 @ X - Y @ Gs.B2 @ CK @ M.T - Y @ (Gs.A + Gs.B2 @ DK @ Gs.C2) @ X
    AK = np.linalg.solve(N, np.linalg.solve(M, core.T).T)
    cond = {
        "cond_I_minus_XY": float(sig[0] / sig[-1]),
        "cond_X": float(np.linalg.cond(X)),
        "cond_Y": float(np.linalg.cond(Y)),
    }
    return StateSpace(AK, BK, CK, DK, Gs.dt), cond


def unscale_controller(K: StateSpace, sc: Scaling) -> StateSpace:
    """Map a controller of the scaled problem (y~ -> u~, scaled time) back to physical units."""
    return StateSpace(sc.w0 * K.A, sc.w0 * K.B / sc.sy, sc.su * K.C, sc.su * K.D / sc.sy, K.dt)
