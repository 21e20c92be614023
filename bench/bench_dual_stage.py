"""IEEJ 2022 dual-stage HDD benchmark: the example controller reproduced, the convex
multi-actuator DO, the limit of performance, the reduced DO, and n = 3.

    .venv/bin/python bench/bench_dual_stage.py [--stages baseline,design,limit,reduce,triple,hinf]
                                               [--cache DIR] [--design DIR/design.json]

Every figure is exact (lifted model, Lyapunov, RRO periodic state, Hamiltonian Ms) unless
marked "sim" (the benchmark-structure time simulation, seeds 1..14, 1 s after 0.1 s).
Ratios are against the example controller computed in the same process.  With --cache the
designs are stored and reused between runs of separate stages; with --design the DO of a
multi-actuator design.json (``dobgen design examples/hdd_dual_stage.toml --out DIR``) is
evaluated instead of designing one.  The last lines compare every figure with its target.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dobgen.multi.benchmark import hdd_dual_stage  # noqa: E402
from dobgen.multi.convex import Options  # noqa: E402
from dobgen.multi.design import baseline, design, figures_with_do  # noqa: E402
from dobgen.multi.design_file import do_system, read  # noqa: E402
from dobgen.multi.figures import noise_covariance  # noqa: E402
from dobgen.multi.hinf import HinfOptions, design_hinf  # noqa: E402
from dobgen.multi.reduce import export_do, hankel_balance, output_rms, truncate  # noqa: E402
from dobgen.multi.simulate import simulate  # noqa: E402
from dobgen.multi.spec import load  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REPORTED_WORST, REPORTED_BEST = 14.55, 12.80


def _cached(cache, name, fn):
    if cache is not None and (cache / f"{name}.pkl").exists():
        return pickle.loads((cache / f"{name}.pkl").read_bytes())
    t = time.time()
    out = fn()
    if cache is not None:
        (cache / f"{name}.pkl").write_bytes(pickle.dumps((out, time.time() - t)))
        return out, time.time() - t
    return out, time.time() - t


def _table(p, figs, sims=None, title=""):
    print(f"\n{title}")
    print(
        f"{'case':<16}{'3sig %Tp':>10}{'sim':>9}{'PES 3sig':>10}{'|y_pzt| bound nm':>18}"
        f"{'sim max nm':>12}{'Ms dB':>8}{'stable':>8}"
    )
    for i, (c, f) in enumerate(zip(p.cases, figs)):
        s = sims[i] if sims else None
        print(
            f"{c.name:<16}{f.three_sigma_pct:>10.3f}"
            f"{(s.three_sigma_pct if s else float('nan')):>9.3f}{f.pes_three_sigma_pct:>10.3f}"
            f"{f.act_peak_bound.get('pzt', float('nan')) * 1e9:>18.2f}"
            f"{(s.max_abs.get('pzt', float('nan')) * 1e9 if s else float('nan')):>12.2f}"
            f"{f.ms_db:>8.2f}{str(f.stable):>8}"
        )
    worst = max(f.three_sigma_pct for f in figs)
    k = int(np.argmax([f.three_sigma_pct for f in figs])) + 1
    line = f"worst 3 sigma {worst:.3f} % Tp (case {k})"
    if sims:
        line += f"; sim worst {max(s.three_sigma_pct for s in sims):.3f} % Tp"
    print(line)
    return worst


def _sims(p, do=None):
    out = []
    for c in p.cases:
        t = time.time()
        out.append(simulate(p, c, do=do))
        print(
            f"[bench] sim {c.name}: {out[-1].three_sigma_pct:.3f} % Tp ({time.time() - t:.1f} s)",
            file=sys.stderr,
            flush=True,
        )
    return out


def _checks(p, base, figs, label):
    lim = [b.ms_db + 1.0 for b in base]
    ok_ms = all(f.ms_db <= l + 1e-6 for f, l in zip(figs, lim))
    ok_st = all(f.stable for f in figs)
    ok_pzt = all(f.act_peak_bound["pzt"] < 50e-9 for f in figs)
    print(
        f"{label}: stable {sum(f.stable for f in figs)}/{len(figs)}; Ms <= own + 1 dB on "
        f"every case: {ok_ms}; stroke bound < 50 nm on every case: {ok_pzt}"
    )
    binding = [
        f"{c.name} ({f.ms_db - l:+.3f} dB)"
        for c, f, l in zip(p.cases, figs, lim)
        if f.ms_db > l - 0.05
    ]
    print(
        f"{label}: Ms limit binding (within 0.05 dB) on: {', '.join(binding) or 'none'}; "
        f"largest stroke bound {max(f.act_peak_bound['pzt'] for f in figs) * 1e9:.2f} nm"
    )
    return ok_ms and ok_st and ok_pzt


def _reduce(p, loops, do, do_figs, tol=0.02):
    """Smallest balanced truncation within ``tol`` of the unreduced worst-case 3 sigma."""
    full = max(f.three_sigma_pct for f in do_figs)
    L = loops[p.nominal]
    cov = np.diag(noise_covariance(L))
    w_in = np.sqrt(np.r_[cov[L.outputs["pes"]], cov[L.outputs["v"]]])
    w_out = output_rms(do, w_in)
    hsv = hankel_balance(do, w_in, w_out)[0]
    tail = np.cumsum(hsv[::-1])[::-1] / np.sum(hsv)
    order = int(np.argmax(tail < 1e-3)) or len(hsv)
    tried = []
    while True:
        red = truncate(do, order, w_in, w_out)
        figs = figures_with_do(p, loops, red, grid=False)
        worst = max(f.three_sigma_pct for f in figs)
        tried.append((order, worst))
        print(f"[bench] reduced order {order}: worst {worst:.3f} % Tp", file=sys.stderr, flush=True)
        if (all(f.stable for f in figs) and abs(worst - full) <= tol * full) or order >= do.n:
            return red, figs, tried, hsv
        order = min(do.n, int(order * 1.5) + 1)


def _designed(a, p, loops, base):
    """(DO, exact figures with it, a line about where it came from)."""
    if a.design is not None:
        data = read(a.design)
        do = do_system(data)
        figs = figures_with_do(p, loops, do, grid=False)  # Ms by the Hamiltonian (exact)
        return do, figs, f"DO of {a.design} (order {do.n}, {data['rounds']} refinement rounds)"
    d, t_d = _cached(a.cache, "design", lambda: design(p, Options(), loops, base))
    return (
        d.do,
        d.figures,
        f"designed here: {t_d:.1f} s, last solve {d.solution.seconds:.1f} s, refinement "
        f"rounds {d.rounds}; notes: {d.notes}",
    )


def _verdicts(rows) -> None:
    """The targets, one line each: name, value, target, met."""
    print("\nTargets")
    for name, value, target, ok in rows:
        word = "not run" if ok is None else ("yes" if ok else "no")
        print(f"  {name:<52}{value:<44}{target:<26}{word}")


def _stages(a, p, loops, base, t_base, verdicts) -> None:
    stages = set(a.stages.split(","))
    w0 = max(f.three_sigma_pct for f in base)
    if "baseline" in stages:
        sims = _sims(p)
        _table(p, base, sims, "Example controller (no DO)")
        best = min(f.three_sigma_pct for f in base)
        rel = 100 * (w0 / REPORTED_WORST - 1)
        print(
            f"reported: worst ~{REPORTED_WORST} (case 9), best ~{REPORTED_BEST} (case 5); exact "
            f"worst {w0:.3f} ({rel:+.2f} %), best {best:.3f} "
            f"({100 * (best / REPORTED_BEST - 1):+.2f} %); sim worst "
            f"{max(s.three_sigma_pct for s in sims):.3f}; baseline figures {t_base:.1f} s"
        )
        verdicts.append(
            (
                "example controller: worst 3 sigma vs reported 14.55",
                f"{w0:.3f} % Tp ({rel:+.2f} %)",
                "within 5 %",
                abs(rel) <= 5.0,
            )
        )
    if stages & {"design", "reduce"}:
        do, figs_do, origin = _designed(a, p, loops, base)
        if "design" in stages:
            _design_stage(p, base, do, figs_do, origin, w0, verdicts)
        if "reduce" in stages:
            _reduce_stage(p, loops, base, do, figs_do, verdicts)
    if "limit" in stages:
        lp, t_l = _cached(
            a.cache, "limit", lambda: design(p, Options(n_fir=60, repeat=2), loops, base)
        )
        w = _table(p, lp.figures, None, "Limit of performance (n_fir 60, disturbance poles x2)")
        _checks(p, base, lp.figures, "limit")
        print(
            f"limit: the solver's worst-case normalized variance {lp.solution.worst:.4f}, i.e. "
            f"3 sigma >= {np.sqrt(lp.solution.worst):.4f} x the example on the design grid "
            f"(a relaxation); exact ratio of that design {w / w0:.4f}; {t_l:.1f} s"
        )
        verdicts.append(
            (
                "limit of performance (any DO in the n_fir 60 basis)",
                f">= {np.sqrt(lp.solution.worst):.4f} x (grid relaxation)",
                "reported",
                True,
            )
        )
    if "triple" in stages:
        _triple_stage(a, w0)
    if "hinf" in stages:
        _hinf_stage(a, p, loops, base, w0, verdicts)


#: the H-inf DO of docs/dual_stage.md: W_base (1/W = -14 dB below 300 Hz), two W_peak at the
#: largest fan lines, channel penalty 2 (the smallest of 0.1, 0.5, 1, 2 stable on 9/9)
HINF = HinfOptions(
    lower_db=-14.0,
    bandwidth_hz=300.0,
    peaks=((5850.0, 0.04, -6.0), (6660.0, 0.01, -6.0)),
    effort=2.0,
    model_order=16,
)


def _hinf_stage(a, p, loops, base, w0, verdicts) -> None:
    d, t_h = _cached(a.cache, "hinf", lambda: design_hinf(p, HINF, loops, base))
    w = _table(p, d.figures, None, f"H-inf DO (order {d.do.n}; {d.notes[0]})")
    _checks(p, base, d.figures, "H-inf DO")
    stable = all(f.stable for f in d.figures)
    print(f"H-inf ratio worst 3 sigma / example: {w / w0:.4f}; {t_h:.1f} s")
    verdicts.append(
        (
            "H-inf DO: worst 3 sigma / example's",
            f"{w / w0:.4f} x" if stable else "unstable case(s)",
            "<= 0.55",
            stable and w / w0 <= 0.55,
        )
    )


def _design_stage(p, base, do, figs_do, origin, w0, verdicts) -> None:
    sims = _sims(p, do)
    w = _table(p, figs_do, sims, f"With the DO (order {do.n})")
    _checks(p, base, figs_do, "DO")
    print(f"ratio worst 3 sigma DO / example: {w / w0:.4f} (target <= 0.55, stretch 0.5); {origin}")
    stable = sum(f.stable for f in figs_do)
    margin = max(f.ms_db - b.ms_db for b, f in zip(base, figs_do))
    pk = max(f.act_peak_bound["pzt"] for f in figs_do) * 1e9
    pk_sim = max(s.max_abs["pzt"] for s in sims) * 1e9
    w_sim = max(s.three_sigma_pct for s in sims)
    verdicts += [
        (
            "DO: worst 3 sigma / example's (exact; sim)",
            f"{w / w0:.4f} x ({w:.3f} % Tp; sim {w_sim / w0:.4f} x)",
            "<= 0.55 (stretch 0.5)",
            w / w0 <= 0.55,
        ),
        ("DO: stable cases", f"{stable}/{len(figs_do)}", "9/9", stable == len(figs_do)),
        (
            "DO: max |y_pzt| (5-sigma bound; sim max)",
            f"{pk:.2f} nm (sim {pk_sim:.2f} nm)",
            "< 50 nm",
            pk < 50.0 and pk_sim < 50.0,
        ),
        (
            "DO: largest Ms increase over own without the DO",
            f"{margin:+.3f} dB",
            "<= +1 dB",
            margin <= 1.0 + 1e-6,
        ),
    ]


def _reduce_stage(p, loops, base, do, figs_do, verdicts) -> None:
    red, figs, tried, hsv = _reduce(p, loops, do, figs_do)
    w = _table(p, figs, None, f"Reduced DO, order {red.n} (from {do.n})")
    full = max(f.three_sigma_pct for f in figs_do)
    print(
        f"reduced worst {w:.3f} vs unreduced {full:.3f}: {100 * (w / full - 1):+.3f} % "
        f"(target within 2 %); tried {tried}"
    )
    _checks(p, base, figs, "reduced DO")
    ex = export_do(red, p.names, do.n)
    print(
        f"export: {ex['order']} states at {ex['rate_hz']:.1f} Hz, inputs {ex['inputs']}, "
        f"outputs {ex['outputs']}"
    )
    verdicts.append(
        (
            f"reduced DO (order {red.n}): worst vs unreduced",
            f"{100 * (w / full - 1):+.3f} %",
            "within 2 %",
            abs(w / full - 1) <= 0.02 and all(f.stable for f in figs),
        )
    )


def _triple_stage(a, w0) -> None:
    p3 = load(ROOT / "examples" / "hdd_triple_stage.toml")
    (l3, b3), _ = _cached(a.cache, "baseline3", lambda: baseline(p3))
    print(
        f"\ntriple stage (n = 3): no-DO worst {max(f.three_sigma_pct for f in b3):.3f} % Tp "
        f"(dual-stage {w0:.3f}: the third actuator has no outer controller)"
    )
    d3, t3 = _cached(a.cache, "design3", lambda: design(p3, Options(n_fir=10), l3, b3))
    w3 = _table(p3, d3.figures, None, "Triple stage with the DO (n_fir 10)")
    print(
        f"triple-stage ratio: {w3 / w0:.4f}; {t3:.1f} s; max |y_ma| bound "
        f"{max(f.act_peak_bound['ma'] for f in d3.figures) * 1e9:.2f} nm (stroke 10 nm)"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", default="baseline,design,limit,reduce,triple")
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--design", type=Path, default=None, help="a multi design.json to evaluate")
    a = ap.parse_args(argv)
    if a.cache is not None:
        a.cache.mkdir(parents=True, exist_ok=True)
    p = hdd_dual_stage()
    (loops, base), t_base = _cached(a.cache, "baseline", lambda: baseline(p))
    verdicts: list = []
    _stages(a, p, loops, base, t_base, verdicts)
    _verdicts(verdicts)
    return 0


if __name__ == "__main__":
    sys.exit(main())
