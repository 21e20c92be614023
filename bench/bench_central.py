"""The convex DO's central point: Newton on the structured KKT system against the baseline.

The shipped point of the convex method is the barrier minimizer at a fixed mu
(dobgen.convex.central). Its Newton systems are assembled by blocks on a fixed pattern and
solved with the dense Youla coefficients eliminated last (dobgen.convex.kkt), and a path
stage ends at the roundoff floor of its decrement. The baseline, run in the same process
on the same problems, is the first version: the whole KKT matrix formed by sparse
products and factorized by sparse LU at every step, and every stage run until the
decrement stalls for three steps.

Prints (does not assert), per example: the synthesis time (problem build + solve with its
grid refinements), the time spent in the central point and its Newton steps, best of N,
for the baseline and the current code; the ratio current / baseline; and the largest
difference of the Youla parameter theta between the two, relative to its largest entry.

Run: OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python bench/bench_central.py
     [--examples ois_convex,hdd_convex] [--repeat 2]
"""

import argparse
import contextlib
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

ROOT = Path(__file__).resolve().parents[1]


def _baseline_newton_step(P, c, A, b, mu, cones, z, eq):
    """The first version's Newton step: the KKT matrix from whole-matrix sparse products."""
    s = b - A @ z
    gs, w = cones.derivatives(s)
    rows, cols = cones.pattern()
    W = sp.csr_array((w, (rows, cols)), shape=(s.size, s.size))
    g = (P @ z + c) / mu - A.T @ gs
    H = (P / mu + A.T @ W @ A).tocsc()
    Aeq, beq = eq[0], eq[1]
    k = Aeq.shape[0]
    h = H.diagonal()
    d = np.where(h > 0, 1 / np.sqrt(np.where(h > 0, h, 1.0)), 1.0)
    D = sp.diags_array(d)
    K = sp.block_array([[D @ H @ D, (Aeq @ D).T], [Aeq @ D, None]], format="csc")
    rhs = np.concatenate([-d * g, beq - Aeq @ z]) if k else -d * g
    lu = spla.splu(K)
    y = lu.solve(rhs)
    for _ in range(2):
        y = y + lu.solve(rhs - K @ y)
    dz = d * y[: z.size]
    return dz, float(dz @ (H @ dz)) / 2


@contextlib.contextmanager
def baseline():
    """The first version's Newton step and stopping rules, inside the block."""
    from dobgen.convex import central

    saved = (central._newton_step, central.PATH_DECREMENT, central.FLOOR_RATIO)
    central._newton_step = _baseline_newton_step
    central.PATH_DECREMENT = central.DECREMENT_TOL  # every stage to the floor
    central.FLOOR_RATIO = 0.0  # only the stall test ends a stage
    try:
        yield
    finally:
        central._newton_step, central.PATH_DECREMENT, central.FLOOR_RATIO = saved


def _synthesis(name: str):
    """A function running the convex synthesis of ``name``: (theta, total s, central s, steps)."""
    from dobgen.convex import solve as solve_mod
    from dobgen.convex.convex import bounds_from_spec, build_problem, solve, spec_variants
    from dobgen.convex.youla import youla_loop
    from dobgen.loop.running import build_loop
    from dobgen.spec.parse import load_spec

    spec = load_spec(ROOT / "examples" / f"{name}.toml")
    rl = build_loop(spec)
    loop = youla_loop(rl)
    vs, _names = spec_variants(spec)

    def run():
        spent, steps = [0.0], [0]
        inner = solve_mod.central_point

        def timed(pr, x):
            t = time.perf_counter()
            r = inner(pr, x)
            spent[0] += time.perf_counter() - t
            steps[0] += r.newton_steps
            return r

        solve_mod.central_point = timed
        try:
            t = time.perf_counter()
            prob = build_problem(loop, spec.convex, vs, rl.shaping)
            sol = solve(prob, spec.convex, bounds_from_spec(prob, spec.convex))
            total = time.perf_counter() - t
        finally:
            solve_mod.central_point = inner
        return np.asarray(sol.theta, float), total, spent[0], steps[0]

    return run


def _best(run, n: int):
    out = [run() for _ in range(n)]
    return min(out, key=lambda r: r[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", default="ois_convex,hdd_convex")
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    for name in a.examples.split(","):
        run = _synthesis(name)
        with baseline():
            th0, t0, c0, s0 = _best(run, a.repeat)
        th1, t1, c1, s1 = _best(run, a.repeat)
        diff = float(np.max(np.abs(th1 - th0)) / max(np.max(np.abs(th0)), 1e-300))
        print(
            f"{name}: synthesis baseline {t0:6.2f} s (central point {c0:5.2f} s, {s0} Newton "
            f"steps), current {t1:6.2f} s (central point {c1:5.2f} s, {s1} steps)"
        )
        print(
            f"{name}: ratio current / baseline: synthesis {t1 / t0:.2f}, central point "
            f"{c1 / c0:.2f}; theta difference {diff:.1e} (relative to its largest entry)"
        )


if __name__ == "__main__":
    main()
