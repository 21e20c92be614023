"""`dobgen prove`: Frama-C EVA on generated controllers, and seeded bugs that must fail it."""

import re
import shutil

import pytest

from dobgen.errors import VerificationError

pytestmark = pytest.mark.skipif(
    shutil.which("frama-c") is None, reason="frama-c not installed (scripts/setup.sh installs it)"
)


@pytest.fixture(scope="module")
def design_json(tmp_path_factory, hdd_discrete):
    from dobgen.pipeline.design_json import write_json

    p = tmp_path_factory.mktemp("design") / "design.json"
    write_json(hdd_discrete, p)
    return p


def _gen(design_json, base, fmt, real):
    from dobgen.codegen.generate import generate

    out = base / f"{fmt}-{real}"
    generate(design_json, fmt, out, realization=real)
    return out


@pytest.fixture(scope="module")
def sos(tmp_path_factory, design_json):
    base = tmp_path_factory.mktemp("prove")
    return {f: _gen(design_json, base, f, "sos") for f in ("q31", "q15", "float32")}


def _check_proven(d):
    from dobgen.verify.prove import prove, render

    r = prove(d)
    text = render(r)
    assert r.alarms == [], text
    assert r.total > 20 and r.proven == r.total, text
    assert r.passed and "PROVEN" in text and "Assumptions:" in text
    # the step's contract is among the proven properties (not only helper preconditions)
    assert any(
        p.function.endswith("_step") and p.kind == "postcondition" and p.status == "Valid"
        for p in r.counted
    )
    return r


@pytest.mark.parametrize("fmt", ["q31", "q15", "float32"])
def test_sos_controllers_are_proven(sos, fmt):
    _check_proven(sos[fmt])


# hdd_discrete's DO (the analytic-centre design): in q31 dense and modal a DO node's exact
# bound reaches full scale (1.000000000), so the saturation certificate does not hold there
AT_FULL_SCALE = pytest.mark.xfail(
    strict=False, reason="q31 node bound at full scale: saturation not certified"
)


@pytest.mark.slow
@pytest.mark.parametrize("real", ["dense", "modal"])
@pytest.mark.parametrize("fmt", [pytest.param("q31", marks=AT_FULL_SCALE), "q15", "float32"])
def test_every_realization_is_proven(design_json, tmp_path, fmt, real):
    _check_proven(_gen(design_json, tmp_path, fmt, real))


def _table(text, key):
    m = re.search(
        r"(static const \w+ \w+_" + key + r"_k\[\d+\] DOB_ALIGNED\(8\) = \{)(.*?)(\};)", text, re.S
    )
    nums = [
        int(v)
        for v in re.findall(r"(?<![\w/])-?\d+(?![\w.])", re.sub(r"/\*.*?\*/", "", m.group(2)))
    ]
    return m, nums


def _rows(text, key):
    """(coefficient lists per row) of one table, from the row comments' layout."""
    m, _ = _table(text, key)
    rows = []
    for line in m.group(2).splitlines():
        s = line.strip()
        if s and not s.startswith("/*"):
            rows.append([int(v) for v in s.rstrip(",").split(",")])
    return m, rows


def _seed_overflow(d, vmax):
    """Set every coefficient of the DO's first row to +-vmax (signs kept): then
    sum |k| * max|x| exceeds the accumulator and the proof must report an overflow alarm.
    (A merely doubled coefficient stays free of run-time errors here: the rows keep a margin
    and the rounding saturates; this proof does not claim to catch it.)"""
    c = next(p for p in d.glob("hdd_discrete_*.c") if not p.name.startswith("test_"))
    text = c.read_text()
    m, rows = _rows(text, "d")
    row = [vmax if v >= 0 else -vmax for v in rows[0]]
    lines = m.group(2).splitlines()
    n = next(i for i, ln in enumerate(lines) if ln.strip() and not ln.strip().startswith("/*"))
    lines[n] = "    " + ", ".join(str(v) for v in row) + ","
    c.write_text(text[: m.start(2)] + "\n".join(lines) + text[m.end(2) :])
    return len(row)


@pytest.mark.parametrize(
    "fmt,limit,vmax", [("q15", 2**31 - 1, 2**15 - 1), ("q31", 2**63 - 1, 2**31 - 1)]
)
def test_seeded_coefficient_row_that_can_overflow_fails(sos, tmp_path, fmt, limit, vmax):
    from dobgen.verify.prove import prove

    d = tmp_path / fmt
    shutil.copytree(sos[fmt], d)
    terms = _seed_overflow(d, vmax)
    assert terms * vmax * (vmax + 1) > limit  # the seeded row can overflow (independent check)
    r = prove(d)
    assert not r.passed and any("overflow" in a for a in r.alarms), r.alarms


def _ctrl_c(d):
    return next(p for p in d.glob("hdd_discrete_*.c") if not p.name.startswith("test_"))


@pytest.mark.parametrize("fmt", ["q31", "q15"])
def test_seeded_doubled_coefficient_fails(sos, tmp_path, fmt):
    """One DO coefficient doubled: no run-time error appears (the rounding saturates), but the
    exact bound certificate must fail (a node can now reach the saturation limit)."""
    from dobgen.verify.prove import prove

    d = tmp_path / fmt
    shutil.copytree(sos[fmt], d)
    c = _ctrl_c(d)
    text = c.read_text()
    m, rows = _rows(text, "d")
    lim = 2 ** (30 if fmt == "q31" else 14)
    i, j = max(
        ((i, j) for i, r in enumerate(rows) for j, v in enumerate(r) if abs(v) < lim),
        key=lambda ij: abs(rows[ij[0]][ij[1]]),
    )
    rows[i][j] *= 2
    lines = m.group(2).splitlines()
    data = [n for n, ln in enumerate(lines) if ln.strip() and not ln.strip().startswith("/*")]
    lines[data[i]] = "    " + ", ".join(str(v) for v in rows[i]) + ","
    c.write_text(text[: m.start(2)] + "\n".join(lines) + text[m.end(2) :])
    r = prove(d)
    assert r.alarms == [] and not r.saturation.certified and not r.passed


@pytest.mark.parametrize("fmt", ["q31", "q15"])
def test_seeded_shift_off_by_one_fails(sos, tmp_path, fmt):
    """The first DO row's rounding shift one too small (its result doubled): the certificate
    fails."""
    from dobgen.verify.prove import prove

    d = tmp_path / fmt
    shutil.copytree(sos[fmt], d)
    c = _ctrl_c(d)
    text = c.read_text()
    a = text.index("/* disturbance observer */", text.index("_step("))
    m = re.compile(r"(t0 = dob_rnd_sat\w*\(acc, )(\d+)u\)").search(text, a)
    text = text[: m.start()] + f"{m.group(1)}{int(m.group(2)) - 1}u)" + text[m.end() :]
    c.write_text(text)
    r = prove(d)
    assert not r.saturation.certified and not r.passed


def test_seeded_shift_out_of_range_fails(sos, tmp_path):
    """A rounding shift beyond the helper's domain violates its precondition."""
    from dobgen.verify.prove import prove

    d = tmp_path / "s"
    shutil.copytree(sos["q15"], d)
    c = d / "hdd_discrete_q15.c"
    text = c.read_text()
    m = re.search(r"dob_rnd_sat_q15\(acc, (\d+)u\)", text)
    text = text.replace(m.group(0), "dob_rnd_sat_q15(acc, 31u)", 1)
    c.write_text(text)
    r = prove(d)
    assert not r.passed


def test_not_a_generated_directory_is_refused(tmp_path):
    from dobgen.verify.prove import prove

    with pytest.raises(VerificationError, match="not a `dobgen codegen` output"):
        prove(tmp_path)
