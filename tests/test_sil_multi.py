"""SIL of the n-actuator multirate controller (``dobgen codegen-multi`` folders) over CAN.

Fast tests: the DBC against frames packed as the node packs them (decoded by cantools), the
harness's benchmark plant against the benchmark's own time simulation, bad input.  Slow test
(one VM boot for the module): q31 and float32 nodes of the IEEJ dual-stage controller with a
DO, bit-exact against the model in both phases, the 3 sigma over the bus against the model's
time simulation, and the injected faults detected.
"""

import json
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from dobgen.codegen.dbc import MULTI_CAN, render_multi_dbc
from dobgen.errors import OutputError, VerificationError
from dobgen.lti import StateSpace
from dobgen.multi import hdd_dual_stage
from dobgen.multi.multirate import stack
from dobgen.multi.simulate import simulate
from dobgen.verify.sil.frames import pack
from dobgen.verify.sil.multi_plant import BusPlant, fine_error, plant_tables, three_sigma
from dobgen.verify.sil.multi_run import SIGMA_RTOL, checked_multi, problem_for

FIG = {
    "prefix": "hdd2_q31",
    "format": "q31",
    "channels": ["vcm", "pzt"],
    "m": 2,
    "ts": 1.0 / 50400,
    "e_full_scale": 5.2697e-08,
    "u_full_scale": [1.85e-05, 2.56e-07],
}


@pytest.fixture(scope="module")
def problem():
    return hdd_dual_stage()


@pytest.mark.parametrize("fmt", ["q31", "float32"])
def test_dbc_describes_the_node_frames(fmt):
    cantools = pytest.importorskip("cantools")
    fig = dict(FIG, format=fmt, prefix=f"hdd2_{fmt}")
    db = cantools.database.load_string(
        render_multi_dbc(fig, units={"e": "m", "vcm": "A"}), database_format="dbc"
    )
    names = sorted(m.name for m in db.messages)
    assert names == ["command_pzt", "command_vcm", "control", "sensor"]
    for j, ch in enumerate(FIG["channels"]):
        msg = db.get_message_by_frame_id(MULTI_CAN["command_id"] + j)
        assert msg.name == f"command_{ch}"
        sig = msg.get_signal_by_name(f"u_{ch}")
        if fmt == "q31":
            assert sig.scale == pytest.approx(FIG["u_full_scale"][j] / 2**31, rel=1e-15)
            raw = -123456789
            value = raw & 0xFFFFFFFF
            want = raw * FIG["u_full_scale"][j] / 2**31
        else:
            value = struct.unpack("<I", struct.pack("<f", -1.25e-6))[0]
            want = float(np.float32(-1.25e-6))
        # the frame as sil_multi_node.c sends it (dob_link_pack): channel j, sub-step 1
        got = db.decode_message(msg.frame_id, pack(7, 0x10, value, 1))
        assert got[f"u_{ch}"] == pytest.approx(want, rel=1e-12)
        assert (got["substep"], got["seq"], got["do_on"]) == (1, 7, 1)
    assert db.get_message_by_name("command_vcm").get_signal_by_name("u_vcm").unit == "A"
    sensor = db.get_message_by_frame_id(MULTI_CAN["sensor_id"])
    assert sensor.get_signal_by_name("pes").unit == "m"
    e_raw = 2**30 if fmt == "q31" else struct.unpack("<I", struct.pack("<f", 2.5e-9))[0]
    got = db.decode_message(sensor.frame_id, pack(3, 0, e_raw))
    want = FIG["e_full_scale"] / 2 if fmt == "q31" else float(np.float32(2.5e-9))
    assert got["pes"] == pytest.approx(want, rel=1e-12)


def _step(g: StateSpace, x, u):
    """One step of a discrete system: (y, x')."""
    return g.C @ x + g.D @ u, g.A @ x + g.B @ u


def test_bus_plant_is_the_benchmark_simulation(problem):
    """The harness's plant, closed with the float64 controllers and filters stepped here, gives
    the benchmark's time simulation (dobgen.multi.simulate) of the same case and noise."""
    p = problem
    case = p.cases[3]
    K = 1500
    tb = plant_tables(p, case, K)
    plant = BusPlant(tb.runtime())
    Cd, Fm = stack(list(p.controllers)), stack(list(p.filters))
    xc, xf = np.zeros(Cd.n), np.zeros(Fm.n)
    U = np.zeros((K, p.m, p.n))
    for k in range(K):
        e = plant.pes()
        v, xc = _step(Cd, xc, np.full(p.n, e))
        for i in range(p.m):
            U[k, i], xf = _step(Fm, xf, v)
        plant.apply(U[k])
    e_fine, pes = fine_error(tb, U)
    assert pes.shape == (K,) and e_fine.shape == (K * p.n_fine,)
    T = K * p.ts
    ref = simulate(p, case, None, seconds=T, drop=T / 11)
    i0 = e_fine.size - ref.e_fine.size
    assert i0 == int(round(K / 11)) * p.n_fine
    assert np.max(np.abs(e_fine[i0:] - ref.e_fine)) <= 1e-9 * np.max(np.abs(ref.e_fine))
    assert three_sigma(e_fine, p.n_fine, p.track_pitch) == pytest.approx(
        ref.three_sigma_pct, rel=1e-9
    )


@pytest.mark.parametrize("fmt", ["q31", "float32"])
def test_fast_replay_is_the_model(fmt):
    """The replay's residual DO (numpy) against the model's (term by term), bit for bit, on a
    random stable 12-state DO with inputs [e, v (2)] driven over and beyond full scale."""
    from dobgen.codegen.multi_mimo import MimoState, prepare_mimo
    from dobgen.codegen.numformat import get_format
    from dobgen.verify.sil.multi_replay import FastMimo

    rng = np.random.default_rng(5)
    N, n = 12, 2
    A = rng.standard_normal((N, N))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    do = StateSpace(A, rng.standard_normal((N, n + 1)), rng.standard_normal((n, N)),
                    np.hstack([rng.standard_normal((n, 1)), np.zeros((n, n))]), 1e-4)  # fmt: skip
    f = get_format(fmt)
    b = prepare_mimo(do, f, None, 1.0, [3.0, 2.0])
    ref, fast = MimoState(b, f.frac), FastMimo(b, f.frac)
    for k in range(400):
        if f.fixed:
            lim = 2**31
            e, v = int(rng.integers(-lim, lim)), [int(x) for x in rng.integers(-lim, lim, n)]
        else:
            e = np.float32(rng.uniform(-1.5, 1.5))
            v = [np.float32(x) for x in rng.uniform(-3, 3, n)]
        a, c = ref.outputs(e), fast.outputs(e)
        assert np.array_equal(np.asarray(a, np.float64), np.asarray(c, np.float64)), k
        if not f.fixed:
            assert np.array_equal(np.asarray(a, np.float32).view(np.uint32),
                                  np.asarray(c, np.float32).view(np.uint32))  # fmt: skip
        ref.update(e, v)
        fast.update(e, v)
        assert [float(x) for x in ref.x] == [float(x) for x in fast.x], k


def test_problem_mismatch_is_refused(problem):
    with pytest.raises(VerificationError, match="does not match the plant"):
        problem_for(dict(FIG, channels=["vcm", "pzt", "ma"]), problem)
    with pytest.raises(VerificationError, match="does not match the plant"):
        problem_for(dict(FIG, m=4), problem)
    with pytest.raises(VerificationError, match="ts"):
        problem_for(dict(FIG, ts=2e-5), problem)
    assert problem_for(FIG, problem) is problem


def test_bad_folders_are_refused(tmp_path):
    with pytest.raises(VerificationError, match="cannot be read"):
        (tmp_path / "multi.json").write_text("{")
        checked_multi(tmp_path)
    (tmp_path / "multi.json").write_text(json.dumps({"prefix": "x"}))
    with pytest.raises(VerificationError, match="lacks format"):
        checked_multi(tmp_path)
    full = dict(FIG, do="ts", do_ramp_log2=4, blocks=[])
    (tmp_path / "multi.json").write_text(json.dumps(full))
    with pytest.raises(VerificationError, match="no hdd2_q31.c"):
        checked_multi(tmp_path)
    (tmp_path / "multi.json").write_text(json.dumps(dict(full, prefix="../x")))
    with pytest.raises(OutputError, match="cannot be used as a file name"):
        checked_multi(tmp_path)
    (tmp_path / "multi.json").write_text(json.dumps(dict(full, format="q15")))
    with pytest.raises(VerificationError, match="float32 or q31"):
        checked_multi(tmp_path)


def test_mixed_folders_are_refused_before_any_build(tmp_path):
    from dobgen.verify.sil.run import SilOptionError, sil

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "multi.json").write_text("{}")
    (b / "model.json").write_text("{}")
    with pytest.raises(SilOptionError, match="cannot share one run"):
        sil([str(a), str(b)], 10, None, "auto", None)


# ---- over the bus (one VM boot) -------------------------------------------------------------

CLEAN_STEPS = 3000  # PES samples per phase of the clean runs (0.06 s of the benchmark)
FAULT_STEPS = 300


def _synthetic_do(ts: float, n: int) -> StateSpace:
    """A small SIMO DO from e (bench/bench_multi_cstep.py's), enough to change the loop."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from bench_multi_cstep import synthetic_do

    return synthetic_do(ts, n)


@pytest.fixture(scope="module")
def bus_run(tmp_path_factory, problem):
    from dobgen.codegen.multi_generate import generate_multi
    from dobgen.verify.sil import vm
    from dobgen.verify.sil.multi_run import evaluate, multi_verdict, prepare_jobs
    from dobgen.verify.sil.run import native_bus, run_jobs

    if not native_bus()[0] and not vm.available()[0]:
        pytest.fail(f"no bus for the SIL: {vm.available()[1]}")
    base = tmp_path_factory.mktemp("silm")
    p = problem
    do = _synthetic_do(p.ts, p.n)
    nodes = []
    for fmt in ("q31", "float32"):
        g = generate_multi(p, fmt, base / fmt, do=do, name="hdd2", realization="sos")
        nodes.append(checked_multi(g.out))
    work = base / "run"
    work.mkdir()
    jobs, host = prepare_jobs(nodes, CLEAN_STEPS, None, work, p)
    fj, fh = prepare_jobs(nodes[:1], FAULT_STEPS, "drop=0.02,corrupt=0.02", work / "f", p)
    kj, kh = prepare_jobs(nodes[:1], FAULT_STEPS, "kill-node", work / "k", p)
    wj, wh = prepare_jobs(nodes[:1], FAULT_STEPS, None, work / "w", p)
    wj[0].update(watchdog_ms=3000, stall_at=100)
    dj, dh = prepare_jobs(nodes[:1], FAULT_STEPS, "delay=700", work / "d", p)
    jobs, host = jobs + fj + kj + wj + dj, host + fh + kh + wh + dh
    results, used, wall = run_jobs(jobs, "auto", work)
    out = [evaluate(r, j, h, do) for r, j, h in zip(results, jobs, host)]
    return {"results": out, "verdicts": [multi_verdict(r) for r in out], "used": used}


@pytest.mark.slow
@pytest.mark.sil
@pytest.mark.parametrize("i", [0, 1], ids=["q31", "float32"])
def test_bus_bit_exact_and_three_sigma(bus_run, i):
    r = bus_run["results"][i]
    assert bus_run["verdicts"][i][0] == 0, bus_run["verdicts"][i][1]
    for name in ("with", "without"):
        ph = r["phases"][name]
        assert ph["steps_run"] == CLEAN_STEPS and ph["missing"] == 0
        assert ph["received"] == CLEAN_STEPS * 2 * 2  # m x n command frames per PES sample
        assert ph["identical"] and ph["mismatched_steps"] == 0
        # the plant in the VM and its recomputation on the host agree on every PES sample
        assert ph["pes_max_abs_diff_lsb"] <= 1.0
        sim = ph["model"]["sim"]
        assert abs(ph["three_sigma_pct"] / sim - 1) <= SIGMA_RTOL
    # the DO changes the loop: the two phases differ (the DO is really switched over the bus)
    a, b = r["phases"]["with"]["three_sigma_pct"], r["phases"]["without"]["three_sigma_pct"]
    assert abs(a - b) > 1e-4 * b


@pytest.mark.slow
@pytest.mark.sil
def test_bus_faults_detected(bus_run):
    r, (code, msgs) = bus_run["results"][2], bus_run["verdicts"][2]
    assert code == 6, msgs
    events = [e for p in r["phases"].values() for e in p["events"]]
    injected = {int(e.split(":")[0].split()[1]) for e in events if "(injected)" in e}
    assert injected
    for k in injected:  # every dropped or corrupted frame is seen at its own step
        assert any(e.startswith(f"step {k}:") and "(injected)" not in e for e in events), (
            f"step {k} not detected"
        )


@pytest.mark.slow
@pytest.mark.sil
def test_bus_killed_node_and_watchdog(bus_run):
    r, (code, _) = bus_run["results"][3], bus_run["verdicts"][3]
    assert code == 6
    assert "signal SIGKILL" in r["node_exit"]
    w = bus_run["results"][4]
    assert w["node_exit"].startswith("exit 3"), w["node_exit"]
    assert "watchdog" in w["node_stderr"]
    assert bus_run["verdicts"][4][0] == 5


@pytest.mark.slow
@pytest.mark.sil
def test_bus_delay_detected(bus_run):
    r, (code, msgs) = bus_run["results"][5], bus_run["verdicts"][5]
    assert code == 6, msgs
    events = [e for p in r["phases"].values() for e in p["events"]]
    delayed = [int(e.split(":")[0].split()[1]) for e in events if "delayed" in e]
    assert delayed
    for k in delayed:  # every delayed frame's reply is reported late (at least the delay)
        late = [e for e in events if e.startswith(f"step {k}: reply arrived late")]
        assert late and float(late[0].split("(")[1].split()[0]) >= 700, k
