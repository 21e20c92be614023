"""The outer-loop target search when the targets are out of reach: the binding target, the
target that can never be met, and the nearest reachable set (taken by ``--relax``).

The plant is a first-order motor 1000 / (s + 20) as its own nominal model.  With one real
controller pole p_c and one real estimator pole p_e the loop is

    L(s) = (p_c - 20)(p_e - 20) / ((s + 20)(s + p_c + p_e - 20)),

so (independently of dobgen) its phase never reaches -180 deg (no phase crossover: the gain
margin is infinite), and at a crossover w_c the phase margin is smallest when the controller's
pole a = p_c + p_e - 20 is smallest, which the gain |L(j w_c)| = 1 bounds by
(p_c - 20)(p_e - 20) <= ((a - 20) / 2)^2 (equality at p_c = p_e).
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import brentq

from conftest import ROOT
from dobgen.loop.outer import UnreachableTargets, design_outer_loop, loop_gain
from dobgen.lti import StateSpace, siso, tf2ss
from dobgen.spec.parse import OuterLoopSpec

P1 = tf2ss([1000.0], [1.0, 20.0])


def _targets(fc_hz, pm, gm=None, ms=None):
    return OuterLoopSpec(
        "targets",
        crossover_rad_s=2 * np.pi * fc_hz,
        gain_margin_db=gm,
        phase_margin_deg=pm,
        sensitivity_peak_db=ms,
        nominal_order=1,
    )


def _sweep(ol):
    """fc (Hz), PM (deg) and the largest phase lag (deg) of the loop by a dense sweep."""
    w = 2 * np.pi * np.geomspace(0.1, 1e5, 200000)
    Lw = siso(loop_gain(P1, ol.C), w)
    i = np.argmin(np.abs(np.abs(Lw) - 1.0))
    lag = -np.degrees(np.unwrap(np.angle(Lw))).min()
    return w[i] / 2 / np.pi, 180 + np.degrees(np.angle(Lw[i])), lag


def _pm_min(fc_hz: float) -> float:
    """The smallest phase margin any real pole pair reaches at crossover fc (derivation above)."""
    wc = 2 * np.pi * fc_hz

    def room(a):  # the largest gain the poles give at this a, over the gain the crossover needs
        return ((a - 20) / 2) ** 2 - abs(1j * wc + 20) * abs(1j * wc + a)

    a = brentq(room, 40.0, 1e6)
    return 180 - np.degrees(np.arctan(wc / 20) + np.arctan(wc / a))


@pytest.mark.slow
def test_a_gm_target_on_a_loop_without_phase_crossover_is_named_and_dropped():
    with pytest.raises(UnreachableTargets) as e:
        design_outer_loop(P1, P1, _targets(20.0, 75.0, gm=10.0))
    err = e.value
    assert err.never == ("GM",)
    assert "GM 10 dB can never be met" in str(err) and "phase crossover" in str(err)
    assert "--relax" in str(err)
    prop = err.proposal
    assert prop.gain_margin_db is None and "GM 10 dB -> dropped" in err.changes
    # the relaxed set is met, and the loop has no phase crossover (independent sweep)
    ol = design_outer_loop(P1, P1, prop)
    fc, pm, lag = _sweep(ol)
    assert abs(fc - prop.crossover_rad_s / 2 / np.pi) <= 0.01 * fc
    assert abs(pm - prop.phase_margin_deg) <= 1.0
    assert lag < 180.0 and not np.isfinite(ol.figures.gm_db)


@pytest.mark.slow
def test_an_unreachable_phase_margin_binds_and_the_proposal_is_the_nearest_reachable():
    want_pm = 75.0
    bound = _pm_min(20.0)
    assert bound > want_pm + 5  # the target is out of reach by the derivation above
    with pytest.raises(UnreachableTargets) as e:
        design_outer_loop(P1, P1, _targets(20.0, want_pm))
    err = e.value
    assert err.binding == ("PM",) and err.never == ()
    prop = err.proposal
    # the crossover target is kept, the PM proposed is the smallest reachable one
    assert prop.crossover_rad_s == pytest.approx(2 * np.pi * 20.0, rel=1e-12)
    assert abs(prop.phase_margin_deg - bound) <= 1.0
    ol = design_outer_loop(P1, P1, prop)
    fc, pm, _ = _sweep(ol)
    assert abs(fc - 20.0) <= 0.2 and abs(pm - prop.phase_margin_deg) <= 1.0


@pytest.mark.slow
def test_design_relax_takes_the_nearest_reachable_set_and_the_report_says_so(tmp_path):
    spec = tmp_path / "spec.toml"
    text = (ROOT / "tests" / "specs" / "dcmotor_targets.toml").read_text()
    spec.write_text(text.replace("phase_margin_deg = 75.0", "phase_margin_deg = 75.0\n"
                                 "gain_margin_db = 20.0"))  # fmt: skip
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "DOBGEN_PROGRESS": "0"}
    cmd = [sys.executable, "-m", "dobgen", "design", str(spec)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 3 and "binding: GM" in r.stderr and "--relax" in r.stderr, r.stderr
    out = tmp_path / "out"
    r = subprocess.run(
        [*cmd, "--relax", "--out", str(out)], capture_output=True, text=True, env=env, timeout=900
    )
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stderr.splitlines() if x.startswith("dobgen: --relax:"))
    change = line.split("found: ")[1]
    assert change.startswith("GM 20 dB -> ")
    gm = float(change.split("-> ")[1].split(" dB")[0])
    report = (out / "report.md").read_text()
    assert "## Outer-loop targets relaxed" in report and change in report
    # the relaxed GM is the one the continuous loop of design.json reaches: a dense sweep of
    # L = -C P for the phase crossover (-180 deg), to the search's 0.3 dB tolerance
    d = json.loads((out / "design.json").read_text())
    P, C = (StateSpace.from_dict(d["systems"][k]) for k in ("P", "C"))
    w = 2 * np.pi * np.geomspace(1.0, 1e5, 400000)
    Lw = -siso(P, w) * siso(C, w)
    ph = np.unwrap(np.angle(Lw))
    i = np.argmin(np.abs(ph + np.pi))
    assert abs(ph[i] + np.pi) < 1e-3
    assert abs(-20 * np.log10(abs(Lw[i])) - gm) <= 0.3
