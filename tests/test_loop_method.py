"""The loop that runs as one type, and the DO-method interface with its registry.

A third DO method is registered here, in the test, without touching the H-inf or convex
modules; the pipeline designs with it, evaluates the loop that runs with its DO, renders
its checks and writes design.json.  Figures are checked against independent computations
(the loop's own transfer functions, a direct sample-by-sample simulation).
"""

import dataclasses
import json

import numpy as np
import pytest

from conftest import EXAMPLES
from dobgen.errors import DesignError
from dobgen.loop import method as mm
from dobgen.loop.outer import loop_gain
from dobgen.loop.running import Loop, build_loop
from dobgen.loop.sampled import running_controller, sampled_metrics
from dobgen.lti import StateSpace, c2d, siso
from dobgen.pipeline import design as _pipeline  # noqa: F401  (registers the hinf and convex methods)
from dobgen.spec.parse import load_spec


@pytest.fixture(scope="module")
def spec():
    return load_spec(EXAMPLES / "hdd_discrete.toml")


@pytest.fixture(scope="module")
def loop(spec):
    return build_loop(spec)


def test_loop_is_frozen_and_carries_the_loop_that_runs(spec, loop):
    with pytest.raises(dataclasses.FrozenInstanceError):
        loop.delay = 0
    assert loop.n_actuators == 1 and loop.delay == spec.implementation.delay_samples
    assert loop.fs == spec.sample_rate_hz and loop.dt == pytest.approx(
        1 / spec.sample_rate_hz, rel=1e-15
    )
    # the ZOH plant is the continuous plant sampled: same step response at the sample instants
    Pz = c2d(loop.plant.P, spec.sample_rate_hz, "zoh")
    w = 2 * np.pi * np.geomspace(1.0, 0.45 * spec.sample_rate_hz, 50)
    assert np.allclose(siso(loop.P_d, w), siso(Pz, w), rtol=1e-12)
    # the running controller carries the delay: |phase| grows by w T at every frequency
    K = StateSpace([[0.5]], [[1.0]], [[1e-3]], [[0.0]], loop.dt)
    Cu = loop.controller(K)
    direct = (siso(loop.C_d, w) - siso(K, w)) * np.exp(-1j * w * loop.dt * loop.delay)
    assert np.allclose(siso(Cu, w), direct, rtol=1e-9)


def test_loop_metrics_are_the_sampled_metrics(loop):
    K = StateSpace([[0.5]], [[1.0]], [[1e-3]], [[0.0]], loop.dt)
    a = loop.metrics(K)
    b = sampled_metrics(loop.P_d, loop.C_d, K, loop.delay, loop.shaping)
    assert a.ms_db == b.ms_db and a.pes_var == b.pes_var
    # Ms against an independent dense evaluation of 1 / |1 + L|
    w = 2 * np.pi * np.linspace(1.0, 0.5 * loop.fs * (1 - 1e-9), 200_000)
    L = siso(loop_gain(loop.P_d, running_controller(loop.C_d, K, loop.delay)), w)
    assert a.ms_db == pytest.approx(float(np.max(-20 * np.log10(np.abs(1 + L)))), abs=0.01)
    other = loop.with_plant(loop.P_d)
    assert isinstance(other, Loop) and other.C_d is loop.C_d and other.delay == loop.delay


class _ToyCertificate:
    """A certificate of the toy method: one value and the design.json object."""

    def __init__(self, stable: bool, norm: float):
        self.closed_loop_stable, self.gamma, self.hinf_norm = stable, norm, norm

    def as_dict(self) -> dict:
        return {
            "gamma": self.gamma,
            "hinf_norm": self.hinf_norm,
            "closed_loop_stable": self.closed_loop_stable,
        }


class ToyMethod:
    """A first-order low-pass DO of small gain: a method nobody else knows about."""

    name = "toy-lowpass"

    def synthesize(self, loop, spec):
        from dobgen.hinf.problem import weights

        K = StateSpace([[0.9]], [[1.0]], [[2e-3]], [[0.0]], loop.dt)
        rho = float(np.max(np.abs(loop.controller(K).poles())))
        checks = (
            mm.Check("DO poles inside the unit circle", mm.YES, "|z| = 0.9"),
            mm.Check("a check this method cannot complete", mm.UNKNOWN, "by construction"),
        )
        W, W_d = weights(spec)
        return mm.DoResult(
            method=self.name,
            K=K,
            K_d=K,
            W=W,
            W_d=W_d,
            checks=checks,
            certificate=_ToyCertificate(True, 1.0),
            figures={"gamma": 1.0, "gamma_opt": 1.0, "stable": rho < 1.0},
        )


def test_a_third_method_is_designed_through_the_pipeline(spec, tmp_path):
    from dobgen.pipeline.design import design
    from dobgen.pipeline.design_json import write_json
    from dobgen.report.design import render_report

    mm.register(ToyMethod)
    assert "toy-lowpass" in mm.methods() and {"hinf", "convex"} <= set(mm.methods())
    sp = dataclasses.replace(
        spec, synthesis=dataclasses.replace(spec.synthesis, method="toy-lowpass")
    )
    d = design(sp)
    assert d.do.method == "toy-lowpass" and d.convex is None and d.G is None
    K = d.do.K_d
    # the loop that runs with the toy DO, against a direct evaluation of the same loop
    ref = sampled_metrics(d.loop.P_d, d.loop.C_d, K, d.loop.delay, d.loop.shaping)
    assert d.sampled.with_do.pes_var == pytest.approx(ref.pes_var, rel=1e-12)
    assert d.sampled.checks["pes"]["verdict"] == "yes"  # the pipeline's two-way checks ran
    text = render_report(d)
    assert "## Certificate (toy-lowpass)" in text
    assert "**NOT ESTABLISHED**" in text  # never hidden
    write_json(d, tmp_path / "design.json")
    data = json.loads((tmp_path / "design.json").read_text())
    assert data["certificate"]["hinf_norm"] == 1.0 and data["convex"] is None
    assert np.allclose(data["systems"]["C_DO_d"]["A"], K.A)


def test_registry_refuses_what_is_not_a_method_and_names_the_registered_ones():
    class NotAMethod:
        name = "x"

    with pytest.raises(TypeError, match="not a DO method"):
        mm.register(NotAMethod)
    with pytest.raises(
        DesignError, match=r"'nope' is not a registered DO method \(registered: .*hinf"
    ):
        mm.method("nope")
