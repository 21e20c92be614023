"""Plants from measured frequency responses: reading, vector fitting, the design on the data."""

import importlib.util
import warnings

import numpy as np
import pytest

from conftest import EXAMPLES


def _frd():
    from dobgen.plant.frd import load_frd

    return load_frd(EXAMPLES / "hdd_frd.csv")


def test_example_data_is_reproduced_by_its_script(tmp_path):
    spec = importlib.util.spec_from_file_location("make_hdd_frd", EXAMPLES / "make_hdd_frd.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(tmp_path / "x.csv")
    assert (tmp_path / "x.csv").read_bytes() == (EXAMPLES / "hdd_frd.csv").read_bytes()


def test_vector_fit_recovers_the_model_poles_from_clean_data(hdd_spec):
    from dobgen.lti import siso
    from dobgen.plant.build import build_plant
    from dobgen.plant.frd import vector_fit

    P = build_plant(hdd_spec).P
    w = 2 * np.pi * np.geomspace(10, 30e3, 300)
    fit = vector_fit(w, siso(P, w), 6)
    assert fit.max_error < 1e-6
    true, got = np.sort_complex(P.poles()), np.sort_complex(fit.model.poles())
    assert np.max(np.abs(got - true) / np.abs(true)) < 1e-6


def test_noisy_data_fit_order_error_and_refusal():
    from dobgen.errors import SpecError
    from dobgen.plant.frd import fit_order

    frd = _frd()
    fit = fit_order(frd, 0, 12, 0.05)
    # 1 % RMS complex noise: the smallest order within 5 % is the model's (6), its error is the noise's
    assert fit.order == 6 and fit.rel_error.shape == frd.w.shape
    assert 0.008 < fit.rms_error < 0.013 and fit.max_error < 0.05
    assert 0.008 < fit.noise < 0.012  # the noise level estimated from the data alone
    # a limit below the noise does not refuse the true model: the worst of 400 noisy points is
    # allowed sigma sqrt(ln(100 N))
    tight = fit_order(frd, 0, 12, 0.005)
    assert tight.order == 6 and tight.limit == pytest.approx(
        fit.noise * np.sqrt(np.log(100 * frd.w.size))
    )
    with pytest.raises(SpecError, match=r"plant fit is refused: orders 1\.\.4, none within"):
        fit_order(frd, 0, 4, 0.05)


def _noisy(model, sigma: float, seed: int, n: int = 400):
    """``model`` at n log-spaced points 10 Hz..30 kHz with sigma RMS complex relative noise."""
    from dobgen.lti import siso
    from dobgen.plant.frd import Frd

    w = 2 * np.pi * np.geomspace(10.0, 30e3, n)
    rng = np.random.default_rng(seed)
    e = sigma * (rng.standard_normal(n) + 1j * rng.standard_normal(n)) / np.sqrt(2)
    return Frd(w, siso(model, w) * (1 + e)), e


def test_two_percent_noise_is_accepted_at_the_true_order(hdd_spec):
    """A known model (the HDD plant, order 6) with 2 % RMS noise over 400 points: accepted by
    default (max_error 5 %) at the true order, whatever the draw; the worst single point of
    the true model itself errs by about 5 %, so a worst-point rule at 5 % refused some draws."""
    from dobgen.plant.build import build_plant
    from dobgen.plant.frd import fit_order

    P = build_plant(hdd_spec).P
    assert P.n == 6
    worst_noise = []
    for seed in range(1, 9):
        frd, e = _noisy(P, 0.02, seed)
        fit = fit_order(frd, 0, 16, 0.05)
        assert fit.order == P.n, seed
        assert 0.017 < fit.noise < 0.023 and 0.017 < fit.rms_error < 0.023
        assert fit.max_error <= fit.limit
        worst_noise.append(float(np.max(np.abs(e))))
    assert max(worst_noise) > 0.05  # some draw the old worst-point rule at 5 % refused


def test_wrong_order_is_refused_naming_the_order_a_raise_accepts(hdd_spec):
    """A clearly wrong order (4 for a 6th-order plant) is refused naming it; without a given
    order, the refusal names the order that the limit it suggests then accepts."""
    import re

    from dobgen.errors import SpecError
    from dobgen.plant.build import build_plant
    from dobgen.plant.frd import fit_order

    frd, _ = _noisy(build_plant(hdd_spec).P, 0.02, 1)
    with pytest.raises(SpecError, match=r"order 4, none within .* closest is order 4") as ei:
        fit_order(frd, 4, 16, 0.05)
    assert "accepts order 4" in str(ei.value)
    with pytest.raises(SpecError, match=r"orders 1\.\.5") as ei:
        fit_order(frd, 0, 5, 0.05)
    m = re.search(r"plant\.fit\.max_error = ([0-9.e+-]+) accepts order (\d+)", str(ei.value))
    assert m, str(ei.value)
    again = fit_order(frd, 0, 5, float(m.group(1)))  # the named limit accepts the named order
    assert again.order == int(m.group(2))


def test_csv_npz_mat_and_column_forms_agree(tmp_path):
    from scipy.io import savemat

    from dobgen.plant.frd import load_frd

    frd = _frd()
    f, H = frd.f_hz, frd.H
    np.savez(tmp_path / "a.npz", freq_hz=f, response=H)
    savemat(tmp_path / "a.mat", {"freq_rad_s": 2 * np.pi * f, "real": H.real, "imag": H.imag})
    rows = "\n".join(
        f"{float(a)!r},{float(abs(h))!r},{float(np.degrees(np.angle(h)))!r}" for a, h in zip(f, H)
    )
    (tmp_path / "a.csv").write_text("# absolute magnitude\nfreq_hz,mag,phase_deg\n" + rows + "\n")
    for name in ("a.npz", "a.mat", "a.csv"):
        g = load_frd(tmp_path / name)
        assert np.allclose(g.w, frd.w, rtol=1e-12) and np.allclose(g.H, H, rtol=1e-9), name


def test_bad_data_files_are_refused_clearly(tmp_path):
    from dobgen.errors import SpecError
    from dobgen.plant.frd import load_frd

    (tmp_path / "a.csv").write_text(
        "freq_hz,mag_db\n" + "\n".join(f"{i + 1},0" for i in range(10)) + "\n"
    )
    with pytest.raises(SpecError, match="expected mag_db|mag with phase_deg"):
        load_frd(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text(
        "freq_hz,real,imag\n" + "\n".join(f"{10 - i},1,0" for i in range(10)) + "\n"
    )
    with pytest.raises(SpecError, match="strictly increasing"):
        load_frd(tmp_path / "b.csv")
    (tmp_path / "c.npz").write_bytes(b"not a zip")
    with pytest.raises(SpecError, match="cannot be read"):
        load_frd(tmp_path / "c.npz")


def test_spec_rejects_a_missing_file_and_two_plant_forms(tmp_path):
    from dobgen.errors import SpecError
    from dobgen.spec.parse import load_spec

    text = (EXAMPLES / "hdd_frd.toml").read_text()
    (tmp_path / "s.toml").write_text(text)  # hdd_frd.csv is not next to it
    with pytest.raises(SpecError, match="plant.frd.*cannot read"):
        load_spec(tmp_path / "s.toml")
    (tmp_path / "t.toml").write_text(
        text.replace('frd = "hdd_frd.csv"', 'frd = "x.csv"\nstate_space = {}')
    )
    with pytest.raises(
        SpecError, match="give one of plant.sections, plant.state_space, plant.frd or plant.modes"
    ):
        load_spec(tmp_path / "t.toml")


def test_design_from_measured_data_matches_the_model_design(hdd_design):
    import dobgen

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        d = dobgen.design(EXAMPLES / "hdd_frd.toml")
    assert not caught, [str(w.message) for w in caught]  # warnings stay inside the API
    a, b = hdd_design, d
    # within 1 % PES of the design from the eq. 18 model (continuous figure and the loop that runs)
    assert abs(b.with_do.pes_var / a.with_do.pes_var - 1) < 0.01
    assert abs(b.sampled.with_do.pes_var / a.sampled.with_do.pes_var - 1) < 0.01
    chk = d.frd_check
    assert chk["fit"]["order"] == 6 and len(chk["fit"]["rel_error"]) == 400
    # the loop on the measured points agrees with the loop on the fitted model at the same points
    for k in ("without", "with"):
        assert abs(chk[k]["ms_db"] - chk[k + "_model"]["ms_db"]) < 0.1
        assert abs(chk[k]["pm_deg"] - chk[k + "_model"]["pm_deg"]) < 1.0
    # the loop that runs, on the data sampled with its aliases summed, against the exact ZOH model
    for k in ("without", "with"):
        assert abs(chk["sampled"][k]["ms_db"] - chk["sampled"][k + "_model"]["ms_db"]) < 0.2
        assert abs(chk["sampled"][k]["fc_hz"] / chk["sampled"][k + "_model"]["fc_hz"] - 1) < 0.01
    # the outer loop was searched on the fitted plant for the spec's targets: met on the data
    assert abs(chk["without"]["fc_hz"] / 914.0 - 1) < 0.01
    from dobgen.report.design import render_report

    rep = render_report(d)
    assert "## On the measured data" in rep and "order 6" in rep
    assert d.metrics()["measured_data"]["fit"]["max_rel_error"] < 0.05
    from dobgen.report.plots import _plant_fit

    fig = _plant_fit(d)  # data against the fit, and the fit error per frequency
    assert len(fig.axes) == 3 and fig.axes[2].lines[0].get_ydata().size == 400


def test_unknown_plant_key_names_every_plant_form(tmp_path):
    from dobgen.errors import SpecError
    from dobgen.spec.parse import load_spec

    (tmp_path / "s.toml").write_text(
        (EXAMPLES / "hdd.toml")
        .read_text()
        .replace("input_full_scale = 1.0\n", "input_full_scale = 1.0\nmodel = 3\n", 1)
    )
    with pytest.raises(
        SpecError, match=r"plant\.model: unknown key.*plant\.state_space.*plant\.frd"
    ):
        load_spec(tmp_path / "s.toml")
