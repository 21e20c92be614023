"""Loop-aware reduction of a residual-form DO for the multirate C, and the order choice.

The DO of ``dobgen.multi`` (inputs ``[e, v (n)]``, n injections, at ts) is a residual
generator on the nominal lifted plant times a Youla parameter Q: on the benchmark 131 states.
Open-loop balanced truncation of its ``[e, v] -> d`` map keeps what is large in the DO alone,
not what the loop needs (the residual generator must keep cancelling the plant's response to
v), and low orders destabilize cases.  Here the DO is reduced by closed-loop balanced
truncation (Enns' frequency weighting with the loop as the weights):

* input side: the stationary covariance of the DO's states in the closed loop of every case,
  driven by the benchmark's disturbances (the fine-step noise with its exact covariance, and
  the RRO's periodic steady state: the time average of ``x x'`` over one revolution);
* output side: the observability Gramian of the closed loop of every case for the head
  position error at the fine instants (weighted ``1 / n_fine``, so that ``b' Q b`` is the
  mean-square error an impulse ``b`` on the states adds);
* the DO-state blocks of both, summed over the cases, are balanced (square-root method) and
  the states with the smallest closed-loop singular values are dropped.

The reduced DO is not guaranteed stable (a weighted truncation); an unstable one is refused
for that order (the residual block's q31 scaling needs stable states).  The order is the
smallest whose DO as it runs (reduced, the format's coefficients) keeps the worst-case 3 sigma
over the cases within ``tolerance`` (relative) of the unreduced DO's, every case stable; exact
(Lyapunov for the noise, the periodic steady state for the RRO), and no case's Ms (Hamiltonian,
exact) more than ``MS_SLACK_DB`` above its Ms with the unreduced DO, so that the Ms limits the
design certified still hold: a truncation that keeps the variance can still raise a peak of the
sensitivity between the PES samples' resonances (order 37 of the benchmark's 131-state DO:
+0.40 % in 3 sigma but Ms 18.9-25.5 dB on the high-temperature cases).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dobgen.codegen.multi_compile import outer_l1, residual_v_scale
from dobgen.codegen.multi_mimo import MimoDO, mimo_system, prepare_mimo
from dobgen.errors import CodegenError
from dobgen.lti import StateSpace, freqresp
from dobgen.multi.design import baseline, closed_with_do
from dobgen.multi.figures import (
    noise_covariance,
    rro_response,
    sensitivity_peak,
    state_covariance,
)

__all__ = [
    "ReductionResult",
    "loop_gramians",
    "truncate_in_loop",
    "three_sigma",
    "choose_order",
    "reduce_to",
    "reduce_for_codegen",
    "TOLERANCE",
    "MS_SLACK_DB",
    "ms_db",
]

#: the largest relative change of the worst-case 3 sigma the reduced DO may cause
TOLERANCE = 0.02

#: how far above its Ms with the unreduced DO a case's Ms with the reduced DO may be (dB): the
#: design's own grid margin, inside which its Ms limits are certified
MS_SLACK_DB = 0.05


@dataclass(frozen=True)
class ReductionResult:
    """The chosen reduced DO and what was measured: per tried order ``(order, worst 3 sigma
    in % Tp or None when a case or the DO is unstable, stable cases, how it was checked:
    ``pre-screen`` (float64, the unreduced worst case only), ``unstable DO`` or the
    format's name (every case, the format's coefficients))``."""

    do: StateSpace
    order: int
    full_order: int
    hsv: tuple
    unreduced_pct: float
    reduced_pct: float
    stable_cases: int
    cases: int
    tried: tuple
    tolerance: float

    @property
    def relative(self) -> float:
        """(reduced / unreduced - 1) of the worst-case 3 sigma."""
        return self.reduced_pct / self.unreduced_pct - 1.0


def _rro_state_average(cl: StateSpace, b_rro: np.ndarray, rro: np.ndarray) -> np.ndarray:
    """Time average over one revolution of ``x x'`` in the periodic steady state under the
    RRO (the RRO's exact share of the states' second moment)."""
    N = rro.size
    k = np.arange(N // 2 + 1)
    w = 2 * np.pi * k / (N * cl.dt)
    g = StateSpace(cl.A, b_rro, np.eye(cl.n), np.zeros((cl.n, 1)), cl.dt)
    T = freqresp(g, w)[:, :, 0]  # (K, states)
    X = np.fft.irfft(T.T * np.fft.rfft(rro)[None, :], n=N, axis=1)
    return X @ X.T / N


def loop_gramians(p, loops, do: StateSpace) -> tuple[np.ndarray, np.ndarray]:
    """(P, Q): the DO-state blocks of the closed-loop covariance (noise and RRO) and of the
    closed-loop observability Gramian of the fine-instant head error, summed over the cases
    (see the module docstring)."""
    N = do.n
    P, Q = np.zeros((N, N)), np.zeros((N, N))
    for L in loops:
        g = closed_with_do(L, do).sys
        iw, ir = L.inputs["w"], L.inputs["rro"]
        gw = StateSpace(g.A, g.B[:, iw], g.C, g.D[:, iw], g.dt)
        Pc = state_covariance(gw, np.diag(L.noise_var))
        Pc = Pc + _rro_state_average(g, g.B[:, ir], np.asarray(p.rro, float))
        ce = g.C[L.outputs["e_fine"]] / np.sqrt(p.n_fine)
        k = len(ce)  # the observability Gramian: the covariance of the dual system
        Qo = state_covariance(StateSpace(g.A.T, ce.T, ce, np.zeros((k, k)), g.dt), np.eye(k))
        P += Pc[-N:, -N:]
        Q += Qo[-N:, -N:]
    return 0.5 * (P + P.T), 0.5 * (Q + Q.T)


def _sqrt_psd(M: np.ndarray) -> np.ndarray:
    lam, U = np.linalg.eigh(M)
    return U * np.sqrt(np.clip(lam, 0.0, None))[None, :]


def truncate_in_loop(
    do: StateSpace, P: np.ndarray, Q: np.ndarray, order: int
) -> tuple[StateSpace, np.ndarray]:
    """(reduced DO, closed-loop singular values): square-root balanced truncation of ``do``
    with the Gramians ``P`` (input side) and ``Q`` (output side) of :func:`loop_gramians`."""
    Lp, Lq = _sqrt_psd(P), _sqrt_psd(Q)
    U, hsv, Vt = np.linalg.svd(Lq.T @ Lp)
    r = int(min(order, np.sum(hsv > 1e-15 * max(hsv[0], 1e-300))))
    if r < 1:
        raise CodegenError("the DO has no state the loop sees (closed-loop Gramians zero)")
    s = hsv[:r] ** -0.5
    T = (Lp @ Vt[:r].T) * s[None, :]
    Ti = (s[:, None] * U[:, :r].T) @ Lq.T
    red = StateSpace(Ti @ do.A @ T, Ti @ do.B, do.C @ T, do.D, do.dt)
    return red, hsv


def three_sigma(p, loops, do: StateSpace) -> tuple[list, int]:
    """(3 sigma of the head position error in % Tp per case, None where unstable; the
    number of stable cases) of every case's loop with ``do`` closed: the exact noise
    variance (Lyapunov) plus the RRO's periodic steady state, over the fine instants."""
    out, stable = [], 0
    for L in loops:
        cl = closed_with_do(L, do)
        if np.max(np.abs(np.linalg.eigvals(cl.sys.A))) >= 1.0:
            out.append(None)
            continue
        stable += 1
        sl = cl.outputs["e_fine"]
        sub = type(cl)(
            StateSpace(cl.sys.A, cl.sys.B, cl.sys.C[sl], cl.sys.D[sl], cl.sys.dt),
            cl.inputs,
            {"e_fine": slice(0, sl.stop - sl.start)},
            cl.noise_var,
        )
        cov = np.maximum(np.diag(noise_covariance(sub)), 0.0)
        per = rro_response(sub, np.asarray(p.rro, float))
        s2 = float(np.mean(cov) + np.mean((per - per.mean()) ** 2))
        out.append(300.0 * np.sqrt(s2) / p.track_pitch)
    return out, stable


def _worst(vals) -> float | None:
    return None if any(v is None for v in vals) else max(vals)


def _running(do, fmt, e_fs, v_scale_of) -> tuple[MimoDO, StateSpace] | None:
    """The DO as it runs (its block in ``fmt``, physical units), or None when unstable."""
    if np.max(np.abs(np.linalg.eigvals(do.A))) >= 1.0 - 1e-12:
        return None
    try:
        b = prepare_mimo(do, fmt, None, e_fs, v_scale_of(do))
    except CodegenError:
        return None
    return b, mimo_system(b, do.dt)


def ms_db(loops, do: StateSpace) -> list[float]:
    """Ms (dB, RRO -> PES, Hamiltonian: exact) of every case's loop with ``do`` closed."""
    return [20.0 * np.log10(sensitivity_peak(closed_with_do(L, do), False)[0]) for L in loops]


def _ms_excess(p, loops, do: StateSpace, base_ms) -> float:
    """The largest Ms (dB) of a case's loop with ``do`` above its Ms with the unreduced DO."""
    return max(m - b for m, b in zip(ms_db(loops, do), base_ms))


def _passes(worst, full, tolerance) -> bool:
    return worst is not None and abs(worst / full - 1.0) <= tolerance


def choose_order(
    p,
    loops,
    do: StateSpace,
    fmt,
    e_fs: float,
    v_scale_of,
    tolerance: float = TOLERANCE,
    orders=None,
    log=None,
) -> ReductionResult:
    """The smallest order (of ``orders``, default 1 .. the DO's order) whose reduced DO as it
    runs in ``fmt`` keeps every case stable and the worst-case 3 sigma within ``tolerance``
    of the unreduced float64 DO's.  ``v_scale_of(do)`` gives the commands' full scales for a
    DO (as the generator computes them).  A pre-screen on the case worst without reduction
    (float64 reduced DO, twice the tolerance) skips the orders that cannot pass; the
    others are checked with the format's coefficients on every case."""
    base, _ = three_sigma(p, loops, do)
    full = _worst(base)
    if full is None:
        raise CodegenError("the unreduced DO does not stabilize every case")
    k_worst = int(np.argmax(base))
    base_ms = ms_db(loops, do)
    P, Q = loop_gramians(p, loops, do)
    orders = range(1, do.n + 1) if orders is None else sorted(set(int(o) for o in orders))
    tried = []
    for r in orders:
        red, hsv = truncate_in_loop(do, P, Q, r)
        first, st = three_sigma(p, [loops[k_worst]], red)
        if st == 0 or first[0] > full * (1 + 2 * tolerance):
            tried.append((red.n, None if st == 0 else first[0], st, "pre-screen"))
            continue
        run = _running(red, fmt, e_fs, v_scale_of)
        if run is None:
            tried.append((red.n, None, 0, "unstable DO"))
            continue
        vals, st = three_sigma(p, loops, run[1])
        worst = _worst(vals)
        tried.append((red.n, worst, st, fmt.name))
        if log is not None:
            log(f"DO order {red.n}: worst-case 3 sigma {worst} % Tp ({st}/{len(loops)} stable)")
        if _passes(worst, full, tolerance):
            excess = _ms_excess(p, loops, run[1], base_ms)
            if excess > MS_SLACK_DB:
                tried[-1] = (red.n, worst, st, f"{fmt.name}, Ms +{excess:.2f} dB")
                if log is not None:
                    log(f"DO order {red.n}: Ms {excess:.2f} dB above the unreduced DO's")
                continue
            return ReductionResult(
                red, red.n, do.n, tuple(float(x) for x in hsv), full, worst, st, len(loops),
                tuple(tried), tolerance,
            )  # fmt: skip
    raise CodegenError(
        f"no reduced order of the DO keeps the worst-case 3 sigma within {100 * tolerance:g} % "
        f"of the unreduced {full:.4f} % Tp with every case stable and every Ms within "
        f"{MS_SLACK_DB:g} dB of the unreduced DO's (tried {len(tried)} orders)"
    )


def reduce_to(
    p, loops, do: StateSpace, fmt, e_fs: float, v_scale_of, order: int
) -> ReductionResult:
    """The DO reduced in the loop to ``order`` (no search), with its figures measured as in
    :func:`choose_order` (the tolerance is not applied: ``relative`` says how far it is)."""
    base, _ = three_sigma(p, loops, do)
    full = _worst(base)
    if full is None:
        raise CodegenError("the unreduced DO does not stabilize every case")
    P, Q = loop_gramians(p, loops, do)
    red, hsv = truncate_in_loop(do, P, Q, order)
    run = _running(red, fmt, e_fs, v_scale_of)
    if run is None:
        raise CodegenError(
            f"the DO reduced in the loop to order {order} is unstable (its states run open "
            "loop): choose another order, or let the order be chosen (do_order auto)"
        )
    vals, st = three_sigma(p, loops, run[1])
    worst = _worst(vals)
    return ReductionResult(
        red, red.n, do.n, tuple(float(x) for x in hsv), full,
        float("nan") if worst is None else worst, st, len(loops),
        ((red.n, worst, st, fmt.name),), float("nan"),
    )  # fmt: skip


def _info(res: ReductionResult, method: str) -> dict:
    return {
        "method": method,
        "order": res.order,
        "from_order": res.full_order,
        "tolerance": res.tolerance,
        "worst_three_sigma_pct_unreduced": res.unreduced_pct,
        "worst_three_sigma_pct_reduced": res.reduced_pct,
        "relative": res.relative,
        "stable_cases": res.stable_cases,
        "cases": res.cases,
        "closed_loop_singular_values": list(res.hsv),
        "tried": [
            {"order": o, "worst_three_sigma_pct": w, "stable_cases": s, "check": c}
            for o, w, s, c in res.tried
        ],
    }


def reduce_for_codegen(
    problem, spec, fmt, do_order, method: str, tolerance: float, loops=None, log=None
):
    """``(spec, info)``: the spec with its residual DO reduced in the loop (``method``
    ``loop``; ``auto``: loop when ``problem`` is a ``dobgen.multi`` Problem, else the DO as
    given) and what was measured (None when nothing was reduced here).  ``do_order``: None
    or ``"auto"`` (the smallest order within ``tolerance``, :func:`choose_order`) or an
    int (:func:`reduce_to`); ``loops``: the cases' lifted loops if already computed."""
    if method not in ("auto", "loop", "open"):
        raise CodegenError(f"unknown DO reduction {method!r}; valid: auto, loop, open")
    if not (isinstance(tolerance, (int, float)) and 0 < tolerance < 1):
        raise CodegenError(f"the DO reduction tolerance must be in (0, 1) (got {tolerance!r})")
    has_plant = hasattr(problem, "cases") and hasattr(problem, "rro")
    if method == "loop" and not has_plant:
        raise CodegenError(
            "the loop-aware DO reduction needs the plant and its cases (a dobgen.multi "
            "Problem, e.g. hdd_dual_stage); with a dict of blocks use do_reduction='open'"
        )
    if spec.do_res is None or method == "open" or not has_plant:
        return spec, None
    auto = do_order is None or do_order == "auto"
    if not auto and (isinstance(do_order, bool) or not isinstance(do_order, int) or do_order < 1):
        raise CodegenError(
            f"do_order for the DO in residual form: a positive integer or 'auto' (got {do_order!r})"
        )
    if loops is None:
        loops = baseline(problem)[0]
    lc = outer_l1(spec.outer)
    efs = spec.e_full_scale

    def v_scale_of(red):
        return [residual_v_scale(red, j, lc[j], efs) for j in range(spec.n)]

    do = spec.do_res
    if auto:
        res = choose_order(problem, loops, do, fmt, efs, v_scale_of, tolerance, log=log)
    else:
        res = reduce_to(problem, loops, do, fmt, efs, v_scale_of, do_order)
    return replace(spec, do_res=res.do), _info(res, "closed-loop balanced truncation")
