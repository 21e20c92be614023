"""The disturbance set in convex synthesis through the spec: objective
``convex.objective = "disturbance_set"`` and the PES 3-sigma cap, checked against the
independent state-space figures of dobgen.loop.disturbances on the loop that runs."""

import json
import tomllib

import pytest

from conftest import EXAMPLES
from dobgen.errors import SpecError
from dobgen.loop.disturbances import disturbance_set, figures
from dobgen.loop.sampled import running_controller
from dobgen.pipeline.design import design
from dobgen.spec.parse import parse_spec
from dobgen.verify.population import verify_population


def _data(**convex):
    data = tomllib.loads((EXAMPLES / "hdd_population.toml").read_text())
    data["population"] = {"loop_gain": 0.1}  # nominal + 2 gain corners
    data["convex"].update({"n_params": 12, "grid_points": 400, **convex})
    return data


def _p3s(d):
    """Exact PES 3-sigma of the disturbance set (Lyapunov + runout DFT), without and with d's DO."""
    s = d.sampled
    ds = disturbance_set(d.spec)
    return [
        figures(
            s.P_d, running_controller(s.C_d, K, s.delay), ds, simulate_too=False
        ).pes_3sigma_exact
        for K in (None, s.K_d)
    ]


@pytest.fixture(scope="module")
def default_and_set():
    d0 = design(parse_spec(_data()))
    data = _data(objective="disturbance_set")
    del data["convex"]["sensor_noise"]  # the set has its own sensor noise
    return d0, design(parse_spec(data))


def test_disturbance_set_objective_beats_the_default_objective_under_the_same_bounds(
    default_and_set, tmp_path
):
    from dobgen.pipeline.design_json import write_json
    from dobgen.report.design import render_report

    d0, d1 = default_and_set
    assert d0.convex.bounds == d1.convex.bounds  # the same hard bounds, solved two ways
    none, p0 = _p3s(d0)
    _, p1 = _p3s(d1)
    assert p1 < p0 < none
    assert p1 < 0.99 * p0  # not a tie within the solver's tolerance
    # the solve's quadratic form and the certificate agree with the state-space evaluation
    ob = d1.convex.objective
    assert ob["name"] == "disturbance_set" and d0.convex.objective["name"] == "pes"
    assert ob["pes_3sigma_without"] == pytest.approx(none, rel=1e-6)
    assert ob["pes_3sigma_realized"] == pytest.approx(p1, rel=1e-9)
    assert ob["pes_3sigma_optimum"] == pytest.approx(p1, rel=0.01)
    assert d1.convex.certificate["all_met"]
    # every bound holds on every member, evaluated exactly on the loop that runs
    s = d1.sampled
    from dobgen.plant.population import members

    rep = verify_population(members(d1.spec), s.C_d, s.K_d, s.delay, d1.spec, simulate=False)
    for r in rep.results:
        assert r.with_do.stable and r.with_do.ms_db <= r.without.ms_db + 0.5 + 0.01
    # report and design.json say which objective was used
    text = render_report(d1)
    assert 'convex.objective = "disturbance_set"' in text
    # the limit of performance is stated for the objective the design minimized
    import re

    m = re.search(
        r"best disturbance-set PES variance .*? is \*\*([-+0-9.]+) %\*\*.*?the shipped DO gives "
        r"([-+0-9.]+) %",
        text,
    )
    assert m and float(m.group(2)) == pytest.approx(100 * ((p1 / none) ** 2 - 1), abs=0.05)
    assert float(m.group(1)) <= float(m.group(2)) + 0.05
    assert 'convex.objective = "pes"' in render_report(d0)
    write_json(d1, tmp_path / "design.json")
    j = json.loads((tmp_path / "design.json").read_text())
    assert j["convex"]["objective"]["name"] == "disturbance_set"
    assert j["convex"]["objective"]["pes_3sigma_realized"] == pytest.approx(p1, rel=1e-9)
    # the CLI summary gives the objective's own figure, not only the plant-input PES headline
    from dobgen.report.convex import cli_summary

    for d, p, name in ((d1, p1, "disturbance_set"), (d0, p0, "pes")):
        line = cli_summary(d).splitlines()[0]
        assert (
            f"disturbance set (objective {name}): PES 3-sigma {p:.4g}, without the DO {none:.4g} "
            f"({100 * (p / none - 1):+.1f} %)"
        ) in line


def test_pes_3sigma_cap_binds_and_holds(default_and_set):
    """A cap between the two optima: the default objective must give up some of its own optimum
    to meet it, and the realized DO meets it exactly."""
    d0, d1 = default_and_set
    _, p0 = _p3s(d0)
    _, p1 = _p3s(d1)
    cap = (p0 + p1) / 2
    d2 = design(parse_spec(_data(pes_3sigma_max=cap)))
    _, p2 = _p3s(d2)
    assert d2.convex.objective["name"] == "pes" and d2.convex.bounds[
        "pes_3sigma_max"
    ] == pytest.approx(cap)
    assert p2 <= cap * (1 + 1e-4)
    assert d2.convex.certificate["violations_db"]["dset_var_cap"] <= 0.01
    # the cap costs plant-input PES: the default optimum (which violates it) had less
    assert d2.sampled.with_do.pes_var >= d0.sampled.with_do.pes_var * (1 - 1e-3)


def test_disturbance_set_keys_are_checked():
    data = _data(objective="disturbance_set")
    with pytest.raises(SpecError, match=r"convex\.sensor_noise.*objective = \"pes\" only"):
        parse_spec(data)
    data = _data(objective="disturbance_set")
    del data["convex"]["sensor_noise"], data["disturbance_set"]
    with pytest.raises(SpecError, match=r"convex\.objective.*needs a \[disturbance_set\]"):
        parse_spec(data)
    data = _data(pes_3sigma_cap_pct=-10.0)
    del data["disturbance_set"]
    with pytest.raises(SpecError, match=r"convex\.pes_3sigma_cap_pct.*needs a \[disturbance_set\]"):
        parse_spec(data)
    with pytest.raises(SpecError, match="not both"):
        parse_spec(_data(pes_3sigma_cap_pct=-10.0, pes_3sigma_max=1e-2))
    with pytest.raises(SpecError, match=r"convex\.objective"):
        parse_spec(_data(objective="nrpe"))


def test_runout_peak_to_peak_cap_binds_and_holds(default_and_set):
    """convex.rro_pp_max: the steady-state runout error (linear in Q at the sectors) capped below
    what the default objective gives; the realized DO meets it (dobgen.loop.disturbances' DFT)."""
    d0, _ = default_and_set
    s = d0.sampled
    rpp0 = figures(
        s.P_d,
        running_controller(s.C_d, s.K_d, s.delay),
        disturbance_set(d0.spec),
        simulate_too=False,
    ).rro_pp_exact
    cap = 0.8 * rpp0
    d = design(parse_spec(_data(rro_pp_max=cap)))
    s = d.sampled
    rpp = figures(
        s.P_d,
        running_controller(s.C_d, s.K_d, s.delay),
        disturbance_set(d.spec),
        simulate_too=False,
    ).rro_pp_exact
    assert rpp <= cap * (1 + 1e-4)
    c = d.convex.certificate
    assert c["rro_pp"] == pytest.approx(rpp, rel=1e-9) and c["violations_db"]["rro_pp_cap"] <= 0.01
    assert d.convex.bounds["rro_pp_max"] == cap and c["all_met"]
    data = _data(rro_pp_max=1e-3)
    del data["disturbance_set"]["runout"]
    with pytest.raises(SpecError, match=r"convex\.rro_pp_max.*runout"):
        parse_spec(data)


def test_an_unreachable_pes_3sigma_cap_is_diagnosed(default_and_set):
    """The infeasibility diagnosis names the cap, and its smallest feasible PES 3-sigma is the
    disturbance-set optimum under the same other bounds (two independent solves agree)."""
    import re

    from dobgen.errors import DesignError

    _, d1 = default_and_set
    with pytest.raises(DesignError, match="disturbance-set PES 3-sigma cap binds") as e:
        design(parse_spec(_data(pes_3sigma_max=0.6 * d1.convex.objective["pes_3sigma_optimum"])))
    smallest = float(
        re.search(r"smallest feasible PES 3-sigma is ([0-9.e-]+)", str(e.value)).group(1)
    )
    assert smallest == pytest.approx(d1.convex.objective["pes_3sigma_optimum"], rel=0.01)


def test_nrpe_cap_binds_and_holds(default_and_set):
    """convex.nrpe_3sigma_max: the expected NRPE over the set's revolutions as a quadratic in Q;
    its value without the DO and the realized DO's are dobgen.loop.disturbances.nrpe_variance's."""
    import numpy as np

    from dobgen.loop.disturbances import nrpe_variance

    d0, _ = default_and_set
    s = d0.sampled
    ds = disturbance_set(d0.spec)
    n_none, n0 = (
        3 * np.sqrt(nrpe_variance(s.P_d, running_controller(s.C_d, K, s.delay), ds))
        for K in (None, s.K_d)
    )
    cap = 0.97 * n0
    d = design(parse_spec(_data(nrpe_3sigma_max=cap)))
    s = d.sampled
    n1 = 3 * np.sqrt(nrpe_variance(s.P_d, running_controller(s.C_d, s.K_d, s.delay), ds))
    c = d.convex.certificate
    assert c["nrpe_3sigma_without"] == pytest.approx(n_none, rel=1e-6)
    assert n1 <= cap * (1 + 1e-4) and c["nrpe_3sigma"] == pytest.approx(n1, rel=1e-9)
    assert c["violations_db"]["nrpe_var_cap"] <= 0.01 and c["all_met"]
    data = _data(nrpe_3sigma_max=1e-3)
    data["disturbance_set"]["sectors_per_rev"] = 0
    del data["disturbance_set"]["runout"]
    with pytest.raises(SpecError, match=r"convex\.nrpe_3sigma_max.*sectors_per_rev"):
        parse_spec(data)
