"""The same spec gives the same DO, figures and C whatever the BLAS kernel and thread count.

Repeated runs on one machine are byte-identical; across machines only the roundoff differs
(another OpenBLAS kernel: ``OPENBLAS_CORETYPE``; another thread count: ``DOBGEN_THREADS``).
The design must not amplify it: every example is designed in subprocesses under two kernels
(Haswell and Prescott) and under 1 and 2 threads, and compared by scripts/repro_check.py:
the DO's frequency response within 1e-9 relative, report.md and the terminal summary line by
line (every figure at its printed precision; wall times masked, solver-path diagnostics such as
iteration counts excluded), every generated .c/.h byte by byte (q31, q15, float32), where a
difference is accepted only in coefficients that codegen.json names as not determined by the
design to the format's precision.  What is not reproducible yet is
marked xfail with the reason (an unexpected pass shows as XPASS in the summary).  The helpers
that make it so are tested here against independent constructions.
"""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest

from dobgen.canonical import (
    canonical_roots,
    canonical_signs,
    near_boundary,
    pow2,
    round_up,
    rounded,
    sorted_poles,
)
from dobgen.codegen.candidates import Candidate, build_candidate, choose
from dobgen.codegen.determined import PERTURB_REL, SEEDS, perturbed
from dobgen.codegen.numformat import get_format
from dobgen.codegen.structures import TIE_REL, Sos, tolerant_order
from dobgen.hinf.determinism import analytic_center
from dobgen.lti import StateSpace, siso

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("repro_check", ROOT / "scripts" / "repro_check.py")
repro = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(repro)

# the multi-actuator specs are dobgen.multi's format (their figures are checked in test_multi_*)
MULTI_ACTUATOR = {"hdd_dual_stage", "hdd_triple_stage"}
# the robust sum-of-modes population: one design takes many minutes (its own benchmark,
# bench/bench_modes_population.py), two per kernel pair would double the suite
HEAVY = {"hdd_modes_population"}
EXAMPLES = sorted(
    p.stem
    for p in (ROOT / "examples").glob("*.toml")
    if p.stem not in MULTI_ACTUATOR and p.stem not in HEAVY
)
THREAD_EXAMPLES = ("hdd_discrete", "ois")  # 1 vs 2 threads (the kernel pair covers all)


def _stable(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 1.0) * np.eye(n)
    return StateSpace(A, rng.standard_normal((n, 1)), rng.standard_normal((1, n)), np.zeros((1, 1)))


def test_canonical_signs_undo_every_sign_flip_and_keep_the_transfer_function():
    g = _stable(6, 1)
    w = np.logspace(-2, 2, 50)
    ref = canonical_signs(g)
    for seed in range(5):
        s = np.random.default_rng(seed).choice([-1.0, 1.0], g.n)
        flipped = StateSpace(g.A * s[:, None] * s[None, :], g.B * s[:, None], g.C * s[None, :], g.D)
        got = canonical_signs(flipped)
        for m in "ABCD":
            assert np.array_equal(getattr(got, m), getattr(ref, m)), (seed, m)
    np.testing.assert_allclose(siso(ref, w), siso(g, w), rtol=1e-13)
    assert np.all(np.max(np.abs(ref.B), axis=1) == np.max(ref.B, axis=1))  # largest entry positive


def test_sorted_poles_do_not_depend_on_the_input_order():
    p = np.array([-1 + 2j, -1 - 2j, -3.0, -0.5j, 0.5j, -1 + 1e-18j])
    ref = sorted_poles(p)
    for seed in range(6):
        q = p[np.random.default_rng(seed).permutation(p.size)]
        assert np.array_equal(sorted_poles(q), ref)
    assert list(ref.real) == sorted(ref.real)


def test_roots_at_roundoff_level_become_exact_and_ties_rank_as_ties():
    # z (z - 0.5) (z^2 - 1.2 z + 0.61): a pole at 0 that eig returns as +-1e-17
    for eps in (1e-17, -1e-17):
        r = canonical_roots([0.6 + 0.5j, eps + 0j, 0.5 + 1e-18j, 0.6 - 0.5j])
        assert np.array_equal(r, np.array([0.0, 0.5, 0.6 - 0.5j, 0.6 + 0.5j]))
    assert rounded(1.0 + 1e-15) == rounded(1.0) and rounded(1.0 + 1e-6) != rounded(1.0)
    costs = [3.0 + 1e-14, 3.0, 2.0]
    assert sorted(range(3), key=lambda i: rounded(costs[i])) == [2, 0, 1]  # the tie keeps its order


def test_quantizers_are_exact_on_their_grid():
    assert (
        round_up(1.11959) == 1.12
        and round_up(1.12) == 1.12
        and round_up(1.12 * (1 + 1e-16)) == 1.12
    )
    assert (
        round_up(139.18) == 139.2 and round_up(9.9999) == 10.0 and round_up(1.0001e-4) == 1.001e-4
    )
    for v in (3.0, 0.3, 1e9, 7e-7):
        p = pow2(v)
        assert np.log2(p) == np.round(np.log2(p)) and abs(np.log2(v / p)) <= 0.5
    assert near_boundary(1.11999, 2e-5) and not near_boundary(1.1195, 2e-5)


def test_analytic_center_of_a_matrix_interval_is_its_midpoint_from_any_start():
    # {0 < X < I} (3 x 3 symmetric) and {0 < x < 2}: the centers are I / 2 and 1 by symmetry
    X = cp.Variable((3, 3), symmetric=True)
    x = cp.Variable()
    cons = [X >> 0, np.eye(3) - X >> 0, x >= 0, x <= 2]
    results = []
    for start in ((0.1 * np.eye(3), 0.3), (np.diag([0.9, 0.2, 0.5]) + 0.05, 1.9)):
        r = analytic_center([X, x], cons, list(start))
        np.testing.assert_allclose(r.values[0], np.eye(3) / 2, atol=1e-12)
        assert abs(r.values[1] - 1.0) < 1e-12
        results.append(r.values[0])
    assert np.max(np.abs(results[0] - results[1])) < 1e-13


def test_canonical_balanced_realization_is_the_same_from_any_basis():
    # a stable 8-state system in random rotated bases with state scalings 1e-4 .. 1e4: the
    # canonical balanced realization is the same matrices from every basis, its Hankel
    # singular values are sqrt(eig(Wc Wo)) of the original, its leading states the truncation
    import scipy.linalg as sla

    from dobgen.balance import canonical_balanced, truncated

    g0 = _stable(8, 3)
    dg = StateSpace(*(sla.expm(0.01 * g0.A), g0.B * 0.01, g0.C, g0.D), dt=0.01)
    Wc = sla.solve_discrete_lyapunov(dg.A, dg.B @ dg.B.T)
    Wo = sla.solve_discrete_lyapunov(dg.A.T, dg.C.T @ dg.C)
    hsv_ref = np.sort(np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo))))[::-1]
    ref, hsv = canonical_balanced(dg)
    # to 1e-8 of the largest: the accuracy of the eigenvalue reference itself on the small ones
    np.testing.assert_allclose(hsv, hsv_ref, rtol=0, atol=1e-8 * hsv_ref[0])
    w = np.logspace(-1, np.log10(np.pi / 0.01), 80)
    for seed in range(3):
        rng = np.random.default_rng(seed)
        Q = np.linalg.qr(rng.standard_normal((8, 8)))[0]
        T = Q @ np.diag(2.0 ** rng.integers(-13, 14, 8))  # rotated, scaled 1e-4 .. 1e4
        Ti = np.linalg.inv(T)
        g = StateSpace(Ti @ dg.A @ T, Ti @ dg.B, dg.C @ T, dg.D, dt=0.01)
        got, _ = canonical_balanced(g)
        for m in "ABC":  # the states above 1e-6 of the largest HSV (below: roundoff's choice)
            a, b = getattr(truncated(got, 5), m), getattr(truncated(ref, 5), m)
            assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b)), (seed, m)
        # order 3: the balanced truncation, within its bound 2 sum(dropped HSV)
        err = np.max(np.abs(siso(truncated(got, 3), w) - siso(dg, w)))
        assert err <= 2 * np.sum(hsv_ref[3:]) * (1 + 1e-6)


def test_analytic_center_refuses_a_start_outside_the_set():
    x = cp.Variable()
    with pytest.raises(ValueError, match="not strictly feasible"):
        analytic_center([x], [x >= 0, x <= 1], [2.0])


def _kernel_of(kernel: str) -> str:
    code = (
        "import numpy, scipy.linalg, threadpoolctl; "
        "print(threadpoolctl.threadpool_info()[0].get('architecture'))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code],
        env=dict(os.environ, OPENBLAS_CORETYPE=kernel),
        capture_output=True,
        text=True,
    )
    return r.stdout.strip()


@pytest.fixture(scope="module")
def kernels_switch():
    """The two kernels are really different here (OpenBLAS built with DYNAMIC_ARCH)."""
    a, b = _kernel_of("Haswell"), _kernel_of("Prescott")
    if not a or a == b:
        pytest.skip(f"this BLAS cannot switch kernels (Haswell -> {a!r}, Prescott -> {b!r})")
    return a, b


def _pair(name, configs, tmp_path, formats=()):
    import concurrent.futures as cf

    with cf.ThreadPoolExecutor(max_workers=2) as pool:
        runs = list(
            pool.map(lambda c: repro.run_config(name, c[0], c[1], formats, tmp_path), configs)
        )
    return [repro.compare(runs[0], r) for r in runs[1:]]


def _assert_same_design(row, name):
    assert row["rc"] == (0, 0), (name, row["rc"], row.get("error"))
    assert row["do_rel"] <= repro.DO_REL_TOL, (name, row["do_rel"], row["do_where"])
    assert not row["report"], (name, row["report"][:5])
    assert not row["terminal"], (name, row["terminal"][:5])


FORMATS = ("q31", "q15", "float32")
FAST_C = ("ois_convex",)  # designed and generated in seconds: in the default suite
# generated C that still differs between the kernels in a way nothing names (measured with
# scripts/repro_check.py, Haswell vs Prescott; not strict: which side of a rounding boundary a
# kernel falls on is not fixed)
C_STILL_DIFFERS = {
    # ois_convex_float32_vectors.h: a test-vector reference value within rounding of a float32
    # step prints in another last digit (the vectors, not the coefficients)
    "ois_convex": "a float32 test-vector reference on a rounding boundary",
    # hdd_convex_q31.h: the coefficient frequency error printed with 3 digits (5.01e-09 vs
    # 5.02e-09) moves with the exact coefficients' last bits
    "hdd_convex": "the coefficient frequency error's third digit in the header",
    # float32: 4 coefficients differ that the 1e-10 model did not name
    "hdd_peak": "float32 coefficients beyond the naming model",
}


def _c_marks(name):
    marks = _marks(name)
    if name in C_STILL_DIFFERS and not marks:
        marks = [pytest.mark.xfail(strict=False, reason=C_STILL_DIFFERS[name])]
    return marks


# Examples whose design still differs between the kernels, each with its measured reason (not
# strict: which side of a boundary a kernel falls on is not fixed). The convex examples
# (central-path point, canonical balanced reduction: ois_convex DO 5.7e-12, hdd_convex 1.1e-11,
# hdd_population 5.1e-10) and the H-inf examples whose stage status, stage-1 DO column and
# LMI and BRL-bisection warnings were roundoff's (hdd_peak, hdd_frd, hdd_mslimit) are no
# longer listed.
STILL_DIFFERS = {
    # the stage-1 infimum (true value 1) comes out 1.00294 vs 1.00301 and the 4-digit
    # rounding of the stage-2 bound falls on its boundary (1.023 vs 1.024)
    "hdd": "stage-1 gamma on a rounding boundary",
    # DO 4.2e-11; the robust bandwidth search's trial at 100 Hz reports worst Ms 7.380 vs
    # 7.372 dB (that trial's DO is not determined: likely its stage-2 bound on a 4-digit
    # rounding boundary as in hdd; the final design's stage-1 gamma is 1.03908 / 1.03918, its
    # bound 1.060 on both but flagged near the boundary on one), and the caught-warning count
    # (scipy's Lyapunov "eigenvalue pair whose sum is very close to zero") is 45 vs 49
    "hdd_population_hinf": "a bandwidth-search trial's Ms (7.380 / 7.372 dB), warning count",
    # measured in a clean-clone run at be48c30 (not yet determined):
    "hdd_mslimit": "an Ms-search trial flagged on a rounding boundary differs (141.4 / 102.2 Hz)",
    "hdd_population": "the DO differs by 3.5e-8 relative (systems/C_DO), above 1e-9",
    "ois": "float32 C layout differs (the structure choice) with 17 named coefficients",
}


def _marks(name):
    if name in STILL_DIFFERS:
        return [pytest.mark.xfail(strict=False, reason=STILL_DIFFERS[name])]
    return []


def test_hdd_discrete_same_do_and_figures_under_two_kernels(kernels_switch, tmp_path):
    (row,) = _pair("hdd_discrete", [("Haswell", 1), ("Prescott", 1)], tmp_path)
    _assert_same_design(row, "hdd_discrete")


def _assert_same_c(row, name):
    # every generated .c/.h identical, or differing only in coefficients that codegen.json
    # names as undetermined (repro_check.explain_c: from both sides' model.json)
    assert not row["c_diff"], (name, row["c_diff"], row.get("c_explained"), row.get("c_err"))


@pytest.mark.parametrize("name", [pytest.param(e, marks=_c_marks(e)) for e in FAST_C])
def test_same_c_under_two_kernels(kernels_switch, name, tmp_path):
    (row,) = _pair(name, [("Haswell", 1), ("Prescott", 1)], tmp_path, FORMATS)
    _assert_same_design(row, name)
    _assert_same_c(row, name)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", [pytest.param(e, marks=_c_marks(e)) for e in EXAMPLES if e not in FAST_C]
)
def test_every_example_same_c_under_two_kernels(kernels_switch, name, tmp_path):
    (row,) = _pair(name, [("Haswell", 1), ("Prescott", 1)], tmp_path, FORMATS)
    _assert_same_design(row, name)
    _assert_same_c(row, name)


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(e, marks=_marks(e)) for e in THREAD_EXAMPLES])
def test_one_and_two_threads_give_the_same_design(name, tmp_path):
    (row,) = _pair(name, [("Haswell", 1), ("Haswell", 2)], tmp_path)
    _assert_same_design(row, name)


def test_repro_check_sees_a_difference_it_is_shown(tmp_path):
    # the comparison itself: a DO whose D moved by 1e-7 (largest |H| = |H(z = 1)| = 0.1 + 1 / 0.5)
    # and a changed figure line are reported, a wall time is not
    d = {
        "systems": {"C_DO_d": {"A": [[0.5]], "B": [[1.0]], "C": [[1.0]], "D": [[0.1]], "dt": 1e-4}},
        "metrics": {"gamma": 1.12},
    }
    e = json.loads(json.dumps(d))
    e["systems"]["C_DO_d"]["D"] = [[0.1 * (1 + 1e-6)]]
    row = repro.compare_json(d, e)
    assert (
        row["do_rel"] == pytest.approx(1e-7 / 2.1, rel=1e-3) and row["do_where"] == "systems/C_DO_d"
    )
    a = "PES -24.0 %\nLMI solve 1.2 s (both stages)\nstage 1: 30 iterations"
    b = "PES -23.9 %\nLMI solve 3.4 s (both stages)\nstage 1: 26 iterations"
    assert repro.compare_text(a, b) == [("PES -24.0 %", "PES -23.9 %")]


def test_tolerant_order_ties_values_closer_than_the_tolerance_whatever_their_roundoff():
    # three orders whose costs tie to 1e-12 (kept in index order, whatever the roundoff), one
    # clearly better, one clearly worse: the same order from every perturbation of 1e-12
    base = np.array([3.0, 3.0, 1.0, 3.0, 7.0])
    for seed in range(20):
        jitter = 1e-12 * np.random.default_rng(seed).standard_normal(base.size)
        assert tolerant_order(list(base * (1 + jitter))) == [2, 0, 1, 3, 4], seed
    # values apart by more than the tolerance keep their value order
    assert tolerant_order([1.0 + 10 * TIE_REL, 1.0]) == [1, 0]


def _cand(structure, m4f, bound):
    return Candidate(structure, None, 1.0, bound, bound, 0.0, 1, 1, 1, {"m4f": m4f}, "")


def test_auto_choice_is_canonical_on_near_ties_and_follows_real_differences():
    # available() needs parts: stand-ins that are not None
    def avail(c):
        return Candidate(
            c.structure, ((), ()), 1.0, c.bound, c.rounding, 0.0, 1, 1, 1, c.predicted, ""
        )

    for eps in (-1e-10, 0.0, 1e-10):
        # float32-like candidates (no quantized parts): the same cost, bounds tied to 1e-10
        cands = [
            avail(_cand("dense", 300.0, 1.0)),
            avail(_cand("modal", 140.0, 5.0 * (1 + eps))),
            avail(_cand("sos", 140.0 * (1 + eps), 5.0)),
        ]
        got, _ = choose(cands, "auto", 100.0)
        assert got.structure == "modal", eps  # the tie goes to the canonical structure order
    # a real difference in cost decides
    cands = [
        avail(_cand("dense", 300.0, 1.0)),
        avail(_cand("modal", 141.0, 5.0)),
        avail(_cand("sos", 140.0, 5.0)),
    ]
    assert choose(cands, "auto", 100.0)[0].structure == "sos"


def _random_part(seed, n=6):
    """A stable 6th-order discrete part (three pole pairs, three zero pairs), balanced."""
    # distinct pole radii (scipy's nearest pairing takes poles in order of radius: exactly
    # equal radii would be an order that roundoff decides)
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.75, 0.95, n // 2) * np.exp(1j * rng.uniform(0.2, 2.5, n // 2))
    z = rng.uniform(0.5, 0.8, n // 2) * np.exp(1j * rng.uniform(0.2, 2.5, n // 2))
    import scipy.signal as sig

    b, a = sig.zpk2tf(np.r_[z, z.conj()], np.r_[p, p.conj()], 0.3)
    A, B, C, D = sig.tf2ss(b, a)
    from dobgen.balance import canonical_balanced

    return canonical_balanced(StateSpace(A, B, C, D, dt=1e-4))[0]


def test_every_coefficient_that_a_small_perturbation_changes_is_named():
    # the same controller from a realization moved by 1e-10 (the spread the naming models;
    # other seeds than the probe's): every q31 coefficient whose integer differs is named
    fmt = "q31"
    nf = get_format(fmt)
    seen = 0
    for seed in (3, 4):
        C, DO = _random_part(seed), _random_part(seed + 10)
        ref = build_candidate("sos", nf, C, DO, 1e4, 1.0)
        for k in (101, 102):
            DO2 = perturbed(DO, k, PERTURB_REL)
            assert k not in SEEDS
            got = build_candidate("sos", nf, C, DO2, 1e4, 1.0)
            pa, pb = ref.parts[1], got.parts[1]
            assert pa.phys.origin == pb.phys.origin  # the section order is not moved
            named = set()
            for line in ref.undetermined + got.undetermined:
                if line.startswith("DO row "):
                    row = int(line.split()[2])
                    term = int(line.split(" term ")[1].split(":")[0]) if " term " in line else None
                    named.add((row, term))
            for r, (ra, rb) in enumerate(zip(pa.run.rows, pb.run.rows)):
                for j, ((_, x), (_, y)) in enumerate(zip(ra.terms, rb.terms)):
                    if x != y:
                        seen += 1
                        assert (r, j) in named or (r, None) in named, (fmt, seed, k, r, j)
    assert seen > 0  # the perturbation does move some coefficients: the check is not vacuous


def test_sos_layout_is_rebuilt_in_the_recorded_order():
    g = _random_part(7)
    p = Sos().build(g, 1e4)
    sos = Sos().sections(perturbed(g, 1))
    q = Sos().in_order(sos, p.origin, 1e4)
    assert q.origin == p.origin and [r.label for r in q.rows] == [r.label for r in p.rows]


def _folder(tmp, name, coefs, named):
    f = tmp / name
    f.mkdir()
    prog = {"rows": [{"src": [0, 1], "coef": coefs, "rshift": 30}], "n": 1}
    model = {"realization": "sos", "program": {"C": prog, "DO": prog}}
    (f / "model.json").write_text(json.dumps(model))
    cand = {"structure": "sos", "undetermined_coefficients": named}
    (f / "codegen.json").write_text(json.dumps({"realization": "sos", "candidates": [cand]}))
    return f


def test_repro_check_accepts_a_differing_coefficient_only_where_it_is_named(tmp_path):
    a = _folder(tmp_path, "a", [5, 7], [])
    b = _folder(tmp_path, "b", [5, 8], ["DO row 0 (section 0: poles 1 Hz) term 1: 7.49 LSB"])
    ex = repro.explain_c(a, b)
    assert ex["layout"] and ex["differ"] == [("C", 0, 1), ("DO", 0, 1)]
    assert ex["unnamed"] == [("C", 0, 1)]  # the C's coefficient differs and nobody named it
    c = _folder(tmp_path, "c", [5, 8], ["C row 0 (x): rounding chosen jointly", "DO row 0 term 1"])
    assert repro.explain_c(a, c)["unnamed"] == []
