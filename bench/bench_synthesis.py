"""Synthesis speed (prints, asserts nothing; run with one BLAS thread).

1. The LMI (cvxpy + Clarabel) against the Riccati solver (slycot via python-control hinfsyn)
   on the same scaled continuous HDD generalized plant.
2. The discrete HDD (hdd_discrete: ZOH plant, discrete outer loop, one-sample delay): both LMI
   stages as dobgen runs them (through the bilinear map) against the baseline of the direct
   discrete LMIs (4n + 2 rows), same process, same plant; goal <= 1 s.
3. The certificate's Riccati cross-check on the discrete HDD (python-control imported
   beforehand, as in a design run; the one-off import is printed separately); goal <= 0.3 s.
"""

import os
import sys
import time
import warnings
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
warnings.simplefilter("ignore")


def _best(fn, repeats):
    out, ts = None, []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def continuous_rows(repeats: int = 3):
    import control

    from dobgen.hinf.conditioning import scale_plant
    from dobgen.hinf.lmi import solve_lmi
    from dobgen.hinf.problem import generalized_plant_of, weights
    from dobgen.loop.running import build_loop
    from dobgen.spec.parse import load_spec

    spec = load_spec(ROOT / "examples" / "hdd.toml")
    Gs, _ = scale_plant(generalized_plant_of(build_loop(spec), "continuous", *weights(spec)))
    n = Gs.n
    t_lmi, s = _best(lambda: solve_lmi(Gs, "CLARABEL"), repeats)
    B = np.hstack([Gs.B1, np.zeros((n, 1)), Gs.B2])
    C = np.vstack([Gs.C1, Gs.C2])
    D = np.block([[Gs.D11, np.zeros((1, 1)), Gs.D12], [Gs.D21, np.array([[1e-4]]), Gs.D22]])
    t_ric, r = _best(lambda: control.hinfsyn(control.ss(Gs.A, B, C, D), 1, 1), repeats)
    return [
        ("synthesis: LMI (cvxpy + Clarabel), stage 1", t_lmi, s.gamma),
        ("synthesis: Riccati (slycot hinfsyn, noise 1e-4)", t_ric, float(r[2])),
    ], t_lmi / t_ric


def discrete_rows(repeats: int = 3):
    from dobgen.hinf.certificate import riccati_crosscheck
    from dobgen.hinf.conditioning import scale_plant
    from dobgen.hinf.lmi import solve_lmi, synthesize
    from dobgen.hinf.problem import generalized_plant_of, weights
    from dobgen.loop.running import build_loop
    from dobgen.spec.parse import load_spec

    spec = load_spec(ROOT / "examples" / "hdd_discrete.toml")
    G = generalized_plant_of(build_loop(spec), "discrete", *weights(spec))

    def direct():  # baseline: the discrete LMIs solved as they are (both stages)
        Gs, _ = scale_plant(G)
        s1 = solve_lmi(Gs, "CLARABEL", allow_fallback="scs")
        s2 = solve_lmi(
            Gs, "CLARABEL", gamma_max=1.02 * s1.gamma, xy_margin=0.03, allow_fallback="scs"
        )
        return s2.gamma

    t_new, syn = _best(lambda: synthesize(G), repeats)
    t_base, g_base = _best(direct, 1)
    import subprocess  # the one-off import of python-control + slycot, in a fresh interpreter

    t_import = float(
        subprocess.run(
            [
                sys.executable,
                "-c",
                "import time; t = time.perf_counter(); import control, "
                "slycot; print(time.perf_counter() - t)",
            ],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    t_ric, (rg, _) = _best(
        lambda: riccati_crosscheck(
            G, spec.synthesis.noise_for_riccati, gamma_start=4.0 * syn.gamma_opt
        ),
        repeats,
    )
    t_ric0, (rg0, _) = _best(lambda: riccati_crosscheck(G, spec.synthesis.noise_for_riccati), 1)
    rows = [
        ("discrete HDD synthesis, both stages (bilinear map)", t_new, syn.gamma),
        ("discrete HDD synthesis, both stages (direct LMIs, baseline)", t_base, g_base),
        ("discrete HDD Riccati cross-check (certificate, bisection from 4 gamma_opt)", t_ric, rg),
        ("discrete HDD Riccati cross-check (python-control hinfsyn, baseline)", t_ric0, rg0),
    ]
    return rows, t_new / t_base, t_import, syn


if __name__ == "__main__":
    rows, ratio = continuous_rows()
    t_cont = rows[0][1]
    for name, t, g in rows:
        print(f"{name:60s} {t * 1000:9.1f} ms  gamma {g:.4f}")
    print(f"ratio LMI / Riccati wall time: {ratio:.1f}")
    drows, dratio, t_imp, syn = discrete_rows()
    for name, t, g in drows:
        print(f"{name:60s} {t * 1000:9.1f} ms  gamma {g:.4f}")
    print(
        f"ratio discrete synthesis / direct-LMI baseline: {dratio:.2f} "
        f"(goal <= 1 s: {'met' if drows[0][1] <= 1.0 else 'NOT met'}; stage times "
        + ", ".join(f"{s['time_s'] * 1000:.0f} ms" for s in syn.stages)
        + ")"
    )
    print(
        "ratio discrete synthesis (both stages) / continuous stage 1 in this process: "
        f"{drows[0][1] / t_cont:.1f} "
        "(load-independent; times this ratio the unloaded continuous stage-1 time estimates the "
        "unloaded figure)"
    )
    print(
        f"ratio cross-check / hinfsyn baseline: {drows[2][1] / drows[3][1]:.2f}; "
        f"Riccati cross-check {drows[2][1] * 1000:.0f} ms (goal <= 300 ms: "
        f"{'met' if drows[2][1] <= 0.3 else 'NOT met'}); one-off import of python-control + "
        f"slycot (fresh interpreter) {t_imp * 1000:.0f} ms"
    )
    sys.exit(0)
