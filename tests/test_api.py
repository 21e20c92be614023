"""The Python API: python-control in and out, figures without a backend switch, and the quickstart
notebook run end to end (codegen of a Design and its Unity tests, inline figures)."""

import subprocess
import sys

import numpy as np
import pytest

from conftest import EXAMPLES


def test_import_is_light_and_api_names_are_functions():
    code = (
        "import sys, dobgen; assert 'cvxpy' not in sys.modules and 'matplotlib' not in "
        "sys.modules; "
        "import dobgen.pipeline.design, dobgen.codegen.generate; "
        "assert callable(dobgen.design) and callable(dobgen.codegen), (dobgen.design, "
        "dobgen.codegen); "
        "from dobgen.pipeline.design import Design; print(dobgen.__version__)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "0.1.0"


def test_do_and_controller_as_control_statespace(hdd_design):
    import control

    from dobgen.lti import siso

    d = hdd_design
    K, Kd, C = d.do_ss(), d.do_ss(sampled=True), d.controller_ss()
    assert all(isinstance(x, control.StateSpace) for x in (K, Kd, C))
    assert K.dt == 0 and Kd.dt == pytest.approx(1 / d.spec.sample_rate_hz)
    w = 2 * np.pi * np.array([10.0, 300.0, 3000.0])
    # python-control's own evaluation against dobgen's frequency response of the internal systems
    assert np.allclose(np.array([K(1j * x) for x in w]), siso(d.synthesis.K, w), rtol=1e-8)
    assert np.allclose(np.array([C(1j * x) for x in w]), siso(d.outer.C, w), rtol=1e-8)
    zd = np.exp(1j * w / d.spec.sample_rate_hz)
    assert np.allclose(np.array([Kd(z) for z in zd]), siso(d.sampled.K_d, w), rtol=1e-8)
    r = repr(d)
    assert r.startswith("<Design hdd: continuous") and len(r) < 160
    # the two figures are the loop that runs and the idealized continuous loop, not one twice
    assert f"{-d.pes_improvement_pct:+.1f} % in the loop that runs" in r
    assert f"idealized continuous loop {-d.continuous_pes_improvement_pct:+.1f} %" in r


def test_spec_from_control_models_arrays_and_overrides(hdd_design, tmp_path, monkeypatch):
    import control

    from dobgen.api import spec_from
    from dobgen.errors import SpecError
    from dobgen.hinf.weights import build_weight
    from dobgen.lti import siso
    from dobgen.plant.build import build_plant

    P, Pn = hdd_design.plant_ss(), hdd_design.plant_ss(nominal=True)
    num, den = control.tfdata(control.tf(Pn))
    sp = spec_from(
        EXAMPLES / "hdd.toml",
        plant=control.tf(P),
        nominal=(np.ravel(num[0][0]), np.ravel(den[0][0])),
        name="lti",
        synthesis__domain="discrete",
        weight__base__bandwidth_hz=120.0,
        weight_factor=control.tf([1, 2000.0], [1, 1000.0]),
    )
    assert sp.name == "lti" and sp.synthesis.domain == "discrete" and sp.plant_ss is not None
    pm = build_plant(sp)
    w = 2 * np.pi * np.geomspace(10, 2e4, 50)
    assert np.allclose(siso(pm.P, w), siso(hdd_design.plant.P, w), rtol=1e-6)
    assert np.allclose(siso(pm.Pn, w), siso(hdd_design.plant.Pn, w), rtol=1e-6)
    # the weight factor multiplies W: |W| = |W_base| |(s + 2000)/(s + 1000)|
    from dataclasses import replace

    base = build_weight(replace(sp.weight, factor=None))
    f = 1j * w
    assert np.allclose(
        siso(build_weight(sp.weight), w), siso(base, w) * (f + 2000) / (f + 1000), rtol=1e-8
    )
    # a MATLAB model as loaded by scipy.io.loadmat, and a measured control.FrequencyResponseData
    mat = {
        "A": np.array(P.A),
        "B": np.array(P.B),
        "C": np.array(P.C),
        "D": np.array(P.D),
        "__header__": b"",
    }
    sp = spec_from(EXAMPLES / "hdd.toml", plant=mat, nominal=Pn)
    assert np.allclose(siso(build_plant(sp).P, w), siso(hdd_design.plant.P, w), rtol=1e-6)
    from dobgen.plant.frd import load_frd

    fr = load_frd(EXAMPLES / "hdd_frd.csv")
    monkeypatch.setenv("DOBGEN_CACHE_DIR", str(tmp_path))  # the FRD is stored in the cache
    sp = spec_from(
        EXAMPLES / "hdd.toml", plant=control.frd(fr.H, fr.w), nominal=Pn, plant__fit__max_error=0.05
    )
    assert sp.plant_frd is not None and build_plant(sp).P.n == 6
    with pytest.raises(SpecError, match="single-input single-output"):
        spec_from(
            EXAMPLES / "hdd.toml",
            plant=control.ss(np.eye(2) * -1, np.eye(2), np.eye(2), np.zeros((2, 2))),
            nominal=Pn,
        )
    # a discrete plant at another rate than the spec's (10680 Hz) is refused naming both
    with pytest.raises(SpecError, match=r"spec's rate only.*10000 Hz.*10680"):
        spec_from(EXAMPLES / "hdd.toml", plant=control.c2d(P, 1e-4), nominal=Pn)
    with pytest.raises(SpecError, match="unknown key"):
        spec_from(EXAMPLES / "hdd.toml", synthesis__bogus=1)
    with pytest.raises(SpecError, match="nominal"):
        spec_from(EXAMPLES / "hdd.toml", plant=P)


def test_figures_are_matplotlib_figures_and_make_plots_creates_its_dir(hdd_design, tmp_path):
    import matplotlib.figure

    from dobgen.api import figures
    from dobgen.report.plots import make_plots

    figs = figures(hdd_design)
    assert set(figs) == {"weights", "open_loops", "nyquist", "sensitivity", "torque", "pes"}
    assert all(isinstance(f, matplotlib.figure.Figure) for f in figs.values())
    names = make_plots(hdd_design, tmp_path / "a" / "b")
    assert (
        sorted(p.name for p in (tmp_path / "a" / "b").iterdir()) == sorted(names)
        and len(names) == 6
    )
    # importing dobgen's plots keeps the user's backend
    code = (
        "import matplotlib; matplotlib.use('svg'); import dobgen.report.plots, "
        "dobgen.verify.sil.run; "
        "print(matplotlib.get_backend())"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "svg", r.stderr


def test_quickstart_notebook_runs(tmp_path):
    import nbclient
    import nbformat

    nb = nbformat.read(EXAMPLES / "quickstart.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(EXAMPLES)}}
    )
    client.execute()
    outs = {i: c.outputs for i, c in enumerate(nb.cells) if c.cell_type == "code"}
    text = "\n".join(
        o.get("text", "") for os_ in outs.values() for o in os_ if o.output_type == "stream"
    )
    assert "passed, 0 failed" in text and "PES variance" in text
    images = sum(1 for os_ in outs.values() for o in os_ if "image/png" in o.get("data", {}))
    assert images >= 3  # the python-control Bode plot and two dobgen figures, inline


def test_design_from_a_transfer_function_in_one_call():
    """Plant first: a control.tf, the sample rate and the crossover give a design; the spec it
    built holds the stated defaults and the plant is the tf (python-control evaluates it)."""
    import control

    import dobgen
    from dobgen.lti import siso

    P = control.tf([4.84e4], [1, 407, 4.6e5])
    d = dobgen.design_from(P, fs=10e3, crossover_hz=300, name="tf_plant")
    sp = d.spec
    assert sp.sample_rate_hz == 10e3 and sp.synthesis.domain == "discrete"
    assert sp.implementation.delay_samples == 1 and sp.synthesis.method == "hinf"
    assert sp.outer_loop.crossover_rad_s == pytest.approx(2 * np.pi * 300)
    assert sp.outer_loop.phase_margin_deg == 45.0 and sp.outer_loop.gain_margin_db is None
    assert sp.weight.bandwidth_rad_s == pytest.approx(2 * np.pi * 300 / 5)
    w = 2 * np.pi * np.array([1.0, 100.0, 1e3, 4e3])
    assert np.allclose(siso(d.plant.P, w), [P(1j * x) for x in w], rtol=1e-9)
    m = d.metrics()["sampled"]
    assert m["with"]["stable"] and m["without"]["stable"]
    with pytest.raises(dobgen.errors.SpecError) as e:  # every bad argument named at once
        dobgen.design_from(P, fs=-1.0, crossover_hz=300, name="Bad Name")
    assert [p for p, _ in e.value.errors] == ["name", "sample_rate_hz"]


def test_load_design_reads_design_json_back(hdd_design, tmp_path):
    import control

    import dobgen
    from dobgen.pipeline.design_json import write_json

    write_json(hdd_design, tmp_path / "design.json")
    s = dobgen.load_design(tmp_path / "design.json")
    assert s.name == "hdd" and s.metrics["gamma"] == pytest.approx(hdd_design.metrics()["gamma"])
    Kd = s.system("C_DO_d")
    assert isinstance(Kd, control.StateSpace)
    assert Kd.dt == pytest.approx(1 / hdd_design.spec.sample_rate_hz)
    z = np.exp(1j * 2 * np.pi * np.array([50.0, 500.0]) / hdd_design.spec.sample_rate_hz)
    ref = hdd_design.do_ss(sampled=True)
    assert np.allclose([Kd(x) for x in z], [ref(x) for x in z], rtol=1e-9)
    with pytest.raises(KeyError):
        s.system("nope")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(dobgen.errors.CodegenError):
        dobgen.load_design(tmp_path / "bad.json")


def test_api_codegen_takes_every_cli_option_and_records_it(hdd_design, tmp_path):
    import inspect
    import json

    import dobgen
    from dobgen.cli.design import codegen as cli_codegen

    cli = {p.name for p in cli_codegen.params if p.expose_value}  # not --quiet/--verbose/--threads
    cli -= {"design_json", "out", "force", "fmt"}
    api = set(inspect.signature(dobgen.codegen).parameters)
    rename = {"max_ms_loss": "max_ms_loss_db", "max_pes_loss": "max_pes_loss_pct"}
    assert {rename.get(n, n) for n in cli} <= api, cli
    g = dobgen.codegen(hdd_design, "q31", tmp_path / "c", realization="dense", do_ramp=32)
    settings = json.loads((g.out / "codegen.json").read_text())["settings"]
    flat = json.dumps(settings)
    assert "dense" in flat and "32" in flat and "argument" in flat


def test_verification_runs_share_one_result_type(monkeypatch, tmp_path):
    """run_unity, run_pil and run_sil return Verification with the CLI's exit code."""
    import dobgen
    import dobgen.verify.pil
    import dobgen.verify.sil.run
    import dobgen.verify.unity
    from dobgen.api import Verification
    from dobgen.verify.unity import TestRun

    monkeypatch.setattr(
        dobgen.verify.unity,
        "run_tests",
        lambda d: [TestRun(10, 0, 0, "10 Tests 0 Failures"), TestRun(9, 1, 0, "x")],
    )
    u = dobgen.run_unity(tmp_path)
    assert isinstance(u, Verification) and (u.passed, u.failed, u.exit_code, u.ok) == (
        19,
        1,
        5,
        False,
    )
    monkeypatch.setattr(dobgen.verify.pil, "run_pil", lambda cdir, targets: [])
    p = dobgen.run_pil(tmp_path, "m4f")
    assert isinstance(p, Verification) and p.exit_code == 5 and not p.ok
    monkeypatch.setattr(dobgen.verify.sil.run, "sil", lambda *a: (6, "faults detected"))
    s = dobgen.run_sil(tmp_path, steps=10, inject="drop=0.5")
    assert isinstance(s, Verification) and (s.kind, s.exit_code, s.report) == (
        "sil",
        6,
        "faults detected",
    )


@pytest.mark.parametrize("name", ["hdd_discrete", "hdd_convex"])
def test_loops_in_python_control_give_dobgens_figures(request, name):
    """python-control closes the loop that runs from dobgen.loops(d): its Ms, GM and the PM at
    fc agree with dobgen's within 0.01 dB / deg, with and without the DO (both methods)."""
    import control

    import dobgen

    d = request.getfixturevalue(name)
    for with_do, m in ((True, d.sampled.with_do), (False, d.sampled.without)):
        sy = dobgen.loops(d, with_do)
        L = sy["L"]
        assert L.input_labels == ["e"] and L.output_labels == ["y"] and L.dt > 0
        gm, pm, wcg, wcp = control.margin(L)
        assert abs(20 * np.log10(gm) - m.gm_db) < 0.01
        gms, pms, _, _, wcs, _ = control.stability_margins(L, returnall=True)
        k = int(np.argmin(np.abs(np.asarray(wcs) / (2 * np.pi) - m.fc_hz)))
        assert abs(np.asarray(pms)[k] - m.pm_deg) < 0.01 and min(pms) <= m.pm_deg + 1e-9
        w = np.linspace(1e-3, np.pi / L.dt * (1 - 1e-9), 400000)
        ms = 20 * np.log10(np.max(np.abs(np.squeeze(sy["S"](np.exp(1j * w * L.dt))))))
        assert abs(ms - m.ms_db) < 0.01
        T = control.feedback(L, 1)  # python-control's own closing is the T returned
        z = np.exp(1j * 2 * np.pi * 300.0 * L.dt)
        assert abs(np.squeeze(T(z)) - np.squeeze(sy["T"](z))) < 1e-9
        assert np.all(np.abs(control.poles(T)) < 1)  # the closed loop is stable
