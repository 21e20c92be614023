"""The Python reference simulation (sample-by-sample loop of plant, outer loop, DO, delay)
against scipy.signal.dlsim on the same closed-loop system.  Prints, does not assert."""

import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main(n: int = 2**15):
    from scipy.signal import dlsim

    from dobgen.loop.analysis import disturbance_loop
    from dobgen.loop.sampled import running_controller, simulate_loop
    from dobgen.pipeline.design import design
    from dobgen.spec.parse import load_spec

    d = design(load_spec(ROOT / "examples" / "hdd_discrete.toml"))
    s = d.sampled
    w = np.random.default_rng(1).standard_normal(n)
    t = time.perf_counter()
    y1 = simulate_loop(s.P_d, s.C_d, s.K_d, s.delay, w)["y"]
    t_ref = time.perf_counter() - t
    T = disturbance_loop(s.P_d, running_controller(s.C_d, s.K_d, s.delay))
    t = time.perf_counter()
    _, y2, _ = dlsim((T.A, T.B, T.C, T.D, T.dt), w)
    t_dl = time.perf_counter() - t
    err = float(np.max(np.abs(y1 - y2[:, 0])) / np.max(np.abs(y2)))
    return (
        [
            ("simulation: dobgen reference loop", t_ref, n / t_ref),
            ("simulation: scipy.signal.dlsim, same loop", t_dl, n / t_dl),
        ],
        t_ref / t_dl,
        err,
    )


if __name__ == "__main__":
    rows, ratio, err = main()
    for name, t, rate in rows:
        print(f"{name:52s} {t * 1000:9.1f} ms  {rate:12.0f} steps/s")
    print(f"ratio reference / dlsim wall time: {ratio:.2f} (traces agree to {err:.1e} relative)")
