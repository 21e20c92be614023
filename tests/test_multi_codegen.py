"""Multirate n-actuator C: the generated code against the Python model (host Unity, PIL on
QEMU), the model against float64 within its bound, the DO conversion, and bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg as sla

from dobgen.app.resources import ResourceError, unity_src
from dobgen.codegen.multi_blocks import do_from_e
from dobgen.codegen.multi_compile import outer_l1, residual_v_scale
from dobgen.codegen.multi_generate import generate_multi, scenarios
from dobgen.codegen.multi_mimo import mimo_system
from dobgen.codegen.multi_model import MultiModel
from dobgen.codegen.multi_reduce import (
    MS_SLACK_DB,
    choose_order,
    loop_gramians,
    ms_db,
    three_sigma,
    truncate_in_loop,
)
from dobgen.codegen.numformat import get_format
from dobgen.errors import CodegenError
from dobgen.lti import StateSpace, freqresp
from dobgen.multi.design import closed_with_do
from dobgen.multi.multirate import Lifted
from dobgen.verify.pil import run_pil

TS = 1.0 / 50400.0


def _ss(A, B, C, D, dt):
    return StateSpace(np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C), np.atleast_2d(D), dt)


def _outer(k: float, integrator: bool) -> StateSpace:
    """A PI-lead-like outer controller at TS (integrator optional: a marginal block)."""
    a = 1.0 if integrator else 0.95
    A = [[a, 0.0], [0.1, 0.6]]
    return _ss(A, [[0.02], [0.5]], [[k * 0.3, k * -0.8]], [[k]], TS)


def _filter(f: float) -> StateSpace:
    """A 4th-order lightly damped filter at TS/2."""
    r1, r2 = 0.97, 0.8
    w1, w2 = 2 * np.pi * f * TS / 2, 2 * np.pi * 2 * f * TS / 2
    A = np.zeros((4, 4))
    A[:2, :2] = r1 * np.array([[np.cos(w1), np.sin(w1)], [-np.sin(w1), np.cos(w1)]])
    A[2:, 2:] = r2 * np.array([[np.cos(w2), np.sin(w2)], [-np.sin(w2), np.cos(w2)]])
    return _ss(A, [[0.1], [0.05], [0.2], [0.1]], [[0.3, -0.2, 0.1, 0.4]], [[0.5]], TS / 2)


def _do(n: int, dt: float) -> StateSpace:
    A = np.diag([0.9, 0.5, 0.8])
    A[0, 1] = 0.2
    C = np.array([[0.3, 0.1, -0.2], [0.05, 0.02, 0.01], [-0.1, 0.2, 0.05]])[:n]
    return _ss(A, [[1.0], [0.5], [0.2]], C, np.array([[0.1], [0.02], [0.03]])[:n], dt)


def _problem(n: int) -> dict:
    names = ["vcm", "pzt", "tsa"][:n]
    return {
        "ts": TS,
        "m": 2,
        "channels": names,
        "e_full_scale": 1.0,
        "outer": [_outer(1.0 + j, integrator=(j == 0)) for j in range(n)],
        "filters": [_filter(3000.0 * (j + 1)) for j in range(n)],
    }


def _unity_dir():

    try:
        return unity_src()
    except ResourceError:
        return None


def _make(d, target):
    unity = _unity_dir()
    if shutil.which("gcc") is None or unity is None:
        pytest.skip("gcc and Unity are needed")
    r = subprocess.run(
        ["make", "-s", "-C", str(d), target, f"UNITY_DIR={unity}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    return r


@pytest.mark.parametrize(
    "fmt,n,real",
    [("q31", 2, "sos"), ("float32", 2, "modal"), ("q31", 3, "dense"), ("float32", 3, "sos")],
)
def test_unity_bit_exact(tmp_path, fmt, n, real):
    g = generate_multi(
        _problem(n), fmt, tmp_path / "out", do=_do(n, TS), realization=real, name="syn"
    )
    chk = g.figures["model_vs_float64"]
    assert len(chk["max_err"]) == n
    # the model is within the analytic bound against float64, and the error is not trivially 0
    assert all(0 < e <= b for e, b in zip(chk["max_err"], chk["bound"]))
    r = _make(g.out, "test")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 Failures" in r.stdout
    r = _make(g.out, "arm") if shutil.which("arm-none-eabi-gcc") else None
    assert r is None or r.returncode == 0, r.stderr


def test_fast_do_and_sanitizers(tmp_path):
    """A DO at ts/m (added to the filter outputs), under ASan/UBSan, and in a C++ build."""
    g = generate_multi(
        _problem(2),
        "q31",
        tmp_path / "out",
        do=_do(2, TS / 2),
        realization={"filter": "modal", "default": "sos"},
        name="fast",
    )
    assert g.figures["do"] == "ts/m"
    assert [b["structure"] for b in g.figures["blocks"] if b["role"] == "filter"] == ["modal"] * 2
    r = _make(g.out, "test-san")
    assert r.returncode == 0 and "0 Failures" in r.stdout, r.stdout + r.stderr
    if shutil.which("g++"):
        r = _make(g.out, "cxx")
        assert r.returncode == 0, r.stderr


def test_deterministic(tmp_path):
    a = generate_multi(
        _problem(2), "q31", tmp_path / "a", do=_do(2, TS), realization="sos", name="det"
    )
    b = generate_multi(
        _problem(2), "q31", tmp_path / "b", do=_do(2, TS), realization="sos", name="det"
    )
    for f in a.files:
        assert (a.out / f).read_bytes() == (b.out / f).read_bytes(), f


def test_symbols_carry_the_model_name(tmp_path):
    g = generate_multi(
        _problem(2), "float32", tmp_path / "o", do=_do(2, TS), realization="sos", name="abc"
    )
    c = (g.out / "abc_float32.c").read_text()
    h = (g.out / "abc_float32.h").read_text()
    assert 'extern "C"' in h
    for word in ("abc_float32_step", "abc_float32_init", "abc_float32_set_do", "abc_float32_t"):
        assert word in h
    # every file-scope table and function is named after the model (no globals: static const)
    for line in c.splitlines():
        if line.startswith("static const"):
            assert "abc_float32_" in line
    assert "malloc" not in c


def test_do_with_command_inputs_is_converted_exactly():
    """A DO reading [e, v] gives the same injections as its SIMO form from e (time domain)."""
    rng = np.random.default_rng(3)
    outer = [_outer(1.0, True), _outer(2.0, False)]
    A = np.diag([0.7, 0.4, -0.3])
    do = _ss(
        A,
        rng.normal(size=(3, 3)) * 0.3,
        rng.normal(size=(2, 3)) * 0.2,
        np.array([[0.1, 0.0, 0.0], [0.05, 0.0, 0.0]]),
        TS,
    )
    simo = do_from_e(do, outer)
    e = rng.normal(size=200)
    xc = [np.zeros(2), np.zeros(2)]
    xq, xs = np.zeros(3), np.zeros(simo.n)
    for k in range(200):
        c = np.array([(g.C @ x)[0] + g.D[0, 0] * e[k] for g, x in zip(outer, xc)])
        inj = do.C @ xq + do.D[:, 0] * e[k]  # D on the v inputs is zero here
        v = c + inj
        xq = do.A @ xq + do.B @ np.r_[e[k], v]
        xc = [g.A @ x + g.B[:, 0] * e[k] for g, x in zip(outer, xc)]
        inj2 = simo.C @ xs + simo.D[:, 0] * e[k]
        xs = simo.A @ xs + simo.B[:, 0] * e[k]
        assert np.allclose(inj, inj2, rtol=1e-10, atol=1e-12)


def test_pil_m4f_zero_mismatches(tmp_path):
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None:
        pytest.skip("arm-none-eabi-gcc and qemu-system-arm are needed")

    g = generate_multi(
        _problem(2), "q31", tmp_path / "out", do=_do(2, TS), realization="sos", name="pil"
    )
    (r,) = run_pil(g.out, targets=("m4f",))
    assert r.samples == 4 * 1000 * 2 * 2
    assert r.mismatches == 0 and r.passed
    assert r.instructions_per_step > 0


@pytest.mark.parametrize(
    "change,msg",
    [
        (lambda d: d.update(outer=d["outer"][:1]), "1 outer controllers for 2 channels"),
        (lambda d: d.update(filters=[_filter(3000.0), _outer(1.0, False)]), "sample time"),
        (lambda d: d.update(channels=["vcm", "VCM"]), "not a C identifier"),
        (lambda d: d.update(m=0), "m (command updates per PES sample)"),
        (lambda d: d.update(e_full_scale=-1.0), "full scale"),
    ],
)
def test_bad_input(tmp_path, change, msg):
    d = _problem(2)
    change(d)
    with pytest.raises(CodegenError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        generate_multi(d, "q31", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_bad_do_and_format(tmp_path):
    with pytest.raises(CodegenError, match="unknown format"):
        generate_multi(_problem(2), "q15", tmp_path / "o")
    with pytest.raises(CodegenError, match="got 1 inputs, 3 outputs"):
        generate_multi(_problem(2), "q31", tmp_path / "o", do=_do(3, TS))
    with pytest.raises(CodegenError, match="sample time"):
        generate_multi(_problem(2), "q31", tmp_path / "o", do=_do(2, TS / 3))
    with pytest.raises(CodegenError, match="unknown realization"):
        generate_multi(_problem(2), "q31", tmp_path / "o", realization="lattice")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("fmt", ["q31", "float32"])
def test_model_from_json_matches(tmp_path, fmt):
    """multi.json rebuilds the model (what a SIL harness needs): the same commands."""
    g = generate_multi(
        _problem(2), fmt, tmp_path / "o", do=_do(2, TS), realization="sos", name="js"
    )
    a = MultiModel.from_compiled(g.compiled, 4)
    b = MultiModel.from_json(json.loads((g.out / "multi.json").read_text()))
    s = scenarios(31, 300, np.random.default_rng(5))[0]
    e = s["e"] if fmt == "q31" else (s["e"] / 2.0**31).astype(np.float32)
    ua, ub = a.run(e, s["en"]), b.run(e, s["en"])
    assert ua.shape == (300, 2, 2)
    assert np.array_equal(ua, ub)
    assert np.any(ua != 0)


def _residual_do(n: int) -> StateSpace:
    """A stable DO reading [e, v (n)] with a weak loop through v (no feedthrough from v)."""
    A = np.diag([0.9, 0.6, -0.4, 0.75])
    B = np.zeros((4, n + 1))
    B[:, 0] = [1.0, 0.5, 0.2, -0.3]
    B[:, 1:] = 0.01 * np.arange(1, 4 * n + 1).reshape(4, n) / (4 * n)
    C = 0.05 * np.vstack([[1.0, -0.5, 0.3, 0.2], [0.2, 0.1, -0.4, 0.3], [0.1, 0.1, 0.1, 0.1]])[:n]
    D = np.zeros((n, n + 1))
    D[:, 0] = 0.01
    return _ss(A, B, C, D, TS)


@pytest.mark.parametrize("fmt", ["q31", "float32"])
def test_residual_do(tmp_path, fmt):
    """The DO in residual form runs as one MIMO block: C bit-exact against the model, and the
    model near float64 on the scenarios where the commands stay inside full scale."""
    g = generate_multi(
        _problem(2),
        fmt,
        tmp_path / "o",
        do=_residual_do(2),
        realization="sos",
        name="res",
        do_order=3,
    )
    assert g.figures["do"] == "res" and g.figures["residual_do"]["N"] == 3
    chk = g.figures["model_vs_float64"]
    # far above rounding (an integrator accumulates it over 1000 samples), far below a wrong row
    us = g.figures["u_full_scale"]
    tol = [1e-6 * 2**31] * 2 if fmt == "q31" else [1e-5 * u for u in us]
    assert all(0 < e < t for e, t in zip(chk["max_err"], tol)), chk
    r = _make(g.out, "test")
    assert r.returncode == 0 and "0 Failures" in r.stdout, r.stdout + r.stderr
    a = MultiModel.from_compiled(g.compiled, 4)
    b = MultiModel.from_json(json.loads((g.out / "multi.json").read_text()))
    s = scenarios(31, 200, np.random.default_rng(2))[0]
    e = s["e"] if fmt == "q31" else (s["e"] / 2.0**31).astype(np.float32)
    assert np.array_equal(a.run(e, s["en"]), b.run(e, s["en"]))


def test_residual_do_realization_choice(tmp_path):
    g = generate_multi(
        _problem(2),
        "q31",
        tmp_path / "d",
        do=_residual_do(2),
        realization={"do": "dense", "default": "sos"},
        name="rd",
        do_order=3,
    )
    assert g.compiled.mimo.macs > 0
    with pytest.raises(CodegenError, match="not possible for the DO in residual form"):
        generate_multi(
            _problem(2),
            "q31",
            tmp_path / "e",
            do=_residual_do(2),
            realization={"do": "sos"},
            name="rd",
        )
    assert not (tmp_path / "e").exists()


# --- the residual DO reduced in the loop -------------------------------------------------


def _stable_pairs(rng, radii, n_real=0):
    """A real block-diagonal A with complex pairs of the given radii (and real poles)."""
    blocks = []
    for r in radii:
        w = rng.uniform(0.2, 2.5)
        blocks.append(r * np.array([[np.cos(w), np.sin(w)], [-np.sin(w), np.cos(w)]]))
    blocks += [np.array([[x]]) for x in rng.uniform(-0.6, 0.9, n_real)]
    return sla.block_diag(*blocks)


def _toy_loops(seed: int = 7, n: int = 2, nf: int = 3, nw: int = 2):
    """Three lifted loops (inputs w, rro, inj; outputs pes, e_fine, v, as dobgen.multi's) of
    one toy plant with its gain varied, and a residual DO of order 12 that matters."""
    rng = np.random.default_rng(seed)
    A = _stable_pairs(rng, [0.95, 0.9, 0.7], 1)
    nx = A.shape[0]
    B = np.hstack([rng.normal(size=(nx, nw)), rng.normal(size=(nx, 1)), rng.normal(size=(nx, n))])
    Ce = rng.normal(size=(1, nx)) * 0.3
    loops = []
    for k in (0.9, 1.0, 1.1):
        C = np.vstack(
            [
                Ce,
                np.repeat(Ce, nf, 0) * np.linspace(1, 1.2, nf)[:, None],
                0.1 * rng.normal(size=(n, nx)),
            ]
        )
        D = np.zeros((1 + nf + n, nw + 1 + n))
        D[: 1 + nf, :nw] = 0.2
        D[: 1 + nf, nw] = 1.0
        D[1 + nf :, nw + 1 :] = np.eye(n)
        D[1 : 1 + nf, nw + 1 :] = 0.5  # the injections reach the head error directly
        Bk = B.copy()
        Bk[:, nw + 1 :] *= k * 0.3
        sys = StateSpace(A, Bk * 0.2, C, D, TS)
        outs = {"pes": slice(0, 1), "e_fine": slice(1, 1 + nf), "v": slice(1 + nf, 1 + nf + n)}
        ins = {"w": slice(0, nw), "rro": slice(nw, nw + 1), "inj": slice(nw + 1, nw + 1 + n)}
        loops.append(Lifted(sys, ins, outs, np.array([1.0, 0.5])))
    Aq = _stable_pairs(rng, [0.97, 0.93, 0.9, 0.8, 0.6, 0.4])
    nq = Aq.shape[0]
    Bq = np.hstack([rng.normal(size=(nq, 1)), 0.05 * rng.normal(size=(nq, n))])
    Cq = rng.normal(size=(n, nq)) * 0.4
    Dq = np.zeros((n, n + 1))
    Dq[:, 0] = [-0.3, 0.2][:n]
    p = SimpleNamespace(
        rro=np.sin(np.arange(16) * 2 * np.pi / 16) + 0.3 * np.cos(np.arange(16) * 6 * np.pi / 16),
        n_fine=nf,
        track_pitch=1.0,
        cases=("a", "b", "c"),
        ts=TS,
        m=2,
        names=("vcm", "pzt")[:n],
        n=n,
        controllers=tuple(_outer(1.0 + j, integrator=(j == 0)) for j in range(n)),
        filters=tuple(_filter(3000.0 * (j + 1)) for j in range(n)),
    )
    return p, loops, StateSpace(Aq, Bq, Cq, Dq, TS)


def _sigma_time_domain(p, L, do, k_max: int = 5000) -> float | None:
    """3 sigma (% Tp) of the head error with the DO, by stepping the loop and the DO in the
    time domain: noise variance as the sum of squared impulse responses, the RRO part from
    the periodic steady state after the transient (independent of Lyapunov and the DFT)."""
    g = L.sys
    iw, ir, ii = L.inputs["w"], L.inputs["rro"], L.inputs["inj"]
    op, oe, ov = L.outputs["pes"], L.outputs["e_fine"], L.outputs["v"]
    nx, nq = g.n, do.n

    def step(x, q, w, r):
        # pes and v do not depend on inj through D except v (identity): compute pes first
        pes = g.C[op] @ x + g.D[op][:, iw] @ w + g.D[op][:, ir] @ r
        inj = do.C @ q + do.D[:, :1] @ pes
        v = g.C[ov] @ x + g.D[ov][:, iw] @ w + g.D[ov][:, ir] @ r + g.D[ov][:, ii] @ inj
        e = g.C[oe] @ x + g.D[oe][:, iw] @ w + g.D[oe][:, ir] @ r + g.D[oe][:, ii] @ inj
        x1 = g.A @ x + g.B[:, iw] @ w + g.B[:, ir] @ r + g.B[:, ii] @ inj
        q1 = do.A @ q + do.B @ np.vstack([pes, v])
        return x1, q1, e

    nw, nz = iw.stop - iw.start, nx + nq
    # the step is linear in (x, q, w, r): stepped once on unit vectors it gives the matrices
    Z = np.eye(nz + nw + 1)
    x1, q1, e = step(Z[:nx], Z[nx:nz], Z[nz : nz + nw], Z[nz + nw :])
    M = np.vstack([x1, q1])
    A, Bw, Br = M[:, :nz], M[:, nz : nz + nw], M[:, nz + nw :]
    Ce, Dw, Dr = e[:, :nz], e[:, nz : nz + nw], e[:, nz + nw :]
    X = Bw * np.sqrt(L.noise_var)[None, :]  # impulse responses of the noise inputs
    var = float(np.sum((Dw * np.sqrt(L.noise_var)[None, :]) ** 2))
    for _ in range(k_max):
        var += float(np.sum((Ce @ X) ** 2))
        X = A @ X
        if not np.all(np.isfinite(X)) or np.max(np.abs(X)) > 1e12:
            return None
    if np.max(np.abs(X)) > 1e-9 * max(1.0, np.sqrt(var)):
        return None  # not decayed: unstable or too slow
    var /= oe.stop - oe.start
    N = p.rro.size
    z, rec = np.zeros(nz), []
    for k in range(N * 300):
        r = p.rro[k % N]
        if k >= N * 299:
            rec.append(Ce @ z + Dr[:, 0] * r)
        z = A @ z + Br[:, 0] * r
    per = np.array(rec)
    s2 = var + float(np.mean((per - per.mean()) ** 2))
    return 300.0 * np.sqrt(s2) / p.track_pitch


def test_three_sigma_against_time_domain():
    p, loops, do = _toy_loops()
    vals, st = three_sigma(p, loops, do)
    assert st == 3
    for L, v in zip(loops, vals):
        ref = _sigma_time_domain(p, L, do)
        assert ref is not None and abs(v / ref - 1) < 1e-6, (v, ref)


def test_truncation_in_loop_full_order_exact_and_balanced():
    p, loops, do = _toy_loops()
    P, Q = loop_gramians(p, loops, do)
    full, hsv = truncate_in_loop(do, P, Q, do.n)
    w = np.linspace(1.0, 0.99 * np.pi / TS, 200)
    a, b = freqresp(do, w), freqresp(full, w)
    assert np.max(np.abs(a - b)) < 1e-8 * np.max(np.abs(a))
    # the closed-loop singular values are those of the product of the Gramians
    ev = np.sort(np.sqrt(np.abs(np.linalg.eigvals(P @ Q))))[::-1]
    assert np.allclose(hsv[: len(ev)], ev, rtol=1e-6, atol=1e-9 * ev[0])


def test_choose_order_is_the_smallest_within_tolerance():
    """Against the time-domain 3 sigma: the chosen order passes, every smaller one fails."""
    p, loops, do = _toy_loops()
    lc = outer_l1(p.controllers)

    def vs(red):
        return [residual_v_scale(red, j, lc[j], 1.0) for j in range(p.n)]

    tol = 0.02
    res = choose_order(p, loops, do, get_format("q31"), 1.0, vs, tol)
    full = max(_sigma_time_domain(p, L, do) for L in loops)
    assert abs(res.unreduced_pct / full - 1) < 1e-6
    assert 1 <= res.order < do.n  # the toy's DO does reduce, and not to nothing
    red_ref = [_sigma_time_domain(p, L, res.do) for L in loops]
    assert all(r is not None for r in red_ref)
    # the q31 coefficients move the 3 sigma by far less than the tolerance
    assert abs(max(red_ref) / res.reduced_pct - 1) < 1e-3
    assert abs(max(red_ref) / full - 1) <= tol + 1e-3
    # no case's Ms above its Ms with the unreduced DO by more than the slack (an independent
    # dense frequency evaluation of RRO -> PES, which can only be below the exact peak)
    w = np.linspace(0.0, np.pi / TS, 20001)
    for L in loops:
        dense = []
        for d in (do, res.do):
            S = closed_with_do(L, d).block("pes", "rro")
            dense.append(20 * np.log10(np.max(np.abs(freqresp(S, w)))))
        assert dense[1] <= dense[0] + MS_SLACK_DB + 0.05, dense
    base_ms = ms_db(loops, do)
    P, Q = loop_gramians(p, loops, do)
    for r in range(1, res.order):  # exact 3 sigma (checked against the time domain above)
        red, _ = truncate_in_loop(do, P, Q, r)
        vals, st = three_sigma(p, loops, red)
        if np.max(np.abs(np.linalg.eigvals(red.A))) < 1 and st == len(loops):
            ms_over = max(m - b for m, b in zip(ms_db(loops, red), base_ms)) > MS_SLACK_DB
            assert ms_over or abs(max(vals) / full - 1) > tol - 1e-3, (r, max(vals), full)


@pytest.mark.parametrize("fmt", ["q31", "float32"])
def test_generate_reduces_in_the_loop(tmp_path, fmt):
    """generate_multi with a Problem-like object and its loops: the residual DO reduced to
    the chosen order (recorded in multi.json), and the C bit-exact against the model."""
    p, loops, do = _toy_loops()
    g = generate_multi(p, fmt, tmp_path / "o", do=do, name="red", loops=loops)
    red = g.figures["do_reduction"]
    assert red["order"] == g.compiled.mimo.N < do.n
    assert red["from_order"] == do.n and red["cases"] == 3 and red["stable_cases"] == 3
    assert abs(red["relative"]) <= red["tolerance"] == 0.02
    # the DO as it runs closes the toy loops to the recorded worst 3 sigma (time domain)
    run = mimo_system(g.compiled.mimo, TS)
    ref = max(_sigma_time_domain(p, L, run) for L in loops)
    assert abs(ref / red["worst_three_sigma_pct_reduced"] - 1) < 1e-6
    js = json.loads((g.out / "multi.json").read_text())
    assert js["do_reduction"]["order"] == red["order"]
    r = _make(g.out, "test")
    assert r.returncode == 0 and "0 Failures" in r.stdout, r.stdout + r.stderr


def test_reduction_bad_input(tmp_path):
    p, loops, do = _toy_loops()
    cases = [
        (dict(do_reduction="optimal"), "unknown DO reduction"),
        (dict(do_tolerance=0.0), "tolerance must be in"),
        (dict(do_order="best"), "a positive integer or 'auto'"),
        (dict(realization="lattice"), "unknown realization"),
    ]
    for kw, msg in cases:
        with pytest.raises(CodegenError, match=msg):
            generate_multi(p, "q31", tmp_path / "o", do=do, loops=loops, **kw)
    with pytest.raises(CodegenError, match="needs the plant and its cases"):
        generate_multi(_problem(2), "q31", tmp_path / "o", do=_residual_do(2), do_reduction="loop")
    assert not (tmp_path / "o").exists()


def test_channel_without_filter(tmp_path):
    """A channel without a multirate filter outputs its held command m times: in q31 in the
    command's own scale, so the model stays within its bound and the C matches it."""
    d = _problem(2)
    d["filters"] = [None, d["filters"][1]]
    g = generate_multi(d, "q31", tmp_path / "o", do=_do(2, TS), realization="sos", name="nf")
    assert g.figures["u_full_scale"][0] == g.figures["v_full_scale"][0]
    chk = g.figures["model_vs_float64"]
    assert all(0 < e <= b for e, b in zip(chk["max_err"], chk["bound"]))
    r = _make(g.out, "test")
    assert r.returncode == 0 and "0 Failures" in r.stdout, r.stdout + r.stderr
