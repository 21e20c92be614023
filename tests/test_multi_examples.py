"""The shipped multi-actuator examples: copied with their data, the triple-stage variant
designed through the same command body as the dual-stage one (n is not hard-coded)."""

import json

import pytest
from click.testing import CliRunner

from dobgen.cli.multi import design_multi_cmd
from dobgen.multi.design_file import read
from dobgen.multi.spec import data_files, load, read_doc
from test_multi_cli import EX, SMALL_DESIGN


def test_example_copies_the_data_it_names(tmp_path):
    from dobgen.app.examples import write_example

    files = write_example("hdd_dual_stage", tmp_path / "ex")
    names = {f.name for f in files}
    assert set(data_files(read_doc(EX / "hdd_dual_stage.toml"))) <= names
    p = load(tmp_path / "ex" / "hdd_dual_stage.toml")
    assert p.n == 2 and len(p.cases) == 9


def test_examples_name_their_data_and_licence():
    for name in ("hdd_dual_stage", "hdd_triple_stage"):
        names = data_files(read_doc(EX / f"{name}.toml"))
        assert "ieej2022_NOTICE.txt" in names
        assert all((EX / n).is_file() for n in names)


def _small_triple(folder):
    folder.mkdir(parents=True, exist_ok=True)
    for f in EX.glob("ieej2022_*"):
        (folder / f.name).write_bytes(f.read_bytes())
    text = "".join(
        ln
        for ln in (EX / "hdd_triple_stage.toml").read_text().splitlines(keepends=True)
        if not ln.strip().startswith('{ name = "case') or "case2_" in ln
    )
    spec = folder / "triple.toml"
    spec.write_text(text[: text.index("[design]")] + SMALL_DESIGN)
    return spec


@pytest.mark.slow
def test_triple_stage_designs_through_the_command(tmp_path):
    """Three actuators (the third assumed: 60 kHz, 10 nm stroke, no outer controller): the
    DO has three outputs, the loop is stable, the error is smaller than without the DO, and
    the verdicts agree with the figures in the same file."""
    spec = _small_triple(tmp_path / "spec")
    r = CliRunner().invoke(design_multi_cmd, [str(spec), "--out", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    doc = read(tmp_path / "out" / "design.json")
    assert [a["name"] for a in doc["actuators"]] == ["vcm", "pzt", "ma"]
    assert doc["do"]["outputs"] == ["inj_vcm", "inj_pzt", "inj_ma"]
    (a,), (b,) = doc["without_do"], doc["with_do"]
    assert b["stable"] and b["three_sigma_pct"] < a["three_sigma_pct"]
    verdict = {c["name"]: c["verdict"] for c in doc["checks"]}
    assert verdict["stroke_ma"] == ("yes" if b["act_peak_bound_nm"]["ma"] <= 10.0 else "no")
    assert verdict["stroke_pzt"] == ("yes" if b["act_peak_bound_nm"]["pzt"] <= 50.0 else "no")
    assert json.loads((tmp_path / "out" / "design.json").read_text())["format_version"] == 1
