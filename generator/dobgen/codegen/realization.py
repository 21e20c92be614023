"""Realization of the controller that runs: u = u_C - en * u_DO from the measured y.

Each part (outer loop C, DO) is discretized (ZOH by default, or Tustin with
prewarp) at the spec's sample rate when the design is continuous, made minimal,
and balanced.  Unstable parts are split (stable/unstable) and only the stable
part is balanced and truncated.  Optional balanced truncation of the DO to a
given order reports the Hankel singular values and the a-posteriori error, and
the sampled-data loop is re-verified.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from dobgen.app import progress
from dobgen.balance import balanced_truncation
from dobgen.errors import CodegenError
from dobgen.loop.sampled import sampled_metrics
from dobgen.lti import StateSpace, c2d, hinf_norm

__all__ = [
    "MINIMAL_TOL",
    "Part",
    "Realization",
    "balance_discrete",
    "realize_part",
    "sampled_figures",
    "pes_loss_pp",
    "realize",
]

MINIMAL_TOL = 1e-9  # relative Hankel singular value below which a state is dropped


@dataclass(frozen=True, eq=False)
class Part:
    sys: StateSpace  # discrete, balanced (stable part first)
    hsv: tuple[float, ...]  # Hankel singular values of the stable part (before truncation)
    n_unstable: int


@dataclass(frozen=True, eq=False)
class Realization:
    name: str
    fs: float
    method: str
    C: Part
    DO: Part
    P_d: StateSpace  # plant ZOH at fs (for the sampled-data checks)
    truncation_error: float  # a-posteriori H-inf error of the DO truncation (0 when none)
    sampled: dict  # sampled-data figures of the loop that runs
    delay: int = 0
    sampled_full: dict | None = None  # the same with the untruncated DO (when --order truncates)
    order_note: str = ""


def _split_unstable(g: StateSpace) -> tuple[StateSpace, StateSpace | None]:
    """Additive split g = stable + unstable (discrete: |z| >= 1 is unstable)."""
    T, Z, k = sla.schur(g.A, output="real", sort=lambda re, im: abs(complex(re, im)) < 1.0 - 1e-12)
    if k == g.n:
        return g, None
    n = g.n
    X = sla.solve_sylvester(T[:k, :k], -T[k:, k:], -T[:k, k:])
    S = Z @ np.block([[np.eye(k), X], [np.zeros((n - k, k)), np.eye(n - k)]])
    A = np.linalg.solve(S, g.A @ S)
    B = np.linalg.solve(S, g.B)
    C = g.C @ S
    st = StateSpace(A[:k, :k], B[:k], C[:, :k], g.D, g.dt)
    un = StateSpace(A[k:, k:], B[k:], C[:, k:], np.zeros_like(g.D), g.dt)
    return st, un


def balance_discrete(g: StateSpace, order: int | None = None) -> tuple[StateSpace, np.ndarray]:
    """Balanced (and minimal, optionally truncated) realization of a stable discrete system."""
    return balanced_truncation(g, MINIMAL_TOL, order)


def realize_part(g: StateSpace, fs: float, method: str, order: int | None = None) -> Part:
    gd = g if g.dt else c2d(g, fs, method, prewarp_rad_s=None)
    st, un = _split_unstable(gd)
    nun = 0 if un is None else un.n
    if order is not None and order < nun:
        raise CodegenError(
            f"order {order} is below the number of unstable controller modes ({nun})"
        )
    bal, hsv = balance_discrete(st, None if order is None else order - nun)
    if un is not None:
        A = sla.block_diag(bal.A, un.A)
        bal = StateSpace(A, np.vstack([bal.B, un.B]), np.hstack([bal.C, un.C]), bal.D, gd.dt)
    return Part(bal, tuple(float(x) for x in hsv), nun)


def sampled_figures(
    P_d: StateSpace,
    C: StateSpace,
    DO: StateSpace,
    delay: int = 0,
    shaping: StateSpace | None = None,
) -> dict:
    """Stability, margins and PES of the loop that runs, without and with the DO (PES for
    unit white noise through ``shaping``, the spec's disturbance model; None: white)."""

    out = {}
    for label, K in (("without", None), ("with", DO)):
        m = sampled_metrics(P_d, C, K, delay, shaping)
        out[label] = {
            "stable": m.stable,
            "spectral_radius": m.spectral_radius,
            "pes_var": m.pes_var,
            "ms_db": m.ms_db,
            "gm_db": m.gm_db,
            "pm_deg": m.pm_deg,
        }
    out["pes_improvement_pct"] = 100 * (1 - out["with"]["pes_var"] / out["without"]["pes_var"])
    return out


def pes_loss_pp(full: dict, reduced: dict) -> float:
    """Percentage points of PES-variance improvement the reduced DO loses against the full DO.

    The improvement is ``100 (1 - var_with / var_without)`` of each loop (both share the outer
    loop, so the same ``var_without``); the loss is full minus reduced (negative: the reduced
    loop is better). E.g. a -24.1 % variance change falling to -7.4 % loses 16.8 points.
    """
    return float(full["pes_improvement_pct"] - reduced["pes_improvement_pct"])


def _loop_line(label: str, f: dict) -> str:
    w = f["with"]
    return (
        f"{label}: stable {w['stable']}, spectral radius {w['spectral_radius']:.6f}, Ms "
        f"{w['ms_db']:.2f} dB, "
        f"GM {w['gm_db']:.2f} dB, PM {w['pm_deg']:.1f} deg, PES variance "
        f"{-f['pes_improvement_pct']:+.2f} %"
    )


def _truncated(
    DO: StateSpace, full: Part, fs: float, method: str, order: int | None
) -> tuple[Part, float, str]:
    """The DO part that runs (``full``, or truncated to ``order``), the a-posteriori H-inf
    error of the truncation and, when there is nothing to truncate, a note."""
    if order is None:
        return full, 0.0, ""
    if order < 1:
        raise CodegenError(f"--order must be >= 1 (got {order})")
    if order >= full.sys.n:
        note = (
            f"--order {order} is at or above the DO's minimal order {full.sys.n}: nothing to "
            "truncate, "
            f"the DO runs at order {full.sys.n}"
        )
        return full, 0.0, note
    progress.stage(
        f"checking the DO truncated to order {order} against the full order {full.sys.n}"
    )
    DOp = realize_part(DO, fs, method, order)
    diff = StateSpace(
        sla.block_diag(full.sys.A, DOp.sys.A),
        np.vstack([full.sys.B, DOp.sys.B]),
        np.hstack([full.sys.C, -DOp.sys.C]),
        full.sys.D - DOp.sys.D,
        full.sys.dt,
    )
    return DOp, hinf_norm(diff)[0], ""


def _accept_reduced(
    full_fig: dict,
    fig: dict,
    n_full: int,
    order: int,
    max_ms_loss_db: float,
    max_pes_loss_pct: float,
) -> str:
    """Refuse a reduced loop that is unstable or loses too much Ms or PES improvement
    against the full one; the line that compares the two."""
    lines = (
        _loop_line(f"full DO (order {n_full})", full_fig)
        + "; "
        + _loop_line(f"reduced DO (order {order})", fig)
    )
    if not fig["with"]["stable"]:
        raise CodegenError(
            f"the sampled-data loop with the DO truncated to order {order} is unstable: "
            f"{lines}; "
            "choose a higher --order"
        )
    loss = fig["with"]["ms_db"] - full_fig["with"]["ms_db"]
    if not loss <= max_ms_loss_db:
        raise CodegenError(
            f"truncating the DO to order {order} raises Ms by {loss:.2f} dB (allowed "
            f"{max_ms_loss_db:g} dB, --max-ms-loss): {lines}; choose a higher --order"
        )
    pes = pes_loss_pp(full_fig, fig)
    if not pes <= max_pes_loss_pct:
        raise CodegenError(
            f"truncating the DO to order {order} loses {pes:.2f} percentage points of the PES "
            f"improvement (allowed {max_pes_loss_pct:g}, --max-pes-loss): {lines}; choose a "
            "higher --order"
        )
    return lines


def realize(
    name: str,
    C: StateSpace,
    DO: StateSpace,
    P: StateSpace,
    fs: float,
    method: str = "zoh",
    order: int | None = None,
    delay: int = 0,
    max_ms_loss_db: float = 0.5,
    shaping: StateSpace | None = None,
    max_pes_loss_pct: float = 2.0,
) -> Realization:
    """Discrete, minimal, balanced parts of the controller that runs; optional DO truncation.

    With ``order`` below the DO's minimal order the reduced loop is refused when it is
    unstable, its Ms exceeds the full loop's by more than ``max_ms_loss_db``, or it loses more
    than ``max_pes_loss_pct`` percentage points of the full loop's PES-variance improvement
    (:func:`pes_loss_pp`).
    """

    if method not in ("zoh", "tustin"):
        raise CodegenError(f"unknown discretization {method!r}; valid: zoh, tustin")
    Cp = realize_part(C, fs, method)
    full = realize_part(DO, fs, method)
    P_d = P if P.dt else c2d(P, fs, "zoh")
    DOp, err, note = _truncated(DO, full, fs, method, order)
    full_fig = None
    if DOp is not full:
        full_fig = sampled_figures(P_d, Cp.sys, full.sys, delay, shaping)
    fig = sampled_figures(P_d, Cp.sys, DOp.sys, delay, shaping)
    if not fig["without"]["stable"]:
        raise CodegenError(
            "the sampled-data loop with the discretized outer loop alone is unstable "
            f"(spectral radius {fig['without']['spectral_radius']:.6f})"
        )
    if full_fig is not None:
        note = _accept_reduced(full_fig, fig, full.sys.n, order, max_ms_loss_db, max_pes_loss_pct)
    if not fig["with"]["stable"]:
        raise CodegenError(
            f"the sampled-data loop with the discretized DO is unstable (spectral radius "
            f"{fig['with']['spectral_radius']:.6f}); the continuous DO does not survive "
            "discretization at this rate"
        )
    return Realization(name, fs, method, Cp, DOp, P_d, err, fig, delay, full_fig, note)
