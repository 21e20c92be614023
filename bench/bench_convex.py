"""Convex DO on hdd_convex: the targets and the synthesis time.

Prints (does not assert):
* synthesis time (problem build + cvxpy/Clarabel solve with grid refinement and the
  per-member Ms re-linearization), best of 3, and its ratio to the paper's H-inf LMI
  synthesis of the same loop (hdd_discrete, stage 1 + 2) timed in the same process;
* target 1: Ms <= baseline + 0.0 dB, output noise <= +2 %: PES (realized, certified DO);
* target 2: hdd_convex as shipped (cap +10 %): PES, noise, Ms, order, each member's Ms;
* the limit of performance of the H-inf hdd_discrete DO.

Run: OMP_NUM_THREADS=1 .venv/bin/python bench/bench_convex.py
"""

import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def best_of(f, n=3):
    ts, out = [], None
    for _ in range(n):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def main():
    from dobgen.convex.convex import (
        bounds_from_spec,
        build_problem,
        limit_of_performance,
        solve,
        spec_variants,
        synthesize_convex,
    )
    from dobgen.convex.youla import youla_loop
    from dobgen.hinf.problem import generalized_plant_of, weights
    from dobgen.hinf.problem import synth as _synth
    from dobgen.loop.running import build_loop
    from dobgen.pipeline.design import design
    from dobgen.spec.parse import load_spec

    spec = load_spec(ROOT / "examples" / "hdd_convex.toml")
    rl = build_loop(spec)
    loop = youla_loop(rl)
    vs, names = spec_variants(spec)
    sh = rl.shaping
    cs = spec.convex

    def synth():
        t = time.perf_counter()
        prob = build_problem(loop, cs, vs, sh)
        return prob, time.perf_counter() - t, solve(prob, cs, bounds_from_spec(prob, cs))

    t_syn, (prob, t_build, sol) = best_of(synth)
    hd = load_spec(ROOT / "examples" / "hdd_discrete.toml")
    G = generalized_plant_of(build_loop(hd), "discrete", *weights(hd))
    t_hinf, _ = best_of(lambda: _synth(G, hd), 1)
    print(
        f"synthesis (hdd_convex, {len(vs)} population members): {t_syn:.2f} s "
        f"(problem build {t_build:.2f} s, then {sol.setup_time_s + sol.solve_time_s:.2f} s cvxpy "
        "+ Clarabel, "
        f"{sol.rounds} round(s), "
        f"{sol.grid_points} grid points); H-inf LMI synthesis of the same loop {t_hinf:.2f} s; "
        f"ratio convex / H-inf {t_syn / t_hinf:.2f}"
    )

    c1 = replace(cs, ms_delta_db=0.0, noise_cap_pct=2.0)
    r1, _ = synthesize_convex(loop, c1, vs, sh, (), "CLARABEL", names)
    c = r1.certificate
    print(
        "target 1 (Ms <= baseline + 0.0 dB, noise <= +2 %, goal PES <= -20.9 %): PES "
        f"{c['pes_change_pct']:+.2f} %, "
        f"noise {c['noise_change_pct']:+.2f} %, Ms {c['ms_db'] - r1.baseline['ms_db']:+.3f} dB, "
        f"order {r1.order}, "
        f"certificate {'passed' if c['all_met'] else 'FAILED'}"
    )

    t = time.perf_counter()
    d = design(spec)
    t_design = time.perf_counter() - t
    r = d.convex
    c = r.certificate
    worst = max(v["ms_db"] - m0 for v, m0 in zip(c["variants"], r.baseline["variant_ms_db"]))
    print(
        "target 2 (hdd_convex: cap +10 %, goal PES <= -35 %, members Ms <= own + 0.5 dB, order "
        "<= 10): "
        f"PES {c['pes_change_pct']:+.2f} %, noise {c['noise_change_pct']:+.2f} %, "
        f"Ms {c['ms_db'] - r.baseline['ms_db']:+.3f} dB, worst member Ms over its own without DO "
        f"{worst:+.3f} dB, "
        f"order {r.order} (full {r.K_full.n}), certificate "
        f"{'passed' if c['all_met'] else 'FAILED'}, "
        f"design wall time {t_design:.1f} s"
    )
    for s in r.reduction:
        print(
            f"  order {s['order']:2d}: Ms {s['ms_db']:.3f} dB ({s['ms_loss_db']:+.3f}), PES loss "
            f"{s['pes_loss_pct']:+.2f} %, {'accepted' if s['accepted'] else 'rejected'}: "
            f"{s['reason']}"
        )

    dh = design(hd)
    lp = limit_of_performance(dh.sampled, dh.spec)
    print(
        "limit of performance, hdd_discrete (H-inf): shipped PES "
        f"{lp['shipped_pes_change_pct']:+.2f} % at Ms "
        f"{lp['ms_change_db']:+.2f} dB and noise {lp['noise_change_pct']:+.1f} %; convex optimum "
        f"{lp['optimum_pes_change_pct']:+.2f} %; fraction {lp['fraction_pct']:.0f} %"
    )


if __name__ == "__main__":
    main()
