"""`codegen --order`'s PES-loss gate, and the progress codegen and tradeoff report.

On the discrete HDD design (full DO order 10, sampled PES variance about -24 %) truncating the
DO to order 2 keeps Ms within 0.5 dB but loses far more than 2 points of the PES improvement:
the gate (``--max-pes-loss``, spec ``[codegen] max_pes_loss_pct``, default 2 percentage points)
refuses it; order 4 keeps the figure and passes.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dobgen.errors import CodegenError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def disc_json(tmp_path_factory, hdd_discrete):
    from dobgen.pipeline.design_json import write_json

    p = tmp_path_factory.mktemp("gates") / "design.json"
    write_json(hdd_discrete, p)
    return p


def _pes_change_pct(data):
    """PES-variance change of the loop that runs with the DO, in %, from design.json's systems."""
    from dobgen.loop.sampled import sampled_metrics
    from dobgen.pipeline.design_json import system

    P_d, C_d, K_d = system(data, "P_d"), system(data, "C_d"), system(data, "C_DO_d")
    delay = int(data["delay_samples"])
    with_do = sampled_metrics(P_d, C_d, K_d, delay, condition=False)
    without = sampled_metrics(P_d, C_d, None, delay, condition=False)
    return 100.0 * (with_do.pes_var / without.pes_var - 1.0)


def _loss(f):
    """Percentage points of PES improvement lost, from the two loops' variances (independently of
    realization.pes_loss_pp): both loops share the outer loop, so var_without is the same."""
    full, red = f["sampled_full_DO"], f["sampled_float64"]
    assert full["without"]["pes_var"] == pytest.approx(red["without"]["pes_var"], rel=1e-12)
    return 100 * (red["with"]["pes_var"] - full["with"]["pes_var"]) / full["without"]["pes_var"]


def test_pes_collapse_is_refused_with_both_loops_and_an_allowance_passes(disc_json, tmp_path):
    from dobgen.codegen.generate import generate

    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dobgen.cli",
            "codegen",
            str(disc_json),
            "--format",
            "float32",
            "--realization",
            "dense",
            "--order",
            "2",
            "--out",
            str(tmp_path / "r2"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 4 and "Traceback" not in r.stderr, r.stderr
    assert (
        "truncating the DO to order 2 loses" in r.stderr
        and "(allowed 2, --max-pes-loss)" in r.stderr
    )
    assert "full DO (order 10)" in r.stderr and "reduced DO (order 2)" in r.stderr
    # the full loop's PES figure as printed, against the loop recomputed from design.json's own
    # systems without the conditioning codegen applies (another realization path), 0.01 points
    full_line = r.stderr.split("full DO (order 10)")[1].split("reduced DO")[0]
    printed = float(full_line.split("PES variance")[1].split("%")[0])
    want = _pes_change_pct(json.loads(disc_json.read_text()))
    assert abs(printed - want) < 0.01, (printed, want)
    assert not (tmp_path / "r2").exists()
    # an argument that allows it: generated, the loss as the refusal printed it, the source recorded
    g = generate(
        disc_json, "float32", tmp_path / "a2", order=2, realization="dense", max_pes_loss_pct=20.0
    )
    f = g.figures
    loss = _loss(f)
    assert 2 < loss < 20, loss  # above the default allowance of 2 points, within the one given
    assert f"loses {loss:.2f} percentage points" in r.stderr
    red = f["sampled_float64"]["pes_improvement_pct"]
    assert (
        "reduced DO (order 2): stable True" in r.stderr
        and f"PES variance {-red:+.2f} %" in r.stderr
    )
    assert f["settings"]["max_pes_loss_pct"] == {"value": 20.0, "source": "argument"}
    md = (tmp_path / "a2" / "codegen.md").read_text()
    assert "| max_pes_loss_pct | 20.0 | argument |" in md
    assert f"PES improvement lost {loss:.2f} percentage points (allowed 20, argument" in md
    with pytest.raises(CodegenError, match="--max-pes-loss must be a finite number >= 0"):
        generate(disc_json, "float32", tmp_path / "bad", order=2, max_pes_loss_pct=-1.0)


def test_spec_max_pes_loss_is_used_and_recorded_and_the_cli_overrides_it(hdd_discrete, tmp_path):
    import dataclasses

    from dobgen.codegen.generate import generate
    from dobgen.pipeline.design_json import write_json
    from dobgen.spec.parse import CodegenSpec

    cg = CodegenSpec(format="float32", realization="dense", max_pes_loss_pct=20.0)
    p = tmp_path / "design.json"  # the spec's [codegen] table, carried by design.json
    write_json(
        dataclasses.replace(hdd_discrete, spec=dataclasses.replace(hdd_discrete.spec, codegen=cg)),
        p,
    )
    assert json.loads(p.read_text())["codegen"] == {
        "format": "float32",
        "realization": "dense",
        "max_pes_loss_pct": 20.0,
    }
    g = generate(p, None, tmp_path / "s", order=2)
    st = json.loads((tmp_path / "s" / "codegen.json").read_text())["settings"]
    assert (
        st["max_pes_loss_pct"] == {"value": 20.0, "source": "spec"} and g.figures["order_DO"] == 2
    )
    assert "| max_pes_loss_pct | 20.0 | spec |" in (tmp_path / "s" / "codegen.md").read_text()
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dobgen.cli",
            "codegen",
            str(p),
            "--order",
            "2",
            "--max-pes-loss",
            "1.5",
            "--out",
            str(tmp_path / "c"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 4 and "(allowed 1.5, --max-pes-loss)" in r.stderr, r.stderr


def test_order_that_keeps_the_figures_passes_the_default_and_codegen_reports_its_stages(
    disc_json, tmp_path
):
    from dobgen.app.progress import RecordingReporter, reporting
    from dobgen.codegen.generate import generate

    rec = RecordingReporter()
    with reporting(rec):
        g = generate(disc_json, "q31", tmp_path / "o4", order=4)
    f = g.figures
    assert f["order_DO"] == 4 and f["settings"]["max_pes_loss_pct"] == {
        "value": 2.0,
        "source": "default",
    }
    assert abs(_loss(f)) < 0.5, _loss(f)
    stages = [e[1] for e in rec.events if e[0] == "stage"]
    assert stages[0].startswith("realizing C and the DO")
    assert "checking the DO truncated to order 4 against the full order 10" in stages
    assert [
        s.split()[1] for s in stages if s.endswith("scaling, quantization and error bound")
    ] == ["dense", "modal", "sos"]
    assert any(s.startswith(f"{f['realization']} chosen; checking the q31 model") for s in stages)
    assert stages.index(
        "rendering C, test vectors, model.json and the CAN database"
    ) < stages.index("measuring code size (arm-none-eabi-gcc -Os, Cortex-M4F and M0)")


def test_tradeoff_reports_a_bar_over_its_points():
    import tomllib

    from dobgen.app.progress import RecordingReporter, reporting
    from dobgen.convex.tradeoff import tradeoff
    from dobgen.spec.parse import parse_spec

    src = (EXAMPLES / "hdd_convex.toml").read_text()
    src = src.split("[population]")[0].replace(
        "n_params = 20\n", "n_params = 20\ngrid_points = 400\n"
    )
    spec = parse_spec(tomllib.loads(src))
    rec = RecordingReporter()
    with reporting(rec):
        t = tradeoff(spec, ms_allowances=(0.0, 0.5), noise_caps=(None,))
    bars = [e for e in rec.events if e[0] == "bar" and e[1].startswith("tradeoff points")]
    n = len(t.vs_ms) + len(t.vs_noise)
    assert n >= 3 and bars == [("bar", "tradeoff points (one convex solve each)", n)]
    i = rec.events.index(bars[0])
    assert rec.events[i + 1 : i + 1 + n] == [("advance", 1)] * n and rec.events[i + 1 + n] == (
        "bar_end",
    )
    assert ("stage", "building the convex problem (Youla basis, frequency grid)") in rec.events[:i]
