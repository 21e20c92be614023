"""PIL on emulated Cortex-M4F (mps2-an386) and Cortex-M0 (microbit)."""

import pytest


@pytest.fixture(scope="session")
def pil_dirs(tmp_path_factory, hdd_discrete):
    """The discrete HDD controller in every format (auto realization) and q31 in each realization."""
    from dobgen.codegen.generate import generate
    from dobgen.pipeline.design_json import write_json

    base = tmp_path_factory.mktemp("pil")
    write_json(hdd_discrete, base / "design.json")
    out = {}
    for fmt, real in (
        ("float32", "auto"),
        ("q31", "auto"),
        ("q15", "auto"),
        ("q31", "dense"),
        ("q31", "modal"),
    ):
        d = base / f"{fmt}_{real}"
        out[(fmt, real)] = (generate(base / "design.json", fmt, d, realization=real), d)
    return out


@pytest.mark.parametrize("fmt", ["float32", "q31", "q15"])
def test_pil_matches_python_model_on_both_cores(pil_dirs, fmt):
    from dobgen.verify.pil import run_pil

    g, d = pil_dirs[(fmt, "auto")]
    res = run_pil(d, ("m4f", "m0"))
    for r in res:
        assert r.passed and r.mismatches == 0 and r.samples == 12500, r.console
        assert r.stack_bytes >= 0 and r.text > 0
    m4f, m0 = res
    if fmt == "float32":  # soft float on the M0 costs far more than the M4F's FPU
        assert m0.instructions_per_step > 3 * m4f.instructions_per_step
    # the instruction model codegen ranks the candidates with, against the exact count
    pred = next(c for c in g.figures["candidates"] if c["structure"] == g.figures["realization"])
    for r in res:
        assert abs(pred["predicted_instructions"][r.target] / r.instructions_per_step - 1) < 0.15, (
            r.target,
            pred["predicted_instructions"],
            r.instructions_per_step,
        )


@pytest.mark.parametrize("real", ["dense", "modal"])
def test_pil_covers_each_realization(pil_dirs, real):
    """Bit-exact on the M4F for the other structures too; the cost order the model predicts holds."""
    from dobgen.verify.pil import run_pil

    g, d = pil_dirs[("q31", real)]
    (r,) = run_pil(d, ("m4f",))
    assert r.passed and r.mismatches == 0, r.console
    pred = next(c for c in g.figures["candidates"] if c["structure"] == real)[
        "predicted_instructions"
    ]["m4f"]
    assert abs(pred / r.instructions_per_step - 1) < 0.15, (pred, r.instructions_per_step)
    cands = {c["structure"]: c for c in pil_dirs[("q31", "auto")][0].figures["candidates"]}
    assert (
        cands["dense"]["predicted_instructions"]["m4f"]
        > cands["modal"]["predicted_instructions"]["m4f"]
        > cands["sos"]["predicted_instructions"]["m4f"]
    )


def test_instruction_counter_counts_between_markers(tmp_path):
    from dobgen.verify.pil import count_instructions

    t = tmp_path / "t.txt"
    t.write_text(
        "\n".join(
            f"Trace 0: 0x1 [00000000/{pc:08x}/00000000/0] f"
            for pc in (0x10, 0x100, 0x104, 0x108, 0x10C, 0x200, 0x204)
        )
    )
    assert count_instructions(t, 0x100, 0x200) == 3


def test_pil_report_says_when_a_step_does_not_fit_the_sample_period():
    from dobgen.verify.pil import PilResult, render

    slow = PilResult("m0", "Cortex-M0", True, 12500, 0, 20000.0, 1, 0, 0, 8, "")
    fast = PilResult("m4f", "Cortex-M4F", True, 12500, 0, 180.0, 1, 0, 0, 8, "")
    text = render("x", [fast, slow], 10680.0, 100e6)
    assert "| 213.60 % | **no** |" in text and "| 1.92 % | yes |" in text
    assert "Does not fit:** one step takes longer than the sample period on Cortex-M0" in text
    assert "Does not fit" not in render("x", [fast], 10680.0, 100e6)
