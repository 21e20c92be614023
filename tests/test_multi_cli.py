"""Multi-actuator specs through the design and verify command bodies (cli/multi.py): the
design.json (schema, checks), report.md, the terminal lines, determinism, the figures
against the benchmark-structure time simulation, and bad input before any long work.

The designs use two of the benchmark's nine cases and a small basis (a few tens of seconds).
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dobgen.cli.multi import design_multi_cmd, is_multi_spec, is_multi_target, verify_multi_cmd
from dobgen.multi import benchmark as bm
from dobgen.multi.design_file import check, do_system, read
from dobgen.multi.simulate import simulate
from dobgen.multi.spec import load

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
SMALL_DESIGN = "[design]\nn_fir = 4\nn_log = 400\nfixed_point = 1\nmax_cuts = 3\nrefine = 1\n"
KEEP = ("case2_", "case9_")


def small_spec(folder: Path, keep=KEEP, extra: str = "", edit=None) -> Path:
    """The shipped dual-stage example with its data, cut to ``keep`` cases and a small basis."""
    folder.mkdir(parents=True, exist_ok=True)
    for f in EX.glob("ieej2022_*"):
        shutil.copy(f, folder / f.name)
    lines = (EX / "hdd_dual_stage.toml").read_text().splitlines(keepends=True)
    text = "".join(
        ln
        for ln in lines
        if not ln.strip().startswith('{ name = "case') or any(k in ln for k in keep)
    )
    text = text[: text.index("[design]")] + SMALL_DESIGN + extra
    if edit is not None:
        text = edit(text)
    spec = folder / "small.toml"
    spec.write_text(text)
    return spec


def invoke(cmd, args):
    return CliRunner().invoke(cmd, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    """One design with --strict and an unreachable target (exit 10), and the same spec
    designed again without --strict into another folder (determinism)."""
    d = tmp_path_factory.mktemp("multi_cli")
    spec = small_spec(d / "spec", extra="\n[targets]\nworst_ratio = 0.01\n")
    r1 = invoke(design_multi_cmd, [spec, "--out", d / "a", "--strict"])
    r2 = invoke(design_multi_cmd, [spec, "--out", d / "b"])
    return spec, d, r1, r2


def test_multi_spec_detection():
    assert is_multi_spec(EX / "hdd_dual_stage.toml")
    assert is_multi_spec(EX / "hdd_triple_stage.toml")
    assert not is_multi_spec(EX / "hdd.toml")
    assert not is_multi_target(EX / "hdd_convex.toml")
    assert not is_multi_spec(EX / "ieej2022_example_controllers.json")


@pytest.mark.slow
def test_design_writes_a_checked_design_json_report_and_terminal_lines(designed):
    spec, d, r1, r2 = designed
    assert r1.exit_code == 10, r1.output
    assert r2.exit_code == 0, r2.output
    doc = read(d / "a" / "design.json")
    assert check(json.loads((d / "b" / "design.json").read_text()))
    names = doc["cases"]
    assert names == ["case2_RT_g1", "case9_HT_g0.95"]
    # the verdicts say what the figures in the same file say
    verdict = {c["name"]: c["verdict"] for c in doc["checks"]}
    ms_ok = all(
        b["ms_db"] <= a["ms_db"] + 1.0 + 1e-6 for a, b in zip(doc["without_do"], doc["with_do"])
    )
    assert verdict["ms_limit"] == ("yes" if ms_ok else "no")
    pk = max(r["act_peak_bound_nm"]["pzt"] for r in doc["with_do"])
    assert verdict["stroke_pzt"] == ("yes" if pk <= 50.0 else "no")
    assert verdict["stable"] == "yes" and all(r["stable"] for r in doc["with_do"])
    # the unreachable target is reported missed, and --strict exits on it
    (t,) = doc["targets"]
    assert t["name"] == "worst_ratio" and t["met"] is False and t["value"] > 0.01
    assert "dobgen: targets missed: worst_ratio" in r1.output
    assert "--strict: not met:" in r1.output and "worst_ratio" in r1.output
    assert "dobgen: exact checks:" in r2.output
    # the report: one row per case with both figures, the worst case, every check
    rep = (d / "a" / "report.md").read_text()
    for row, n in zip(doc["with_do"], names):
        assert f"| {n} | " in rep and f"→ {row['three_sigma_pct']:.3f}" in rep
    assert f"{doc['worst']['with_do']['three_sigma_pct']:.3f} % Tp with the DO" in rep
    assert all(f"| {c['name']} | {c['verdict']} |" in rep for c in doc["checks"])


@pytest.mark.slow
def test_design_output_is_deterministic(designed):
    _, d, _, _ = designed
    for f in ("design.json", "report.md"):
        assert (d / "a" / f).read_bytes() == (d / "b" / f).read_bytes()


@pytest.mark.slow
def test_design_json_figures_agree_with_the_time_simulation(designed):
    """The DO read back from design.json, in the benchmark-structure simulation (an
    independent route: continuous plant at ts/20, uniform noise, RRO per sector, 1 s): its
    3 sigma within 5 % of the exact figure in the file (a 1 s run scatters by about 2 %)."""
    spec, d, _, _ = designed
    doc = read(d / "a" / "design.json")
    p = load(spec)
    r = simulate(p, p.cases[1], do=do_system(doc))
    ref = doc["with_do"][1]["three_sigma_pct"]
    assert abs(r.three_sigma_pct - ref) <= 0.05 * ref
    assert r.max_abs["pzt"] * 1e9 <= doc["with_do"][1]["act_peak_bound_nm"]["pzt"]


@pytest.mark.slow
def test_design_json_checks_refuse_damaged_files(designed):
    from dobgen.errors import SpecError

    _, d, _, _ = designed
    good = json.loads((d / "a" / "design.json").read_text())
    bad = [
        dict(good, format_version=99),
        dict(good, do=dict(good["do"], D=[[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])),
        dict(good, do=dict(good["do"], A=good["do"]["A"][:-1])),
        dict(good, do=dict(good["do"], dt=good["ts"] * 2)),
        dict(good, with_do=good["with_do"][:1]),
        dict(good, cases="x"),
    ]
    for b in bad:
        with pytest.raises(SpecError):
            check(b)


@pytest.mark.slow
def test_verify_design_json_exact_and_simulated(designed):
    spec, d, _, _ = designed
    r = invoke(
        verify_multi_cmd,
        ["--json", d / "a" / "design.json", "--spec", spec, "--limit", "1", "--out", d / "v"],
    )
    assert r.exit_code == 0, r.output
    s = json.loads((d / "v" / "verify.json").read_text())
    (c,) = s["cases"]
    doc = read(d / "a" / "design.json")
    # the exact figures are recomputed from the spec and the DO: those of the design
    assert abs(c["with_do"]["three_sigma_pct"] - doc["with_do"][0]["three_sigma_pct"]) < 1e-6
    assert abs(c["without_do"]["three_sigma_pct"] - doc["without_do"][0]["three_sigma_pct"]) < 1e-6
    for k in ("without_do", "with_do"):
        ex, sim = c[k]["three_sigma_pct"], c[f"sim_{k}"]["three_sigma_pct"]
        assert abs(sim - ex) <= 0.05 * ex
    assert s["seed_sets"] == [list(range(1, 15))]
    assert "stable with the DO on 1/1 cases" in r.output


@pytest.mark.slow
def test_verify_refuses_a_spec_that_is_not_the_one_designed_from(designed, tmp_path):
    spec, d, _, _ = designed
    other = small_spec(tmp_path, keep=("case2_",))
    r = invoke(verify_multi_cmd, [d / "a" / "design.json", "--spec", other, "--no-sim"])
    assert r.exit_code == 2 and "is not the spec" in r.output
    r = invoke(verify_multi_cmd, [d / "a" / "design.json", "--no-sim"])
    assert r.exit_code == 2 and "--spec" in r.output


# -- bad input: each a clear error before any long work ------------------------------------


def _swap(old, new):
    return lambda text: text.replace(old, new, 1)


@pytest.mark.parametrize(
    "edit, code, words",
    [
        (
            _swap("[controllers.pzt]", "[controllers.ma]\nD = [[0.0]]\n\n[controllers.pzt]"),
            8,
            ["controllers", "do not match the plant's"],
        ),
        (
            _swap(
                '[multirate.filters.pzt]\nfile = "ieej2022_example_controllers.json"\n'
                'key = "Fm_pzt"',
                "[multirate.filters.pzt]\nD = [[1.0]]\ndt = 1.984126984126984e-05",
            ),  # fmt: skip
            8,
            ["multirate.filters.pzt", "sample time", "does not match"],
        ),
        (
            _swap('key = "Cd_vcm"', 'key = "Fm_vcm"'),
            8,
            ["controllers.vcm", "sample time"],
        ),
        (
            _swap("pzt = [1.0, 1.0, 1.0] }", "pzt = [1.0, 1.0, 1.0], ma = [1, 1, 1] }"),
            8,
            ["unknown actuator", "ma"],
        ),
        (_swap("n_fir = 4", "n_fir = 0"), 8, ["design.n_fir", "integer >= 1"]),
        (_swap("[design]", "[targets]\nratio = 1\n\n[design]"), 8, ["targets", "ratio"]),
    ],
)
def test_bad_multi_specs_are_spec_errors(tmp_path, edit, code, words):
    spec = small_spec(tmp_path, keep=("case2_",), edit=edit)
    r = invoke(design_multi_cmd, [spec, "--out", tmp_path / "out"])
    assert r.exit_code == code, r.output
    assert all(w in r.output for w in words), r.output
    assert not (tmp_path / "out" / "design.json").exists()


def test_a_controller_that_does_not_stabilize_a_case_is_named(tmp_path):
    """The VCM controller with its sign flipped: a design error naming the case, from the
    loop without the DO (before the DO problem is built)."""
    c = json.loads((EX / "ieej2022_example_controllers.json").read_text())
    c["Cd_vcm"]["C"] = (-np.asarray(c["Cd_vcm"]["C"])).tolist()
    c["Cd_vcm"]["D"] = (-np.asarray(c["Cd_vcm"]["D"])).tolist()
    spec = small_spec(tmp_path, keep=("case2_",))
    (tmp_path / "ieej2022_example_controllers.json").write_text(json.dumps(c))
    r = invoke(design_multi_cmd, [spec])
    assert r.exit_code == 3, r.output
    assert "do not stabilize case case2_RT_g1" in r.output


def test_the_benchmark_module_and_the_example_are_the_same_problem():
    p, q = bm.hdd_dual_stage(), load(EX / "hdd_dual_stage.toml")
    assert [c.factors for c in p.cases] == [c.factors for c in q.cases]
    assert np.array_equal(p.rro, q.rro) and p.names == q.names


def test_an_infeasible_stroke_names_the_binding_case_and_the_smallest_allowance(tmp_path):
    """A 0.1 nm PZT stroke (the loop without the DO moves it by about 17 nm): a design error
    from the feasibility solve, before the DO iterations, with the actuator, the case and an
    allowance between the requested stroke and the loop without the DO."""
    import re

    spec = small_spec(tmp_path, keep=("case2_",), edit=_swap("stroke = 50e-9", "stroke = 0.1e-9"))
    r = invoke(design_multi_cmd, [spec, "--out", tmp_path / "out"])
    assert r.exit_code == 3, r.output
    assert "the stroke of pzt (0.1 nm) cannot be met on case case2_RT_g1" in r.output
    m = re.search(r"allowance is at least ([0-9.]+) nm \(without the DO: ([0-9.]+) nm\)", r.output)
    assert m, r.output
    assert 0.1 < float(m.group(1)) < float(m.group(2))
    assert not (tmp_path / "out" / "design.json").exists()


@pytest.mark.slow
def test_codegen_multi_takes_the_do_from_design_json(designed, tmp_path):
    """``dobgen codegen-multi --do DIR/design.json``: the DO read is the file's, and a damaged
    file is a codegen error (exit 4) before any C is written."""
    from dobgen.cli.multi import _do, codegen_multi_cmd

    _, d, _, _ = designed
    g, ref = _do(str(d / "a" / "design.json")), do_system(read(d / "a" / "design.json"))
    assert np.array_equal(g.A, ref.A) and np.array_equal(g.B, ref.B) and g.dt == ref.dt
    bad = tmp_path / "design.json"
    bad.write_text(
        (d / "a" / "design.json").read_text().replace('"format_version": 1', '"format_version": 7')
    )
    r = invoke(codegen_multi_cmd, ["hdd_dual_stage", "--format", "q31", "--out", tmp_path / "c",
                                   "--do", bad])  # fmt: skip
    assert r.exit_code == 4 and "format_version" in r.output
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("what", ["nan", "big", "fifo", "states"])
def test_codegen_multi_refuses_a_bad_do_file_at_once(tmp_path, what):
    """``--do`` an .npz: non-finite or huge entries, too many states, or a FIFO (which must
    not block): a codegen error naming --do (exit 4), nothing written."""
    import os

    from dobgen.cli.multi import codegen_multi_cmd
    from dobgen.multi.design_file import MAX_ORDER

    f = tmp_path / "do.npz"
    n = MAX_ORDER + 1 if what == "states" else 1
    A = np.full((n, n), {"nan": np.nan, "big": 1e300}.get(what, 0.0))
    if what == "fifo":
        os.mkfifo(f)
    else:
        np.savez(f, A=A, B=np.zeros((n, 3)), C=np.zeros((2, n)), D=np.zeros((2, 3)), dt=bm.TS)
    r = invoke(codegen_multi_cmd, ["hdd_dual_stage", "--format", "q31", "--out", tmp_path / "c",
                                   "--do", f])  # fmt: skip
    assert r.exit_code == 4 and "--do" in r.output, r.output
    assert not (tmp_path / "c").exists()


def test_a_sweep_too_large_is_refused_before_dask(tmp_path):
    from dobgen.errors import UsageError
    from dobgen.verify.multi_sweep import run_multi_sweep

    spec = small_spec(tmp_path, keep=("case2_",))
    with pytest.raises(UsageError, match="population.*at most 10000"):
        run_multi_sweep(spec, n_sets=10**9, workers=1)


def test_a_spec_nested_too_deeply_is_a_spec_error(tmp_path):
    from dobgen.errors import SpecError
    from dobgen.multi.spec import read_doc

    p = tmp_path / "deep.toml"
    p.write_text("a = " + "[" * 100000 + "]" * 100000 + "\n")
    with pytest.raises(SpecError, match="nested too deeply"):
        read_doc(p)
    assert not is_multi_spec(p)
