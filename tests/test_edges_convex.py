"""The convex method on a plant unlike the examples: ``do_stability = "enforce"`` delivers a
stable DO where the optimum needs an unstable one, and the report states the output-noise cap
(or that there is none)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from dobgen.lti import StateSpace

SPEC = ROOT / "tests" / "specs" / "rhp_stage_discrete.toml"


@pytest.mark.slow
def test_enforce_delivers_a_stable_do_on_the_rhp_zero_stage_and_the_report_states_the_cap(
    tmp_path,
):
    spec = tmp_path / "spec.toml"
    spec.write_text(
        SPEC.read_text().replace(
            'domain = "discrete"',
            'method = "convex"\ndomain = "discrete"\n\n[convex]\ndo_stability = "enforce"',
        )
    )
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "DOBGEN_PROGRESS": "0"}
    out = tmp_path / "design"
    r = subprocess.run(
        [sys.executable, "-m", "dobgen", "design", str(spec), "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=1800,
    )
    assert r.returncode == 0, r.stderr
    d = json.loads((out / "design.json").read_text())
    K = StateSpace.from_dict(d["systems"]["C_DO_d"])
    assert K.n > 0 and float(np.max(np.abs(np.linalg.eigvals(K.A)))) < 1.0  # independent
    assert "the DO itself is unstable" not in r.stdout + r.stderr
    report = (out / "report.md").read_text()
    assert "output-noise variance not capped (convex.noise_cap_pct not set)" in report
