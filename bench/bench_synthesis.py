"""Synthesis speed: the LMI (cvxpy + Clarabel) against the Riccati solver (slycot via
python-control hinfsyn) on the same scaled HDD generalized plant.  Prints, does not assert."""
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main(repeats: int = 3):
    import control
    from dobgen.design import design_pieces
    from dobgen.genplant import generalized_plant
    from dobgen.scaling import scale_plant
    from dobgen.spec import load_spec
    from dobgen.synthesis import solve_lmi

    spec = load_spec(ROOT / "examples" / "hdd.toml")
    pm, ol, W, *_ = design_pieces(spec)
    Gs, _ = scale_plant(generalized_plant(pm.P, ol.C, W))
    n = Gs.n
    t_lmi, t_ric = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        s = solve_lmi(Gs, "CLARABEL")
        t_lmi.append(time.perf_counter() - t)
        B = np.hstack([Gs.B1, np.zeros((n, 1)), Gs.B2])
        C = np.vstack([Gs.C1, Gs.C2])
        D = np.block([[Gs.D11, np.zeros((1, 1)), Gs.D12], [Gs.D21, np.array([[1e-4]]), Gs.D22]])
        t = time.perf_counter()
        _, _, gam, _ = control.hinfsyn(control.ss(Gs.A, B, C, D), 1, 1)
        t_ric.append(time.perf_counter() - t)
    rows = [("synthesis: LMI (cvxpy + Clarabel), stage 1", min(t_lmi), s.gamma),
            ("synthesis: Riccati (slycot hinfsyn, noise 1e-4)", min(t_ric), float(gam))]
    return rows, min(t_lmi) / min(t_ric)


if __name__ == "__main__":
    rows, ratio = main()
    for name, t, g in rows:
        print(f"{name:52s} {t * 1000:9.1f} ms  gamma {g:.4f}")
    print(f"ratio LMI / Riccati wall time: {ratio:.1f}")
    sys.exit(0)
