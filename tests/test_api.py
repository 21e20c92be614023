"""The Python API: python-control in and out, figures without a backend switch, and the quickstart
notebook run end to end (codegen of a Design and its Unity tests, inline figures)."""
import subprocess
import sys

import numpy as np
import pytest

from conftest import EXAMPLES


def test_import_is_light_and_api_names_are_functions():
    code = ("import sys, dobgen; assert 'cvxpy' not in sys.modules and 'matplotlib' not in sys.modules; "
            "import dobgen.pipeline.design, dobgen.codegen.generate; "
            "assert callable(dobgen.design) and callable(dobgen.codegen), (dobgen.design, dobgen.codegen); "
            "from dobgen.pipeline.design import Design; print(dobgen.__version__)")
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
    from dobgen.lti import siso
    from dobgen.plant.build import build_plant
    from dobgen.hinf.weights import build_weight
    P, Pn = hdd_design.plant_ss(), hdd_design.plant_ss(nominal=True)
    num, den = control.tfdata(control.tf(Pn))
    sp = spec_from(EXAMPLES / "hdd.toml", plant=control.tf(P), nominal=(np.ravel(num[0][0]), np.ravel(den[0][0])),
                   name="lti", synthesis__domain="discrete", weight__base__bandwidth_hz=120.0,
                   weight_factor=control.tf([1, 2000.0], [1, 1000.0]))
    assert sp.name == "lti" and sp.synthesis.domain == "discrete" and sp.plant_ss is not None
    pm = build_plant(sp)
    w = 2 * np.pi * np.geomspace(10, 2e4, 50)
    assert np.allclose(siso(pm.P, w), siso(hdd_design.plant.P, w), rtol=1e-6)
    assert np.allclose(siso(pm.Pn, w), siso(hdd_design.plant.Pn, w), rtol=1e-6)
    # the weight factor multiplies W: |W| = |W_base| |(s + 2000)/(s + 1000)|
    from dataclasses import replace
    base = build_weight(replace(sp.weight, factor=None))
    f = 1j * w
    assert np.allclose(siso(build_weight(sp.weight), w), siso(base, w) * (f + 2000) / (f + 1000), rtol=1e-8)
    # a MATLAB model as loaded by scipy.io.loadmat, and a measured control.FrequencyResponseData
    mat = {"A": np.array(P.A), "B": np.array(P.B), "C": np.array(P.C), "D": np.array(P.D), "__header__": b""}
    sp = spec_from(EXAMPLES / "hdd.toml", plant=mat, nominal=Pn)
    assert np.allclose(siso(build_plant(sp).P, w), siso(hdd_design.plant.P, w), rtol=1e-6)
    from dobgen.plant.frd import load_frd
    fr = load_frd(EXAMPLES / "hdd_frd.csv")
    monkeypatch.setenv("DOBGEN_CACHE_DIR", str(tmp_path))  # the FRD is stored in the cache
    sp = spec_from(EXAMPLES / "hdd.toml", plant=control.frd(fr.H, fr.w), nominal=Pn, plant__fit__max_error=0.05)
    assert sp.plant_frd is not None and build_plant(sp).P.n == 6
    with pytest.raises(SpecError, match="single-input single-output"):
        spec_from(EXAMPLES / "hdd.toml", plant=control.ss(np.eye(2) * -1, np.eye(2), np.eye(2), np.zeros((2, 2))),
                  nominal=Pn)
    with pytest.raises(SpecError, match="continuous-time"):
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
    assert sorted(p.name for p in (tmp_path / "a" / "b").iterdir()) == sorted(names) and len(names) == 6
    # importing dobgen's plots keeps the user's backend
    code = ("import matplotlib; matplotlib.use('svg'); import dobgen.report.plots, dobgen.verify.sil.run; "
            "print(matplotlib.get_backend())")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "svg", r.stderr


def test_quickstart_notebook_runs(tmp_path):
    import nbclient
    import nbformat
    nb = nbformat.read(EXAMPLES / "quickstart.ipynb", as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(EXAMPLES)}})
    client.execute()
    outs = {i: c.outputs for i, c in enumerate(nb.cells) if c.cell_type == "code"}
    text = "\n".join(o.get("text", "") for os_ in outs.values() for o in os_ if o.output_type == "stream")
    assert "passed, 0 failed" in text and "PES variance" in text
    images = sum(1 for os_ in outs.values() for o in os_ if "image/png" in o.get("data", {}))
    assert images >= 3   # the python-control Bode plot and two dobgen figures, inline
