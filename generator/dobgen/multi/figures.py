"""Exact figures of merit of a lifted loop: 3 sigma of the position error, actuator strokes,
sensitivity peak, stability.

* Noise: the stationary covariance of the lifted state by a discrete Lyapunov equation with
  the exact covariance ``B diag(var) B'`` of the fine-step noise (exact, no quadrature).
* RRO: periodic (one value per sector, ``N`` sectors): the exact periodic steady state is the
  inverse DFT of the loop's frequency response at the N harmonics times the profile's DFT.
* The two add (the noise is zero-mean and independent of the RRO): ``sigma^2 = var_noise +
  var_rro`` over the evaluated samples, as ``np.std`` of a long record would give.
* Ms: the peak of |S| (RRO -> PES at the PES rate) by Hamiltonian level sets (exact), cross-
  checked on a log grid packed around every lightly damped pole and refined around peaks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from dobgen.lti import StateSpace, freqresp, hinf_norm, hinf_norm_grid
from dobgen.multi.multirate import Lifted

__all__ = [
    "Figures",
    "state_covariance",
    "noise_covariance",
    "rro_response",
    "loop_figures",
    "sensitivity_peak",
    "PEAK_K",
]

#: the stroke bound: max |y| <= max |periodic part| + PEAK_K * sigma(noise part)
PEAK_K = 5.0


@dataclass(frozen=True)
class Figures:
    """Per loop: 3 sigma (m and % track pitch), PES 3 sigma, actuator sigma / peak bound (m),
    Ms (absolute and dB) and its frequency (Hz), the spectral radius and stability."""

    three_sigma: float
    three_sigma_pct: float
    pes_three_sigma_pct: float
    act_sigma: dict
    act_peak_bound: dict
    ms: float
    ms_db: float
    ms_hz: float
    radius: float
    stable: bool
    act_periodic: dict = field(default_factory=dict)  # max |periodic part| per actuator (m)


def state_covariance(g: StateSpace, Wcov: np.ndarray) -> np.ndarray:
    """Stationary covariance of x[k+1] = A x + B w, cov(w) = Wcov, by a Lyapunov solve in
    diagonally balanced coordinates (an exact similarity), symmetrized."""
    _, (sca, _) = sla.matrix_balance(g.A, permute=False, separate=True)
    A = (g.A * sca[None, :]) / sca[:, None]
    B = g.B / sca[:, None]
    Qm = B @ Wcov @ B.T
    P = sla.solve_discrete_lyapunov(A, Qm, method="bilinear")
    P = 0.5 * (P + P.T)
    return P * sca[:, None] * sca[None, :]


def noise_covariance(L: Lifted) -> np.ndarray:
    """Covariance of every output of the lifted loop under the fine-step noise."""
    g = L.sys
    i = L.inputs["w"]
    Wc = np.diag(L.noise_var)
    gw = StateSpace(g.A, g.B[:, i], g.C, g.D[:, i], g.dt)
    P = state_covariance(gw, Wc)
    return gw.C @ P @ gw.C.T + gw.D @ Wc @ gw.D.T


def rro_response(L: Lifted, rro: np.ndarray) -> np.ndarray:
    """Periodic steady state of every output under the RRO: shape (outputs, N sectors)."""
    N = rro.size
    k = np.arange(N // 2 + 1)
    w = 2 * np.pi * k / (N * L.sys.dt)
    i = L.inputs["rro"]
    g = L.sys
    T = freqresp(StateSpace(g.A, g.B[:, i], g.C, g.D[:, i], g.dt), w)[:, :, 0]  # (K, p)
    R = np.fft.rfft(rro)
    return np.fft.irfft(T.T * R[None, :], n=N, axis=1)


def sensitivity_peak(L: Lifted, grid: bool = True) -> tuple[float, float]:
    """(Ms, frequency in Hz) of RRO -> PES: Hamiltonian value, and (``grid``) the value on a
    dense log grid packed around the lightly damped poles and refined, if it is larger."""
    S = L.block("pes", "rro")
    val, w = hinf_norm(S)
    if grid:
        gval, gw = hinf_norm_grid(S, n=3000)
        if gval > val:
            val, w = gval, gw
    return float(val), float(w / (2 * np.pi))


def loop_figures(
    L: Lifted, rro: np.ndarray, track_pitch: float, names, grid: bool = True
) -> Figures:
    """All figures of one lifted loop (see the module docstring).

    Parameters
    ----------
    L : Lifted
        The lifted closed loop (inputs w and rro; outputs pes, e_fine, y_<actuator>).
    rro : numpy.ndarray
        The RRO profile, one value per sector (m).
    track_pitch : float
        The track pitch (m), for the figures in % Tp.
    names : list of str
        The actuator names.
    grid : bool
        Also evaluate Ms on a packed grid and keep the larger value (``sensitivity_peak``).

    Returns
    -------
    Figures
    """
    radius = float(np.max(np.abs(L.sys.poles())))
    if radius >= 1.0:
        nan = float("nan")
        return Figures(nan, nan, nan, {}, {}, nan, nan, nan, radius, False)
    # an output the noise does not reach (an actuator nothing drives) has a variance of
    # roundoff size and either sign: clipped at 0
    cov = np.maximum(np.diag(noise_covariance(L)), 0.0)
    per = rro_response(L, rro)
    o = L.outputs

    def sig2(sl):
        p = per[sl]
        return float(np.mean(cov[sl]) + np.mean((p - p.mean()) ** 2))

    s_fine = np.sqrt(sig2(o["e_fine"]))
    s_pes = np.sqrt(sig2(o["pes"]))
    act_s, act_pk, act_per = {}, {}, {}
    for nme in names:
        sl = o[f"y_{nme}"]
        act_s[nme] = np.sqrt(sig2(sl))
        act_per[nme] = float(np.max(np.abs(per[sl])))
        act_pk[nme] = act_per[nme] + PEAK_K * float(np.sqrt(np.max(cov[sl])))
    ms, hz = sensitivity_peak(L, grid)
    return Figures(
        3 * s_fine,
        300 * s_fine / track_pitch,
        300 * s_pes / track_pitch,
        act_s,
        act_pk,
        ms,
        20 * np.log10(ms),
        hz,
        radius,
        True,
        act_per,
    )
