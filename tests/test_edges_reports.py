"""Report lines that must say what the reader needs: an unstable DO with its pole in z and s,
and the search trials whose bound sits on a rounding boundary (another machine may differ)."""

import re

import numpy as np

from dobgen.lti import StateSpace
from dobgen.pipeline.verdicts import do_stability
from dobgen.report.robust import ms_limit_lines


def test_an_unstable_do_is_named_with_its_pole_in_z_and_s():
    fs = 10000.0
    z = np.exp(6.24 / fs)  # s = +6.24 rad/s
    K = StateSpace(np.diag([z, 0.3]), np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)), 1 / fs)
    (w,) = do_stability(K)
    assert "the DO itself is unstable" in w
    assert abs(float(re.search(r"s = ([+-][0-9.]+)", w).group(1)) - 6.24) < 1e-3
    assert f"spectral radius {z:.6f}" in w
    stable = StateSpace(
        np.diag([0.9, 0.3]), np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)), 1e-4
    )
    assert do_stability(stable) == [] and do_stability(None) == []


def test_trials_on_a_rounding_boundary_are_marked():
    ms = {
        "limit_db": 3.0,
        "spec_bandwidth_hz": 100.0,
        "chosen_bandwidth_hz": 90.0,
        "trials": [
            {"bandwidth_hz": 100.0, "ms_db": 3.1, "pes_var": 1e-3,
             "bound_near_rounding_boundary": True},
            {"bandwidth_hz": 90.0, "ms_db": 2.9, "pes_var": 1e-3},
        ],
    }  # fmt: skip
    rows = [x for x in ms_limit_lines(ms) if x.startswith("| 100.0") or x.startswith("| 90.0")]
    assert "rounding boundary" in rows[0] and "rounding boundary" not in rows[1]
