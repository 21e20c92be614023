"""The DO's structure: a residual generator on the nominal lifted plant and a stable Q.

With the nominal PES-rate plant ``G0`` (held commands v -> sampled head position y) and an
observer gain L (steady-state Kalman gain, A - L C stable), the residual

    r = M~ y - N~ v_tot,   M~ = I - C (zI - A + L C)^-1 L,   N~ = C (zI - A + L C)^-1 B,

is the observer's innovation (``y = -e``: the DO sees the PES only, so the RRO is part of what
it estimates).  On the nominal plant ``r = M~ (d_eq - rro)`` whatever the commands: adding
``inj = Q r`` (n outputs) to the outer controllers' commands leaves every closed-loop map affine
in Q and the loop stable for every stable Q (the Youla parameterization around the given
controllers; it keeps the outer controllers' own poles, e.g. their integrators).  On another
plant the residual also sees ``Delta = (injection -> r)``, and the loop is stable iff
``1 - Delta Q`` has no zero outside the unit circle (a scalar Nyquist condition).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from dobgen.errors import DesignError
from dobgen.lti import StateSpace

__all__ = ["residual_generator", "do_block", "close_do"]


def residual_generator(g0: StateSpace, rel_noise: float = 1e-2) -> StateSpace:
    """Residual generator, inputs [e, v_tot (n)], output r (the innovation of y = -e).

    L is the steady-state Kalman gain for process noise at the command inputs (B B') and a
    measurement noise of ``rel_noise`` times the plant's largest gain at the input rate
    (squared); a small multiple of the identity makes every mode stabilizable."""
    A, B, C = g0.A, g0.B, g0.C
    if np.any(g0.D != 0):
        raise DesignError(
            "the PES-rate plant must have no feedthrough (the PES is sampled "
            "before the command of the same period acts)"
        )
    _, (sca, _) = sla.matrix_balance(A, permute=False, separate=True)
    Ab, Bb, Cb = (A * sca[None, :]) / sca[:, None], B / sca[:, None], C * sca[None, :]
    scale = float(np.linalg.norm(Cb) * np.linalg.norm(Bb)) or 1.0
    Qn = Bb @ Bb.T / scale + 1e-9 * np.eye(A.shape[0]) * np.max(np.abs(Bb @ Bb.T)) / scale
    Rn = np.array([[rel_noise**2 * scale]])
    X = sla.solve_discrete_are(Ab.T, Cb.T, Qn, Rn)
    Lb = Ab @ X @ Cb.T @ np.linalg.inv(Cb @ X @ Cb.T + Rn)
    L = Lb * sca[:, None]
    Ar = A - L @ C
    if np.max(np.abs(np.linalg.eigvals(Ar))) >= 1.0:
        raise DesignError("no stable observer for the nominal plant (not detectable)")
    Br = np.hstack([-L, B])
    return StateSpace(Ar, Br, -C, np.hstack([[[-1.0]], np.zeros((1, B.shape[1]))]), g0.dt)


def do_block(res: StateSpace, Ab: np.ndarray, Bb: np.ndarray, theta: np.ndarray) -> StateSpace:
    """DO = Q . residual: inputs [e, v_tot], outputs n injections.  ``theta`` (n x (1 + nb)):
    column 0 multiplies r, the others the basis states (zI - Ab)^-1 Bb r."""
    nb = Ab.shape[0]
    td, ts_ = theta[:, :1], theta[:, 1:]
    A = np.block([[res.A, np.zeros((res.n, nb))], [Bb @ res.C, Ab]])
    B = np.vstack([res.B, Bb @ res.D])
    C = np.hstack([td @ res.C, ts_])
    return StateSpace(A, B, C, td @ res.D, res.dt)


def close_do(loop: StateSpace, do: StateSpace, meas_rows, inj_cols) -> StateSpace:
    """Close ``inj = do([pes; v_tot])`` around the lifted loop; the injection inputs are
    removed, every other input and output is kept."""
    n_inj = len(inj_cols)
    ext = [j for j in range(loop.shape[1]) if j not in set(inj_cols)]
    B1, B2 = loop.B[:, ext], loop.B[:, inj_cols]
    Cm, Dm1, Dm2 = loop.C[meas_rows], loop.D[meas_rows][:, ext], loop.D[meas_rows][:, inj_cols]
    M = np.linalg.inv(np.eye(n_inj) - do.D @ Dm2)
    # inj = M (Cq xq + Dq (Cm z + Dm1 xi))
    Kz, Kq, Kx = M @ do.D @ Cm, M @ do.C, M @ do.D @ Dm1
    Az = np.block([[loop.A + B2 @ Kz, B2 @ Kq], [do.B @ (Cm + Dm2 @ Kz), do.A + do.B @ Dm2 @ Kq]])
    Bz = np.vstack([B1 + B2 @ Kx, do.B @ (Dm1 + Dm2 @ Kx)])
    C1, D1, D2 = loop.C, loop.D[:, ext], loop.D[:, inj_cols]
    Cz = np.hstack([C1 + D2 @ Kz, D2 @ Kq])
    return StateSpace(Az, Bz, Cz, D1 + D2 @ Kx, loop.dt)
