"""Robust convex DO on a sum-of-modes HDD population: the figures, not timings.

examples/hdd_modes_population.toml: a single-stage VCM written as a mode table (zeta
0.001-0.002), every mode's frequency varying +-15 %, damping -30 % and residue +-20 % on its
own; the convex DO is designed on the nominal drive and 16 seeded members
(examples/populations/hdd_modes_fresh.toml: 100 fresh ones, another seed).  Prints, for the
design set and the fresh set: members stable with the DO (by the eigenvalues of the loop that
runs), the worst Ms with and without the DO and their difference, each member's NRPE 3-sigma change
(the non-repeatable error, exact), the worst member's, and how many members improve; and the
worst disagreement between the reported Ms and an independent |S| evaluation on a grid packed
around each member's modes.

Run: OPENBLAS_NUM_THREADS=1 nice .venv/bin/python bench/bench_modes_population.py [--out DIR]
(about 10-20 min on a loaded 2-core machine; DIR keeps design.json for `dobgen verify`).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def independent_ms_db(P_d, C_d, K, delay):
    """max |S| (dB) with S = 1 / (1 - P (C - K) z^-delay), on a log + linear grid packed
    around every lightly damped pole of P_d (rad/s)."""
    from dobgen.lti import siso

    fs = 1 / P_d.dt
    f = [np.geomspace(1.0, fs / 2 * 0.999999, 20000), np.linspace(1.0, fs / 2 * 0.999999, 20000)]
    for p in np.linalg.eigvals(P_d.A):
        if p.imag > 0 and abs(p) > 0.2:
            s = np.log(p) * fs
            z = max(-s.real / abs(s), 1e-4)
            f.append(abs(s) / 2 / np.pi * (1 + z * np.linspace(-10, 10, 401)))
    f = np.unique(np.concatenate(f))
    f = f[(f > 0) & (f < fs / 2)]
    w = 2 * np.pi * f
    zinv = np.exp(-1j * w / fs * delay)
    cu = siso(C_d, w) - (siso(K, w) if K is not None else 0)
    S = 1 / (1 - siso(P_d, w) * cu * zinv)
    return float(20 * np.log10(np.max(np.abs(S))))


def summary(label, rep, d, mem):
    s = rep.summary()
    res = rep.results
    n = len(res)
    stable = sum(r.with_do.stable for r in res)
    nrpe = [100 * (r.fig_with.nrpe_3sigma_exact / r.fig_without.nrpe_3sigma_exact - 1) for r in res]
    ms_gap = 0.0
    lp = d.sampled.loop
    for m, r in zip(mem, res):
        if r.with_do.stable:
            ms_gap = max(ms_gap, abs(independent_ms_db(m.P_d, lp.C_d, d.sampled.K_d, lp.delay)
                                     - r.with_do.ms_db))  # fmt: skip
    w0, w1 = s["without"]["ms_db"]["max"], s["with"]["ms_db"]["max"]
    print(f"{label}: {n} members")
    print(f"  stable with the DO (eigenvalues): {stable} / {n}")
    print(f"  worst Ms without {w0:.3f} dB, with {w1:.3f} dB: {w1 - w0:+.3f} dB (limit +0.5)")
    print(
        f"  NRPE 3-sigma change per member: worst {max(nrpe):+.2f} %, best {min(nrpe):+.2f} %, "
        f"better on {sum(x < 0 for x in nrpe)} / {n}"
    )
    print(f"  reported Ms vs independent |S| grid: largest difference {ms_gap:.4f} dB")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT / "generator"))
    from dobgen.pipeline.design import design
    from dobgen.plant.population import members
    from dobgen.spec.parse import load_spec
    from dobgen.verify.population import verify_design, with_population_file

    spec = load_spec(ROOT / "examples/hdd_modes_population.toml")
    d = design(spec, population_check=False)
    cert = d.convex.certificate
    print(f"DO order {d.sampled.K_d.n}, |z|max {cert['do_spectral_radius']:.6f}, "
          f"certificate {'met' if cert['all_met'] else 'NOT met: ' + cert['failed']}")  # fmt: skip
    ref = cert.get("stability_refinement")
    print(f"exact stability refinement: {ref if ref else 'not needed (first solve passed)'}")
    if a.out:
        from dobgen.pipeline.design_json import write_json

        Path(a.out).mkdir(parents=True, exist_ok=True)
        write_json(d, Path(a.out) / "design.json")
    for label, sp in (
        ("design set", spec),
        (
            "fresh set",
            with_population_file(spec, ROOT / "examples/populations/hdd_modes_fresh.toml"),
        ),
    ):
        mem = members(sp)
        rep = verify_design(d, sp, simulate=False)
        summary(label, rep, d, mem)


if __name__ == "__main__":
    main()
