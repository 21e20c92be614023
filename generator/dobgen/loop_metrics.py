"""Classical loop figures from a SISO open-loop system L (continuous or discrete).

Definitions (all evaluated on the given L, negative feedback u = -C y):

* ``fc_hz``  lowest gain-crossover frequency (|L| crosses 1 going down).
* ``pm_deg`` smallest phase margin over all gain crossovers.
* ``gm_db``  smallest gain (increase) margin over the phase crossovers where |L| < 1.
* ``ms_db``  peak of |S| = |1/(1+L)|.
* ``fs_hz``  sensitivity bandwidth: the first 0 dB up-crossing of |S|.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .lti import StateSpace, siso


@dataclass(frozen=True)
class LoopFigures:
    fc_hz: float
    gm_db: float
    pm_deg: float
    fs_hz: float
    ms_db: float
    stable: bool

    def as_dict(self) -> dict:
        return {"fc_hz": self.fc_hz, "gm_db": self.gm_db, "pm_deg": self.pm_deg,
                "fs_hz": self.fs_hz, "ms_db": self.ms_db}


def default_grid(L: StateSpace, n: int = 20000) -> np.ndarray:
    """Angular frequencies from 0.1 Hz to 100 kHz (continuous) or to Nyquist (discrete)."""
    hi = 2 * np.pi * 1e5 if not L.dt else np.pi / L.dt * (1 - 1e-9)
    return np.geomspace(2 * np.pi * 0.1, hi, n)


def closed_loop_stable(L: StateSpace) -> bool:
    """Stability of the unity negative feedback loop around the strictly proper L."""
    d = float(L.D[0, 0])
    Acl = L.A - L.B @ L.C / (1.0 + d)
    return StateSpace(Acl, L.B, L.C, L.D, L.dt).is_stable()


def _crossings(w, f):
    """Index i such that f changes sign between w[i] and w[i+1]."""
    s = np.sign(f)
    return np.nonzero(s[:-1] * s[1:] < 0)[0]


def loop_figures(L: StateSpace, w: np.ndarray | None = None) -> LoopFigures:
    w = default_grid(L) if w is None else w
    resp = siso(L, w)
    ev = lambda x: complex(siso(L, np.array([x]))[0])  # noqa: E731
    mag = np.abs(resp)

    # gain crossovers
    gc = []
    for i in _crossings(w, mag - 1.0):
        x = brentq(lambda t: abs(ev(t)) - 1.0, w[i], w[i + 1], xtol=1e-9 * w[i])
        gc.append((x, mag[i] > 1.0))
    down = [x for x, is_down in gc if is_down]
    fc = (down[0] if down else (gc[0][0] if gc else np.nan)) / (2 * np.pi)
    pm = min((np.degrees(np.angle(ev(x))) + 180.0 for x, _ in gc), default=np.inf)
    pm = (pm + 180.0) % 360.0 - 180.0 if np.isfinite(pm) else pm

    # phase crossovers: Im L = 0 with Re L < 0
    gm = np.inf
    for i in _crossings(w, resp.imag):
        if resp.real[i] >= 0 and resp.real[i + 1] >= 0:
            continue
        x = brentq(lambda t: ev(t).imag, w[i], w[i + 1], xtol=1e-9 * w[i])
        v = ev(x)
        if v.real < 0 and abs(v) < 1.0:
            gm = min(gm, -20 * np.log10(abs(v)))

    # sensitivity
    S = 1.0 / np.abs(1.0 + resp)
    k = int(np.argmax(S))
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)]
    r = minimize_scalar(lambda t: -1.0 / abs(1.0 + ev(t)), bounds=(lo, hi), method="bounded",
                        options={"xatol": 1e-10 * lo})
    ms = 20 * np.log10(max(S[k], -r.fun))
    up = [i for i in _crossings(w, S - 1.0) if S[i] < 1.0]
    fs = np.nan
    if up:
        i = up[0]
        fs = brentq(lambda t: 1.0 / abs(1.0 + ev(t)) - 1.0, w[i], w[i + 1], xtol=1e-9 * w[i]) / (2 * np.pi)
    return LoopFigures(float(fc), float(gm), float(pm), float(fs), float(ms), closed_loop_stable(L))
