import json
import subprocess
import sys

import pytest

from conftest import EXAMPLES


def test_design_outputs_are_complete_and_deterministic(tmp_path):
    """Two runs into the same directory: the second replaces dobgen's files byte for byte
    (deterministic) and leaves a user's file there untouched."""
    out = tmp_path / "o"
    first = {}
    for k in (1, 2):
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "dobgen.cli",
                "design",
                str(EXAMPLES / "hdd.toml"),
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0, r.stderr
        if k == 1:
            first = {p.name: p.read_bytes() for p in out.iterdir()}
            (out / "my_notes.txt").write_text("mine")
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        [
            ".dobgen-output",
            "my_notes.txt",
            "design.json",
            "report.md",
            "weights.png",
            "open_loops.png",
            "nyquist.png",
            "sensitivity.png",
            "torque.png",
            "pes.png",
        ]
    )
    for n in first:
        assert (out / n).read_bytes() == first[n], n
    assert (out / "my_notes.txt").read_text() == "mine"
    # the library writes the same files as the CLI (one function for both)
    from dobgen.pipeline.design import design
    from dobgen.report.outputs import write_outputs
    from dobgen.spec.parse import load_spec

    lib = tmp_path / "lib"
    lib.mkdir()
    assert write_outputs(design(load_spec(EXAMPLES / "hdd.toml")), lib) == []
    assert sorted(p.name for p in lib.iterdir()) == sorted(
        n for n in first if n != ".dobgen-output"
    )
    for n in ("design.json", "report.md"):
        assert (lib / n).read_bytes() == first[n], n
    d = json.loads((out / "design.json").read_text())
    assert set(d["systems"]) == {"P", "Pn", "C", "W", "C_DO", "P_d", "C_d", "C_DO_d"}
    assert d["metrics"]["stable"] is True
    assert "Table 2" in (out / "report.md").read_text()
    # the 8.5 and 13 kHz modes above the 5.34 kHz Nyquist frequency are stated
    assert (
        "Note: plant modes at 8500, 13000 Hz lie above the Nyquist frequency 5340 Hz"
        in (out / "report.md").read_text()
    )


def test_design_json_metrics_object(tmp_path):
    out = tmp_path / "d"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dobgen.cli",
            "design",
            str(EXAMPLES / "hdd.toml"),
            "--json",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    for k in ("gamma", "stable", "without", "with", "pes_improvement_pct"):
        assert k in m
    for side in ("without", "with"):
        assert set(m[side]) == {"fc_hz", "gm_db", "pm_deg", "fs_hz", "ms_db", "mt_db", "pes_var"}
    # the printed variances against the loop that runs rebuilt from design.json's systems, in
    # their stored realization (no conditioning: another path than the design's), 1e-6 relative
    from dobgen.loop.sampled import sampled_metrics
    from dobgen.pipeline.design_json import system

    data = json.loads((out / "design.json").read_text())
    P_d, C_d, K_d = system(data, "P_d"), system(data, "C_d"), system(data, "C_DO_d")
    delay = int(data["delay_samples"])
    with_do = sampled_metrics(P_d, C_d, K_d, delay, condition=False).pes_var
    without = sampled_metrics(P_d, C_d, None, delay, condition=False).pes_var
    assert m["with"]["pes_var"] == pytest.approx(with_do, rel=1e-6)
    assert m["without"]["pes_var"] == pytest.approx(without, rel=1e-6)
    assert m["pes_improvement_pct"] == pytest.approx(100 * (1 - with_do / without), abs=1e-4)
