"""Baselines for the sampled loop: the conventional DO of Fig. 1 and helpers.

Conventional DO (Fig. 1): d_hat = Q (Pn^-1 y) - Q u, where u is the controller's
own plant command; with u = u_C - d_hat this is the y -> u map
    u = (1 + Q_u)^-1 (C y - Q Pn^-1 y),   Q_u = -Q,
with a binomial low-pass Q = 1 / (tau s + 1)^N, N = relative degree of Pn + 1 (so
Q Pn^-1 is proper), tau = 1 / w_Q.  Both Q and Q Pn^-1 are discretized with Tustin.
"""

from __future__ import annotations

import numpy as np

from dobgen.lti import StateSpace, c2d, parallel, tf2ss

__all__ = [
    "binomial_q",
    "conventional_do",
    "relative_degree",
]


def binomial_q(w_q: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    den = np.array([1.0])
    for _ in range(order):
        den = np.polymul(den, [1.0 / w_q, 1.0])
    return np.array([1.0]), den


def _tf_of(g: StateSpace) -> tuple[np.ndarray, np.ndarray]:
    import scipy.signal as ss

    num, den = ss.ss2tf(g.A, g.B, g.C, g.D)
    num = np.trim_zeros(np.where(np.abs(num[0]) < 1e-14 * np.abs(num[0]).max(), 0.0, num[0]), "f")
    return num, den


def relative_degree(Pn: StateSpace) -> int:
    num, den = _tf_of(Pn)
    return len(den) - len(num)


def conventional_do(C_d: StateSpace, Pn: StateSpace, w_q: float, fs: float) -> StateSpace:
    """The whole controller y -> u with the conventional DO around the outer loop C_d."""
    r = relative_degree(Pn)
    nq, dq = binomial_q(w_q, r + 1)
    num, den = _tf_of(Pn)
    qpinv = tf2ss(np.polymul(nq, den), np.polymul(dq, num))  # Q / Pn
    Q = c2d(tf2ss(nq, dq), fs, "tustin")
    QP = c2d(qpinv, fs, "tustin")
    H = parallel(C_d, QP, -1.0)  # v = C y - Q Pn^-1 y
    # u = v + Q u  (d_hat = Q Pn^-1 y - Q u, u = C y - d_hat)
    dq0 = float(Q.D[0, 0])
    g = 1.0 / (1.0 - dq0)
    A = np.block([[H.A, np.zeros((H.n, Q.n))], [Q.B @ H.C * g, Q.A + Q.B @ Q.C * g]])
    A[: H.n, :] = np.hstack([H.A, np.zeros((H.n, Q.n))])
    B = np.vstack([H.B, Q.B * (H.D[0, 0] * g)])
    Cc = np.hstack([H.C * g, Q.C * g])
    D = H.D * g
    return StateSpace(A, B, Cc, D, C_d.dt)
