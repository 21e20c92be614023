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

from .errors import CodegenError
from .lti import StateSpace, c2d, hinf_norm
from .scaling import balanced_truncation

MINIMAL_TOL = 1e-9  # relative Hankel singular value below which a state is dropped


@dataclass(frozen=True, eq=False)
class Part:
    sys: StateSpace              # discrete, balanced (stable part first)
    hsv: tuple[float, ...]       # Hankel singular values of the stable part (before truncation)
    n_unstable: int


@dataclass(frozen=True, eq=False)
class Realization:
    name: str
    fs: float
    method: str
    C: Part
    DO: Part
    P_d: StateSpace              # plant ZOH at fs (for the sampled-data checks)
    truncation_error: float      # a-posteriori H-inf error of the DO truncation (0 when none)
    sampled: dict                # sampled-data figures of the loop that runs
    delay: int = 0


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
        raise CodegenError(f"order {order} is below the number of unstable controller modes ({nun})")
    bal, hsv = balance_discrete(st, None if order is None else order - nun)
    if un is not None:
        A = sla.block_diag(bal.A, un.A)
        bal = StateSpace(A, np.vstack([bal.B, un.B]), np.hstack([bal.C, un.C]), bal.D, gd.dt)
    return Part(bal, tuple(float(x) for x in hsv), nun)


def sampled_figures(P_d: StateSpace, C: StateSpace, DO: StateSpace, delay: int = 0) -> dict:
    """Stability and PES of the loop that runs, without and with the DO."""
    from .sampled import sampled_metrics
    out = {}
    for label, K in (("without", None), ("with", DO)):
        m = sampled_metrics(P_d, C, K, delay)
        out[label] = {"stable": m.stable, "spectral_radius": m.spectral_radius, "pes_var": m.pes_var,
                      "ms_db": m.ms_db}
    out["pes_improvement_pct"] = 100 * (1 - out["with"]["pes_var"] / out["without"]["pes_var"])
    return out


def realize(name: str, C: StateSpace, DO: StateSpace, P: StateSpace, fs: float,
            method: str = "zoh", order: int | None = None, delay: int = 0) -> Realization:
    if method not in ("zoh", "tustin"):
        raise CodegenError(f"unknown discretization {method!r}; valid: zoh, tustin")
    Cp = realize_part(C, fs, method)
    full = realize_part(DO, fs, method)
    DOp, err = full, 0.0
    if order is not None:
        if order < 1:
            raise CodegenError(f"--order must be >= 1 (got {order})")
        if order < full.sys.n:
            DOp = realize_part(DO, fs, method, order)
            diff = StateSpace(sla.block_diag(full.sys.A, DOp.sys.A), np.vstack([full.sys.B, DOp.sys.B]),
                              np.hstack([full.sys.C, -DOp.sys.C]), full.sys.D - DOp.sys.D, full.sys.dt)
            err = hinf_norm(diff)[0]
    P_d = P if P.dt else c2d(P, fs, "zoh")
    fig = sampled_figures(P_d, Cp.sys, DOp.sys, delay)
    if not fig["without"]["stable"]:
        raise CodegenError("the sampled-data loop with the discretized outer loop alone is unstable "
                           f"(spectral radius {fig['without']['spectral_radius']:.6f})")
    if not fig["with"]["stable"]:
        what = f"DO truncated to order {order}" if order is not None else "discretized DO"
        raise CodegenError(f"the sampled-data loop with the {what} is unstable (spectral radius "
                           f"{fig['with']['spectral_radius']:.6f}); "
                           + ("choose a higher --order" if order is not None else
                              "the continuous DO does not survive discretization at this rate"))
    return Realization(name, fs, method, Cp, DOp, P_d, err, fig, delay)
