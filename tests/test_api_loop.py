"""Design.loop(): the loop that runs closed by python-control gives dobgen's figures.

python-control computes Ms (peak of |S| on a dense grid), the gain and phase margins
(``stability_margins(L, method="frd")``) and the PES variance (a discrete Lyapunov equation
on PS) from the systems ``Design.loop()`` returns; they are compared with dobgen's own figures
(Hamiltonian Ms, dobgen's crossing search, dobgen's Lyapunov solve on its own realization).
Design.warnings and the certificate's ``ok`` are compared with the checks they summarize.
"""

from __future__ import annotations

import numpy as np
import pytest

control = pytest.importorskip("control")

CASES = ["hdd_discrete", "hdd_convex"]


def _dense_ms_db(S) -> float:
    """Peak of |S(e^jwT)| (dB) on 400,000 points up to Nyquist."""
    w = np.linspace(1e-3, np.pi / S.dt * (1 - 1e-9), 400_000)
    return float(20 * np.log10(np.max(np.abs(np.squeeze(S(np.exp(1j * w * S.dt)))))))


@pytest.mark.parametrize("name", CASES)
@pytest.mark.parametrize("with_do", [True, False])
def test_python_control_closes_the_loop_to_dobgens_figures(request, name, with_do):
    d = request.getfixturevalue(name)
    m = d.sampled.with_do if with_do else d.sampled.without
    sy = d.loop(with_do)
    L, S, T, PS = sy.L, sy.S, sy.T, sy.PS
    assert sy.with_do is with_do and L.dt == pytest.approx(1 / d.spec.sample_rate_hz, rel=1e-12)
    assert (L.input_labels, L.output_labels) == (["e"], ["y"])
    assert (S.input_labels, S.output_labels) == (["r"], ["e"])
    assert (T.input_labels, T.output_labels) == (["r"], ["y"])
    assert (PS.input_labels, PS.output_labels) == (["w"], ["y"])
    assert L.name.endswith("L with DO" if with_do else "L without DO")
    # python-control's own negative feedback is the T and S returned
    Tpc = control.feedback(L)
    Spc = control.feedback(control.ss([], [], [], [[1.0]], L.dt), L)
    for f in (10.0, 300.0, 1000.0, 2180.0, 4000.0):
        z = np.exp(2j * np.pi * f * L.dt)
        assert abs(complex(np.squeeze(Tpc(z))) - complex(np.squeeze(T(z)))) < 1e-9
        assert abs(complex(np.squeeze(Spc(z))) - complex(np.squeeze(S(z)))) < 1e-9
    assert np.all(np.abs(control.poles(Tpc)) < 1)  # closed loop stable
    # Ms: peak of |S| on a dense grid against dobgen's (Hamiltonian) Ms
    assert abs(_dense_ms_db(S) - m.ms_db) < 0.01
    # GM and PM from python-control's crossing search on the frequency response
    gm, pm, _, _, wgc, _ = control.stability_margins(L, method="frd")
    assert abs(20 * np.log10(gm) - m.gm_db) < 0.01
    assert abs(pm - m.pm_deg) < 0.01
    assert abs(wgc / (2 * np.pi) - m.fc_hz) < 0.05 * m.fc_hz
    # every crossover python-control finds that way is a real one: |L| = 1 there
    _, _, _, _, wgcs, _ = control.stability_margins(L, method="frd", returnall=True)
    mags = np.abs(np.squeeze(L(np.exp(1j * np.atleast_1d(wgcs) * L.dt))))
    assert np.all(np.abs(np.atleast_1d(mags) - 1) < 1e-5)  # the crossover search's own tolerance
    # PES variance under unit white plant-input noise: ||PS||_2^2 by python-control's dlyap
    if d.loop.shaping is None:
        X = control.dlyap(PS.A, PS.B @ PS.B.T)
        var = float((PS.C @ X @ PS.C.T + PS.D @ PS.D.T)[0, 0])
        assert var == pytest.approx(m.pes_var, rel=1e-5)


@pytest.mark.parametrize("name", CASES)
def test_loop_attributes_are_the_loop_without_the_do(request, name):
    """``d.loop`` is still the Loop (P_d, C_d, delay ...); ``d.loop()`` adds the DO."""
    d = request.getfixturevalue(name)
    assert d.loop.P_d is d.sampled.loop.P_d and d.loop.delay == d.sampled.loop.delay
    assert d.loop.metrics(None).ms_db == pytest.approx(d.sampled.without.ms_db, abs=1e-9)
    # the sign trap: python-control's feedback of P * C (C carries the minus sign) is not the
    # loop that runs; feedback of -P * C z^-delay is
    Cd = d.controller_ss(sampled=True)
    Pd = control.ss(*(getattr(d.loop.P_d, k) for k in "ABCD"), d.loop.P_d.dt)
    zinv = control.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], Pd.dt)
    C_del = Cd * zinv if d.loop.delay else Cd
    L = d.loop(False).L
    z = np.exp(2j * np.pi * 500.0 * Pd.dt)
    assert abs(complex(np.squeeze((-Pd * C_del)(z))) - complex(np.squeeze(L(z)))) < 1e-9


@pytest.mark.parametrize("name", CASES)
def test_warnings_say_what_the_checks_say(request, name):
    """Design.warnings names every certificate check that is not "yes", every missed
    outer-loop target and every loop check not established; certificate.ok is every "yes"."""
    d = request.getfixturevalue(name)
    bad = [c for c in d.do.checks if c.verdict != "yes"]
    ot = d.sampled.checks.get("outer_targets")
    missed = ot["missed"] if ot else []
    loop_bad = [k for k in ("ms_without", "ms_with", "pes") if
                d.sampled.checks.get(k, {}).get("verdict", "yes") != "yes"]  # fmt: skip
    rho = float(np.max(np.abs(np.linalg.eigvals(d.sampled.K_d.A))))
    worse = d.sampled.with_do.pes_var > d.sampled.without.pes_var
    n_expected = len(bad) + bool(missed) + len(loop_bad) + (rho >= 1) + worse
    assert len(d.warnings) == n_expected, d.warnings
    for c in bad:
        assert any(c.name in w for w in d.warnings)
    names = {"fc_hz": "fc", "gm_db": "GM", "pm_deg": "PM", "ms_db": "Ms"}
    if missed:
        (w,) = [w for w in d.warnings if "targets missed on the loop that runs" in w]
        for k in ot["targets"]:
            assert (f"{names[k]} " in w) == (k in missed)
    verdicts = [c.verdict for c in d.do.checks]
    assert d.verdicts.certificate_ok == all(v == "yes" for v in verdicts)
    assert d.certificate.ok == all(v == "yes" for v in verdicts)  # either method's certificate

    counts = ", ".join(f"{verdicts.count(v)} {v}" for v in ("yes", "no", "not established"))
    assert d.verdicts.lines[0].startswith(f"dobgen: certificate: {counts}")
    for w in d.warnings:  # every warning is on the terminal too
        assert any(w in ln or ln.endswith(w) for ln in d.verdicts.lines) or "certificate" in w


def test_pm_is_the_worst_crossing_and_pm_fc_the_one_at_fc():
    """Three gain crossovers (an integrator and a lightly damped resonance lifting |L| above 1
    again): pm_deg is the least |PM| of all crossings (python-control's rule), pm_fc_deg the
    one at fc; both against a brute-force sweep of 400,000 points."""
    from dobgen.loop.figures import loop_figures
    from dobgen.lti import StateSpace

    wr = 10.0
    L = control.ss(
        control.tf([1], [1, 0])
        * control.tf([wr**2], [1, 2 * 0.005 * wr, wr**2])
        * control.tf([1], [1 / 30, 1])
    )
    f = loop_figures(StateSpace(L.A, L.B, L.C, L.D))
    w = np.geomspace(0.01, 1000, 400_000)
    r = np.squeeze(L(1j * w))
    i = np.nonzero(np.diff(np.sign(np.abs(r) - 1)))[0]
    pms = np.degrees(np.angle(r[i])) % 360 - 180
    assert len(i) == 3  # the case has three crossings
    assert f.pm_deg == pytest.approx(pms[np.argmin(np.abs(pms))], abs=0.01)
    assert f.pm_fc_deg == pytest.approx(pms[0], abs=0.01)
    assert w[i[0]] <= f.fc_hz * 2 * np.pi <= w[i[0] + 1]  # fc inside the bracketing step


def test_verdicts_name_every_doubt_once_in_lines_and_warnings():
    """Each kind of doubt, built by hand: a failed and a not-established certificate check, a
    missed target, a loop check not established, an unstable DO, a DO that raises the PES."""
    from dobgen.loop.method import Check
    from dobgen.lti import StateSpace
    from dobgen.pipeline.verdicts import verdicts

    checks = (Check("a", "yes"), Check("b", "no", "why b"), Check("c", "not established", "c?"))
    loop_checks = {
        "ms_with": {"verdict": "not established", "detail": "ways disagree"},
        "pes": {"verdict": "yes"},
        "outer_targets": {
            "missed": ["gm_db"],
            "sampled": {"fc_hz": 700.0, "gm_db": 5.0},
            "targets": {"fc_hz": 700.0, "gm_db": 12.0},
        },
    }
    K = StateSpace([[1.01]], [[1.0]], [[1.0]], [[0.0]], 1e-4)  # pole outside the unit circle
    v = verdicts(checks, loop_checks, K, ("x",), pes_ratio=1.2)
    assert v.counts == {"yes": 1, "no": 1, "not established": 1} and not v.certificate_ok
    assert (
        v.lines[0]
        == "dobgen: certificate: 1 yes, 1 no, 1 not established; no: b; not established: c"
    )
    assert len(v.warnings) == 6 and not v.ok
    text = "\n".join(v.lines)
    assert "GM 5.00 dB (target 12.00 dB)" in text and "fc 700" not in text
    for w in v.warnings[2:]:  # the certificate's two are in the count line, by name
        assert w in text
    assert any("spectral radius 1.010000" in w for w in v.warnings)
    assert any("+20.00 %" in w for w in v.warnings)
    assert v.lines[-1] == "dobgen: skipped by --fast: x (not established)"
    clean = verdicts((Check("a", "yes"),), {"pes": {"verdict": "yes"}}, None, pes_ratio=0.8)
    assert (
        clean.ok
        and clean.certificate_ok
        and clean.lines == ("dobgen: certificate: 1 yes, 0 no, 0 not established",)
    )
