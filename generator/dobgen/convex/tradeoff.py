"""Trade-off curves of the convex DO: the best PES any LTI DO reaches in the loop that runs,
against the Ms allowance and against the output-noise cap (``dobgen tradeoff SPEC``).

Each point is one convex problem (:mod:`dobgen.convex.problem`) with the spec's basis and the
spec's other bounds (population members included); only the bound on the curve's axis
changes.  Points are full-order optima of the basis (no order reduction, no solve margin):
the limit of performance, not a shipped DO.  :mod:`dobgen.report.tradeoff` renders them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from dobgen.app import progress
from dobgen.convex.maps import db
from dobgen.convex.problem import (
    bounds_from_spec,
    build_problem,
    spec_disturbance_set,
    spec_variants,
)
from dobgen.convex.solve import solve
from dobgen.convex.youla import do_from_q, youla_loop
from dobgen.loop.running import build_loop

__all__ = [
    "MS_ALLOWANCES_DB",
    "NOISE_CAPS_PCT",
    "Tradeoff",
    "TradeoffPoint",
    "tradeoff",
]

MS_ALLOWANCES_DB = (0.0, 0.25, 0.5, 1.0)
NOISE_CAPS_PCT = (0.0, 2.0, 5.0, 10.0, 20.0, 50.0, None)


@dataclass(frozen=True)
class TradeoffPoint:
    ms_delta_db: float | None
    noise_cap_pct: float | None
    status: str
    pes_change_pct: float | None  # None: infeasible
    noise_change_pct: float | None
    ms_db: float | None  # the bound's value in dB (absolute)
    do_stable: bool | None = (
        None  # is C_DO(Q) itself stable (needed to switch it off while running)
    )

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Tradeoff:
    name: str
    basis: str
    ms_without_db: float
    vs_ms: tuple[TradeoffPoint, ...]  # noise cap at the spec's, then unconstrained
    vs_noise: tuple[TradeoffPoint, ...]  # Ms allowance fixed at the spec's
    fixed_noise_cap_pct: float | None
    fixed_ms_delta_db: float
    variants: int

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "basis": self.basis,
            "ms_without_db": self.ms_without_db,
            "fixed_noise_cap_pct": self.fixed_noise_cap_pct,
            "fixed_ms_delta_db": self.fixed_ms_delta_db,
            "variants": self.variants,
            "vs_ms": [p.as_dict() for p in self.vs_ms],
            "vs_noise": [p.as_dict() for p in self.vs_noise],
        }


def tradeoff(spec, ms_allowances=MS_ALLOWANCES_DB, noise_caps=NOISE_CAPS_PCT) -> Tradeoff:
    """Solve the spec's convex problem along both axes."""
    progress.stage("building the convex problem (Youla basis, frequency grid)")
    rl = build_loop(spec)
    loop = youla_loop(rl)
    vs, _ = spec_variants(spec)
    cs = replace(spec.convex, margin_db=0.0)
    prob = build_problem(
        loop,
        cs,
        vs,
        rl.shaping,
        tuple(p.w_rad_s for p in spec.weight.peaks),
        dset=spec_disturbance_set(spec),
    )
    ms0 = float(db(prob.base.ms))
    fixed_ms = cs.ms_delta_db if cs.ms_max_db is None else cs.ms_max_db - ms0

    def point(ms_delta, cap):
        c = replace(cs, ms_max_db=None, ms_delta_db=ms_delta, noise_cap_pct=cap)
        b = bounds_from_spec(prob, c)
        sol = solve(prob, c, b, spec.synthesis.solver)
        if sol.theta is None:
            return TradeoffPoint(ms_delta, cap, sol.status, None, None, float(db(b.ms)))
        K = do_from_q(prob.basis.q(sol.theta), loop.G)
        return TradeoffPoint(
            ms_delta,
            cap,
            sol.status,
            100 * (sol.pes / prob.base.pes - 1),
            100 * (sol.noise / prob.base.noise - 1),
            float(db(b.ms)),
            bool(K.is_stable()),
        )

    caps = (cs.noise_cap_pct,) if cs.noise_cap_pct is None else (cs.noise_cap_pct, None)
    todo = [(m, c) for c in caps for m in ms_allowances] + [(fixed_ms, c) for c in noise_caps]
    pts = []
    with progress.bar("tradeoff points (one convex solve each)", len(todo)) as advance:
        for m, c in todo:
            pts.append(point(m, c))
            advance()
    na = len(caps) * len(ms_allowances)
    a, b = tuple(pts[:na]), tuple(pts[na:])
    return Tradeoff(
        spec.name, prob.basis.note, ms0, a, b, cs.noise_cap_pct, float(fixed_ms), len(vs)
    )
