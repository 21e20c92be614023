"""Population verification and disturbance figures, checked against independent computations."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import EXAMPLES
from dobgen.loop.disturbances import (
    INPUT,
    OUTPUT,
    SENSOR,
    Channel,
    DisturbanceSet,
    figures,
    flutter_filter,
    simulate,
)
from dobgen.loop.outer import loop_gain
from dobgen.loop.sampled import running_controller
from dobgen.lti import siso
from dobgen.plant.population import members
from dobgen.spec.parse import PopulationSpec
from dobgen.verify.population import verify_design


def _loop(d, K=True):
    s = d.sampled
    return s.loop.P_d, running_controller(s.loop.C_d, s.K_d if K else None, s.loop.delay)


def test_entry_maps_are_s_ps_and_t(hdd_discrete):
    P_d, Cu = _loop(hdd_discrete)
    w = 2 * np.pi * np.array([3.0, 300.0, 1500.0, 4000.0])
    L = siso(loop_gain(P_d, Cu), w)
    S = 1 / (1 + L)
    np.testing.assert_allclose(siso(OUTPUT.closed_loop(P_d, Cu), w), S, rtol=1e-7)
    np.testing.assert_allclose(siso(INPUT.closed_loop(P_d, Cu), w), siso(P_d, w) * S, rtol=1e-7)
    np.testing.assert_allclose(siso(SENSOR.closed_loop(P_d, Cu), w), S - 1, rtol=1e-7, atol=1e-12)


def test_exact_variances_against_frequency_integral_and_runout_against_simulation(hdd_discrete):
    P_d, Cu = _loop(hdd_discrete)
    fs = hdd_discrete.spec.sample_rate_hz
    F = flutter_filter(2 * np.pi * 1100, 0.02, 1e-3, fs)
    ds = DisturbanceSet((Channel("flutter", OUTPUT, F),), None, 0, 50, 1)
    f = figures(P_d, Cu, ds, simulate_too=False)
    # independent: trapezoidal integral of |S F|^2 over 0..pi (dense near the resonance)
    th = np.unique(
        np.concatenate(
            [np.linspace(0, np.pi, 40001), 2 * np.pi * 1100 / fs + np.linspace(-0.02, 0.02, 8001)]
        )
    )
    g = np.abs(siso(OUTPUT.closed_loop(P_d, Cu), th * fs) * siso(F, th * fs)) ** 2
    assert f.pes_var_exact == pytest.approx(np.trapezoid(g, th) / np.pi, rel=2e-4)
    # flutter filter: its own variance is amplitude^2
    gf = np.abs(siso(F, th * fs)) ** 2
    assert np.trapezoid(gf, th) / np.pi == pytest.approx(1e-6, rel=2e-4)
    # runout only: the simulated per-sector mean equals the exact DFT steady state
    n = 89
    k = np.arange(n)
    r = 1e-2 * np.cos(2 * np.pi * k / n) + 3e-3 * np.cos(4 * np.pi * k / n + 0.7)
    dr = DisturbanceSet((), r, n, 20, 1)
    fr = figures(P_d, Cu, dr)
    assert fr.rpe_pp_sim == pytest.approx(fr.rro_pp_exact, rel=1e-6)
    assert fr.nrpe_3sigma_sim < 1e-9 * fr.rro_pp_exact
    e = simulate(P_d, Cu, dr, 4 * n)
    assert np.allclose(e[:n], e[n : 2 * n], atol=1e-12)


def test_population_verification_matches_the_design_and_a_scaled_loop(hdd_discrete):
    d = hdd_discrete
    sp = dataclasses.replace(d.spec, population=PopulationSpec(loop_gain=(-0.1, 0.1)))
    rep = verify_design(d, sp, simulate=False)
    assert [r.name for r in rep.results] == ["nominal", "corner_1", "corner_2"]
    nom = rep.results[0]
    assert nom.with_do.ms_db == pytest.approx(d.sampled.with_do.ms_db, abs=1e-9)
    assert nom.with_do.pes_var == pytest.approx(d.sampled.with_do.pes_var, rel=1e-9)
    # loop gain 1.1 multiplies L: Ms from the nominal loop's response, on a dense grid
    P_d, Cu = _loop(d)
    w = np.linspace(2 * np.pi * 1, np.pi * d.spec.sample_rate_hz * (1 - 1e-9), 50000)
    ms = 20 * np.log10(np.max(np.abs(1 / (1 + 1.1 * siso(loop_gain(P_d, Cu), w)))))
    assert rep.results[2].with_do.ms_db == pytest.approx(ms, abs=0.01)
    s = rep.summary()
    assert s["all_stable_with_do"] and s["with"]["fraction_stable"] == 1.0
    assert s["with"]["ms_db"]["max"] == max(r.with_do.ms_db for r in rep.results)
    assert s["worst_ms_increase_db"] == pytest.approx(
        max(r.with_do.ms_db for r in rep.results) - max(r.without.ms_db for r in rep.results)
    )
    e = rep.envelope
    assert np.all(e.s_max_with >= e.s_nominal_with - 1e-12) and np.all(
        e.s_min_with <= e.s_nominal_with + 1e-12
    )


def test_cli_verify_design_json(hdd_discrete, tmp_path):
    from dobgen.pipeline.design_json import write_json

    write_json(hdd_discrete, tmp_path / "design.json")
    pop = tmp_path / "pop.toml"
    pop.write_text("[population]\nloop_gain = 0.1\n")
    base = [sys.executable, "-m", "dobgen.cli", "verify", str(tmp_path / "design.json")]
    r = subprocess.run(
        base
        + [
            "--spec",
            str(EXAMPLES / "hdd_discrete.toml"),
            "--population",
            str(pop),
            "--no-sim",
            "--out",
            str(tmp_path / "v"),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["members"] == 3 and s["with"]["stable"] == 3
    names = {
        "population.md",
        "population.json",
        "population_members.png",
        "population_sensitivity.png",
    }
    assert names <= {p.name for p in (tmp_path / "v").iterdir()}
    r2 = subprocess.run(
        base
        + [
            "--spec",
            str(EXAMPLES / "hdd_discrete.toml"),
            "--population",
            str(pop),
            "--no-sim",
            "--out",
            str(tmp_path / "v2"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert (
        r2.returncode == 0
        and r2.stdout.strip() == (tmp_path / "v" / "population.md").read_text().strip()
    )
    for n in names:  # byte-identical output
        assert (tmp_path / "v" / n).read_bytes() == (tmp_path / "v2" / n).read_bytes(), n
    # the DO unstable on members (loop gain x 3.5): verification fails with exit 5 and names them
    pop.write_text("[population]\nloop_gain = [0.0, 2.5]\n")
    r = subprocess.run(
        base
        + ["--spec", str(EXAMPLES / "hdd_discrete.toml"), "--population", str(pop), "--no-sim"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 5 and "Unstable with the DO: corner_2" in r.stdout
    # a design.json without its spec, and a spec that is not the design's plant: specific errors
    r = subprocess.run(base, capture_output=True, text=True, timeout=120)
    assert r.returncode == 8 and "--spec" in r.stderr
    r = subprocess.run(
        base + ["--spec", str(EXAMPLES / "ois.toml"), "--population", str(pop)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 8 and "Traceback" not in r.stderr


def test_hdd_population_spec_has_at_least_30_members():
    from dobgen.spec.parse import load_spec

    for name in ("hdd_population", "hdd_population_hinf"):
        sp = load_spec(EXAMPLES / f"{name}.toml")
        assert len(members(sp)) >= 30
        assert sp.disturbance_set.sectors_per_rev == 89


def test_nrpe_exact_against_simulation(hdd_discrete):
    """Few revolutions (R = 4): the per-sector mean takes ~1/R of the variance, so the finite-R
    formula and the stationary 3-sigma differ by ~13 %; the simulations (40 seeds) side with the
    former."""
    from dobgen.loop.disturbances import _gain

    P_d, Cu = _loop(hdd_discrete)
    fs = hdd_discrete.spec.sample_rate_hz
    ch = (
        Channel("force", INPUT, _gain(1.0, 1 / fs)),
        Channel("sensor", SENSOR, _gain(5e-4, 1 / fs)),
        Channel("flutter", OUTPUT, flutter_filter(2 * np.pi * 1100, 0.02, 1e-3, fs)),
    )
    n = 89
    r = 1e-2 * np.cos(2 * np.pi * np.arange(n) / n)
    sims = [figures(P_d, Cu, DisturbanceSet(ch, r, n, 4, seed)) for seed in range(1, 41)]
    exact = sims[0].nrpe_3sigma_exact
    stationary = 3 * np.sqrt(sims[0].pes_var_exact)
    assert exact < 0.92 * stationary
    mean_sq = np.mean([f.nrpe_3sigma_sim**2 for f in sims])  # unbiased for the expected variance
    assert np.sqrt(mean_sq) == pytest.approx(exact, rel=0.04)
