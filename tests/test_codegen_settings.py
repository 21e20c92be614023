"""The spec's [codegen] table: parsed and refused at design time, carried in design.json to
`dobgen codegen`, overridden by the command line, and recorded with its source."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from dobgen.errors import CodegenError, SpecError

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "hdd_discrete.toml"


def _spec_with(tmp_path, table: str):
    from dobgen.spec.parse import load_spec

    p = tmp_path / "s.toml"
    text = EXAMPLE.read_text()
    if "\n[codegen]" in text:  # the example may carry its own table: replace it
        text = text[: text.index("\n[codegen]")]
    p.write_text(text + "\n[codegen]\n" + table + "\n")
    return load_spec(p)


def test_codegen_table_parsed_and_bad_values_refused_with_the_choices(tmp_path):
    from dobgen.spec.parse import CodegenSpec

    sp = _spec_with(
        tmp_path,
        'realization = "modal"\nerror_budget_factor = 2.5\ndo_ramp_samples = 32\n'
        'max_ms_loss_db = 1.0\nformat = "q15"\nmax_pes_loss_pct = 5',
    )
    assert sp.codegen == CodegenSpec("modal", 2.5, 32, 1.0, "q15", 5.0)
    assert sp.codegen.as_dict() == {
        "realization": "modal",
        "error_budget_factor": 2.5,
        "do_ramp_samples": 32,
        "max_ms_loss_db": 1.0,
        "format": "q15",
        "max_pes_loss_pct": 5.0,
    }
    assert (
        _spec_with(tmp_path, "").codegen.as_dict() == {}
    )  # nothing given: codegen's defaults apply
    for table, where, msg in [
        (
            'realization = "cascade"',
            "codegen.realization",
            "valid choices: auto, dense, modal, sos",
        ),
        ('format = "q7"', "codegen.format", "valid choices: float32, q31, q15"),
        (
            'realisation = "sos"',
            "codegen.realisation",
            "unknown key; valid keys here: do_ramp_samples, "
            "error_budget_factor, format, max_ms_loss_db, "
            "max_pes_loss_pct, realization",
        ),
        ("do_ramp_samples = 12", "codegen.do_ramp_samples", "power of two in 1..4096, got 12"),
        ("do_ramp_samples = 8192", "codegen.do_ramp_samples", "integer 1..4096"),
        ("error_budget_factor = 0", "codegen.error_budget_factor", "positive"),
        ("max_ms_loss_db = -1", "codegen.max_ms_loss_db", ">= 0"),
        ("max_pes_loss_pct = -1", "codegen.max_pes_loss_pct", ">= 0"),
    ]:
        with pytest.raises(SpecError) as e:
            _spec_with(tmp_path, table)
        assert e.value.path == where and msg in e.value.message, (table, str(e.value))
    # the command line: exit code of a spec error, the message, no traceback, no output written
    _spec_with(tmp_path, "")
    (tmp_path / "s.toml").write_text(
        (tmp_path / "s.toml").read_text() + 'realization = "cascade"\n'
    )
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dobgen.cli",
            "design",
            str(tmp_path / "s.toml"),
            "--out",
            str(tmp_path / "d"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 8 and "Traceback" not in r.stderr
    assert "codegen.realization: got 'cascade'; valid choices: auto, dense, modal, sos" in r.stderr
    assert not (tmp_path / "d").exists()


@pytest.fixture(scope="module")
def spec_json(tmp_path_factory, hdd_discrete):
    """design.json of the discrete HDD design whose spec says [codegen] realization = "modal",
    format = "q31", do_ramp_samples = 8 (the design itself does not depend on [codegen])."""
    from dobgen.pipeline.design_json import write_json
    from dobgen.spec.parse import CodegenSpec

    cg = CodegenSpec(realization="modal", format="q31", do_ramp_samples=8)
    d = dataclasses.replace(hdd_discrete, spec=dataclasses.replace(hdd_discrete.spec, codegen=cg))
    p = tmp_path_factory.mktemp("cgset") / "design.json"
    write_json(d, p)
    return p


def test_spec_key_chooses_the_realization_and_the_c_stays_bit_exact(spec_json, tmp_path):
    from dobgen.codegen.generate import generate
    from dobgen.verify.unity import run_make

    data = json.loads(spec_json.read_text())
    assert data["codegen"] == {"realization": "modal", "format": "q31", "do_ramp_samples": 8}
    g = generate(spec_json, None, tmp_path / "c")
    f = g.figures
    assert (g.fmt, f["realization"], f["realization_requested"], f["do_ramp_samples"]) == (
        "q31",
        "modal",
        "modal",
        8,
    )
    st = f["settings"]
    assert st["realization"] == {"value": "modal", "source": "spec"}
    assert st["format"] == {"value": "q31", "source": "spec"}
    assert st["do_ramp_samples"] == {"value": 8, "source": "spec"}
    assert st["max_ms_loss_db"] == {"value": 0.5, "source": "default"}
    assert st["max_pes_loss_pct"] == {"value": 2.0, "source": "default"}
    assert json.loads((tmp_path / "c" / "codegen.json").read_text())["settings"] == st
    md = (tmp_path / "c" / "codegen.md").read_text()
    assert "| realization | modal | spec |" in md and "| do_ramp_samples | 8 | spec |" in md
    h = (tmp_path / "c" / f"{g.prefix}.h").read_text()
    assert (
        " * Realization: modal (" in h and "#define HDD_DISCRETE_Q31_DO_RAMP_SAMPLES 8u" in h
    )  # reach the C
    r = run_make(tmp_path / "c", "test")  # the generated Unity vectors: 0 LSB against the model
    assert r.failed == 0 and r.passed == 12, r.output[-2000:]


def test_cli_options_override_the_spec(spec_json, tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dobgen.cli",
            "codegen",
            str(spec_json),
            "--out",
            str(tmp_path / "c"),
            "--realization",
            "sos",
            "--error-budget",
            "50",
            "-q",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    f = json.loads((tmp_path / "c" / "codegen.json").read_text())
    assert f["realization"] == "sos" and f["format"] == "q31"
    assert f["settings"]["realization"] == {"value": "sos", "source": "cli"}
    assert f["settings"]["format"] == {"value": "q31", "source": "spec"}
    assert f["settings"]["error_budget"] == {"value": 50.0, "source": "cli"}
    assert f["settings"]["do_ramp_samples"] == {"value": 8, "source": "spec"}
    assert "| realization | sos | cli |" in (tmp_path / "c" / "codegen.md").read_text()
    assert "dobgen: from the spec's [codegen]: format q31, do_ramp_samples 8" in r.stdout, r.stdout


def test_hand_edited_codegen_block_is_a_codegen_error(spec_json, tmp_path):
    from dobgen.codegen.generate import generate

    data = json.loads(spec_json.read_text())
    for block, msg in [
        (
            {"realization": "cascade"},
            "codegen.realization: got 'cascade'; valid choices: auto, dense, modal, sos",
        ),
        ({"do_ramp_samples": 12}, "power of two"),
        ({"speed": 1}, "codegen.speed: unknown key; valid keys here: do_ramp_samples"),
        ("modal", "codegen: expected a table"),
        ({}, "no number format: give --format (float32, q31, q15)"),
    ]:
        data["codegen"] = block
        p = tmp_path / "design.json"
        p.write_text(json.dumps(data))
        with pytest.raises(CodegenError) as e:
            generate(p, None, tmp_path / "c")
        assert msg in str(e.value), (block, str(e.value))
        assert not (tmp_path / "c").exists()
    r = subprocess.run(
        [sys.executable, "-m", "dobgen.cli", "codegen", str(p), "--out", str(tmp_path / "c")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 4 and "Traceback" not in r.stderr and "no number format" in r.stderr


def test_spec_max_ms_loss_is_the_order_reduction_limit(spec_json, tmp_path):
    """codegen.max_ms_loss_db is what --order is checked against (and an argument overrides it)."""
    from dobgen.codegen.generate import generate

    data = json.loads(spec_json.read_text())
    data["codegen"] = {
        "format": "float32",
        "realization": "dense",
        "max_ms_loss_db": 10.0,
        "max_pes_loss_pct": 100.0,
    }  # order 2 loses ~17 points of PES improvement
    p = tmp_path / "design.json"
    p.write_text(json.dumps(data))
    f = generate(p, None, tmp_path / "ok", order=2).figures
    assert (
        f["settings"]["max_ms_loss_db"] == {"value": 10.0, "source": "spec"} and f["order_DO"] == 2
    )
    loss = f["sampled_float64"]["with"]["ms_db"] - f["sampled_full_DO"]["with"]["ms_db"]
    assert loss > 0.01, loss
    data["codegen"]["max_ms_loss_db"] = loss / 2
    p.write_text(json.dumps(data))
    with pytest.raises(CodegenError, match=f"raises Ms by {loss:.2f} dB"):
        generate(p, None, tmp_path / "no", order=2)
    g = generate(p, None, tmp_path / "arg", order=2, max_ms_loss_db=10.0)
    assert g.figures["settings"]["max_ms_loss_db"] == {"value": 10.0, "source": "argument"}
