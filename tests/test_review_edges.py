"""Review of the package features as a hostile user: each test pins one defect that was fixed.

Fast (no design, no SIL build): the inputs are refused before any work.
"""

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import EXAMPLES

ENV = {
    **os.environ,
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "DOBGEN_PROGRESS": "0",
}


def _cli(*args, env=None, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "dobgen", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**ENV, **(env or {})},
    )


# ---------------------------------------------------------------------------
# plants from measured data


@pytest.mark.parametrize(
    "suffix,content,msg",
    [
        (".mat", b"hi\n", "cannot be read"),
        (".npz", b"PK\x03\x04junk", "cannot be read: not an .npz archive"),
        (".npz", b"hi\n", "cannot be read: not an .npz archive"),
    ],
)
def test_corrupt_mat_or_npz_is_a_spec_error_not_an_internal_error(tmp_path, suffix, content, msg):
    from dobgen.errors import SpecError
    from dobgen.plant.frd import load_frd

    f = tmp_path / f"drive{suffix}"
    f.write_bytes(content)
    with pytest.raises(SpecError, match=f"drive\\{suffix}: {msg}"):  # .mat was an internal error
        load_frd(f)


def test_fit_order_above_the_size_limit_names_the_fit_key(tmp_path):
    from dobgen.errors import SpecError
    from dobgen.spec.parse import load_spec

    shutil.copy(EXAMPLES / "hdd_frd.csv", tmp_path)
    text = (EXAMPLES / "hdd_frd.toml").read_text().replace("max_order = 12", "max_order = 30")
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(SpecError) as e:
        load_spec(tmp_path / "s.toml")
    assert e.value.path == "plant.fit.max_order" and "order 30" in e.value.message


def test_relative_range_message_reads_as_arithmetic():
    import tomllib

    from dobgen.errors import SpecError
    from dobgen.spec.parse import parse_spec

    data = tomllib.loads((EXAMPLES / "hdd_population.toml").read_text())
    data["population"]["loop_gain"] = 1.5
    with pytest.raises(SpecError, match=r"1 - 1.5 = -0.5 must stay above 0"):
        parse_spec(data)


# ---------------------------------------------------------------------------
# the Python API


def test_api_nan_transfer_function_is_refused_not_hung(hdd_spec):
    import control

    import dobgen
    from dobgen.errors import SpecError

    P = control.tf([4.84e4], [1, 407, 4.6e5])
    t0 = time.perf_counter()
    with pytest.raises(SpecError, match="non-finite"):  # slycot's tf -> ss conversion hung on NaN
        dobgen.spec_from(EXAMPLES / "hdd.toml", plant=control.tf([np.nan], [1, 1]), nominal=P)
    with pytest.raises(SpecError, match="non-finite"):
        dobgen.spec_from(EXAMPLES / "hdd.toml", plant=([np.inf], [1, 1, 1]), nominal=P)
    with pytest.raises(
        SpecError, match="strictly proper"
    ):  # was a raw ValueError from python-control
        dobgen.spec_from(EXAMPLES / "hdd.toml", plant=control.tf([1, 2, 3], [1, 1]), nominal=P)
    assert time.perf_counter() - t0 < 60  # a hang guard, not a speed claim


def test_api_bad_measured_response_is_refused_before_the_cache(tmp_path, monkeypatch):
    import control

    import dobgen
    from dobgen.errors import SpecError

    monkeypatch.setenv("DOBGEN_CACHE_DIR", str(tmp_path / "cache"))
    w = np.geomspace(10, 5000, 50)
    with pytest.raises(SpecError, match="non-finite"):
        dobgen.spec_from(
            EXAMPLES / "hdd.toml",
            plant=control.frd(np.full(50, np.nan + 0j), w),
            plant__fit__nominal_order=2,
        )
    assert not (tmp_path / "cache").exists()
    (tmp_path / "file").write_text("x")
    monkeypatch.setenv(
        "DOBGEN_CACHE_DIR", str(tmp_path / "file")
    )  # an unusable cache: a clear SpecError
    with pytest.raises(SpecError, match="cannot store the measured response"):
        dobgen.spec_from(
            EXAMPLES / "hdd.toml",
            plant=control.frd(1 / (1j * w + 1), w),
            plant__fit__nominal_order=2,
        )


def test_api_wrong_argument_types_say_what_was_expected():
    import dobgen

    with pytest.raises(TypeError, match="design: expected a Spec"):
        dobgen.design(5)
    with pytest.raises(TypeError, match="figures: expected a Design"):
        dobgen.figures(None)
    with pytest.raises(TypeError, match="verify_population: expected a Design"):
        dobgen.verify_population(None)
    with pytest.raises(TypeError, match="base must be"):
        dobgen.spec_from(5)


# ---------------------------------------------------------------------------
# verify


def test_verify_design_json_without_delay_is_refused_not_guessed(hdd_spec):
    from dobgen.errors import CodegenError
    from dobgen.verify.population import controllers_from_json

    data = {"sample_rate_hz": hdd_spec.sample_rate_hz, "systems": {"P": {}}}
    with pytest.raises(CodegenError, match="delay_samples"):  # was a KeyError (internal error)
        controllers_from_json(data, hdd_spec)
    with pytest.raises(CodegenError, match="systems.P"):
        controllers_from_json({"sample_rate_hz": hdd_spec.sample_rate_hz, "systems": {}}, hdd_spec)


# ---------------------------------------------------------------------------
# sweep


@pytest.mark.parametrize(
    "item,msg",
    [
        ("weight.base.bandwidth_hz=50,,100", "empty value"),
        ("weight.base.bandwidth_hz=50,", "empty value"),
        ("weight..bandwidth_hz=50", "dotted spec key"),
        ("weight.base.bandwidth_hz=50,50", "given twice"),
        ("weight.base.bandwidth_hz", "key=v1"),
    ],
)
def test_sweep_grid_syntax_errors_are_usage_errors(item, msg):
    from dobgen.errors import UsageError
    from dobgen.verify.sweep import parse_grid

    with pytest.raises(UsageError, match=msg):
        parse_grid([item])


def test_sweep_cli_empty_grid_value_exits_2_before_any_work(tmp_path):
    r = _cli(
        "sweep",
        EXAMPLES / "hdd_population_hinf.toml",
        "--grid",
        "weight.base.bandwidth_hz=1,,2",
        "--out",
        tmp_path / "o",
    )
    assert r.returncode == 2 and "empty value" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_scheduler_that_accepts_and_never_answers_times_out():
    from distributed import Client

    from dobgen.errors import UsageError
    from dobgen.verify.sweep import _connect

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)  # accepts TCP, never speaks the Dask protocol
    try:
        t0 = time.perf_counter()
        with pytest.raises(UsageError, match="did not answer within 2 s"):
            _connect(Client, f"tcp://127.0.0.1:{srv.getsockname()[1]}", timeout_s=2.0)
        assert (
            time.perf_counter() - t0 < 30
        )  # hang guard: before the fix it waited for the peer to close
    finally:
        srv.close()


# ---------------------------------------------------------------------------
# setup


def test_setup_check_writes_nothing(tmp_path, monkeypatch):
    from dobgen.app.provision import setup

    monkeypatch.setenv("DOBGEN_CACHE_DIR", str(tmp_path / "cache"))
    steps = setup(("unity", "guest"), fetch=False, log=lambda m: None)
    assert {s.status for s in steps} == {"missing"}
    assert not (tmp_path / "cache").exists()  # --check used to copy an old checkout's .cache/


@pytest.mark.parametrize("sub", ["file", "file/below"])
def test_setup_unwritable_cache_is_a_clear_error(tmp_path, sub):
    (tmp_path / "file").write_text("user data\n")
    r = _cli("setup", "--only", "unity", env={"DOBGEN_CACHE_DIR": str(tmp_path / sub)})
    assert r.returncode == 5, r.stderr
    assert (
        "cache directory" in r.stderr
        and "DOBGEN_CACHE_DIR" in r.stderr
        and "internal error" not in r.stderr
    )
    assert (tmp_path / "file").read_text() == "user data\n"


# ---------------------------------------------------------------------------
# SIL options


def test_sil_channel_cannot_inject_a_shell_command(tmp_path):
    from dobgen.errors import UsageError
    from dobgen.verify.sil.bus import BusConfig

    with pytest.raises(UsageError, match="not a Linux network interface name"):
        BusConfig(channel="vcan0;touch x").validate()
    with pytest.raises(UsageError, match="not a Linux network interface name"):
        BusConfig(channel="vcan_name_longer_than_15").validate()
    BusConfig(
        interface="virtual", channel="any name", node="remote"
    ).validate()  # other interfaces: free
    marker = tmp_path / "pwned"
    r = _cli("sil", tmp_path, "--steps", "5", "--channel", f"vcan0;touch {marker}")
    assert r.returncode == 2 and "--channel" in r.stderr and not marker.exists()


def test_sil_remote_kill_node_is_a_usage_error(tmp_path):
    from dobgen.errors import UsageError
    from dobgen.verify.sil.bus import BusConfig
    from dobgen.verify.sil.run import sil

    bus = BusConfig(interface="virtual", channel="x", node="remote")
    with pytest.raises(
        UsageError, match="kill-node needs a local node"
    ):  # CLI: exit 2, was an internal error
        sil([str(tmp_path)], 10, "kill-node", "auto", None, False, bus)
    with pytest.raises(UsageError, match="--transport"):
        sil([str(tmp_path)], 10, None, "tcp", None, False, bus)
    with pytest.raises(UsageError, match="--steps"):
        sil([str(tmp_path)], 0, None, "auto", None, False, bus)


def test_sweep_refuses_absurd_local_worker_counts_before_spawning():
    from dobgen.errors import UsageError
    from dobgen.verify.sweep import _client

    with pytest.raises(UsageError, match="--workers: 100000 local worker processes"):
        _client(100000, None)


# ---------------------------------------------------------------------------
# populations


def test_population_file_finds_measured_variants_next_to_itself(hdd_spec, tmp_path):
    from dobgen.verify.population import with_population_file

    sub = tmp_path / "sub"
    sub.mkdir()
    shutil.copy(EXAMPLES / "hdd_frd.csv", sub / "drive17.csv")
    (sub / "pop.toml").write_text(
        '[population]\ncorners = false\n[[population.variants]]\nname = "d17"\n'
        'frd = "drive17.csv"\n'
    )
    sp = with_population_file(
        hdd_spec, sub / "pop.toml"
    )  # was resolved against the working directory
    (v,) = sp.population.variants
    assert Path(v.frd) == (sub / "drive17.csv").resolve()


def test_measured_variant_error_names_the_variant(hdd_spec, tmp_path):
    from dobgen.errors import SpecError
    from dobgen.plant.population import _variant
    from dobgen.spec.parse import PlantVariant

    with pytest.raises(SpecError) as e:
        _variant(hdd_spec, PlantVariant("d17", frd=str(tmp_path / "gone.csv")))
    assert e.value.path == "population.variants[d17].frd" and "gone.csv" in e.value.message


@pytest.mark.parametrize("unit", ['rad"\nBO_ 1 x: 8 y', "a\\b", "x*/y", "\u00b5m", "u" * 33])
def test_units_that_would_break_the_dbc_are_spec_errors(unit):
    import tomllib

    from dobgen.errors import SpecError
    from dobgen.spec.parse import parse_spec

    data = tomllib.loads((EXAMPLES / "hdd.toml").read_text())
    data["plant"]["y_unit"] = unit
    with pytest.raises(SpecError, match="plant.y_unit"):
        parse_spec(data)
    data["plant"]["y_unit"] = "N m/A"
    assert parse_spec(data).units.output == "N m/A"


def test_frd_csv_as_spreadsheets_write_it(tmp_path):
    """A byte-order mark (Excel's UTF-8 CSV) and ';' / tab separators read as the plain file."""
    from dobgen.errors import SpecError
    from dobgen.plant.frd import load_frd

    ref = load_frd(EXAMPLES / "hdd_frd.csv")
    body = [
        ln for ln in (EXAMPLES / "hdd_frd.csv").read_text().splitlines() if not ln.startswith("#")
    ]
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + "\r\n".join(body).encode())
    (tmp_path / "semi.csv").write_text("\n".join(ln.replace(",", ";") for ln in body))
    (tmp_path / "tab.csv").write_text("\n".join(ln.replace(",", "\t") for ln in body))
    for f in ("bom.csv", "semi.csv", "tab.csv"):
        got = load_frd(tmp_path / f)
        assert np.array_equal(got.w, ref.w) and np.array_equal(got.H, ref.H), f
    (tmp_path / "comma.csv").write_text(
        "\n".join(ln.replace(",", ";").replace(".", ",") for ln in body)
    )
    with pytest.raises(SpecError, match="decimal comma"):
        load_frd(tmp_path / "comma.csv")


def test_run_pil_takes_one_target_as_a_string(monkeypatch, tmp_path):
    import dobgen
    import dobgen.verify.pil

    seen = []
    monkeypatch.setattr(
        dobgen.verify.pil, "run_pil", lambda cdir, targets: seen.append(targets) or []
    )
    dobgen.run_pil(tmp_path, targets="m4f")  # was split into ('m', '4', 'f')
    dobgen.run_pil(tmp_path, targets=["m0"])
    assert seen == [("m4f",), ("m0",)]


def test_sweep_workers_with_a_scheduler_is_refused():
    from dobgen.errors import UsageError
    from dobgen.verify.sweep import _client

    with pytest.raises(UsageError, match="give one of them"):  # --workers was silently ignored
        _client(3, "tcp://127.0.0.1:1")


def test_relative_cache_dir_is_made_absolute(monkeypatch, tmp_path):
    from dobgen.app.resources import cache_dir

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(
        "DOBGEN_CACHE_DIR", "rel/cache"
    )  # handed to make -C CDIR as UNITY_DIR: must not be relative
    assert cache_dir() == tmp_path / "rel" / "cache"


def test_verify_population_keeps_numerical_warnings_inside(monkeypatch):
    import warnings

    import dobgen
    import dobgen.verify.population

    def noisy(d, spec=None, limit=None, simulate=True):
        warnings.warn(
            'Input "a" has an eigenvalue pair whose sum is very close to zero',
            RuntimeWarning,
            stacklevel=2,
        )
        return ("report", d, spec, limit, simulate)

    monkeypatch.setattr(dobgen.verify.population, "verify_design", noisy)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = dobgen.verify_population(
            "d", limit=3, simulate=False
        )  # was verify_design itself: leaked them
    assert got == ("report", "d", None, 3, False) and caught == []
    assert dobgen.verify_population.__doc__.lstrip().startswith(
        "Verify a design on a plant population"
    )


def test_sil_candump_options_checked_before_any_build(tmp_path, monkeypatch):
    import dobgen.verify.sil.run as run
    from dobgen.errors import UsageError, VerificationError
    from dobgen.verify.sil.bus import BusConfig

    remote = BusConfig(interface="virtual", channel="x", node="remote")
    with pytest.raises(
        UsageError, match="--candump: needs --out"
    ):  # the recording went to a temp dir
        run.sil([str(tmp_path)], 10, None, "auto", None, True, BusConfig())
    with pytest.raises(
        UsageError, match="SocketCAN buses only"
    ):  # candump on a pcan channel: empty file
        run.sil([str(tmp_path)], 10, None, "auto", str(tmp_path / "o"), True, remote)
    monkeypatch.setattr(run.shutil, "which", lambda name: None)
    with pytest.raises(VerificationError, match="can-utils"):  # was a FileNotFoundError mid-run
        run.sil([str(tmp_path)], 10, None, "auto", str(tmp_path / "o"), True, BusConfig())
    assert not (tmp_path / "o").exists()


def test_verify_headline_gives_no_worst_case_ms_when_a_member_is_unstable():
    from dobgen.report.population import headline

    class Rep:
        def __init__(self, stable_with):
            self.s = {
                "members": 3,
                "all_stable_with_do": stable_with == 3,
                "with": {
                    "stable": stable_with,
                    "unstable_members": ["corner_2"][: 3 - stable_with],
                    "ms_db": {"max": 5.46},
                },
                "without": {"stable": 3, "ms_db": {"max": 5.98}},
                "worst_ms_increase_db": -0.52 if stable_with == 3 else float("inf"),
                "worst_pes_change_pct": -30.0 if stable_with == 3 else float("inf"),
            }

        def summary(self):
            return self.s

    bad = headline(
        Rep(2)
    )  # printed "worst-case Ms 5.46 dB vs 5.98 dB alone" over the stable members only
    assert "corner_2" in bad and "5.46" not in bad and "no worst-case figures" in bad
    good = headline(Rep(3))
    assert "worst-case Ms 5.46 dB vs 5.98 dB alone (-0.52 dB)" in good and "-30.0 %" in good


def test_sweep_summary_has_no_worst_case_over_an_unstable_member():
    from dobgen.verify.sweep import SweepResult, parse_grid, summary

    row = {
        "error": "",
        "stable_with": True,
        "stable_without": True,
        "ms_db_with": 6.0,
        "ms_db_without": 5.0,
        "pes_var_with": 1.0,
        "pes_var_without": 2.0,
        "pes_change_pct": -50.0,
    }
    rows = (
        {"point": 0, "member_index": 0, **row},
        {
            "point": 0,
            "member_index": 1,
            **row,
            "stable_without": False,
            "ms_db_without": float("nan"),
        },
    )
    res = SweepResult(
        parse_grid(["weight.base.bandwidth_hz=5"]),
        ({"weight.base.bandwidth_hz": 5.0},),
        ({"ok": True},),
        rows,
        2,
        1,
        2,
        1.0,
        0.5,
    )
    s = summary(res)[0]
    assert s["worst_ms_db_without"] == float(
        "inf"
    )  # was 5.0: the worst over the stable members only
    assert (
        s["worst_ms_db_with"] == 6.0 and s["fraction_stable_with"] == 1.0
    )  # every member stable with the DO
    assert s["worst_ms_increase_db"] == float("inf")


def test_sweep_population_n_needs_ranges():
    from dobgen.errors import SpecError
    from dobgen.verify.sweep import population_tables

    data = {"population": {"corners": False, "variants": [{"name": "d17", "frd": "d.csv"}]}}
    with pytest.raises(
        SpecError, match="need ranges to sample"
    ):  # dropped the variants: 1 member, not 3
        population_tables(data, 3)
    got = population_tables({"population": {"loop_gain": 0.1, "variants": []}}, 3)["population"]
    assert got["samples"] == 2 and got["corners"] is False and "variants" not in got


def test_setup_never_replaces_a_folder_it_did_not_install(tmp_path, monkeypatch):
    from dobgen.app import provision
    from dobgen.errors import DobgenError

    monkeypatch.setenv("DOBGEN_CACHE_DIR", str(tmp_path))  # e.g. the user's own project folder
    (tmp_path / "guest").mkdir()
    (tmp_path / "guest" / "notes.txt").write_text(
        "mine\n"
    )  # no vmlinuz: 'missing', was rmtree'd on install
    monkeypatch.setattr(
        provision, "_fetch_guest", lambda dest: pytest.fail("fetched before the check")
    )
    monkeypatch.setitem(provision.ITEMS, "guest", ("guest", "vmlinuz", provision._fetch_guest))
    monkeypatch.setattr(provision, "_legacy", lambda item: None)
    with pytest.raises(DobgenError, match="was not installed by dobgen setup"):
        provision.setup(("guest",), fetch=True, log=lambda m: None)
    assert (tmp_path / "guest" / "notes.txt").read_text() == "mine\n"
    src = tmp_path / "src"
    (src / "src").mkdir(parents=True)
    (src / "src" / "unity.c").write_text("/* unity */\n")
    provision._install(src, tmp_path / "unity")  # a dobgen item: marked, replaceable
    assert (tmp_path / "unity" / provision.MARKER).exists()
    provision._install(src, tmp_path / "unity")
    assert (tmp_path / "unity" / "src" / "unity.c").exists()


def test_sil_verdict_names_the_failed_phase_and_a_remote_node():
    from dobgen.verify.sil.run import verdict

    r = {
        "dir": "d",
        "inject": None,
        "phases": {"with": {"error": "node did not acknowledge the control frame"}},
        "node_exit": "remote (on the target; its exit is not seen here)",
        "node_stderr": "",
    }
    code, msgs = verdict(r)  # the failed phase is named first; "phases run" lists completed ones
    assert code == 5 and msgs[0] == "d [with]: node did not acknowledge the control frame"
    assert msgs[1] == "d: phases run: none (node remote (on the target; its exit is not seen here))"


def test_api_codegen_order_must_be_whole(tmp_path):
    import dobgen
    from dobgen.errors import CodegenError

    with pytest.raises(
        CodegenError, match="whole number"
    ):  # was a TypeError from a slice deep in codegen
        dobgen.codegen(tmp_path / "design.json", "q31", tmp_path / "c", order=2.5)
    assert not (tmp_path / "c").exists()


def test_scheduler_without_workers_is_an_error_not_a_hang(monkeypatch):
    from distributed import LocalCluster

    import dobgen.verify.sweep as sweep
    from dobgen.errors import UsageError

    monkeypatch.setattr(sweep, "SCHEDULER_TIMEOUT_S", 2.0)
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cl:
        with pytest.raises(UsageError, match="has no workers"):  # every task waited, silently
            sweep._client(None, cl.scheduler_address)


@pytest.mark.parametrize(
    "var,key",
    [
        ({"name": "k", "frequency": 0.1}, "frequency"),
        ({"name": "k", "sign_flip": True}, "sign_flip"),
        ({"name": "lag", "damping": 0.3}, "damping"),
        ({"name": "integ", "sign_flip": True}, "sign_flip"),
    ],
)
def test_population_variations_that_do_nothing_are_refused(var, key):
    import tomllib

    from dobgen.errors import SpecError
    from dobgen.spec.parse import parse_spec

    data = tomllib.loads((EXAMPLES / "hdd_population.toml").read_text())
    data["plant"]["sections"] += [
        {"name": "k", "kind": "gain", "value": 2.0},
        {"name": "lag", "kind": "tf", "num": [1e5], "den": [1.0, 1e5]},
        {"name": "integ", "kind": "tf", "num": [1.0, 1e5], "den": [1.0, 0.0]},
    ]
    data["population"]["sections"] = [var]
    with pytest.raises(
        SpecError
    ) as e:  # a member equal to the nominal plant, or a DesignError after the design
        parse_spec(data)
    assert e.value.path == f"population.sections[0].{key}"
    data["population"]["sections"] = [
        {"name": "resonance_1", "frequency": 0.05, "damping": 0.3, "sign_flip": True}
    ]
    assert parse_spec(data).population.sections[0].sign_flip


def test_frd_loop_figures_beyond_the_data_are_not_established():
    from dobgen.loop.data import data_figures as _data_figures
    from dobgen.loop.data import report_lines

    w = 2 * np.pi * np.geomspace(10, 490, 200)  # data ending below the crossover (~900 Hz)
    L = 1e6 / (1j * w) ** 2 * np.exp(-1j * w * 1e-4)
    r = _data_figures(w, L * 2 / abs(L[-1]))  # |L| = 2 at the last point: not crossed yet
    assert (
        not r["covered"] and np.isnan(r["ms_db"]) and np.isnan(r["gm_db"]) and np.isnan(r["fc_hz"])
    )
    r1 = _data_figures(
        w, L * 0.5 / abs(L[-1])
    )  # crossed inside the data, but |L| still -6 dB at the end
    assert np.isfinite(r1["fc_hz"]) and np.isnan(r1["ms_db"]) and np.isnan(r1["gm_db"])
    w2 = 2 * np.pi * np.geomspace(10, 20e3, 400)  # data well past the crossover: figures given
    r2 = _data_figures(w2, 1e7 / (1j * w2) ** 2 * (1 + 1j * w2 / 2e3) / (1 + 1j * w2 / 2e4))
    assert r2["covered"] and np.isfinite(r2["ms_db"]) and np.isfinite(r2["fc_hz"])
    chk = {
        "fit": {
            "points": 200,
            "order": 2,
            "max_rel_error": 0.01,
            "worst_hz": 50.0,
            "rms_rel_error": 0.005,
        },
        "band_hz": [10.0, 490.0],
        "loop": "continuous",
        "without": r,
        "with": r,
    }
    text = "\n".join(
        report_lines(chk)
    )  # was "nan | inf | nan | -4.67" (the Ms of the measured band only)
    assert "| not established | not established | not established | not established |" in text
    assert "ends at 490 Hz" in text and "nan" not in text
