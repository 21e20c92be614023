"""Weights of section 2.2: W_base (eq. 4), W_peak (eq. 5) and W = W_base W_peak (eq. 6)."""

from __future__ import annotations

import numpy as np

from dobgen.errors import DesignError
from dobgen.lti import StateSpace, c2d, series, tf2ss
from dobgen.spec.schema import PeakSpec, WeightSpec

__all__ = [
    "build_weight",
    "discrete_weight",
    "w_base_tf",
    "w_peak_tf",
]


def w_base_tf(upper_db: float, lower_db: float, wb: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 4: ((s / M^(1/n) + wB) / (s + wB A^(1/n)))^n with M, A from dB values.

    |W_base| -> 1/A at low frequency and 1/M at high frequency, so 1/W_base
    goes from A (the attenuation floor) to M (the allowed amplification).
    """
    M = 10 ** (upper_db / 20)
    A = 10 ** (lower_db / 20)
    num1 = np.array([1 / M ** (1 / n), wb])
    den1 = np.array([1.0, wb * A ** (1 / n)])
    num, den = np.array([1.0]), np.array([1.0])
    for _ in range(n):
        num, den = np.polymul(num, num1), np.polymul(den, den1)
    return num, den


def w_peak_tf(p: PeakSpec) -> tuple[np.ndarray, np.ndarray]:
    """One factor of eq. 5: (s^2 + 2 z w s + w^2) / (s^2 + 2 g z w s + w^2).

    At s = j w the factor's gain is 1/g, so 1/W_peak has depth g = 10^(depth_db/20).
    """
    g = 10 ** (p.depth_db / 20)
    w, z = p.w_rad_s, p.zeta
    return np.array([1.0, 2 * z * w, w * w]), np.array([1.0, 2 * g * z * w, w * w])


def build_weight(ws: WeightSpec) -> StateSpace:
    """W = W_base * prod W_peak,i as one state-space system."""
    parts = [tf2ss(*w_base_tf(ws.upper_db, ws.lower_db, ws.bandwidth_rad_s, ws.order))]
    parts += [tf2ss(*w_peak_tf(p)) for p in ws.peaks]
    f = getattr(ws, "factor", None)
    if f is not None:  # an extra factor given as a state space (weight.factor)
        parts.append(StateSpace(np.array(f.A), np.array(f.B), np.array(f.C), np.array(f.D)))
    return series(*parts)


def discrete_weight(ws: WeightSpec, fs: float) -> StateSpace:
    """W in discrete time at ``fs``: each section Tustin-discretized with the prewarp at its own
    frequency (W_base at its bandwidth, each W_peak at its centre), so that a narrowband peak
    lands exactly where the spec puts it (one prewarp for the whole weight moved a 480 Hz peak
    to 477 Hz at 10.68 kHz)."""
    parts = [
        c2d(
            tf2ss(*w_base_tf(ws.upper_db, ws.lower_db, ws.bandwidth_rad_s, ws.order)),
            fs,
            "tustin",
            prewarp_rad_s=ws.bandwidth_rad_s,
        )
    ]
    for p in ws.peaks:
        if p.w_rad_s >= np.pi * fs:
            raise DesignError(
                f"weight peak at {p.w_rad_s / 2 / np.pi:g} Hz is at or above Nyquist "
                f"({fs / 2:g} Hz): it cannot be discretized"
            )
        parts.append(c2d(tf2ss(*w_peak_tf(p)), fs, "tustin", prewarp_rad_s=p.w_rad_s))
    f = getattr(ws, "factor", None)
    if f is not None:  # an extra state-space factor: prewarped at the base bandwidth
        parts.append(
            c2d(
                StateSpace(np.array(f.A), np.array(f.B), np.array(f.C), np.array(f.D)),
                fs,
                "tustin",
                prewarp_rad_s=ws.bandwidth_rad_s,
            )
        )
    return series(*parts)
