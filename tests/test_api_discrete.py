"""Discrete (identified) plants at the spec's rate; another rate and biproper plants refused.

A continuous plant discretized with a ZOH at 10 kHz stands for an identified model: given as a
``control.TransferFunction`` with ``dt = 1e-4`` (or a TOML ``plant.state_space`` with ``dt``),
dobgen takes the continuous model whose ZOH it is (the matrix logarithm), so that the loop
that runs has the given plant itself; the continuous model is compared with the plant that
was discretized, the loop's P_d with the given discrete plant.
"""

from __future__ import annotations

import numpy as np
import pytest

from dobgen.errors import SpecError

control = pytest.importorskip("control")

FS = 10e3
BASE = {
    "name": "identified",
    "sample_rate_hz": FS,
    "outer_loop": {"method": "targets", "crossover_hz": 500.0, "phase_margin_deg": 45.0},
    "weight": {"base": {"upper_db": 0.0, "lower_db": -14.0, "bandwidth_hz": 100.0, "order": 1}},
    "synthesis": {"domain": "discrete"},
    "implementation": {"delay_samples": 1},
}
F_HZ = np.array([1.0, 10.0, 100.0, 500.0, 1000.0, 3000.0, 4900.0])


def _continuous():
    """A VCM-like plant with a first-order roll-off at 3 kHz (order 3, strictly proper)."""
    return control.tf([4.84e4], [1, 407, 4.6e5]) * control.tf([1], [1 / (2 * np.pi * 3000), 1])


def _identified(fs=FS):
    return control.c2d(control.ss(_continuous()), 1 / fs, "zoh")


def _resp(sys, z_or_s):
    return np.squeeze(sys(z_or_s))


def test_a_discrete_plant_at_the_spec_rate_becomes_its_continuous_zoh_original():
    from dobgen.api import spec_from
    from dobgen.lti import c2d, siso
    from dobgen.plant.build import build_plant

    Pd = _identified()
    for plant in (Pd, control.tf(Pd)):  # a state space and a transfer function, dt = 1/fs
        sp = spec_from(BASE, plant=plant, nominal=plant)
        assert sp.plant_ss.dt == pytest.approx(1 / FS, rel=1e-15)
        pm = build_plant(sp)
        w = 2 * np.pi * F_HZ
        # the continuous model is the plant that was discretized ...
        ref = _resp(_continuous(), 1j * w)
        assert np.max(np.abs(siso(pm.P, w) / ref - 1)) < 1e-9
        # ... and its ZOH at the spec's rate is the given plant
        given = _resp(Pd, np.exp(1j * w / FS))
        assert np.max(np.abs(siso(c2d(pm.P, FS, "zoh"), w) / given - 1)) < 1e-9


def test_design_from_an_identified_transfer_function():
    """design_from on a control.tf with dt = 1/fs: one call, and the loop that runs has the
    identified plant (its frequency response) as P_d."""
    import dobgen

    Pd = control.tf(_identified())
    d = dobgen.design_from(Pd, fs=FS, crossover_hz=500.0, name="identified")
    w = 2 * np.pi * F_HZ
    got = _resp(control.ss(*(getattr(d.loop.P_d, k) for k in "ABCD"), 1 / FS), np.exp(1j * w / FS))
    assert np.max(np.abs(got / _resp(Pd, np.exp(1j * w / FS)) - 1)) < 1e-8
    assert d.sampled.with_do.stable and np.isfinite(d.pes_improvement_pct)
    L = d.loop().L  # the loop closes in python-control
    assert np.all(np.abs(control.poles(control.feedback(L))) < 1)


def test_another_rate_is_a_clear_spec_error():
    from dobgen.api import spec_from

    with pytest.raises(
        SpecError, match=r"plant\.state_space\.dt.*8000 Hz.*sample_rate_hz is 10000"
    ):
        spec_from(BASE, plant=_identified(8e3), nominal=_identified(8e3))
    P = control.tf([1.0], [1.0, 1.0, 0.0], True)  # discrete, sample time unspecified
    with pytest.raises(SpecError, match="needs its sample time"):
        spec_from(BASE, plant=P, nominal=P)


def test_a_pure_delay_pole_is_refused_clearly():
    from dobgen.api import spec_from
    from dobgen.plant.build import build_plant

    Pd = _identified() * control.tf([1], [1, 0], 1 / FS)  # one more sample of delay: z = 0
    sp = spec_from(BASE, plant=Pd, nominal=Pd)
    with pytest.raises(SpecError, match=r"pole at z = 0.*implementation\.delay_samples"):
        build_plant(sp)


def test_a_discrete_model_in_the_toml_spec(tmp_path):
    from dobgen.plant.build import build_plant
    from dobgen.spec.parse import load_spec

    Pd = _identified()
    rows = lambda m: (
        "["
        + ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in np.atleast_2d(m))
        + "]"
    )  # noqa: E501, E731
    table = f"A = {rows(Pd.A)}\nB = {rows(Pd.B)}\nC = {rows(Pd.C)}\nD = [[0.0]]\n"
    text = (
        f'name = "toml_identified"\nsample_rate_hz = {FS}\n'
        '[outer_loop]\nmethod = "targets"\ncrossover_hz = 500.0\nphase_margin_deg = 45.0\n'
        "[weight.base]\nupper_db = 0.0\nlower_db = -14.0\nbandwidth_hz = 100.0\norder = 1\n"
        f"[plant.state_space]\n{table}dt = {1 / FS!r}\n"
        f"[plant.nominal_state_space]\n{table}dt = {1 / FS!r}\n"
    )
    f = tmp_path / "s.toml"
    f.write_text(text)
    pm = build_plant(load_spec(f))
    w = 2 * np.pi * F_HZ
    from dobgen.lti import siso

    assert np.max(np.abs(siso(pm.P, w) / _resp(_continuous(), 1j * w) - 1)) < 1e-9
    f.write_text(text.replace(f"dt = {1 / FS!r}", "dt = 0.0002", 1))
    with pytest.raises(SpecError, match=r"plant\.state_space\.dt"):
        load_spec(f)


@pytest.mark.parametrize(
    "plant",
    [
        ([1.0, 2.0], [1.0, 3.0]),  # (s + 2) / (s + 3): relative degree 0
        ("tf", ([2.0, 1.0, 5.0], [1.0, 0.5, 4.0])),
        ("dtf", ([1.0, -0.5], [1.0, -0.9])),  # discrete biproper at the spec's rate
    ],
)
def test_biproper_plants_are_refused(plant):
    from dobgen.api import spec_from

    if plant[0] == "tf":
        plant = control.tf(*plant[1])
    elif plant[0] == "dtf":
        plant = control.tf(*plant[1], 1 / FS)
    with pytest.raises(SpecError, match="strictly proper"):
        spec_from(BASE, plant=plant, nominal=plant)


def test_biproper_sections_are_refused(tmp_path):
    from dobgen.spec.parse import load_spec

    f = tmp_path / "s.toml"
    f.write_text(
        'name = "bip"\nsample_rate_hz = 10000.0\n'
        '[plant]\nnominal = ["lead"]\n'
        '[[plant.sections]]\nname = "lead"\nkind = "tf"\nnum = [1.0, 2.0]\nden = [1.0, 3.0]\n'
        '[outer_loop]\nmethod = "targets"\ncrossover_hz = 500.0\nphase_margin_deg = 45.0\n'
        "[weight.base]\nupper_db = 0.0\nlower_db = -14.0\nbandwidth_hz = 100.0\norder = 1\n"
    )
    with pytest.raises(SpecError, match="not strictly proper"):
        load_spec(f)
