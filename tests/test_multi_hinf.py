"""The paper's H-infinity DO for n actuators: the weight against eqs. 4-6, the generalized
plant against the loop it stands for, the per-actuator input cost's bound (why the paper's
cost does not extend as such), and a small synthesis certified by an independent norm.

Tolerances: weights and closed-loop responses are the same rational functions evaluated two
ways (1e-9 relative); the LMI optimum is a solver figure, certified against the Hamiltonian
H-inf norm of the closed loop to 1e-3 relative (the synthesis keeps gamma within
(1 + 0.02) of the stage-1 optimum and the solver's accuracy is 1e-8 on these sizes).
"""

import dataclasses

import numpy as np
import pytest

from dobgen.errors import SpecError
from dobgen.hinf.genplant import close_loop
from dobgen.hinf.lmi import synthesize
from dobgen.lti import StateSpace, freqresp, hinf_norm
from dobgen.multi import benchmark as bm
from dobgen.multi.hinf import (
    HinfOptions,
    design_model,
    generalized_plant,
    input_disturbance_plant,
    weight,
)
from dobgen.multi.spec import design_options, hinf_options

needs_data = pytest.mark.skipif(not bm.DATA_DIR.exists(), reason="benchmark data not present")

OPTS = HinfOptions(upper_db=0.0, lower_db=-14.0, bandwidth_hz=300.0, peaks=((5850.0, 0.04, -6.0),))


def _cont_weight(o: HinfOptions, s):
    """Eqs. 4-5 at s (continuous), written out here."""
    M, A, wb, n = 10 ** (o.upper_db / 20), 10 ** (o.lower_db / 20), 2 * np.pi * o.bandwidth_hz, 1
    w = ((s / M ** (1 / n) + wb) / (s + wb * A ** (1 / n))) ** n
    for f, z, dep in o.peaks:
        wp, g = 2 * np.pi * f, 10 ** (dep / 20)
        w = w * (s * s + 2 * z * wp * s + wp * wp) / (s * s + 2 * g * z * wp * s + wp * wp)
    return w


def test_weight_is_the_papers_at_its_prewarp_frequencies():
    W = weight(OPTS, bm.TS)
    for f in (300.0, 5850.0):  # each section is exact at its own prewarp frequency
        w = 2 * np.pi * f
        got = freqresp(W, np.array([w]))[0, 0, 0]
        # the other section at f is only Tustin-close: compare the section that is exact
        base_only = dataclasses.replace(OPTS, peaks=())
        gb = freqresp(weight(base_only, bm.TS), np.array([w]))[0, 0, 0]
        if f == 300.0:
            assert gb == pytest.approx(_cont_weight(base_only, 1j * w), rel=1e-9)
        else:
            assert got / gb == pytest.approx(
                _cont_weight(OPTS, 1j * w) / _cont_weight(base_only, 1j * w), rel=1e-9
            )
    lo = abs(freqresp(W, np.array([2 * np.pi * 1.0]))[0, 0, 0])
    assert 20 * np.log10(lo) == pytest.approx(14.0, abs=0.05)  # 1/W = -14 dB at low frequency


def _small_model(order=8):
    p = bm.hdd_dual_stage()
    p = dataclasses.replace(p, cases=(p.cases[p.nominal],), nominal=0)
    red, full, _ = design_model(p, order)
    return p, red, full


@pytest.fixture(scope="module")
def small():
    return _small_model()


@needs_data
def test_generalized_plant_closes_to_the_weighted_sensitivity(small):
    _, red, _ = small
    W = weight(OPTS, bm.TS)
    G = generalized_plant(red, W, np.array([0.1, 0.2]))
    K = StateSpace([[0.5]], [[1.0]], [[0.3], [-0.2]], [[0.01], [0.02]], bm.TS)  # e -> inj
    T = close_loop(G, K)
    w = 2 * np.pi * np.array([50.0, 800.0, 3000.0, 9000.0])
    H = freqresp(red, w)[:, 0, :]  # e <- [d, inj]
    k = freqresp(K, w)[:, :, 0]  # inj <- e
    S = H[:, 0] / (1 - np.sum(H[:, 1:] * k, axis=1))
    Wr = freqresp(W, w)[:, 0, 0]
    got = freqresp(T, w)[:, :, 0]
    assert np.allclose(got[:, 0], Wr * S, rtol=1e-9, atol=0)
    assert np.allclose(got[:, 1:], np.array([0.1, 0.2]) * k * S[:, None], rtol=1e-9, atol=0)


@needs_data
@pytest.mark.slow
def test_the_papers_input_cost_cannot_go_below_the_weight_for_two_actuators(small):
    _, red, _ = small
    W = weight(dataclasses.replace(OPTS, peaks=()), bm.TS)
    wmax = 10 ** (14.0 / 20)  # max |W| = 1/A: 1/W is -14 dB at low frequency
    two = synthesize(input_disturbance_plant(red, W))
    assert two.gamma >= wmax * (1 - 1e-3)
    one_model = StateSpace(red.A, red.B[:, :2], red.C, red.D[:, :2], red.dt)  # the VCM only
    one = synthesize(input_disturbance_plant(one_model, W))
    assert one.gamma < 0.5 * wmax  # with one actuator the same cost does reject


@needs_data
@pytest.mark.slow
def test_a_small_synthesis_is_certified(small):
    _, red, full = small
    W = weight(OPTS, bm.TS)
    G = generalized_plant(red, W, np.array([0.1, 0.1]))
    syn = synthesize(G)
    assert syn.K.shape == (2, 1)
    T = close_loop(G, syn.K)
    assert np.max(np.abs(T.poles())) < 1.0
    norm, _ = hinf_norm(T)
    assert norm <= syn.gamma * (1 + 1e-3)
    assert norm >= syn.gamma_opt * (1 - 1e-3)


def test_design_table_errors(small):
    p = small[0]

    def with_design(d):
        return dataclasses.replace(p, meta={**p.meta, "design": d})

    with pytest.raises(SpecError, match="design.method"):
        design_options(with_design({"method": "lqg"}))
    with pytest.raises(SpecError, match="design.hinf"):
        hinf_options(with_design({"method": "hinf", "hinf": {"bandwith_hz": 300.0}}))
    with pytest.raises(SpecError, match=r"design.hinf.peaks\[0\]"):
        hinf_options(with_design({"hinf": {"peaks": [[5850.0, 0.04]]}}))
    with pytest.raises(SpecError, match="design.hinf.model_order"):
        hinf_options(with_design({"hinf": {"model_order": 0}}))
    assert hinf_options(with_design({"hinf": {"peaks": [[5850, 0.04, -6]]}})) == {
        "peaks": ((5850.0, 0.04, -6.0),)
    }


@needs_data
@pytest.mark.slow
def test_design_command_runs_the_hinf_method(tmp_path):
    """``[design] method = "hinf"`` through the design command body: the file records the
    method, and its verdicts and figures are those of the same file's exact rows."""
    import json

    from click.testing import CliRunner

    from dobgen.cli.multi import design_multi_cmd
    from dobgen.multi.design_file import read
    from test_multi_cli import small_spec

    extra = (
        '\nmethod = "hinf"\n[design.hinf]\nmodel_order = 6\neffort = 1.0\n'
        "bandwidth_hz = 200.0\nlower_db = -6.0\n"
    )
    spec = small_spec(tmp_path / "spec", keep=("case2_",), extra=extra)
    r = CliRunner().invoke(design_multi_cmd, [str(spec), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    doc = read(tmp_path / "o" / "design.json")
    assert doc["options"]["method"] == "hinf"
    assert doc["options"]["hinf"]["model_order"] == 6
    assert any(n.startswith("H-inf: gamma") for n in doc["notes"])
    verdict = {c["name"]: c["verdict"] for c in doc["checks"]}
    stable = all(row["stable"] for row in doc["with_do"])
    assert verdict["stable"] == ("yes" if stable else "no")
    assert json.loads((tmp_path / "o" / "design.json").read_text())["do"]["order"] >= 6
