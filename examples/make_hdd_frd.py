"""Generate examples/hdd_frd.csv: the HDD plant of hdd.toml "measured" with 1 % complex noise.

Deterministic (fixed seed, fixed formatting): re-running it reproduces the committed file
byte for byte.  400 log-spaced points from 10 Hz to 30 kHz; columns freq_hz, mag_db,
phase_deg (the format dobgen.plant.frd documents).  Noise: H (1 + 0.01 (n1 + j n2) / sqrt 2),
n1, n2 standard normal, i.e. 1 % RMS relative error.

    python examples/make_hdd_frd.py [OUT.csv]
"""

import sys
from pathlib import Path

import numpy as np

from dobgen.lti import siso
from dobgen.plant.build import build_plant
from dobgen.spec.parse import load_spec

HERE = Path(__file__).resolve().parent


def main(out: Path = HERE / "hdd_frd.csv") -> None:
    P = build_plant(load_spec(HERE / "hdd.toml")).P
    f = np.geomspace(10.0, 30e3, 400)
    H = siso(P, 2 * np.pi * f)
    rng = np.random.default_rng(20261215)
    H = H * (
        1 + 0.01 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / np.sqrt(2)
    )
    lines = [
        "# HDD plant (examples/hdd.toml, eq. 18) with 1 % RMS complex noise; "
        "examples/make_hdd_frd.py",
        "freq_hz,mag_db,phase_deg",
    ]
    lines += [
        f"{a:.10g},{20 * np.log10(abs(h)):.10g},{np.degrees(np.angle(h)):.10g}"
        for a, h in zip(f, H)
    ]
    Path(out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main(*sys.argv[1:2])
