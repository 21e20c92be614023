import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from dobgen.errors import CodegenError

FORMATS = ("float32", "q31", "q15")


@pytest.fixture(scope="session")
def design_json(tmp_path_factory, hdd_design):
    from dobgen.pipeline.design_json import write_json

    p = tmp_path_factory.mktemp("design") / "design.json"
    write_json(hdd_design, p)
    return p


@pytest.fixture(scope="session")
def generated(tmp_path_factory, design_json):
    from dobgen.codegen.generate import generate

    base = tmp_path_factory.mktemp("c")
    return {f: (generate(design_json, f, base / f), base / f) for f in FORMATS}


@pytest.mark.parametrize("fmt", FORMATS)
def test_generated_c_passes_its_unity_tests(generated, fmt):
    """C against the Python model: bit-exact for q31/q15, bounded for float32; plain and ASan/UBSan."""
    _, d = generated[fmt]
    r = subprocess.run(
        [sys.executable, "-m", "dobgen.cli", "test", str(d)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stdout + r.stderr
    # 5 vector scenarios + reset, instances, switch states, bumpless, u_DO, block, limits
    # (+ non-finite input, huge input, non-finite state for float32), plain and sanitized
    assert r.stdout.strip().splitlines()[-1] == (
        "32 passed, 0 failed" if fmt == "float32" else "24 passed, 0 failed"
    )


@pytest.mark.parametrize("fmt", FORMATS)
def test_symbols_prefixed_and_no_mutable_globals(generated, fmt):
    g, d = generated[fmt]
    h = (d / f"{g.prefix}.h").read_text()
    c = (d / f"{g.prefix}.c").read_text()
    assert f"#ifndef {g.prefix.upper()}_H" in h
    for fn in ("init", "reset", "step", "set_do", "step_block", "u_do", "set_limits", "faults"):
        assert f"{g.prefix}_{fn}(" in h
    # every file-scope object in the controller is a static const table
    for line in c.splitlines():
        if line.startswith("static "):
            assert line.startswith("static const "), line
    assert "malloc" not in c


def test_regeneration_is_byte_identical(generated, design_json, tmp_path):
    from dobgen.codegen.generate import generate

    g, d = generated["q31"]
    generate(design_json, "q31", tmp_path / "again")
    for n in g.files:
        assert (tmp_path / "again" / n).read_bytes() == (d / n).read_bytes(), n


def test_fixed_model_matches_independent_python_ints(generated):
    """The integer model of the generated q31 program against plain Python integers (floor
    division, explicit clamp), replayed from model.json."""
    from dobgen.codegen.cmodel import controller_model

    _, d = generated["q31"]
    model = json.loads((d / "model.json").read_text())
    ctrl = controller_model(model)
    parts = model["program"]
    x = {k: [0] * p["n"] for k, p in parts.items()}
    rng = np.random.default_rng(3)
    for y in rng.integers(-(2**31), 2**31, 400):
        out = {}
        for k, p in parts.items():
            v = x[k] + [int(y)]
            for r in p["rows"]:
                acc = sum(int(c) * v[s] for s, c in zip(r["src"], r["coef"]))
                s = r["rshift"]
                v.append(max(-(2**31), min(2**31 - 1, (acc + (1 << (s - 1))) // (1 << s))))
            x[k] = [v[i] for i in p["next_state"]]
            out[k] = v[p["out"]]
        u, _ = ctrl.step(int(y))
        assert u == max(-(2**31), min(2**31 - 1, out["C"] - out["DO"]))


def test_rounding_error_within_predicted_bound(generated):
    """Over all scenarios (incl. the l1-worst-case input) the integer code stays within the
    analytic rounding bound against float64 with the same (quantized) coefficients."""
    g, _ = generated["q31"]
    f = g.figures
    assert f["rounding_err_max_lsb"] <= f["predicted_error_lsb"]
    assert f["controller_spectral_radius"] < 1.0


@pytest.mark.parametrize("fmt,max_pes_change", [("q31", 0.01), ("q15", 0.5)])
def test_quantization_keeps_pes(generated, fmt, max_pes_change):
    g, _ = generated[fmt]
    assert abs(g.figures["pes_degradation_pct"]) < max_pes_change
    assert g.figures["quantized"]["with"]["stable"]


def test_cross_compiled_sizes_reported(generated):
    g, _ = generated["q31"]
    cs = g.figures["code_size"]
    assert cs["measured"], cs
    assert 100 < cs["m4f"]["text"] < 20000 and cs["m4f"]["bss"] == 0


def test_bad_design_file_version(tmp_path, design_json):
    from dobgen.codegen.generate import generate

    d = json.loads(design_json.read_text())
    d["format_version"] = 99
    p = tmp_path / "d.json"
    p.write_text(json.dumps(d))
    with pytest.raises(CodegenError, match="format_version 99"):
        generate(p, "q31", tmp_path / "c")
    assert not (tmp_path / "c").exists()
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dobgen.cli",
            "codegen",
            str(p),
            "--format",
            "q31",
            "--out",
            str(tmp_path / "c"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 4 and "format_version" in r.stderr


def test_order_that_breaks_loop_or_is_invalid_is_refused(tmp_path, design_json):
    from dobgen.codegen.generate import generate

    with pytest.raises(CodegenError, match="order must be >= 1"):
        generate(design_json, "float32", tmp_path / "c", order=0)
    # a DO whose gain is 30x too high destabilizes the sampled loop: refused, nothing written
    d = json.loads(design_json.read_text())
    d["systems"]["C_DO"]["C"] = (30 * np.array(d["systems"]["C_DO"]["C"])).tolist()
    p = tmp_path / "hot.json"
    p.write_text(json.dumps(d))
    for order in (None, 3):
        with pytest.raises(CodegenError, match="is unstable"):
            generate(p, "q31", tmp_path / "c", order=order, method="tustin")
    assert not (tmp_path / "c").exists()


def test_truncation_reports_error(tmp_path, design_json):
    from dobgen.codegen.generate import generate

    g = generate(design_json, "float32", tmp_path / "c", order=6, method="tustin")
    f = g.figures
    assert f["order_DO"] == 6
    hsv = f["hankel_singular_values_DO"]
    # a-posteriori error within the balanced-truncation bound 2 * sum of the discarded HSVs
    assert 0 < f["truncation_error_hinf"] <= 2 * sum(hsv[6:]) * (1 + 1e-6)


def test_runtime_unity_tests():
    from dobgen.verify.unity import unity_dir

    for san in ("0", "1"):
        r = subprocess.run(
            [
                "make",
                "-s",
                "-C",
                str(ROOT / "host_tests"),
                "test",
                f"UNITY_DIR={unity_dir()}",
                f"SAN={san}",
            ],
            capture_output=True,
            text=True,
        )
        assert "12 Tests 0 Failures 0 Ignored" in r.stdout, r.stdout + r.stderr
        assert r.returncode == 0


@pytest.mark.parametrize("fmt", FORMATS)
def test_clamp_test_limit_is_reached_by_its_own_vectors(generated, fmt):
    """The generated clamp test's output limit is half the largest |u| the controller gives on
    the random vector from init (DO on), replayed here from model.json: the test's vectors
    reach it on every design (a fixed full scale / 8 was never reached on some convex DOs)."""
    import re

    from dobgen.codegen.cmodel import controller_model

    g, d = generated[fmt]
    test_c = (d / f"test_{g.prefix}.c").read_text()
    hi = float(re.search(r"hi = \([a-z0-9_]+\)\(([-0-9.e+]+)f?\);", test_c).group(1))
    vec = (d / f"{g.prefix}_vectors.h").read_text()
    body = vec.split(f"{g.prefix}_random_y[")[1].split("{", 1)[1].split("}", 1)[0]
    y = [float(v.strip().rstrip("f")) for v in body.split(",") if v.strip()]
    model = controller_model(json.loads((d / "model.json").read_text()))
    model.reset()
    if fmt == "float32":
        u = model.run(np.array(y, dtype=np.float32), np.ones(len(y), bool))[0]
        assert np.float32(hi) == np.float32(0.5 * np.max(np.abs(u)))  # the literal's float
    else:
        u = model.run(np.array(y, dtype=np.int64), np.ones(len(y), bool))[0]
        assert hi == int(np.max(np.abs(u))) // 2 >= 1
    assert np.sum(np.abs(u) > hi) > 0  # the limit clamps on these vectors
