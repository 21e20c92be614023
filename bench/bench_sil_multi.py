"""SIL over the bus of the IEEJ 2022 dual-stage loop: 3 sigma with and without the DO against
the model's, and the commands bit-exact against the model.

The generated multirate controller (Cd_vcm, Cd_pzt at Ts, Fm_vcm, Fm_pzt at Ts/2, the DO)
runs as a CAN node (natively where the kernel has CAN, else in the SIL VM); the harness
simulates the benchmark's plant (continuous plants at Ts/20, 14 uniform noise sources seeded
1..14, RRO per sector) of one case and closes the loop over the bus: one PES frame in, the
2 x 2 command frames out per PES sample.  Per phase (DO on, DO off) it prints the 3 sigma of
the fine position error over the bus, the model's time simulation of the same record
(float64 blocks, same noise: the difference is the controller's number format), the model's
exact 3 sigma (Lyapunov + periodic RRO: the difference adds the statistics of one record),
whether the commands are bit-exact against the model, and the bus's steps per second.

    python bench/bench_sil_multi.py [--do synthetic|DESIGN.json|DO.npz] [--format q31]
        [--steps 55440] [--case 1] [--codegen DIR] [--transport auto|native|vm]

``--steps 55440`` is the benchmark's 1.1 s (the first 1/11 dropped); ``--case`` indexes the
nine cases (the nominal RT case by default); ``--codegen DIR`` reuses a codegen-multi folder.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from dobgen.codegen.multi_generate import generate_multi
from dobgen.multi import hdd_dual_stage
from dobgen.multi.design_file import do_system, read
from dobgen.verify.sil.multi_run import checked_multi, run_multi
from dobgen.verify.sil.run import run_jobs

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_multi_cstep import load_do, synthetic_do  # noqa: E402


def _do(arg: str, p):
    if arg == "synthetic":
        return synthetic_do(p.ts, p.n)
    if arg.endswith(".json"):
        return do_system(read(arg))
    return load_do(arg)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--do", default="synthetic")
    ap.add_argument("--format", default="q31", choices=["q31", "float32"])
    ap.add_argument("--steps", type=int, default=55440)
    ap.add_argument("--case", type=int, default=None, help="case index 0..8 (default nominal)")
    ap.add_argument("--codegen", default=None, help="an existing codegen-multi folder")
    ap.add_argument("--realization", default="auto")
    ap.add_argument("--transport", default="auto")
    a = ap.parse_args(argv)
    p = hdd_dual_stage()
    do = _do(a.do, p)
    case = p.cases[p.nominal if a.case is None else a.case]
    with tempfile.TemporaryDirectory(prefix="bench-silm-") as td:
        cdir = a.codegen
        if cdir is None:
            t = time.time()
            g = generate_multi(p, a.format, Path(td) / "c", do=do, realization=a.realization)
            cdir = g.out
            print(f"codegen-multi {a.format} ({a.realization}): {time.time() - t:.0f} s")
        work = Path(td) / "run"
        work.mkdir()
        t = time.time()
        code, text, res = run_multi(
            [checked_multi(cdir)], a.steps, None, a.transport, work, None, p, case, do, run_jobs
        )
        print(f"SIL run and evaluation: {time.time() - t:.0f} s, exit {code}")
    print(text)
    r = res[0]
    for name in ("with", "without"):
        ph = r["phases"].get(name, {})
        if "three_sigma_pct" not in ph:
            print(f"{name} DO: not run ({ph.get('error')})")
            continue
        m = ph.get("model", {})
        bus, sim, ex = ph["three_sigma_pct"], m.get("sim"), m.get("exact")
        print(
            f"SIL {name:>7} DO, case {case.name}, {a.format}, {ph['steps_run']} PES samples: "
            f"3 sigma over the bus {bus:.4f} % Tp; model simulation {sim:.4f} % Tp "
            f"(ratio {bus / sim:.6f}); model exact {ex:.4f} % Tp (ratio {bus / ex:.4f}); "
            f"bit-exact {ph.get('identical')}; {ph['throughput_steps_s']:.0f} steps/s"
        )
    return code


if __name__ == "__main__":
    sys.exit(main())
