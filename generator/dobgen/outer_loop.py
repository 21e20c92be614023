"""Outer-loop controller C (eqs. 19-20): estimator-based state feedback by pole placement.

Sign convention (the consistent one; eq. 10 as printed gives positive feedback):
    x_C' = (A_n - B_n K - L C_n) x_C + L y,   u_C = -K x_C,
so B_C = +L, C_C = -K, D_C = 0, and the plant input is u = u_C - u_DO + w.
The loop gain with negative-feedback convention is L_o = P * K (sI - A_C)^-1 L.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .errors import DesignError
from .loop_metrics import LoopFigures, loop_figures
from .lti import StateSpace, series
from .spec import OuterLoopSpec, PolePair

# Tolerances the targets search must meet (fc relative, GM dB, PM deg, Ms dB).
TARGET_TOL = {"fc_rel": 0.01, "gm_db": 0.3, "pm_deg": 1.0, "ms_db": 0.1}


@dataclass(frozen=True, eq=False)
class OuterLoop:
    C: StateSpace            # y -> u_C (includes the minus sign: u_C = C y)
    K: np.ndarray            # state-feedback gain (1 x n)
    L: np.ndarray            # estimator gain (n x 1)
    controller_poles: tuple[PolePair, ...]
    estimator_poles: tuple[PolePair, ...]
    figures: LoopFigures     # on the full plant P


def _roots(pairs) -> np.ndarray:
    r = []
    for p in pairs:
        if p.zeta < 1.0:
            wd = p.w_rad_s * np.sqrt(1.0 - p.zeta ** 2)
            r += [complex(-p.zeta * p.w_rad_s, wd), complex(-p.zeta * p.w_rad_s, -wd)]
        else:
            d = p.w_rad_s * np.sqrt(p.zeta ** 2 - 1.0)
            r += [-p.zeta * p.w_rad_s + d, -p.zeta * p.w_rad_s - d]
    return np.array(r)


def _acker(A: np.ndarray, b: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """Ackermann's formula, in a diagonally scaled basis for conditioning."""
    n = A.shape[0]
    # scale states so that A's entries are comparable
    d = np.ones(n)
    for i in range(1, n):
        d[i] = d[i - 1] * max(abs(A[i, i - 1]) if abs(A[i, i - 1]) > 0 else 1.0, 1e-300)
    Ctrb = np.column_stack([np.linalg.matrix_power(A, k) @ b for k in range(n)])
    if np.linalg.matrix_rank(Ctrb) < n:
        raise DesignError("the nominal model is not controllable/observable: pole placement impossible")
    coeffs = np.real(np.poly(roots))
    phi = sum(c * np.linalg.matrix_power(A, n - k) for k, c in enumerate(coeffs))
    e = np.zeros((1, n))
    e[0, -1] = 1.0
    return e @ np.linalg.solve(Ctrb, phi)


def place(A: np.ndarray, B: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """K such that eig(A - B K) = roots (single input)."""
    K = _acker(A, B, roots)
    got = np.sort_complex(np.linalg.eigvals(A - B @ K))
    want = np.sort_complex(roots)
    if not np.allclose(got, want, rtol=1e-6, atol=1e-9 * np.max(np.abs(want))):
        raise DesignError(f"pole placement inaccurate: wanted {want}, got {got}")
    return K


def controller(Pn: StateSpace, cp, ep) -> tuple[StateSpace, np.ndarray, np.ndarray]:
    K = place(Pn.A, Pn.B, _roots(cp))
    L = place(Pn.A.T, Pn.C.T, _roots(ep)).T
    Ac = Pn.A - Pn.B @ K - L @ Pn.C
    return StateSpace(Ac, L, -K, np.zeros((1, 1))), K, L


def loop_gain(P: StateSpace, C: StateSpace) -> StateSpace:
    """Negative-feedback loop gain L = -C P (C already carries u = C y)."""
    g = series(P, C)
    return StateSpace(g.A, g.B, -g.C, -g.D, g.dt)


def _design(P, Pn, cp, ep) -> OuterLoop:
    C, K, L = controller(Pn, cp, ep)
    return OuterLoop(C, K, L, tuple(cp), tuple(ep), loop_figures(loop_gain(P, C)))


def design_outer_loop(P: StateSpace, Pn: StateSpace, spec: OuterLoopSpec) -> OuterLoop:
    if spec.method == "poles":
        ol = _design(P, Pn, spec.controller_poles, spec.estimator_poles)
        if not ol.figures.stable:
            raise DesignError("the outer loop with the given poles does not stabilize the full plant P")
        return ol
    return _search(P, Pn, spec)


def _search(P, Pn, spec: OuterLoopSpec) -> OuterLoop:
    wc = spec.crossover_rad_s
    tgt = np.array([wc / (2 * np.pi), spec.gain_margin_db, spec.phase_margin_deg, spec.sensitivity_peak_db])
    scale = np.array([tgt[0] * TARGET_TOL["fc_rel"], TARGET_TOL["gm_db"], TARGET_TOL["pm_deg"], TARGET_TOL["ms_db"]])

    def unpack(x):
        return (PolePair(wc * np.exp(x[0]), x[1]),), (PolePair(wc * np.exp(x[2]), x[3]),)

    def resid(x):
        try:
            ol = _design(P, Pn, *unpack(x))
        except (DesignError, ValueError, np.linalg.LinAlgError):
            return np.full(4, 1e3)
        f = ol.figures
        v = np.array([f.fc_hz, f.gm_db, f.pm_deg, f.ms_db])
        if not f.stable or not np.all(np.isfinite(v)):
            return np.full(4, 1e3)
        return (v - tgt) / scale

    best = None
    for x0 in ([np.log(0.6), 0.7, np.log(2.5), 0.7], [np.log(0.8), 0.5, np.log(4.0), 0.5],
               [np.log(0.5), 0.9, np.log(1.5), 0.9], [np.log(1.0), 0.6, np.log(3.0), 1.0]):
        r = least_squares(resid, x0, bounds=([np.log(0.05), 0.05, np.log(0.2), 0.05],
                                             [np.log(5.0), 2.0, np.log(20.0), 3.0]),
                          diff_step=1e-4, xtol=1e-10, ftol=1e-10, max_nfev=60)
        if best is None or r.cost < best.cost:
            best = r
        if np.all(np.abs(r.fun) <= 1.0):
            break
    ol = _design(P, Pn, *unpack(best.x))
    f = ol.figures
    got = np.array([f.fc_hz, f.gm_db, f.pm_deg, f.ms_db])
    if not f.stable or not np.all(np.abs((got - tgt) / scale) <= 1.0):
        raise DesignError(
            "outer-loop targets not reachable with estimator-based state feedback on this plant: "
            f"wanted fc {tgt[0]:.1f} Hz, GM {tgt[1]:.2f} dB, PM {tgt[2]:.2f} deg, Ms {tgt[3]:.2f} dB; "
            f"best found fc {got[0]:.1f} Hz, GM {got[1]:.2f} dB, PM {got[2]:.2f} deg, Ms {got[3]:.2f} dB "
            f"(tolerances 1 % / 0.3 dB / 1 deg / 0.1 dB); give outer_loop.method = \"poles\" instead")
    return ol


def discrete_outer_loop(ol: OuterLoop, Pn: StateSpace, fs: float, form: str, delay: int = 0) -> StateSpace:
    """The outer loop that runs at ``fs``: y[k] -> u_C[k] (discrete, u_C = C y convention).

    * ``current``: estimator-based state feedback redesigned on the ZOH nominal model
      with the continuous poles mapped by z = exp(s T); current estimator
      x_bar = x_hat + Lc (y - H x_hat), u = -K x_bar, x_hat+ = Phi x_bar + Gamma u.
    * ``prediction``: the same with the prediction estimator x_hat+ = Phi x_hat + Gamma u + Lp (y - H x_hat).
    * ``tustin``: the continuous C discretized with the bilinear map.

    With ``delay`` = 1 the estimator forms are designed on the nominal model augmented
    with the one-sample input delay (state u[k-1]); the extra controller and estimator
    poles are placed at z = 0 (deadbeat), the others are the mapped continuous poles.
    """
    from .lti import c2d
    if form == "tustin":
        return c2d(ol.C, fs, "tustin")
    if form not in ("current", "prediction"):
        raise DesignError(f"unknown discrete outer-loop form {form!r}; valid: current, prediction, tustin")
    T = 1.0 / fs
    Pd = c2d(Pn, fs, "zoh")
    Phi, Gam, H = Pd.A, Pd.B, Pd.C
    zk = np.exp(_roots(ol.controller_poles) * T)
    ze = np.exp(_roots(ol.estimator_poles) * T)
    if delay:
        n0 = Phi.shape[0]
        Phi = np.block([[Phi, Gam], [np.zeros((1, n0)), np.zeros((1, 1))]])
        Gam = np.vstack([np.zeros((n0, 1)), np.ones((1, 1))])
        H = np.hstack([H, np.zeros((1, 1))])
        zk, ze = np.append(zk, 0.0), np.append(ze, 0.0)
    K = place(Phi, Gam, zk)
    Lp = place(Phi.T, H.T, ze).T
    n = Phi.shape[0]
    if form == "prediction":
        A = Phi - Gam @ K - Lp @ H
        return StateSpace(A, Lp, -K, np.zeros((1, 1)), T)
    if delay:
        # Phi is singular (deadbeat delay state): Lc solves Phi Lc = Lp in the least-squares sense
        # only if consistent; the current form then uses the prediction gain directly.
        Lc = np.linalg.lstsq(Phi, Lp, rcond=None)[0]
        if not np.allclose(Phi @ Lc, Lp, rtol=1e-9, atol=1e-12 * np.abs(Lp).max()):
            A = Phi - Gam @ K - Lp @ H
            return StateSpace(A, Lp, -K, np.zeros((1, 1)), T)
    else:
        Lc = np.linalg.solve(Phi, Lp)
    M = np.eye(n) - Lc @ H
    A = (Phi - Gam @ K) @ M
    B = (Phi - Gam @ K) @ Lc
    return StateSpace(A, B, -K @ M, -K @ Lc, T)
