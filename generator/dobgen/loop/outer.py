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

from dobgen.app import progress
from dobgen.errors import DesignError
from dobgen.loop.figures import LoopFigures, loop_figures
from dobgen.lti import StateSpace, c2d, series
from dobgen.spec.schema import OuterLoopSpec, PolePair, RealPole

__all__ = [
    "OuterLoop",
    "REST_MULTIPLES",
    "REST_ZETA",
    "TARGET_TOL",
    "check_crossover",
    "controller",
    "describe_poles",
    "design_outer_loop",
    "discrete_outer_loop",
    "dominant_poles",
    "loop_gain",
    "place",
]

# Tolerances the targets search must meet (fc relative, GM dB, PM deg, Ms dB).
TARGET_TOL = {"fc_rel": 0.01, "gm_db": 0.3, "pm_deg": 1.0, "ms_db": 0.1}
# The poles beyond the dominant ones sit at these multiples of the dominant frequency (targets
# search).
REST_MULTIPLES = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0)
REST_ZETA = 0.7

Pole = PolePair | RealPole


@dataclass(frozen=True, eq=False)
class OuterLoop:
    """The estimator-based outer loop designed on the nominal plant: the controller ``C``
    (y -> u_C, the minus sign included: u_C = C y), the state-feedback gain ``K`` and the
    estimator gain ``L`` with the poles each places, and the loop figures on the full plant."""

    C: StateSpace  # y -> u_C (includes the minus sign: u_C = C y)
    K: np.ndarray  # state-feedback gain (1 x n)
    L: np.ndarray  # estimator gain (n x 1)
    controller_poles: tuple[Pole, ...]
    estimator_poles: tuple[Pole, ...]
    figures: LoopFigures  # on the full plant P


def _roots(poles) -> np.ndarray:
    return np.array([r for p in poles for r in p.roots()], dtype=complex)


def _acker(A: np.ndarray, b: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """Ackermann's formula."""
    n = A.shape[0]
    Ctrb = np.column_stack([np.linalg.matrix_power(A, k) @ b for k in range(n)])
    if np.linalg.matrix_rank(Ctrb) < n:
        raise DesignError(
            "the nominal model is not controllable/observable: pole placement impossible"
        )
    coeffs = np.real(np.poly(roots))
    phi = sum(c * np.linalg.matrix_power(A, n - k) for k, c in enumerate(coeffs))
    e = np.zeros((1, n))
    e[0, -1] = 1.0
    return e @ np.linalg.solve(Ctrb, phi)


def place(A: np.ndarray, B: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """K such that eig(A - B K) = roots (single input)."""
    if len(roots) != A.shape[0]:
        raise DesignError(f"{len(roots)} poles given for a model of order {A.shape[0]}")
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


def describe_poles(poles) -> str:
    """The poles as a user reads them (frequencies in Hz)."""
    return "[" + "; ".join(p.describe() for p in poles) + "]"


def design_outer_loop(P: StateSpace, Pn: StateSpace, spec: OuterLoopSpec) -> OuterLoop:
    if spec.method == "poles":
        n = sum(p.order for p in spec.controller_poles)
        if n != Pn.n:
            raise DesignError(
                f"outer_loop: the poles add up to order {n} but the nominal model has order {Pn.n}"
            )
        ol = _design(P, Pn, spec.controller_poles, spec.estimator_poles)
        if not ol.figures.stable:
            raise DesignError(
                "the outer loop with the given poles does not stabilize the full plant P "
                f"(controller poles {describe_poles(ol.controller_poles)}, estimator poles "
                f"{describe_poles(ol.estimator_poles)})"
            )
        return ol
    return _search(P, Pn, spec)


def check_crossover(ol: OuterLoop, fs: float) -> None:
    """The loop that runs must cross over below half the sample rate (checked before any
    synthesis)."""
    fc = ol.figures.fc_hz
    if np.isfinite(fc) and fc >= fs / 2:
        raise DesignError(
            f"the outer loop crosses over at {fc:.4g} Hz, at or above half the sample rate "
            f"({fs / 2:g} Hz): sample_rate_hz must exceed twice the crossover (in practice 6-20 "
            f"times it); place the controller poles lower or raise sample_rate_hz"
        )


def dominant_poles(w: float, zeta: float | None, n: int) -> tuple[Pole, ...]:
    """n poles: a dominant pair (w, zeta) (a real pole at w when n = 1), the rest at multiples of w.

    The rest are pairs with zeta = REST_ZETA at 2 w, 3 w, ... and one real pole when n is odd.
    """
    if n == 1:
        return (RealPole(w),)
    out: list[Pole] = [PolePair(w, zeta)]
    m, k = n - 2, 0
    while m > 0:
        f = w * REST_MULTIPLES[min(k, len(REST_MULTIPLES) - 1)]
        if m >= 2:
            out.append(PolePair(f, REST_ZETA))
            m -= 2
        else:
            out.append(RealPole(f))
            m -= 1
        k += 1
    return tuple(out)


def _starts(pair: bool):
    """Starting points and bounds of the search (log frequency ratios, damping ratios)."""
    if pair:
        starts = (
            [np.log(0.6), 0.7, np.log(2.5), 0.7],
            [np.log(0.8), 0.5, np.log(4.0), 0.5],
            [np.log(0.5), 0.9, np.log(1.5), 0.9],
            [np.log(1.0), 0.6, np.log(3.0), 1.0],
        )
        bounds = ([np.log(0.05), 0.05, np.log(0.2), 0.05], [np.log(5.0), 2.0, np.log(20.0), 3.0])
    else:
        starts = (
            [np.log(0.6), np.log(2.5)],
            [np.log(1.0), np.log(4.0)],
            [np.log(0.3), np.log(1.5)],
            [np.log(2.0), np.log(8.0)],
        )
        bounds = ([np.log(0.01), np.log(0.05)], [np.log(20.0), np.log(50.0)])
    return starts, bounds


def _unreachable(ol: OuterLoop, want, got, used) -> DesignError:
    names = ("fc", "GM", "PM", "Ms")
    units = (" Hz", " dB", " deg", " dB")
    fmt = lambda v, i: f"{names[i]} {v:.4g}{units[i]}"  # noqa: E731
    wanted = ", ".join(fmt(want[i], i) for i in range(4) if used[i])
    reached = ", ".join(fmt(got[i], i) for i in range(4))
    return DesignError(
        "outer-loop targets not reachable with estimator-based state feedback on this plant: "
        f"wanted {wanted}; best found {reached}"
        f"{'' if ol.figures.stable else ' (the loop is unstable)'} with controller poles "
        f"{describe_poles(ol.controller_poles)} and estimator poles "
        f"{describe_poles(ol.estimator_poles)} "
        "(tolerances 1 % / 0.3 dB / 1 deg / 0.1 dB); relax the targets, or give "
        "outer_loop.method = "
        f'"poles" (for example these poles, adjusted)'
    )


def _search(P, Pn, spec: OuterLoopSpec) -> OuterLoop:
    """Search the dominant controller and estimator poles for the crossover, PM (and GM, Ms)
    targets.

    Any nominal order: the dominant pair of each (a real pole for a first-order nominal model)
    is searched, the other poles sit at fixed multiples of its frequency (:func:`dominant_poles`).
    """
    n = Pn.n
    wc = spec.crossover_rad_s
    want = np.array(
        [
            wc / (2 * np.pi),
            np.nan if spec.gain_margin_db is None else spec.gain_margin_db,
            spec.phase_margin_deg,
            np.nan if spec.sensitivity_peak_db is None else spec.sensitivity_peak_db,
        ]
    )
    used = np.isfinite(want)
    tgt = want[used]
    scale = np.array(
        [
            want[0] * TARGET_TOL["fc_rel"],
            TARGET_TOL["gm_db"],
            TARGET_TOL["pm_deg"],
            TARGET_TOL["ms_db"],
        ]
    )[used]
    pair = n >= 2

    def unpack(x):
        if pair:
            return dominant_poles(wc * np.exp(x[0]), x[1], n), dominant_poles(
                wc * np.exp(x[2]), x[3], n
            )
        return dominant_poles(wc * np.exp(x[0]), None, n), dominant_poles(
            wc * np.exp(x[1]), None, n
        )

    def figures(ol):
        f = ol.figures
        return np.array([f.fc_hz, f.gm_db, f.pm_deg, f.ms_db])

    def resid(x):
        try:
            ol = _design(P, Pn, *unpack(x))
        except (DesignError, ValueError, ArithmeticError, np.linalg.LinAlgError):
            return np.full(len(tgt), 1e3)
        v = figures(ol)[used]
        if not ol.figures.stable or not np.all(np.isfinite(v)):
            return np.full(len(tgt), 1e3)
        return (v - tgt) / scale

    starts, bounds = _starts(pair)
    best, costs = None, []
    with progress.bar("outer-loop target search", total=len(starts)) as advance:
        for x0 in starts:
            r = least_squares(
                resid, x0, bounds=bounds, diff_step=1e-4, xtol=1e-10, ftol=1e-10, max_nfev=60
            )
            advance()
            if best is None or r.cost < best.cost:
                best = r
            if np.all(np.abs(r.fun) <= 1.0):
                break
            # two starts ending in the same minimum, short of the targets: the targets are out of
            # reach
            if any(abs(c - r.cost) <= 1e-3 * max(c, 1e-12) for c in costs):
                break
            costs.append(r.cost)
    try:
        ol = _design(P, Pn, *unpack(best.x))
    except (DesignError, ValueError, ArithmeticError, np.linalg.LinAlgError) as e:
        raise DesignError(
            f"outer-loop target search found no usable poles for this plant ({e}); "
            f'give outer_loop.method = "poles"'
        ) from None
    got = figures(ol)
    if not ol.figures.stable or not np.all(np.abs((got[used] - tgt) / scale) <= 1.0):
        raise _unreachable(ol, want, got, used)
    return ol


def discrete_outer_loop(
    ol: OuterLoop, Pn: StateSpace, fs: float, form: str, delay: int = 0
) -> StateSpace:
    """The outer loop that runs at ``fs``: y[k] -> u_C[k] (discrete, u_C = C y convention).

    * ``current``: estimator-based state feedback redesigned on the ZOH nominal model
      with the continuous poles mapped by z = exp(s T); current estimator
      x_bar = x_hat + Lc (y - H x_hat), u = -K x_bar, x_hat+ = Phi x_bar + Gamma u.
    * ``prediction``: the same with the prediction estimator x_hat+ = Phi x_hat + Gamma u + Lp (y -
    H x_hat).
    * ``tustin``: the continuous C discretized with the bilinear map.

    With ``delay`` = 1 the estimator forms are designed on the nominal model augmented
    with the one-sample input delay (state u[k-1]); the extra controller and estimator
    poles are placed at z = 0 (deadbeat), the others are the mapped continuous poles.
    """
    if form == "tustin":
        return c2d(ol.C, fs, "tustin")
    if form not in ("current", "prediction"):
        raise DesignError(
            f"unknown discrete outer-loop form {form!r}; valid: current, prediction, tustin"
        )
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
