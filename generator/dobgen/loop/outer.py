"""Outer-loop controller C (eqs. 19-20): estimator-based state feedback by pole placement.

Sign convention (the consistent one; eq. 10 as printed gives positive feedback):
    x_C' = (A_n - B_n K - L C_n) x_C + L y,   u_C = -K x_C,
so B_C = +L, C_C = -K, D_C = 0, and the plant input is u = u_C - u_DO + w.
The loop gain with negative-feedback convention is L_o = P * K (sI - A_C)^-1 L.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
    "UnreachableTargets",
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


_NAMES = ("fc", "GM", "PM", "Ms")
_UNITS = (" Hz", " dB", " deg", " dB")
_TOL_TEXT = "tolerances 1 % / 0.3 dB / 1 deg / 0.1 dB"
_FAIL = (DesignError, ValueError, ArithmeticError, np.linalg.LinAlgError)


class UnreachableTargets(DesignError):
    """The outer-loop targets are out of reach of the search.

    Attributes
    ----------
    binding : tuple of str
        The targets the search misses (``fc``, ``GM``, ``PM``, ``Ms``) with the others met.
    never : tuple of str
        The targets no loop the search tried can meet (a GM target on loops without a phase
        crossover, whose gain margin is infinite).
    proposal : OuterLoopSpec or None
        The nearest reachable set of targets the search found (the poles that reach it ride
        along as the search's first start), None when no stable loop was found.
    changes : tuple of str
        The proposal against the spec, one target a line (``PM 75 -> 85.3 deg``).
    """

    def __init__(self, message: str, binding=(), never=(), proposal=None, changes=()):
        super().__init__(message)
        self.binding = tuple(binding)
        self.never = tuple(never)
        self.proposal = proposal
        self.changes = tuple(changes)


def _fmt(v: float, i: int) -> str:
    return f"{_NAMES[i]} {v:.4g}{_UNITS[i]}"


def _rounded(v: float, i: int) -> float:
    """A reached figure at a precision well inside its tolerance (fc 4 digits, 0.01 dB, 0.1 deg)."""
    if i == 0:
        return float(f"{v:.4g}")
    return round(float(v), 1 if i == 2 else 2)


class _Targets:
    """The target search of one spec: residuals over (log frequency ratios, damping ratios)."""

    def __init__(self, P, Pn, spec: OuterLoopSpec):
        self.P, self.Pn, self.spec, self.n = P, Pn, spec, Pn.n
        self.wc = spec.crossover_rad_s
        gm, ms = spec.gain_margin_db, spec.sensitivity_peak_db
        self.want = np.array(
            [
                self.wc / (2 * np.pi),
                np.nan if gm is None else gm,
                spec.phase_margin_deg,
                np.nan if ms is None else ms,
            ]
        )
        self.used = np.isfinite(self.want)
        tol = TARGET_TOL
        self.scale = np.array(
            [self.want[0] * tol["fc_rel"], tol["gm_db"], tol["pm_deg"], tol["ms_db"]]
        )
        self.pair = self.n >= 2
        self.stable_seen = 0  # stable loops evaluated, and those with a phase crossover
        self.gm_seen = 0

    def unpack(self, x):
        n, wc = self.n, self.wc
        if self.pair:
            return dominant_poles(wc * np.exp(x[0]), x[1], n), dominant_poles(
                wc * np.exp(x[2]), x[3], n
            )
        return dominant_poles(wc * np.exp(x[0]), None, n), dominant_poles(
            wc * np.exp(x[1]), None, n
        )

    def hint(self, bounds) -> list | None:
        """The spec's poles (a proposal's witness) as a start, when they fit the search's form."""
        cp, ep = self.spec.controller_poles, self.spec.estimator_poles
        if not cp or not ep:
            return None
        x = []
        for poles in (cp, ep):
            if dominant_poles(poles[0].w_rad_s, getattr(poles[0], "zeta", None), self.n) != tuple(
                poles
            ):
                return None
            x.append(np.log(poles[0].w_rad_s / self.wc))
            if self.pair:
                x.append(poles[0].zeta)
        return list(np.clip(x, bounds[0], bounds[1]))

    def evaluate(self, x) -> tuple[OuterLoop | None, np.ndarray]:
        try:
            ol = _design(self.P, self.Pn, *self.unpack(x))
        except _FAIL:
            return None, np.full(4, np.nan)
        f = ol.figures
        if f.stable:
            self.stable_seen += 1
            self.gm_seen += bool(np.isfinite(f.gm_db))
        return ol, np.array([f.fc_hz, f.gm_db, f.pm_deg, f.ms_db])

    def resid(self, x, used, want, weight=None):
        ol, got = self.evaluate(x)
        v = got[used]
        if ol is None or not ol.figures.stable or not np.all(np.isfinite(v)):
            return np.full(int(used.sum()), 1e3)
        r = (v - want[used]) / self.scale[used]
        return r if weight is None else r * weight[used]

    def misses(self, got, used, want) -> np.ndarray:
        """Per target: the miss in tolerances (0 for a target not used)."""
        r = np.zeros(4)
        r[used] = np.abs((got[used] - want[used]) / self.scale[used])
        return np.where(np.isfinite(r), r, np.inf)

    def minimize(self, used, want, starts, bounds, weight=None, nfev=60):
        best = None
        with progress.bar("outer-loop target search", total=len(starts)) as advance:
            for x0 in starts:
                r = least_squares(
                    self.resid,
                    x0,
                    bounds=bounds,
                    diff_step=1e-4,
                    xtol=1e-10,
                    ftol=1e-10,
                    max_nfev=nfev,
                    args=(used, want, weight),
                )
                advance()
                if best is None or r.cost < best.cost:
                    best = r
                if np.all(np.abs(r.fun) <= 1.0) and weight is None:
                    break
        return best


def _search(P, Pn, spec: OuterLoopSpec) -> OuterLoop:
    """Search the dominant controller and estimator poles for the crossover, PM (and GM, Ms)
    targets.

    Any nominal order: the dominant pair of each (a real pole for a first-order nominal model)
    is searched, the other poles sit at fixed multiples of its frequency (:func:`dominant_poles`).
    Every start is tried before the targets are called unreachable; then :func:`_diagnose`
    names the binding targets and the nearest reachable set (:class:`UnreachableTargets`).
    """
    t = _Targets(P, Pn, spec)
    starts, bounds = _starts(t.pair)
    hint = t.hint(bounds)
    starts = ([hint] if hint is not None else []) + list(starts)
    best = t.minimize(t.used, t.want, starts, bounds)
    ol, got = t.evaluate(best.x)
    if ol is None:
        raise DesignError(
            "outer-loop target search found no usable poles for this plant; "
            'give outer_loop.method = "poles"'
        )
    if ol.figures.stable and np.all(t.misses(got, t.used, t.want) <= 1.0):
        return ol
    raise _diagnose(t, best.x, starts, bounds)


def _never(t: _Targets, used) -> np.ndarray:
    """Targets no loop of the search can meet: GM when no stable loop had a phase crossover."""
    never = np.zeros(4, dtype=bool)
    never[1] = bool(used[1] and t.stable_seen and not t.gm_seen)
    return never


def _single_binding(t: _Targets, x, used, bounds):
    """The one target that binds alone: freed (a small pull), the others are met. Returns
    (index, x) of the smallest relaxation, or None."""
    ol, got = t.evaluate(x)
    miss = t.misses(got, used, t.want)
    found = None
    for i in [j for j in np.argsort(-miss) if used[j] and miss[j] > 1.0][:2]:
        w = np.ones(4)
        w[i] = 0.02
        r = t.minimize(used, t.want, [x], bounds, weight=w, nfev=25)
        ol_i, g = t.evaluate(r.x)
        m = t.misses(g, used, t.want)
        if ol_i is not None and ol_i.figures.stable and np.all(np.delete(m, i) <= 1.0):
            if found is None or m[i] < found[2]:
                found = (i, r.x, m[i])
    return None if found is None else found[:2]


def _proposal(t: _Targets, x, used, keep) -> tuple[np.ndarray, bool]:
    """Targets reached at x: the wanted value where ``keep`` and met, else the reached one
    (rounded); and whether x meets them (the witness)."""
    ol, got = t.evaluate(x)
    prop = np.full(4, np.nan)
    for i in np.flatnonzero(used):
        met = t.misses(got, used, t.want)[i] <= 1.0
        prop[i] = t.want[i] if keep[i] and met else _rounded(got[i], i)
    ok = ol is not None and ol.figures.stable and bool(np.all(t.misses(got, used, prop) <= 1.0))
    return prop, ok


def _diagnose(t: _Targets, x, starts, bounds) -> UnreachableTargets:
    """Why the targets are out of reach and the nearest set the search reaches."""
    never = _never(t, t.used)
    used = t.used & ~never
    if never.any():  # search again without the target that cannot be met
        x = t.minimize(used, t.want, [x, *starts], bounds).x
    ol, got = t.evaluate(x)
    if ol is None or not ol.figures.stable:
        return _message(t, ol, got, never, (), None)
    single = _single_binding(t, x, used, bounds)
    if single is not None:
        x = single[1]
        prop, ok = _proposal(t, x, used, keep=np.arange(4) != single[0])
    else:
        prop, ok = _proposal(t, x, used, keep=np.ones(4, dtype=bool))
    if not ok:  # rounding or a drift of a kept target: every target at its reached value
        prop, ok = _proposal(t, x, used, keep=np.zeros(4, dtype=bool))
    ol, got = t.evaluate(x)
    binding = [i for i in np.flatnonzero(used) if t.misses(got, used, t.want)[i] > 1.0]
    if single is not None:
        binding = [single[0]]
    return _message(t, ol, got, never, binding, prop if ok else None)


def _proposal_spec(t: _Targets, prop, ol: OuterLoop) -> OuterLoopSpec:
    return replace(
        t.spec,
        crossover_rad_s=float(2 * np.pi * prop[0]),
        gain_margin_db=None if np.isnan(prop[1]) else float(prop[1]),
        phase_margin_deg=float(prop[2]),
        sensitivity_peak_db=None if np.isnan(prop[3]) else float(prop[3]),
        controller_poles=ol.controller_poles,
        estimator_poles=ol.estimator_poles,
    )


def _message(t: _Targets, ol, got, never, binding, prop) -> UnreachableTargets:
    want, used = t.want, t.used
    wanted = ", ".join(_fmt(want[i], i) for i in range(4) if used[i])
    text = (
        "outer-loop targets not reachable with estimator-based state feedback on this plant: "
        f"wanted {wanted}"
    )
    for i in np.flatnonzero(never):
        text += (
            f"; {_fmt(want[i], i)} can never be met: none of the {t.stable_seen} stable loops "
            "the search tried has a phase crossover below 0 dB (the gain margin is infinite), "
            "drop gain_margin_db"
        )
    if binding:
        text += "; binding: " + ", ".join(_NAMES[i] for i in binding)
    never_names = tuple(_NAMES[i] for i in np.flatnonzero(never))
    if ol is None:
        text += '; no usable poles: give outer_loop.method = "poles"'
        return UnreachableTargets(text, (), never_names)
    reached = ", ".join(_fmt(got[i], i) for i in range(4))
    text += (
        f"; best found {reached}{'' if ol.figures.stable else ' (the loop is unstable)'} with "
        f"controller poles {describe_poles(ol.controller_poles)} and estimator poles "
        f"{describe_poles(ol.estimator_poles)} ({_TOL_TEXT})"
    )
    changes = []
    spec = None
    if prop is not None:
        for i in range(4):
            if used[i] and (np.isnan(prop[i]) or prop[i] != want[i]):
                new = "dropped" if np.isnan(prop[i]) else f"{prop[i]:.4g}{_UNITS[i]}"
                changes.append(f"{_NAMES[i]} {want[i]:.4g}{_UNITS[i]} -> {new}")
        spec = _proposal_spec(t, prop, ol)
        nearest = ", ".join(_fmt(prop[i], i) for i in range(4) if np.isfinite(prop[i]))
        text += (
            f"; the nearest reachable set found: {nearest} ({'; '.join(changes)}): rerun with "
            "--relax to design with it, or set these targets, or give outer_loop.method = "
            '"poles" with these poles'
        )
    else:
        text += '; relax the targets, or give outer_loop.method = "poles"'
    return UnreachableTargets(
        text, tuple(_NAMES[i] for i in binding), never_names, spec, tuple(changes)
    )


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
