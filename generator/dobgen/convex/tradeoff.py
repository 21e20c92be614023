"""Trade-off curves of the convex DO: the best PES any LTI DO reaches in the loop that runs,
against the Ms allowance and against the output-noise cap (``dobgen tradeoff SPEC``).

Each point is one convex problem (:mod:`dobgen.convex.convex`) with the spec's basis and the spec's
other bounds (population members included); only the bound on the curve's axis changes.
Points are full-order optima of the basis (no order reduction, no solve margin): the limit
of performance, not a shipped DO.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from dobgen.app import progress

MS_ALLOWANCES_DB = (0.0, 0.25, 0.5, 1.0)
NOISE_CAPS_PCT = (0.0, 2.0, 5.0, 10.0, 20.0, 50.0, None)


@dataclass(frozen=True)
class TradeoffPoint:
    ms_delta_db: float | None
    noise_cap_pct: float | None
    status: str
    pes_change_pct: float | None     # None: infeasible
    noise_change_pct: float | None
    ms_db: float | None              # the bound's value in dB (absolute)
    do_stable: bool | None = None    # is C_DO(Q) itself stable (needed to switch it off while running)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Tradeoff:
    name: str
    basis: str
    ms_without_db: float
    vs_ms: tuple[TradeoffPoint, ...]       # noise cap at the spec's, then unconstrained
    vs_noise: tuple[TradeoffPoint, ...]    # Ms allowance fixed at the spec's
    fixed_noise_cap_pct: float | None
    fixed_ms_delta_db: float
    variants: int

    def as_dict(self) -> dict:
        return {"name": self.name, "basis": self.basis, "ms_without_db": self.ms_without_db,
                "fixed_noise_cap_pct": self.fixed_noise_cap_pct, "fixed_ms_delta_db": self.fixed_ms_delta_db,
                "variants": self.variants, "vs_ms": [p.as_dict() for p in self.vs_ms],
                "vs_noise": [p.as_dict() for p in self.vs_noise]}


def tradeoff(spec, ms_allowances=MS_ALLOWANCES_DB, noise_caps=NOISE_CAPS_PCT) -> Tradeoff:
    """Solve the spec's convex problem along both axes."""
    from dobgen.convex.convex import bounds_from_spec, build_problem, _variants, db, solve, spec_disturbance_set
    from dobgen.pipeline.design import design_pieces, disturbance_shaping
    from dobgen.convex.youla import do_from_q, running_loop
    progress.stage("building the convex problem (Youla basis, frequency grid)")
    _, _, _, P_d, C_d, _, delay = design_pieces(spec)
    loop = running_loop(P_d, C_d, delay)
    vs, _ = _variants(spec)
    cs = replace(spec.convex, margin_db=0.0)
    prob = build_problem(loop, cs, vs, disturbance_shaping(spec), tuple(p.w_rad_s for p in spec.weight.peaks),
                         dset=spec_disturbance_set(spec))
    ms0 = float(db(prob.base.ms))
    fixed_ms = cs.ms_delta_db if cs.ms_max_db is None else cs.ms_max_db - ms0

    def point(ms_delta, cap):
        c = replace(cs, ms_max_db=None, ms_delta_db=ms_delta, noise_cap_pct=cap)
        b = bounds_from_spec(prob, c)
        sol = solve(prob, c, b, spec.synthesis.solver)
        if sol.theta is None:
            return TradeoffPoint(ms_delta, cap, sol.status, None, None, float(db(b.ms)))
        K = do_from_q(prob.basis.q(sol.theta), loop.G)
        return TradeoffPoint(ms_delta, cap, sol.status, 100 * (sol.pes / prob.base.pes - 1),
                             100 * (sol.noise / prob.base.noise - 1), float(db(b.ms)), bool(K.is_stable()))

    caps = (cs.noise_cap_pct,) if cs.noise_cap_pct is None else (cs.noise_cap_pct, None)
    todo = [(m, c) for c in caps for m in ms_allowances] + [(fixed_ms, c) for c in noise_caps]
    pts = []
    with progress.bar("tradeoff points (one convex solve each)", len(todo)) as advance:
        for m, c in todo:
            pts.append(point(m, c))
            advance()
    na = len(caps) * len(ms_allowances)
    a, b = tuple(pts[:na]), tuple(pts[na:])
    return Tradeoff(spec.name, prob.basis.note, ms0, a, b, cs.noise_cap_pct, float(fixed_ms), len(vs))


def _f(v, fmt):
    return "infeasible" if v is None else fmt.format(v)


def _st(p: TradeoffPoint) -> str:
    return "-" if p.do_stable is None else ("yes" if p.do_stable else "no")


def render(t: Tradeoff) -> str:
    cap = "unconstrained" if t.fixed_noise_cap_pct is None else f"{t.fixed_noise_cap_pct:+g} %"
    out = [f"# Trade-off: {t.name}", "",
           f"PES variance (plant-input disturbance) at the convex optimum of the spec's objective over all "
           f"stable Youla parameters in the basis {t.basis}, in the loop that runs; Ms without the DO {t.ms_without_db:.2f} dB"
           + (f"; Ms bounds on {t.variants} population members as the spec asks" if t.variants else "") + ".", "",
           f"## PES vs Ms allowance (output-noise cap {cap}" + (", then none)" if t.fixed_noise_cap_pct is not None
                                                                else ")"), "",
           "| Ms allowance (dB) | Ms bound (dB) | output-noise cap | PES change | output-noise change | DO stable |",
           "|---:|---:|---:|---:|---:|---|"]
    for p in t.vs_ms:
        c = "none" if p.noise_cap_pct is None else f"{p.noise_cap_pct:+g} %"
        out.append(f"| {p.ms_delta_db:+.2f} | {p.ms_db:.2f} | {c} | {_f(p.pes_change_pct, '{:+.2f} %')} | "
                   f"{_f(p.noise_change_pct, '{:+.2f} %')} | {_st(p)} |")
    out += ["", f"## PES vs output-noise cap (Ms allowance {t.fixed_ms_delta_db:+.2f} dB)", "",
            "| output-noise cap | PES change | output-noise change | DO stable |", "|---:|---:|---:|---|"]
    for p in t.vs_noise:
        c = "none" if p.noise_cap_pct is None else f"{p.noise_cap_pct:+g} %"
        out.append(f"| {c} | {_f(p.pes_change_pct, '{:+.2f} %')} | {_f(p.noise_change_pct, '{:+.2f} %')} | "
                   f"{_st(p)} |")
    out += ["", "Full-order optima of the basis (no solve margin, no order reduction). Every stabilizing DO is "
            "a candidate, also those that are unstable themselves (DO stable: no); a shipped DO must be stable "
            "(convex.do_stability)."]
    return "\n".join(out) + "\n"


def plot(t: Tradeoff, path: Path) -> None:
    from matplotlib.figure import Figure    # no pyplot: no global backend switch, no open figures
    fig = Figure(figsize=(10, 4))
    ax = fig.subplots(1, 2)
    for c in dict.fromkeys(p.noise_cap_pct for p in t.vs_ms):
        pts = [p for p in t.vs_ms if p.noise_cap_pct == c and p.pes_change_pct is not None]
        ax[0].plot([p.ms_delta_db for p in pts], [p.pes_change_pct for p in pts], "o-",
                   label="no noise cap" if c is None else f"noise cap {c:+g} %")
    ax[0].legend()
    ax[0].set(xlabel="Ms allowance over the loop without DO (dB)", ylabel="PES variance change (%)",
              title="PES vs Ms allowance")
    pts = [p for p in t.vs_noise if p.pes_change_pct is not None]
    finite = [p for p in pts if p.noise_cap_pct is not None]
    ax[1].plot([p.noise_cap_pct for p in finite], [p.pes_change_pct for p in finite], "o-", label="capped")
    free = [p for p in pts if p.noise_cap_pct is None]
    for p in free:
        ax[1].axhline(p.pes_change_pct, color="gray", ls="--",
                      label=f"no cap (noise {p.noise_change_pct:+.0f} %)")
    ax[1].set(xlabel="output-noise variance cap (%)", ylabel="PES variance change (%)",
              title="PES vs output-noise cap")
    ax[1].legend()
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})


def write_outputs(t: Tradeoff, out: Path) -> list[str]:
    import json
    from dobgen.pipeline.design_json import _clean
    (out / "tradeoff.md").write_text(render(t))
    (out / "tradeoff.json").write_text(json.dumps(_clean(t.as_dict()), indent=1, sort_keys=True) + "\n")
    plot(t, out / "tradeoff.png")
    return ["tradeoff.md", "tradeoff.json", "tradeoff.png"]



def new_output_dir(out) -> Path:
    """``out`` as a new or empty directory (for builds without :mod:`dobgen.app.outdir`)."""
    from dobgen.errors import DobgenError
    p = Path(out)
    if p.exists() and (not p.is_dir() or any(p.iterdir())):
        raise DobgenError(f"{p} exists and is not an empty directory: give a new one")
    p.mkdir(parents=True, exist_ok=True)
    return p
