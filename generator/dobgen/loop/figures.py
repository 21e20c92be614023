"""Classical loop figures from a SISO open-loop system L (continuous or discrete).

Definitions (all evaluated on the given L, negative feedback u = -C y):

* ``fc_hz``  lowest gain-crossover frequency (|L| crosses 1 going down).
* ``pm_deg`` phase margin at the worst gain crossover: at each crossover the angle of L from
  -180 deg, wrapped into [-180, 180); the one of least magnitude (python-control's
  ``stability_margins`` rule).  ``pm_fc_deg`` is the one at fc.
* ``gm_db``  smallest gain (increase) margin over the phase crossovers where |L| < 1.
* ``ms_db``  peak of |S| = |1/(1+L)|.
* ``fs_hz``  sensitivity bandwidth: the first 0 dB up-crossing of |S|.

The frequency grid is a log sweep plus a dense cluster around every pole of L and of S
(:func:`dobgen.lti.peak_grid`), so a crossing or a peak inside a resonance of zeta = 0.001
is sampled.  Ms is computed two independent ways: the H-infinity norm of the state-space S
by Hamiltonian level sets, and the refined sweep of 1 / |1 + L| evaluated from the product of
the factor responses when the caller gives them (``factors``), else from L's own realization.
When the two disagree by more than ``MS_AGREE_DB`` the figure is not established: ``ms_db`` is
NaN and ``ms_check`` says why.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from dobgen.lti import StateSpace, hinf_norm, peak_grid, refine_peaks, siso

__all__ = [
    "LoopFigures",
    "MS_AGREE_DB",
    "closed_loop_stable",
    "default_grid",
    "loop_figures",
    "ms_two_ways",
    "sensitivity",
]

MS_AGREE_DB = 0.02


@dataclass(frozen=True)
class LoopFigures:
    fc_hz: float
    gm_db: float
    pm_deg: float
    fs_hz: float
    ms_db: float
    stable: bool
    ms_hz: float = float("nan")
    ms_check: dict = field(default_factory=dict, compare=False)
    pm_fc_deg: float = float("nan")  # the phase margin at fc (pm_deg: at the worst crossover)

    def as_dict(self) -> dict:
        return {
            "fc_hz": self.fc_hz,
            "gm_db": self.gm_db,
            "pm_deg": self.pm_deg,
            "fs_hz": self.fs_hz,
            "ms_db": self.ms_db,
        }


def default_grid(L: StateSpace, n: int = 3000) -> np.ndarray:
    """Angular frequencies from 0.1 Hz to 100 kHz (continuous) or to Nyquist (discrete), plus a
    dense cluster around every pole of L and of its sensitivity."""
    hi = 2 * np.pi * 1e5 if not L.dt else np.pi / L.dt * (1 - 1e-9)
    lo = 2 * np.pi * 0.1
    w = [peak_grid(L, n, lo, hi)]
    S = sensitivity(L)
    if S is not None:
        w.append(peak_grid(S, 16, lo, hi))
    w = np.unique(np.concatenate(w))
    return w[(w >= lo) & (w <= hi)]


def sensitivity(L: StateSpace) -> StateSpace | None:
    """S = 1 / (1 + L) as a state-space system (None when 1 + D = 0)."""
    d = float(L.D[0, 0])
    if abs(1.0 + d) < 1e-14:
        return None
    e = 1.0 / (1.0 + d)
    return StateSpace(L.A - e * L.B @ L.C, e * L.B, -e * L.C, np.array([[e]]), L.dt)


def closed_loop_stable(L: StateSpace) -> bool:
    """Stability of the unity negative feedback loop around the strictly proper L."""
    S = sensitivity(L)
    return S is not None and S.is_stable()


def _crossings(w, f):
    """Index i such that f changes sign between w[i] and w[i+1]."""
    s = np.sign(f)
    return np.nonzero(s[:-1] * s[1:] < 0)[0]


def _sweep_peak(resp_fn, w, Sw) -> tuple[float, float]:
    """Largest |S| on the grid, refined (grid zoom) at every local maximum."""
    return refine_peaks(
        lambda x: 1.0 / np.abs(1.0 + resp_fn(x)), w, Sw, peaks=12, rounds=4, points=21
    )


def ms_two_ways(
    L: StateSpace, w: np.ndarray, resp: np.ndarray, factors=None
) -> tuple[float, float, dict]:
    """Ms (dB) and its frequency (Hz): Hamiltonian H-inf norm of S against the refined sweep."""
    fn = factors if factors is not None else (lambda x: siso(L, x))
    Sw = 1.0 / np.abs(1.0 + (fn(w) if factors is not None else resp))
    sweep, wsw = _sweep_peak(fn, w, Sw)
    S = sensitivity(L)
    ham, wh = hinf_norm(S) if S is not None and S.is_stable() else (float("nan"), float("nan"))
    d_sweep = 20 * np.log10(sweep)
    how = "product of factor responses" if factors is not None else "L's realization"
    if not np.isfinite(ham):  # unstable loop: the peak of |S| on the sweep (no H-inf norm)
        return (
            d_sweep,
            wsw / (2 * np.pi),
            {
                "verdict": "not established",
                "sweep_db": d_sweep,
                "detail": "closed loop unstable: only the sweep value",
            },
        )
    d_ham = 20 * np.log10(ham)
    ok = abs(d_ham - d_sweep) <= MS_AGREE_DB
    chk = {
        "verdict": "yes" if ok else "not established",
        "hamiltonian_db": d_ham,
        "sweep_db": d_sweep,
        "detail": f"Hamiltonian H-inf norm of S {d_ham:.3f} dB at {wh / 2 / np.pi:.1f} Hz; "
        "refined sweep "
        f"({how}) {d_sweep:.3f} dB at {wsw / 2 / np.pi:.1f} Hz",
    }
    return (d_ham if ok else float("nan")), wh / (2 * np.pi), chk


def loop_figures(L: StateSpace, w: np.ndarray | None = None, factors=None) -> LoopFigures:
    """Loop figures of L; ``factors`` (optional) maps angular frequencies to L's response computed
    from the separate factors (e.g. -P Cu) for the independent Ms evaluation."""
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
    pms = [(np.degrees(np.angle(ev(x))) % 360.0) - 180.0 for x, _ in gc]  # in [-180, 180)
    pm = min(pms, key=abs, default=np.inf)  # the worst crossover
    at_fc = [p for (x, _), p in zip(gc, pms) if abs(x / (2 * np.pi) - fc) <= 1e-12 * fc]
    pm_fc = at_fc[0] if at_fc else np.inf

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
    ms, ms_hz, chk = ms_two_ways(L, w, resp, factors)
    S = 1.0 / np.abs(1.0 + resp)
    up = [i for i in _crossings(w, S - 1.0) if S[i] < 1.0]
    fs = np.nan
    if up:
        i = up[0]
        fs = brentq(lambda t: 1.0 / abs(1.0 + ev(t)) - 1.0, w[i], w[i + 1], xtol=1e-9 * w[i]) / (
            2 * np.pi
        )
    return LoopFigures(
        float(fc),
        float(gm),
        float(pm),
        float(fs),
        float(ms),
        closed_loop_stable(L),
        float(ms_hz),
        chk,
        float(pm_fc),
    )
