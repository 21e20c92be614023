"""`dobgen prove`: Frama-C EVA on generated controllers, and seeded bugs that must fail it."""

import re
import shutil

import pytest

from dobgen.errors import VerificationError

pytestmark = pytest.mark.skipif(
    shutil.which("frama-c") is None, reason="frama-c not installed (scripts/setup.sh installs it)"
)


EXAMPLES = ("hdd_discrete", "hdd_convex", "ois")
FORMATS = ("q31", "q15", "float32")
REALIZATIONS = ("sos", "modal", "dense")


@pytest.fixture(scope="module")
def generated(request, tmp_path_factory):
    """One design per example (the session's design fixtures), its design.json written once,
    and each format x realization generated at most once for the whole module."""
    from dobgen.codegen.generate import generate
    from dobgen.pipeline.design_json import write_json

    base = tmp_path_factory.mktemp("prove")
    designs, dirs = {}, {}
    fixture = {"hdd_discrete": "hdd_discrete", "hdd_convex": "hdd_convex", "ois": "ois_design"}

    def get(example, fmt, real):
        if example not in designs:
            p = base / example / "design.json"
            p.parent.mkdir()
            write_json(request.getfixturevalue(fixture[example]), p)
            designs[example] = p
        key = (example, fmt, real)
        if key not in dirs:
            out = base / example / f"{fmt}-{real}"
            generate(designs[example], fmt, out, realization=real)
            dirs[key] = out
        return dirs[key]

    return get


@pytest.fixture(scope="module")
def sos(generated):
    return {f: generated("hdd_discrete", f, "sos") for f in FORMATS}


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
    if r.fmt != "float32":
        b = r.saturation
        assert b.certified and b.worst_bound < 1 and b.horizon >= 64, text
    return r


@pytest.mark.parametrize("fmt", FORMATS)
def test_sos_controllers_are_proven(sos, fmt):
    _check_proven(sos[fmt])


CASES = [
    (ex, f, r)
    for ex in EXAMPLES
    for f in FORMATS
    for r in REALIZATIONS
    if (ex, r) != ("hdd_discrete", "sos")
]


@pytest.mark.slow
@pytest.mark.parametrize("example,fmt,real", CASES)
def test_every_format_and_realization_is_proven(generated, example, fmt, real):
    """ois: DO poles at |z| 0.9977, partial sums of more than 8192 steps and the contraction
    tail; hdd_discrete q31 dense/modal: nodes scaled with the margin below full scale."""
    _check_proven(generated(example, fmt, real))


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


def _one_part(rows, n, nxt, out):
    return {"n": n, "next": nxt, "out": out, "rows": rows}


def _float_l1(A, b, c, steps):
    """Independent float64 sum of |c A^m b| over many steps (the tail beyond is negligible)."""
    import numpy as np

    x, s = np.array(b, float), 0.0
    for _ in range(steps):
        s += abs(float(np.dot(c, x)))
        x = A @ x
    return s


def test_bound_of_one_slow_real_pole_is_the_geometric_sum():
    """t = a x + b y, x+ = t with a = 1 - 2^-9 (slower than the ois DO's pole): the l1 norm from
    y is |b| / (1 - a) in closed form, from the rounding error 1 / (1 - a)."""
    from fractions import Fraction

    from dobgen.verify.bounds import _part_bounds

    sh = 20
    a, b = (1 << sh) - (1 << (sh - 9)), 3 << (sh - 4)  # a = 1 - 2^-9, b = 3/16
    part = _one_part([([0, 1], [a, b], sh)], 1, [2], 2)
    bounds, N = _part_bounds(part, 15)
    av, bv = Fraction(a, 1 << sh), Fraction(b, 1 << sh)
    exact = float(bv / (1 - av)) * 2**15 + 0.5 * float(1 / (1 - av))  # in LSB, |y| <= 2^15
    assert N > 8192  # more steps than the earlier fixed horizon allowed
    assert exact <= bounds[0] <= exact * (1 + 1e-9)


def test_bound_of_a_lightly_damped_pair_matches_a_float_sum():
    """A second-order section with poles at |z| = 0.998 (a resonance): the certified l1 bound
    from y agrees with a long float64 sum to 1e-9 and is never below it."""
    import numpy as np

    from dobgen.verify.bounds import _part_bounds

    sh = 28
    r, th = 0.998, 0.3
    a1, a2 = round(2 * r * np.cos(th) * 2**sh), round(-(r**2) * 2**sh)
    b0 = 1 << (sh - 6)
    # t0 = a1 x0 + a2 x1 + b0 y ; x0+ = t0, x1+ = x0
    part = _one_part([([0, 1, 2], [a1, a2, b0], sh)], 2, [3, 0], 3)
    bounds, _ = _part_bounds(part, 31)
    A = np.array([[a1, a2], [2**sh, 0]]) / 2**sh
    s_y = _float_l1(A, [b0 / 2**sh, 0.0], [a1 / 2**sh, a2 / 2**sh], 200_000) + b0 / 2**sh
    s_e = _float_l1(A, [1.0, 0.0], [a1 / 2**sh, a2 / 2**sh], 200_000) + 1.0
    ref = s_y * 2**31 + 0.5 * s_e
    assert ref * (1 - 1e-12) <= bounds[0] <= ref * (1 + 1e-9)


def test_marginal_pole_has_no_certificate():
    from dobgen.verify.bounds import _part_bounds

    sh = 20
    part = _one_part([([0, 1], [1 << sh, 1 << (sh - 4)], sh)], 1, [2], 2)  # an integrator
    assert _part_bounds(part, 31) == ([], 0)
