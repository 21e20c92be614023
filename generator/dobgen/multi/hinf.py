"""The paper's H-infinity DO for n actuators and one measurement (``[design] method = "hinf"``).

The paper (section 2.2) asks the DO's output to equal the disturbance at the plant input:
``z = W (w - u_DO)``.  With n actuators and one measurement that cost does not extend: with
one disturbance per actuator input, ``w -> w - u_DO`` is the identity minus a rank-one map
(the DO sees the n disturbances through one sensor), whose largest singular value is at
least 1 at every frequency, so ``||T_zw||_inf >= max |W|`` whatever the DO (no rejection can
be asked for).  What does extend is the same cost referred to the one place every actuator
and every disturbance meet, the head: an output disturbance d at the PES (the lifted loop's
RRO input, the output-equivalent of any disturbance) and

    z = [ W e ;  rho_1 inj_1 ; ... ; rho_n inj_n ],   e = S_DO d,

with ``W = W_base W_peak`` (eqs. 4-6, Tustin at ts with the prewarp at each section's own
frequency), one DO input (the PES e) and n outputs (the injections).  For n = 1 this is the
paper's cost with the weight ``W P`` (``e = P (w - u_DO)`` in the open loop).  The
generalized plant has n control inputs; Theorem 1's LMIs are the same full-order synthesis
(:func:`dobgen.hinf.lmi.synthesize`, unchanged) with ``B2`` of n columns.  The ``rho_a``
(``effort`` divided by the peak gain from inj_a to e) keep D12 of full column rank and
penalize each channel's use.

Size: the full-order LMIs have ~n_x^2 variables; the exact lifted dual-stage loop has 96
states (87 after removing the unobservable/uncontrollable ones) and its LMIs did not fit in
memory here (7.6 GB within a minute of canonicalization).  The loop the DO sees, from
``[d, inj]`` to e, is therefore reduced by balanced truncation to ``model_order`` states
before the weight is added; the DO found on that model is then checked exactly on every
case's full lifted loop (stability, Ms, 3 sigma, stroke), as the convex DO is.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from dobgen.balance import balanced_truncation
from dobgen.errors import DesignError
from dobgen.hinf.genplant import GeneralizedPlant
from dobgen.hinf.lmi import synthesize
from dobgen.hinf.weights import w_base_tf, w_peak_tf
from dobgen.lti import StateSpace, c2d, freqresp, series, tf2ss
from dobgen.multi.convex import Solution, log
from dobgen.multi.design import Design, baseline, figures_with_do
from dobgen.multi.multirate import lift_loop
from dobgen.multi.problem import Problem
from dobgen.spec.schema import PeakSpec

__all__ = [
    "HinfOptions",
    "weight",
    "design_model",
    "generalized_plant",
    "input_disturbance_plant",
    "design_hinf",
]


@dataclass(frozen=True)
class HinfOptions:
    """Settings of the H-infinity DO (see the module docstring).

    ``upper_db``, ``lower_db``, ``bandwidth_hz``, ``order``: W_base (eq. 4: 1/W from
    ``lower_db`` at low frequency to ``upper_db`` above the bandwidth); ``peaks``: W_peak
    factors ``(f_hz, zeta, depth_db)`` (eq. 5); ``effort``: the per-channel penalty relative
    to each channel's peak gain to e; ``model_order``: the balanced truncation of the loop
    the DO sees."""

    upper_db: float = 0.0
    lower_db: float = -14.0
    bandwidth_hz: float = 300.0
    order: int = 1
    peaks: tuple = ()
    effort: float = 0.1
    model_order: int = 16
    solver: str = "CLARABEL"
    verbose: bool = True


def weight(opts: HinfOptions, ts: float) -> StateSpace:
    """W = W_base prod W_peak at ts (Tustin, each section prewarped at its own frequency)."""
    fs = 1.0 / ts
    wb = 2 * np.pi * opts.bandwidth_hz
    parts = [
        c2d(
            tf2ss(*w_base_tf(opts.upper_db, opts.lower_db, wb, opts.order)),
            fs,
            "tustin",
            prewarp_rad_s=wb,
        )
    ]
    for f_hz, zeta, depth in opts.peaks:
        w = 2 * np.pi * float(f_hz)
        if w >= np.pi * fs:
            raise DesignError(f"hinf peak at {f_hz:g} Hz is at or above Nyquist ({fs / 2:g} Hz)")
        pk = PeakSpec(w, float(zeta), float(depth))
        parts.append(c2d(tf2ss(*w_peak_tf(pk)), fs, "tustin", prewarp_rad_s=w))
    return series(*parts)


def design_model(p: Problem, order: int) -> tuple[StateSpace, StateSpace, np.ndarray]:
    """(reduced, full, Hankel singular values) of the nominal loop with the given controllers,
    inputs [d (the output disturbance at the PES), inj (n)], output e."""
    q = dataclasses.replace(p, noises=())
    L = lift_loop(q, q.cases[q.nominal])
    g = L.sys
    cols = list(range(*L.inputs["rro"].indices(g.shape[1])))
    cols += list(range(*L.inputs["inj"].indices(g.shape[1])))
    row = [L.outputs["pes"].start]
    full = StateSpace(g.A, g.B[:, cols], g.C[row], g.D[row][:, cols], g.dt)
    red, hsv = balanced_truncation(full, 1e-12, order=order)
    return red, full, hsv


def generalized_plant(model: StateSpace, W: StateSpace, rho: np.ndarray) -> GeneralizedPlant:
    """Inputs [d; inj], outputs [W e; rho inj; e] of the model (see the module docstring)."""
    n = model.shape[1] - 1
    A0, Bd, Bu = model.A, model.B[:, :1], model.B[:, 1:]
    Ce, Dd, Du = model.C, model.D[:, :1], model.D[:, 1:]
    nx, nw = model.n, W.n
    A = np.block([[A0, np.zeros((nx, nw))], [W.B @ Ce, W.A]])
    B1 = np.vstack([Bd, W.B @ Dd])
    B2 = np.vstack([Bu, W.B @ Du])
    C1 = np.vstack([np.hstack([W.D @ Ce, W.C]), np.zeros((n, nx + nw))])
    D11 = np.vstack([W.D @ Dd, np.zeros((n, 1))])
    D12 = np.vstack([W.D @ Du, np.diag(rho)])
    C2 = np.hstack([Ce, np.zeros((1, nw))])
    return GeneralizedPlant(A, B1, B2, C1, C2, D11, D12, Dd, Du, model.dt)


def input_disturbance_plant(model: StateSpace, W: StateSpace) -> GeneralizedPlant:
    """The paper's cost taken literally per actuator: a disturbance w_a added to each command
    (the model's injection inputs), the DO's output u_a subtracted there, and
    ``z_a = W (w_a - u_a)``; inputs [w (n); u (n)], outputs [z (n); e].  For n = 1 this is
    eq. 16 on the loop the DO sees; for n >= 2 its optimum is at least max |W| (the module
    docstring), which tests/test_multi_hinf.py measures."""
    n = model.shape[1] - 1
    A0, Bu, Ce, Du = model.A, model.B[:, 1:], model.C, model.D[:, 1:]
    nx, nw = model.n, W.n
    N = nx + n * nw
    A = np.zeros((N, N))
    A[:nx, :nx] = A0
    B1, C1 = np.zeros((N, n)), np.zeros((n, N))
    B1[:nx] = Bu
    for a in range(n):
        sl = slice(nx + a * nw, nx + (a + 1) * nw)
        A[sl, sl] = W.A
        B1[sl, a] = W.B[:, 0]
        C1[a, sl] = W.C[0]
    D11 = float(W.D[0, 0]) * np.eye(n)
    C2 = np.hstack([Ce, np.zeros((1, n * nw))])
    return GeneralizedPlant(A, B1, -B1, C1, C2, D11, -D11, Du, -Du, model.dt)


def _rho(full: StateSpace, effort: float, ts: float) -> np.ndarray:
    w = 2 * np.pi * np.geomspace(10.0, 0.49 / ts, 400)
    H = freqresp(StateSpace(full.A, full.B[:, 1:], full.C, full.D[:, 1:], full.dt), w)[:, 0, :]
    return effort / np.maximum(np.max(np.abs(H), axis=0), 1e-300)


def design_hinf(p: Problem, opts: HinfOptions = HinfOptions(), loops=None, base=None) -> Design:
    """The H-infinity DO of the module docstring, with its exact figures on every case."""
    t0 = time.time()
    v = opts.verbose
    if loops is None:
        loops, base = baseline(p)
    red, full, hsv = design_model(p, opts.model_order)
    W = weight(opts, p.ts)
    G = generalized_plant(red, W, _rho(full, opts.effort, p.ts))
    log(
        f"H-inf: loop model {full.n} -> {red.n} states (next Hankel value "
        f"{hsv[red.n] / hsv[0] if red.n < hsv.size else 0.0:.3g} of the first), weight "
        f"{W.n} states, generalized plant {G.n} states, {p.n} control inputs",
        v,
    )
    syn = synthesize(G, opts.solver)
    K = syn.K
    if K.shape != (p.n, 1):
        raise DesignError(f"the H-inf DO has shape {K.shape}, expected ({p.n}, 1)")
    do = StateSpace(
        K.A,
        np.hstack([K.B, np.zeros((K.n, p.n))]),
        K.C,
        np.hstack([K.D, np.zeros((p.n, p.n))]),
        p.ts,
    )
    log(f"H-inf: gamma {syn.gamma:.4g} (stage-1 optimum {syn.gamma_opt:.4g}), {syn.status}", v)
    figs = figures_with_do(p, loops, do, grid=False, verbose=v)
    notes = [
        f"H-inf: gamma {syn.gamma:.6g} (stage-1 optimum {syn.gamma_opt:.6g}); loop model "
        f"{red.n} of {full.n} states; {syn.status}"
    ]
    sol = Solution(np.zeros((p.n, 0)), float(syn.gamma), np.array([]), syn.status)
    return Design(
        do, np.zeros((p.n, 0)), (), red, base, figs, np.array([]), sol, 0, time.time() - t0, notes
    )
