"""codegen.md names the coefficients another machine may round differently (or says none)."""

from dobgen.codegen.report_md import _determined_section


def _f(und):
    cand = {"structure": "sos", "available": True, "undetermined_coefficients": und}
    other = {"structure": "modal", "available": True, "undetermined_coefficients": ["x"] * 3}
    return {"format": "q31", "realization": "sos", "candidates": [other, cand]}


def test_every_undetermined_coefficient_of_the_chosen_realization_is_counted_and_named():
    und = [f"DO row {i} term 1: moves by 0.3 LSB" for i in range(12)]
    text = "\n".join(_determined_section(_f(und)))
    assert "12 coefficient(s) of the sos realization are not determined" in text
    assert "- DO row 9 term 1" in text and "- DO row 10 term 1" not in text
    assert "and 2 more" in text


def test_a_determined_realization_says_so_and_an_old_codegen_json_adds_nothing():
    assert "Every coefficient of the sos realization is determined to q31" in "\n".join(
        _determined_section(_f([]))
    )
    f = _f([])
    del f["candidates"][1]["undetermined_coefficients"]
    assert _determined_section(f) == []
