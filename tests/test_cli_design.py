import json
import subprocess
import sys

from conftest import EXAMPLES


def test_design_outputs_are_complete_and_deterministic(tmp_path):
    outs = []
    for k in (1, 2):
        out = tmp_path / f"o{k}"
        r = subprocess.run([sys.executable, "-m", "dobgen.cli", "design", str(EXAMPLES / "hdd.toml"),
                            "--out", str(out)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        outs.append(out)
    names = sorted(p.name for p in outs[0].iterdir())
    assert names == sorted(["design.json", "report.md", "weights.png", "open_loops.png", "nyquist.png",
                            "sensitivity.png", "torque.png", "pes.png"])
    for n in names:
        assert (outs[0] / n).read_bytes() == (outs[1] / n).read_bytes(), n
    d = json.loads((outs[0] / "design.json").read_text())
    assert set(d["systems"]) == {"P", "Pn", "C", "W", "C_DO", "P_d", "C_d", "C_DO_d"}
    assert d["metrics"]["stable"] is True
    assert "Table 2" in (outs[0] / "report.md").read_text()


def test_design_json_metrics_object():
    r = subprocess.run([sys.executable, "-m", "dobgen.cli", "design", str(EXAMPLES / "hdd.toml"), "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    for k in ("gamma", "stable", "without", "with", "pes_improvement_pct"):
        assert k in m
    for side in ("without", "with"):
        assert set(m[side]) == {"fc_hz", "gm_db", "pm_deg", "fs_hz", "ms_db", "mt_db", "pes_var"}
    assert abs(m["pes_improvement_pct"] - 100 * (1 - m["with"]["pes_var"] / m["without"]["pes_var"])) < 1e-9
