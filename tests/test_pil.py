"""PIL on emulated Cortex-M4F (mps2-an386) and Cortex-M0 (microbit)."""
import pytest


@pytest.fixture(scope="session")
def pil_dirs(tmp_path_factory, hdd_discrete):
    from dobgen.codegen import generate
    from dobgen.serialize import write_json
    base = tmp_path_factory.mktemp("pil")
    write_json(hdd_discrete, base / "design.json")
    return {f: generate(base / "design.json", f, base / f) and base / f for f in ("float32", "q31", "q15")}


@pytest.mark.parametrize("fmt", ["float32", "q31", "q15"])
def test_pil_matches_python_model_on_both_cores(pil_dirs, fmt):
    from dobgen.pil import run_pil
    res = run_pil(pil_dirs[fmt], ("m4f", "m0"))
    for r in res:
        assert r.passed and r.mismatches == 0 and r.samples == 12500, r.console
        # exact instruction counts: a 2 + 9 state controller needs hundreds to thousands
        assert 100 < r.instructions_per_step < 100000
        assert r.stack_bytes > 0 and r.text > 0
    m4f, m0 = res
    if fmt == "float32":   # soft float on the M0 costs far more than the M4F's FPU
        assert m0.instructions_per_step > 3 * m4f.instructions_per_step


def test_instruction_counter_counts_between_markers(tmp_path):
    from dobgen.pil import count_instructions
    t = tmp_path / "t.txt"
    t.write_text("\n".join(f"Trace 0: 0x1 [00000000/{pc:08x}/00000000/0] f" for pc in
                           (0x10, 0x100, 0x104, 0x108, 0x10c, 0x200, 0x204)))
    assert count_instructions(t, 0x100, 0x200) == 3
