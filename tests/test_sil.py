"""SIL over a real SocketCAN vcan (natively where the kernel has CAN, else in the VM): one bus
bring-up for the whole suite, on the channel ``vcan1`` (not the default) so that --channel is
exercised end to end; the harness against a remote node over python-can's virtual interface."""

import json
import subprocess
import sys

import pytest

from dobgen.verify.sil.frames import crc8, pack, unpack, write_dbc
from dobgen.verify.sil.harness import Faults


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


HANG_S = 900  # a guard against a hang only: these commands fail fast, however loaded the host
CONVEX_STEPS = 1000  # the convex DO: q31 over the same bus, one short job


@pytest.fixture(scope="session")
def sil_run(tmp_path_factory, hdd_discrete, hdd_convex, wheel_venv):
    from dobgen.codegen.generate import generate
    from dobgen.pipeline.design_json import write_json
    from dobgen.verify.sil.run import build_node, run_jobs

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
    write_dbc(base / "q31.dbc", model)  # the same text codegen wrote next to the C
    assert (base / "q31.dbc").read_text() == (dirs["q31"] / f"{model['prefix']}.dbc").read_text()
    jobs = [
        {"dir": str(dirs["q31"]), "steps": 10000, "candump": str(base / "run" / "q31.candump")},
        {"dir": str(dirs["float32"]), "steps": 10000},
    ]
    for inj in ("drop=0.02", "corrupt=0.02", "delay=700", "kill-node"):
        jobs.append({"dir": str(dirs["q31"]), "steps": 300, "inject": inj})
    write_json(hdd_convex, base / "convex.json")
    dirs["convex"] = base / "convex_q31"
    generate(base / "convex.json", "q31", dirs["convex"])
    build_node(dirs["convex"])
    jobs.append({"dir": str(dirs["convex"]), "steps": CONVEX_STEPS})  # results[6]
    # start-up by handshake: a plant side that begins 16 s after the node's READY frame, four
    # times the node's 4000 ms watchdog (a run's watchdog a loaded guest does not reach between
    # two sensor frames), still runs
    jobs.append({"dir": str(dirs["q31"]), "steps": 300, "watchdog_ms": 4000, "hold_s": 16.0})  # [7]
    # and one that begins after the node's start-up limit: the phase never starts and says why
    jobs.append({"dir": str(dirs["q31"]), "steps": 50, "start_ms": 1000, "hold_s": 3.0})  # [8]
    from dobgen.verify.sil.bus import BusConfig

    # the harness runs from the wheel installed outside the tree (sil works from a pip install)
    results, used, wall = run_jobs(
        jobs, "auto", base / "run", BusConfig(channel="vcan1"), python=str(wheel_venv["py"])
    )
    return {"results": results, "used": used, "wall": wall, "base": base, "dirs": dirs}


def test_q31_over_the_bus_is_bit_exact(sil_run):
    from dobgen.verify.sil.run import verdict

    r = sil_run["results"][0]
    code, msgs = verdict(r)
    assert code == 0, msgs
    for phase in ("with", "without"):
        p = r["phases"][phase]
        assert p["steps_run"] == 10000 and p["missing"] == 0 and p["identical"]
    # the DO helps over the bus as the model predicts
    assert r["phases"]["with"]["pes_var_bus"] < r["phases"]["without"]["pes_var_bus"]


def test_convex_do_q31_over_the_bus_is_bit_exact(sil_run, hdd_convex):
    """The convex (Youla) DO runs unchanged through codegen and SIL: bit-exact over the bus, and
    the PES reduction the model predicts."""
    from dobgen.verify.sil.run import verdict

    r = sil_run["results"][6]
    code, msgs = verdict(r)
    assert code == 0, msgs
    for phase in ("with", "without"):
        p = r["phases"][phase]
        assert p["steps_run"] == CONVEX_STEPS and p["missing"] == 0 and p["identical"]
    assert r["phases"]["with"]["pes_var_bus"] < r["phases"]["without"]["pes_var_bus"]
    assert hdd_convex.convex is not None and hdd_convex.sampled.pes_improvement_pct > 30


def test_start_up_is_a_handshake_not_a_timer(sil_run):
    """The node's watchdog starts with the plant's first sensor frame: a plant side that is slow
    to begin (here 16 s after READY, node watchdog 4000 ms) runs bit-exact."""
    from dobgen.verify.sil.run import verdict

    r = sil_run["results"][7]
    code, msgs = verdict(r)
    assert code == 0, msgs + r.get("log", [])
    assert r["phases"]["with"]["identical"] and r["phases"]["without"]["identical"]
    log = "\n".join(r["log"])
    assert "node ready (READY frame)" in log and "holding 16 s" in log
    assert log.index("node ready") < log.index("holding") < log.index("phase with: 300 steps")


def test_a_phase_that_never_started_says_why(sil_run):
    """Past the node's start-up limit the node ends; the verdict names the phase, the node's own
    message, the harness's last lines and the guest's boot lines and last line."""
    from dobgen.verify.sil.run import verdict

    r = sil_run["results"][8]
    code, msgs = verdict(r)
    text = "\n".join(msgs)
    assert code == 5, text
    assert "[with]: not started" in text and "exit 3" in text
    assert "start-up limit: no frame from the plant within 1000 ms" in text
    assert "harness +" in text and "holding 3 s" in text
    assert "dobgen-guest:" in text and "modules loaded" in text and "last guest line:" in text


def test_float32_over_the_bus_within_bound(sil_run):
    from dobgen.verify.sil.run import verdict

    r = sil_run["results"][1]
    code, msgs = verdict(r)
    assert code == 0, msgs
    p = r["phases"]["with"]
    assert p["steps_run"] == 10000 and p["u_max_abs_diff"] <= 1e-4 * p["u_max_abs"]


@pytest.mark.parametrize(
    "i,what",
    [
        (2, "node reports lost sensor frames"),
        (3, "node reports a corrupted sensor frame"),
        (4, "reply arrived late"),
        (5, "controller process ended with signal SIGKILL"),
    ],
)
def test_each_injected_fault_is_detected(sil_run, i, what):
    from dobgen.verify.sil.run import verdict

    r = sil_run["results"][i]
    code, msgs = verdict(r)
    assert code == 6, msgs
    events = [e for p in r["phases"].values() for e in p["events"]]
    assert any(what in e for e in events), events[:10]


def test_dbc_decodes_recorded_traffic(sil_run):
    base = sil_run["base"]
    text = (base / "run" / "q31.candump").read_text()
    assert "vcan1" in text and " 100 " in text
    r = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(base / "q31.dbc")],
        input="\n".join(text.splitlines()[:60]),
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    for word in ("sensor(", "command(", "control(", "y:", "u:", "seq:", "cmd: RESET"):
        assert word in r.stdout, word
    assert (
        " rad" in r.stdout and " A" in r.stdout
    )  # the spec's physical units (plant.y_unit, plant.u_unit)


def test_sil_bad_input_fails_fast_and_clearly(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "dobgen.cli", "sil", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=HANG_S,
    )
    assert r.returncode == 5 and "not a `dobgen codegen` output directory" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "dobgen.cli", "sil", str(tmp_path), "--inject", "explode=1"],
        capture_output=True,
        text=True,
        timeout=HANG_S,
    )
    assert r.returncode == 2 and "valid: drop" in r.stderr


def test_verdict_flags_a_fixed_point_mismatch():
    from dobgen.verify.sil.run import verdict

    phase = {
        "events": [],
        "missing": 0,
        "n_events": 0,
        "identical": False,
        "u_max_abs_diff": 1.0,
        "y_max_abs_diff": 0.0,
        "u_max_abs": 10.0,
    }
    ok = dict(phase, identical=True, u_max_abs_diff=0.0)
    code, msgs = verdict(
        {
            "dir": "x",
            "format": "q31",
            "inject": "",
            "phases": {"with": phase, "without": ok},
            "node_exit": "exit 0 (stop)",
        }
    )
    assert code == 5 and "differ from the bit-exact model" in msgs[0]
    assert (
        verdict(
            {
                "dir": "x",
                "format": "q31",
                "inject": "",
                "phases": {"with": ok, "without": ok},
                "node_exit": "exit 0 (stop)",
            }
        )[0]
        == 0
    )
    # a job whose node ended before a phase ran never passes
    code, msgs = verdict(
        {
            "dir": "x",
            "format": "q31",
            "inject": "",
            "phases": {},
            "node_exit": "exit 3 (watchdog)",
            "node_stderr": "sil_node: watchdog",
        }
    )
    assert code == 5 and "phases run: none" in msgs[0] and "watchdog" in msgs[0]


def test_dbc_signals_scale_to_physical_units(tmp_path):
    import cantools

    from dobgen.codegen.dbc import render_dbc

    model = {
        "prefix": "x_q15",
        "format": "q15",
        "can": {"sensor_id": 0x100, "command_id": 0x101, "control_id": 0x102},
        "y_full_scale": 2.0,
        "u_full_scale": 3.0,
        "units": {"y": "um", "u": "A"},
    }
    (tmp_path / "a.dbc").write_text(render_dbc(model))
    db = cantools.database.load_file(str(tmp_path / "a.dbc"))
    y = db.get_message_by_name("sensor").get_signal_by_name("y")
    assert (y.unit, y.scale, y.minimum) == ("um", 2.0 / 2**15, -2.0)
    frame = pack(1, 0, (-(2**14)) & 0xFFFFFFFF)  # -0.5 full scale
    assert db.decode_message(0x100, frame)["y"] == pytest.approx(-1.0)
    model = dict(model, format="float32")
    (tmp_path / "b.dbc").write_text(render_dbc(model))
    db = cantools.database.load_file(str(tmp_path / "b.dbc"))
    from dobgen.verify.sil.frames import encode_value

    assert db.decode_message(0x101, pack(1, 0, encode_value("float32", 1.25)))[
        "u"
    ] == pytest.approx(1.25)


def test_bus_options_validated_and_passed_to_python_can(monkeypatch):
    import can

    from dobgen.errors import UsageError
    from dobgen.verify.sil.bus import BusConfig

    with pytest.raises(UsageError, match="unknown python-can interface 'nope'"):
        BusConfig("nope").validate()
    with pytest.raises(UsageError, match="--node remote"):
        BusConfig("pcan", "PCAN_USBBUS1").validate()
    with pytest.raises(UsageError, match="--bitrate"):
        BusConfig(bitrate=5).validate()
    seen = {}
    monkeypatch.setattr(can, "Bus", lambda **kw: seen.update(kw) or "bus")
    assert (
        BusConfig("pcan", "PCAN_USBBUS1", 500000, "remote")
        .validate()
        .open([{"can_id": 1, "can_mask": 2}])
        == "bus"
    )
    assert seen == {
        "interface": "pcan",
        "channel": "PCAN_USBBUS1",
        "bitrate": 500000,
        "receive_own_messages": False,
        "can_filters": [{"can_id": 1, "can_mask": 2}],
    }


def _emulated_node(model, channel, stop):
    """A stand-in for the node on a target: the bit-exact model over python-can's virtual bus."""
    import can

    from dobgen.verify.sil import frames as fr
    from dobgen.verify.sil.models import controller_model

    ctrl = controller_model(model)
    ids = model["can"]
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        while not stop.is_set():
            msg = bus.recv(timeout=0.05)
            if msg is None:
                continue
            seq, flags, value, aux, ok = fr.unpack(msg.data)
            if msg.arbitration_id == ids["control_id"]:
                if flags == fr.CMD_RESET:
                    ctrl.reset()
                elif flags in (fr.CMD_DO_ON, fr.CMD_DO_OFF):
                    ctrl.enabled = flags == fr.CMD_DO_ON
                st = fr.ST_ACK | (fr.ST_DO_ON if ctrl.enabled else 0)
                bus.send(
                    can.Message(
                        arbitration_id=ids["command_id"],
                        data=fr.pack(seq, st, 0),
                        is_extended_id=False,
                    )
                )
                if flags == fr.CMD_STOP:
                    return
            elif msg.arbitration_id == ids["sensor_id"]:
                u, sat = ctrl.step(fr.decode_value(model["format"], value))
                st = (fr.ST_SAT if sat else 0) | (fr.ST_DO_ON if ctrl.enabled else 0)
                bus.send(
                    can.Message(
                        arbitration_id=ids["command_id"],
                        data=fr.pack(seq, st, fr.encode_value(model["format"], u)),
                        is_extended_id=False,
                    )
                )
    finally:
        bus.shutdown()


def test_harness_with_a_remote_node_on_another_python_can_interface(tmp_path, hdd_discrete):
    """--interface virtual --node remote: nothing started locally; the loop runs over python-can."""
    import threading

    from dobgen.codegen.generate import generate
    from dobgen.pipeline.design_json import write_json
    from dobgen.verify.sil.bus import BusConfig
    from dobgen.verify.sil.run import run_jobs, verdict

    write_json(hdd_discrete, tmp_path / "design.json")
    generate(tmp_path / "design.json", "q31", tmp_path / "c")
    model = json.loads((tmp_path / "c" / "model.json").read_text())
    stop = threading.Event()
    t = threading.Thread(target=_emulated_node, args=(model, "dobgen-test", stop), daemon=True)
    t.start()
    try:
        bus = BusConfig("virtual", "dobgen-test", 1000000, "remote").validate()
        results, used, _ = run_jobs(
            [{"dir": str(tmp_path / "c"), "steps": 300}], "auto", tmp_path / "run", bus
        )
    finally:
        stop.set()
        t.join(timeout=5)
    assert used == "virtual dobgen-test at 1000000 bit/s, node remote"
    r = results[0]
    code, msgs = verdict(r)
    assert code == 0, msgs
    assert r["phases"]["with"]["steps_run"] == 300 and r["phases"]["with"]["identical"]
    assert r["phases"]["with"]["pes_var_bus"] < r["phases"]["without"]["pes_var_bus"]
    from dobgen.verify.sil.run import sil

    with pytest.raises(ValueError, match="kill-node needs a local node"):
        sil([str(tmp_path / "c")], 10, "kill-node", "auto", None, False, bus)


def test_plant_step_matches_the_state_space_recursion():
    """The fused one-product step against x <- A x + B v, y = C x written out (float64, 1e-12)."""
    import numpy as np

    from dobgen.verify.sil.models import Plant

    rng = np.random.default_rng(3)
    n = 5
    A = np.diag(rng.uniform(-0.9, 0.9, n)) + 0.05 * rng.standard_normal((n, n))
    B, C = rng.standard_normal(n), rng.standard_normal(n)
    model = {
        "P_d": {"A": A.tolist(), "B": B.tolist(), "C": C.tolist()},
        "format": "q15",
        "y_full_scale": 4.0,
        "u_full_scale": 2.0,
        "delay": 1,
    }
    p = Plant(model)
    x = np.zeros(n)
    for v in rng.standard_normal(400):
        x = A @ x + B * v
        y = p.step(float(v))
        assert y == pytest.approx(float(C @ x), rel=1e-12, abs=1e-12)
    lim = 2**15
    assert (
        p.quantize_y(4.0) == lim - 1 and p.quantize_y(-4.0) == -lim and p.quantize_y(-9.0) == -lim
    )
    assert p.quantize_y(1.0) == lim // 4 and p.quantize_y(float("nan")) == lim - 1
    assert p.quantize_y(0.5 * 4.0 / lim) == 0 and p.quantize_y(1.5 * 4.0 / lim) == 2  # half to even
    assert p.u_physical(lim // 2) == 1.0


def test_vm_watch_stops_a_silent_guest_and_not_a_busy_one(tmp_path, monkeypatch):
    """The VM's guard is its output: a guest that prints runs past STALL_S, a silent one stops."""
    from dobgen.verify.sil import vm

    monkeypatch.setattr(vm, "STALL_S", 1.5)
    log = tmp_path / "vm.log"
    busy = subprocess.Popen(
        ["sh", "-c", f"for i in 1 2 3 4 5 6; do echo $i >> {log}; sleep 0.5; done"]
    )
    assert vm._watch(busy, [log], timeout_s=120) is None and busy.returncode == 0
    silent = subprocess.Popen(["sleep", "60"])
    try:
        why = vm._watch(silent, [tmp_path / "none.log"], timeout_s=120)
    finally:
        silent.kill()
        silent.wait()
    assert why is not None and "printed nothing for 2 s" in why
    assert vm.last_line("a\nb\n\n") == "b" and vm.last_line("") == ""


def test_batch_progress_lines_are_stamped_and_throttled():
    import io

    from dobgen.verify.sil.batch import LineReporter

    buf = io.StringIO()
    rep = LineReporter(buf)
    rep.stage("job 1/1")
    rep.bar_start("steps", 1000)
    for _ in range(10):
        rep.bar_advance(100)  # within BAR_EVERY_S of the start: no line
    rep.detail("SIL: +0.1 s: node ready")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2 and all(x.startswith("[guest ") for x in lines)
    assert lines[0].endswith("job 1/1") and lines[1].endswith("node ready")


def test_a_late_reply_detects_only_an_injected_delay():
    """Under load replies come late; that is no detection of a dropped frame (exit 7, not 6)."""
    from dobgen.verify.sil.run import verdict

    def job(inject, events):
        phase = {"events": events, "missing": 0, "n_events": len(events), "identical": True}
        return {
            "dir": "x",
            "format": "q31",
            "inject": inject,
            "node_exit": "exit 0 (stop)",
            "phases": {"with": phase, "without": dict(phase, events=[])},
        }

    late = "step 7: reply arrived late (120 ms)"
    dropped = "step 9: sensor frame dropped (injected)"
    assert verdict(job("drop=0.1", [dropped, late]))[0] == 7
    assert (
        verdict(job("drop=0.1", [dropped, late, "step 10: node reports lost sensor frames"]))[0]
        == 6
    )
    assert (
        verdict(job("delay=700", ["step 25: sensor frame delayed 700 ms (injected)", late]))[0] == 6
    )
