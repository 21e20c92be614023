"""SIL over a real SocketCAN vcan0 (natively where the kernel has CAN, else in the VM):
one bus bring-up for the whole suite."""
import json
import subprocess
import sys

import pytest

from dobgen.sil.frames import crc8, pack, unpack, write_dbc
from dobgen.sil.harness import Faults


def test_frame_layout_and_crc():
    f = pack(5, 0x12, 0xDEADBEEF, 3)
    assert len(f) == 8 and f[7] == crc8(f[:7])
    assert unpack(f) == (5, 0x12, 0xDEADBEEF, 3, True)
    bad = bytearray(f)
    bad[3] ^= 0x10
    assert unpack(bytes(bad))[4] is False
    # CRC-8/ATM (poly 0x07, init 0) check value
    assert crc8(b"123456789") == 0xF4


def test_inject_parser():
    f = Faults.parse("drop=0.01,corrupt=0.02,delay=200,kill-node")
    assert (f.drop, f.corrupt, f.delay_ms, f.kill_node) == (0.01, 0.02, 200.0, True)
    with pytest.raises(ValueError, match="valid: drop"):
        Faults.parse("explode=1")


@pytest.fixture(scope="session")
def sil_run(tmp_path_factory, hdd_discrete):
    from dobgen.codegen import generate
    from dobgen.serialize import write_json
    from dobgen.sil.run import build_node, run_jobs
    base = tmp_path_factory.mktemp("sil")
    (base / "run").mkdir()
    write_json(hdd_discrete, base / "design.json")
    dirs = {}
    for fmt in ("q31", "float32"):
        d = base / fmt
        generate(base / "design.json", fmt, d)
        build_node(d)
        dirs[fmt] = d
    model = json.loads((dirs["q31"] / "model.json").read_text())
    write_dbc(base / "q31.dbc", model)
    jobs = [{"dir": str(dirs["q31"]), "steps": 10000, "candump": str(base / "run" / "q31.candump")},
            {"dir": str(dirs["float32"]), "steps": 10000}]
    for inj in ("drop=0.02", "corrupt=0.02", "delay=700", "kill-node"):
        jobs.append({"dir": str(dirs["q31"]), "steps": 300, "inject": inj})
    results, used, wall = run_jobs(jobs, "auto", base / "run")
    return {"results": results, "used": used, "wall": wall, "base": base, "dirs": dirs}


def test_q31_over_the_bus_is_bit_exact(sil_run):
    from dobgen.sil.run import verdict
    r = sil_run["results"][0]
    code, msgs = verdict(r)
    assert code == 0, msgs
    for phase in ("with", "without"):
        p = r["phases"][phase]
        assert p["steps_run"] == 10000 and p["missing"] == 0 and p["identical"]
    # the DO helps over the bus as the model predicts
    assert r["phases"]["with"]["pes_var_bus"] < r["phases"]["without"]["pes_var_bus"]


def test_float32_over_the_bus_within_bound(sil_run):
    from dobgen.sil.run import verdict
    r = sil_run["results"][1]
    code, msgs = verdict(r)
    assert code == 0, msgs
    p = r["phases"]["with"]
    assert p["steps_run"] == 10000 and p["u_max_abs_diff"] <= 1e-4 * p["u_max_abs"]


@pytest.mark.parametrize("i,what", [(2, "node reports lost sensor frames"),
                                    (3, "node reports a corrupted sensor frame"),
                                    (4, "reply arrived late"),
                                    (5, "controller process ended with signal SIGKILL")])
def test_each_injected_fault_is_detected(sil_run, i, what):
    from dobgen.sil.run import verdict
    r = sil_run["results"][i]
    code, msgs = verdict(r)
    assert code == 6, msgs
    events = [e for p in r["phases"].values() for e in p["events"]]
    assert any(what in e for e in events), events[:10]


def test_dbc_decodes_recorded_traffic(sil_run):
    base = sil_run["base"]
    text = (base / "run" / "q31.candump").read_text()
    assert "vcan0" in text and " 100 " in text
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", str(base / "q31.dbc")],
                       input="\n".join(text.splitlines()[:60]), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for word in ("sensor(", "command(", "control(", "y:", "u:", "seq:", "cmd: RESET"):
        assert word in r.stdout, word


def test_sil_bad_input_fails_fast_and_clearly(tmp_path):
    r = subprocess.run([sys.executable, "-m", "dobgen.cli", "sil", str(tmp_path)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 5 and "not a `dobgen codegen` output directory" in r.stderr
    r = subprocess.run([sys.executable, "-m", "dobgen.cli", "sil", str(tmp_path), "--inject", "explode=1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "valid: drop" in r.stderr


def test_verdict_flags_a_fixed_point_mismatch():
    from dobgen.sil.run import verdict
    phase = {"events": [], "missing": 0, "n_events": 0, "identical": False, "u_max_abs_diff": 1.0,
             "y_max_abs_diff": 0.0, "u_max_abs": 10.0}
    code, msgs = verdict({"dir": "x", "format": "q31", "inject": "", "phases": {"with": phase},
                          "node_exit": "exit 0 (stop)"})
    assert code == 5 and "differ from the bit-exact model" in msgs[0]
