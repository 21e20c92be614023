"""Realizations (dense, modal, sos) on the discrete HDD design: choice, bounds, targets, C.

One generation per format/realization is shared by the tests (session fixtures); the C is
checked against the bit-exact model by the generated Unity tests.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from dobgen.errors import CodegenError


@pytest.fixture(scope="session")
def disc_json(tmp_path_factory, hdd_discrete):
    from dobgen.pipeline.design_json import write_json

    p = tmp_path_factory.mktemp("sdesign") / "design.json"
    write_json(hdd_discrete, p)
    return p


@pytest.fixture(scope="session")
def gen(tmp_path_factory, disc_json):
    """generate(fmt, realization) -> (Generated, dir), cached for the session."""
    from dobgen.codegen.generate import generate

    base = tmp_path_factory.mktemp("sgen")
    cache = {}

    def get(fmt, realization="auto"):
        key = (fmt, realization)
        if key not in cache:
            d = base / f"{fmt}_{realization}"
            cache[key] = (generate(disc_json, fmt, d, realization=realization), d)
        return cache[key]

    return get


def _make(d, target):
    from dobgen.verify.unity import run_make

    return run_make(d, target)


def test_auto_is_the_cheapest_candidate_within_the_budget(gen):
    g, _ = gen("q31")
    f = g.figures
    cands = {c["structure"]: c for c in f["candidates"]}
    assert set(cands) == {"dense", "modal", "sos"} and all(c["available"] for c in cands.values())
    assert f["error_budget"] == pytest.approx(4 * cands["dense"]["bound"])
    ok = [c for c in cands.values() if c["bound"] <= f["error_budget"]]
    assert (
        f["realization"] == min(ok, key=lambda c: c["predicted_instructions"]["m4f"])["structure"]
    )
    # structure costs: the dense realization has every entry, modal 2x2 blocks, sos 5 terms a section
    nc, nd = f["order_C"], f["order_DO"]
    assert cands["dense"]["macs"] == (nd + 1) ** 2 + (nc + 1) ** 2
    assert cands["modal"]["macs"] < cands["dense"]["macs"] / 2
    assert cands["sos"]["macs"] < cands["modal"]["macs"]
    assert "| **chosen** |" in (_dir(gen, "q31") / "codegen.md").read_text()


def _dir(gen, fmt, realization="auto"):
    return gen(fmt, realization)[1]


def test_q31_error_targets_and_bounds(gen):
    """Issue targets on HDD q31 (auto): <= 8 LSB on random full-scale input, <= 12 LSB on the
    worst-case sequence, rounding alone <= 4 LSB; every measured error within its analytic bound."""
    f = gen("q31")[0].figures
    per = f["err_vs_float64_max_lsb_by_scenario"]
    assert per["random"] <= 8 and per["worst"] <= 12 and f["rounding_err_max_lsb"] <= 4
    assert f["err_vs_float64_max_lsb"] <= f["predicted_error_lsb"]
    assert f["rounding_err_max_lsb"] <= f["rounding_bound_lsb"] + 0.5
    assert f["predicted_error_lsb"] == pytest.approx(
        f["rounding_bound_lsb"] + f["coefficient_bound_lsb"] + 0.5
    )
    assert f["node_peak"] < 1 - 2.0**-31  # no state can reach the saturation
    assert abs(f["pes_degradation_pct"]) < 0.01


@pytest.mark.parametrize(
    "fmt,realization", [("q31", "sos"), ("q15", "modal"), ("q31", "dense"), ("float32", "modal")]
)
def test_each_realization_is_bit_exact_in_c(gen, fmt, realization):
    """The generated Unity tests: fixed formats 0 LSB against the model, plus the API behaviours."""
    g, d = gen(fmt, realization)
    assert g.figures["realization"] == realization
    r = _make(d, "test")
    assert r.failed == 0 and r.passed == (16 if fmt == "float32" else 12), r.output[-2000:]


def test_straight_line_code_has_no_loops_or_runtime_tables(gen):
    g, d = gen("q31", "sos")
    c = (d / f"{g.prefix}.c").read_text()
    step = c[c.index(f"{g.prefix}_step({g.prefix}_t *c") : c.index(f"void {g.prefix}_step_block")]
    assert "for (" not in step and "while" not in step and "shift[" not in step
    nsec = (g.figures["order_C"] + 1) // 2 + (g.figures["order_DO"] + 1) // 2
    assert step.count("dob_rnd_sat_acc_q31(acc, ") == nsec  # one rounding per section
    assert "DOB_ALIGNED(8)" in c and "/* row 0: t0 = section 0" in c
    for line in c.splitlines():
        if line.startswith("static "):
            assert line.startswith("static const "), line


def test_two_controllers_of_one_format_link_into_one_image_and_cxx_links(gen, disc_json, tmp_path):
    from dobgen.codegen.generate import generate

    g1, d1 = gen("q31", "sos")
    data = json.loads(disc_json.read_text())
    data["name"] = "second_axis"
    p = tmp_path / "second.json"
    p.write_text(json.dumps(data))
    g2 = generate(p, "q31", tmp_path / "b", realization="modal")
    d2 = tmp_path / "b"
    main = tmp_path / "main.c"
    main.write_text(
        f'#include "{g1.prefix}.h"\n#include "{g2.prefix}.h"\n'
        f"int main(void) {{ {g1.prefix}_t a; {g2.prefix}_t b; int32_t u = 0; int k;\n"
        f"{g1.prefix}_init(&a); {g2.prefix}_init(&b);\n"
        f"for (k = 0; k < 100; k++) {{ u = {g1.prefix}_step(&a, 1 << 28) - {g2.prefix}_step(&b, 1 << 28); }}\n"
        "return u == 0 ? 0 : 0; }\n"
    )
    exe = tmp_path / "two"
    r = subprocess.run(
        [
            "gcc",
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            f"-I{d1}",
            f"-I{d2}",
            str(main),
            str(d1 / f"{g1.prefix}.c"),
            str(d2 / f"{g2.prefix}.c"),
            "-o",
            str(exe),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert subprocess.run([str(exe)]).returncode == 0
    r = subprocess.run(["make", "-s", "-C", str(d1), "cxx-link"], capture_output=True, text=True)
    assert r.returncode == 0 and "C++ link ok" in r.stdout, r.stdout + r.stderr


def test_design_named_like_a_runtime_file_does_not_overwrite_it(gen, disc_json, tmp_path):
    """The name check refuses ``dob_link`` (a runtime file) up front; codegen's own file plan
    cannot collide either."""
    from dobgen.app.resources import firmware_dir
    from dobgen.codegen.generate import generate
    from dobgen.codegen.output import output_files

    data = json.loads(disc_json.read_text())
    data["name"] = "dob_link"
    p = tmp_path / "d.json"
    p.write_text(json.dumps(data))
    with pytest.raises(CodegenError, match="collides with dobgen's runtime"):
        generate(p, "q15", tmp_path / "c")
    assert not (tmp_path / "c").exists()
    g, d = gen("q31", "sos")
    assert (d / "dob_fixed.h").read_text() == (firmware_dir() / "dob_fixed.h").read_text()
    files = output_files(g.prefix)
    assert len(files) == len(set(files)) and sorted(
        p.name for p in d.iterdir() if p.is_file()
    ) == sorted(set(files) | {".dobgen-output"})
    with pytest.raises(CodegenError, match="would overwrite dob_link.c, dob_link.h"):
        output_files("dob_link")


def _with_extra_pole(disc_json, tmp_path, z, gain):
    data = json.loads(disc_json.read_text())
    s = data["systems"]["C_DO_d"]
    A = np.array(s["A"])
    n = A.shape[0]
    A2 = np.zeros((n + 1, n + 1))
    A2[:n, :n] = A
    A2[n, n] = z
    s["A"] = A2.tolist()
    s["B"] = np.vstack([np.array(s["B"]), [[1.0]]]).tolist()
    s["C"] = np.hstack([np.array(s["C"]), [[gain]]]).tolist()
    p = tmp_path / f"pole_{z}.json"
    p.write_text(json.dumps(data))
    return p


def test_slow_stable_do_pole_generates_in_fixed_point(disc_json, tmp_path):
    """|z| = 0.99991 (the galvanometer's slowest DO pole): scaled and generated in q31."""
    from dobgen.codegen.generate import generate

    p = _with_extra_pole(disc_json, tmp_path, 0.99991, 1e-3)
    g = generate(p, "q31", tmp_path / "c")
    f = g.figures
    assert f["bounded"] and any(abs(h) > 0 for h in f["hankel_singular_values_DO"])
    assert f["err_vs_float64_max_lsb"] <= f["predicted_error_lsb"]


def test_integrator_in_the_do_is_refused_in_fixed_point_and_runs_in_float32(disc_json, tmp_path):
    from dobgen.codegen.generate import generate

    p = _with_extra_pole(disc_json, tmp_path, 1.0, 1e-4)
    with pytest.raises(
        CodegenError, match=r"DO has a marginal or unstable mode \(z = 1.000000.*float32"
    ):
        generate(p, "q15", tmp_path / "q")
    assert not (tmp_path / "q").exists()
    g = generate(p, "float32", tmp_path / "f", realization="modal")
    assert (
        not g.figures["bounded"]
        and "first 2500 samples only" in (tmp_path / "f" / f"{g.prefix}.h").read_text()
    )
    r = _make(tmp_path / "f", "test")
    assert r.failed == 0 and r.passed == 16, r.output[-2000:]


def test_order_reduction_prints_both_loops_and_refuses_a_collapse(disc_json, tmp_path):
    from dobgen.codegen.generate import generate

    ok = generate(
        disc_json,
        "float32",
        tmp_path / "o2",
        order=2,
        realization="dense",
        max_ms_loss_db=10.0,
        max_pes_loss_pct=100.0,
    )
    f = ok.figures
    full, red = f["sampled_full_DO"]["with"], f["sampled_float64"]["with"]
    loss = red["ms_db"] - full["ms_db"]
    assert (
        f["order_DO"] == 2
        and "| reduced to order 2 |" in (tmp_path / "o2" / "codegen.md").read_text()
    )
    g20 = generate(disc_json, "float32", tmp_path / "o20", order=20, realization="dense")
    assert (
        f"at or above the DO's minimal order {g20.figures['order_DO']}" in g20.figures["order_note"]
    )
    # the same reduction with a margin below its Ms loss is refused, with both loops' figures
    assert loss > 0.01, loss
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dobgen.cli",
            "codegen",
            str(disc_json),
            "--format",
            "float32",
            "--order",
            "2",
            "--max-ms-loss",
            f"{loss / 2:.4f}",
            "--out",
            str(tmp_path / "r2"),
        ],
        capture_output=True,
        text=True,
    )
    assert (
        r.returncode != 0 and "reduced DO (order 2)" in r.stderr and "full DO (order" in r.stderr
    ), r.stderr
    assert f"raises Ms by {loss:.2f} dB" in r.stderr
    for key in ("Ms", "GM", "PM", "PES variance"):
        assert key in r.stderr
    assert not (tmp_path / "r2").exists()
    with pytest.raises(CodegenError, match=r"order 1 (is unstable|raises Ms).*full DO \(order"):
        generate(disc_json, "float32", tmp_path / "o1", order=1)


def test_bad_realization_options(disc_json, tmp_path):
    from dobgen.codegen.generate import generate

    with pytest.raises(CodegenError, match="unknown realization 'cascade'"):
        generate(disc_json, "q31", tmp_path / "a", realization="cascade")
    with pytest.raises(CodegenError, match="power of two"):
        generate(disc_json, "q31", tmp_path / "a", do_ramp=12)
    with pytest.raises(CodegenError, match="no realization meets the error budget 0.1"):
        generate(disc_json, "q31", tmp_path / "a", error_budget=0.1)
    assert not (tmp_path / "a").exists()


def test_codegen_figures_use_the_spec_disturbance_model_and_say_so(ois_design, tmp_path):
    """OIS has a low-pass plant-input disturbance: codegen's PES of the loop that runs is the
    design's (same shaping), and the header labels the loop and the disturbance model."""
    from dobgen.codegen.generate import generate
    from dobgen.pipeline.design_json import write_json

    write_json(ois_design, tmp_path / "design.json")
    g = generate(tmp_path / "design.json", "float32", tmp_path / "c", realization="dense")
    f = g.figures
    assert f["disturbance"].startswith("lowpass (order")
    assert f["sampled_float64"]["pes_improvement_pct"] == pytest.approx(
        ois_design.sampled.pes_improvement_pct, rel=1e-6, abs=1e-6
    )
    h = (tmp_path / "c" / f"{g.prefix}.h").read_text()
    assert "continuous-loop" not in h and 'disturbance model "lowpass (order' in h
    assert f"PES variance of the {ois_design.domain} design loop" in h
