"""CLI contract and hostile inputs: every bad input gives
its own exit code and a clear message before any work, never a traceback."""

import json
import os
import subprocess
import sys

import click
import pytest
from click.testing import CliRunner

from conftest import EXAMPLES, ROOT

SPECS = ROOT / "tests" / "specs"


def _cli(*args, env=None, timeout=120):
    e = dict(os.environ, **(env or {}))
    return subprocess.run(
        [sys.executable, "-m", "dobgen.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=e,
    )


def test_version():
    from dobgen import __version__

    r = _cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"dobgen, version {__version__}"


def test_first_order_design_with_progress_and_no_raw_warnings(tmp_path):
    """A first-order DC motor designs end to end; stage lines on stderr."""
    out = tmp_path / "o"
    r = _cli(
        "design",
        SPECS / "dcmotor_targets.toml",
        "--out",
        out,
        "--threads",
        "1",
        env={"DOBGEN_PROGRESS": "1"},
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    for stage in (
        "reading the spec",
        "plant and outer loop",
        "outer-loop target search",
        "LMI synthesis",
        "certificate",
        "analysis of the loop that runs",
        "writing the report",
    ):
        assert stage in r.stderr, stage
    assert "Traceback" not in r.stderr
    assert not [
        ln for ln in r.stderr.splitlines() if "Warning:" in ln and not ln.startswith("dobgen:")
    ]
    d = json.loads((out / "design.json").read_text())
    assert all(
        "real_rad_s" in p
        for p in d["outer_loop"]["controller_poles"] + d["outer_loop"]["estimator_poles"]
    )
    assert len(d["systems"]["Pn"]["A"]) == 1
    s = d["metrics"]["sampled"]
    assert s["with"]["stable"] and s["without"]["stable"]
    assert s["pes_improvement_pct"] > 5.0  # the DO lowers the output variance of the loop that runs
    assert 1.0 - 1e-9 < s["without"]["pes_var"] / s["with"]["pes_var"]


def test_quiet_silences_progress_but_not_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        (SPECS / "dcmotor_targets.toml").read_text().replace("den = [1.0, 20.0]", "den = 'x'")
    )
    loud = _cli("design", bad, env={"DOBGEN_PROGRESS": "1"})
    quiet = _cli("-q", "design", bad, env={"DOBGEN_PROGRESS": "1"})
    assert loud.returncode == quiet.returncode == 8
    assert "reading the spec" in loud.stderr and "reading the spec" not in quiet.stderr
    assert quiet.stderr.strip().startswith("dobgen: error: spec error at plant.sections[0].den")
    r = _cli("design", bad, "--quiet", "--verbose")
    assert r.returncode == 2 and "not both" in r.stderr


@pytest.mark.parametrize(
    "args, words",
    [
        (
            ("--steps", "0"),
            "--steps: expected a whole number of steps per phase, 1..1000000, got 0",
        ),
        (("--steps", "1e9"), "'1e9' is not a valid integer"),
        (("--inject", "delay=-5"), "--inject delay must be 0..10000 ms"),
    ],
)
def test_sil_options_are_validated_before_any_work(tmp_path, args, words):
    out = tmp_path / "sil_out"
    r = _cli("sil", tmp_path, "--out", out, *args, timeout=60)
    assert r.returncode == 2 and words in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()  # no output, no build, no VM boot


@pytest.mark.parametrize(
    "steps, inject, words",
    [
        (-5, None, "got -5"),
        (10**9, None, "1..1000000"),
        (True, None, "got True"),
        (10, "drop=nan", "[0, 0.5]"),
        (10, "delay=1e9", "0..10000 ms"),
    ],
)
def test_sil_library_call_validates_before_any_work(tmp_path, steps, inject, words):
    from dobgen.verify.sil.run import sil

    out = tmp_path / "o"
    with pytest.raises(ValueError) as e:
        sil(
            [str(tmp_path)], steps, inject, "auto", str(out)
        )  # tmp_path is no codegen dir: not reached
    assert words in str(e.value) and not out.exists()


def test_threads_option_and_env_are_validated():
    r = _cli("--threads", "many", "design", SPECS / "dcmotor_targets.toml")
    assert r.returncode == 2 and "--threads: expected a whole number of threads" in r.stderr
    r = _cli("design", SPECS / "dcmotor_targets.toml", env={"DOBGEN_THREADS": "-3"})
    assert r.returncode == 2 and "DOBGEN_THREADS: expected 0..1024 threads" in r.stderr


def test_limited_threads_pins_blas_to_one(monkeypatch):
    from threadpoolctl import threadpool_info

    from dobgen.app.threads import limited_threads, thread_count

    monkeypatch.delenv("DOBGEN_THREADS", raising=False)
    assert thread_count() == 1 and thread_count("auto") is None and thread_count(0) is None
    monkeypatch.setenv("DOBGEN_THREADS", "3")
    assert thread_count() == 3
    with limited_threads(1):
        blas = [p for p in threadpool_info() if p["user_api"] == "blas"]
        assert blas and all(p["num_threads"] == 1 for p in blas)


def _design_json(tmp_path, hdd_design, edit):
    from dobgen.pipeline.design_json import design_to_dict

    d = design_to_dict(hdd_design)
    text = edit(d, json.dumps(d, indent=1))
    p = tmp_path / "design.json"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "edit, words",
    [
        (
            lambda d, t: t.replace(
                f'"sample_rate_hz": {d["sample_rate_hz"]}', '"sample_rate_hz": NaN'
            ),
            "not valid JSON: NaN is not a JSON number",
        ),
        (
            lambda d, t: json.dumps(
                {
                    **d,
                    "systems": {
                        **d["systems"],
                        "C_DO_d": {**d["systems"]["C_DO_d"], "A": [["NaN"]]},
                    },
                }
            ),
            "systems.C_DO_d.A[0][0] must be a finite number, got 'NaN'",
        ),
        (
            lambda d, t: json.dumps(
                {**d, "systems": {**d["systems"], "P_d": {**d["systems"]["P_d"], "B": [[1.0]]}}}
            ),
            "systems.P_d.B must have",
        ),
        (
            lambda d, t: json.dumps({**d, "name": "x" * 300}),
            "name: the name is 300 characters long",
        ),
        (
            lambda d, t: json.dumps({**d, "name": "dob_rows"}),
            "collides with dobgen's runtime and generated files",
        ),
        (
            lambda d, t: json.dumps({k: v for k, v in d.items() if k != "systems"}),
            "systems is missing",
        ),
        (
            lambda d, t: json.dumps({**d, "input_full_scale": -1}),
            "input_full_scale must be positive",
        ),
    ],
)
def test_hostile_design_json_is_refused(tmp_path, hdd_design, edit, words):
    from dobgen.errors import CodegenError
    from dobgen.pipeline.design_json import load_design_json

    p = _design_json(tmp_path, hdd_design, edit)
    with pytest.raises(CodegenError) as e:
        load_design_json(p)
    assert words in str(e.value)


def test_cli_codegen_of_a_nan_design_json_fails_cleanly(tmp_path, hdd_design):
    p = _design_json(
        tmp_path,
        hdd_design,
        lambda d, t: t.replace(f'"sample_rate_hz": {d["sample_rate_hz"]}', '"sample_rate_hz": NaN'),
    )
    out = tmp_path / "c"
    r = _cli("codegen", p, "--format", "q31", "--out", out)
    assert r.returncode == 4 and "NaN is not a JSON number" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
    p.write_bytes(b"\xff\xfe{")
    r = _cli("codegen", p, "--format", "q31", "--out", out)
    assert r.returncode == 4 and "not a text (UTF-8) file" in r.stderr and not out.exists()


def test_internal_errors_are_one_clear_line_without_traceback():
    from dobgen.cli import common_options, run

    @click.command()
    @common_options
    def boom():
        run(lambda: 1 / 0)

    r = CliRunner().invoke(boom, [])
    assert r.exit_code == 1
    assert "dobgen: internal error: ZeroDivisionError: division by zero" in r.output
    assert "re-run with --verbose" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(boom, ["--verbose"])
    assert r.exit_code == 1 and "Traceback" in r.output  # the detail is there when asked for


def test_exit_codes_are_documented():
    from dobgen.errors import EXIT_CODES

    text = (ROOT / "docs" / "cli.md").read_text()
    sec = text[text.index("## Exit codes") :]
    for code in EXIT_CODES:
        assert f"| {code} |" in sec, code
    assert len(set(EXIT_CODES)) == len(EXIT_CODES) == 11
    assert "docs/cli.md" in (ROOT / "README.md").read_text()  # the README links the table


def test_strict_design_names_every_doubt_and_exits_10(tmp_path):
    """The terminal says what the report knows: the certificate's verdict counts and the
    outer-loop targets the loop that runs misses; --strict turns them into exit 10."""
    from dobgen.errors import EXIT_STRICT

    out = tmp_path / "o"
    r = _cli("design", SPECS / "dcmotor_targets.toml", "--out", out, "--strict", timeout=300)
    d = json.loads((out / "design.json").read_text())  # written all the same
    verdicts = [v["verdict"] for v in d["certificate"]["verdicts"]]
    counts = ", ".join(f"{verdicts.count(v)} {v}" for v in ("yes", "no", "not established"))
    assert f"dobgen: certificate: {counts}" in r.stdout
    for v in d["certificate"]["verdicts"]:
        if v["verdict"] != "yes":
            assert v["check"] in r.stdout
    ot = d["metrics"]["sampled"]["checks"]["outer_targets"]
    names = {"fc_hz": "fc", "gm_db": "GM", "pm_deg": "PM", "ms_db": "Ms"}
    if ot["missed"]:
        line = [ln for ln in r.stdout.splitlines() if "targets missed on the loop that runs" in ln]
        assert len(line) == 1
        for k in ot["targets"]:
            assert (f"{names[k]} " in line[0]) == (k in ot["missed"]), k
        assert f"fc {ot['sampled']['fc_hz']:.1f} Hz" in line[0] or "fc_hz" not in ot["missed"]
    loop_checks = d["metrics"]["sampled"]["checks"]
    loop_bad = [k for k in ("ms_without", "ms_with", "pes") if loop_checks[k]["verdict"] != "yes"]
    labels = {"ms_without": "Ms without the DO", "ms_with": "Ms with the DO", "pes": "PES variance"}
    for k in loop_bad:  # a loop check not established is a warning line of its own
        assert f"dobgen: warning: loop check not established: {labels[k]}" in r.stdout
    doubtful = bool(ot["missed"]) or any(v != "yes" for v in verdicts) or bool(loop_bad)
    assert r.returncode == (EXIT_STRICT if doubtful else 0), r.stderr
    assert EXIT_STRICT == 10 and "Traceback" not in r.stderr


def test_bad_spec_exit_code_differs_from_usage():
    r = _cli("design", EXAMPLES / "does_not_exist.toml")
    assert r.returncode == 8 and "cannot read" in r.stderr
    r = _cli("design")
    assert r.returncode == 2 and "Missing argument" in r.stderr


def test_sil_bus_phase_reports_a_step_bar():
    """The SIL step loop reports a bar to the installed reporter (terminal, native bus)."""
    import numpy as np

    from dobgen.app.progress import RecordingReporter, reporting
    from dobgen.verify.sil.harness import run_bus_phase

    class Plant:
        A, B, x = np.array([[0.5]]), np.array([1.0]), np.zeros(1)

        def reset(self):
            self.x = np.zeros(1)

        def output(self):
            return float(self.x[0])

        def quantize_y(self, y):
            return int(round(y * 1000))

        def u_physical(self, u):
            return u / 1000.0

    class Node:
        returncode = None

        def poll(self):
            return None

    class Link:  # an echoing node: u = -y
        node, early, last = Node(), set(), 0

        def send_sensor(self, k, yq, res):
            self.last = -yq

        def recv_reply(self, k, res):
            return (0, self.last & 0xFFFFFFFF, 0)

    rec = RecordingReporter()
    with reporting(rec):
        res = run_bus_phase(Link(), {"format": "q31", "delay": 0}, Plant(), np.ones(250), 250)
    assert len(res.u) == 250 and not res.missing
    assert rec.events[0] == ("bar", "SIL steps over the bus (q31)", 250)
    assert rec.events[1:] == [("advance", 100), ("advance", 100), ("bar_end",)]


def test_console_reporter_shows_stages_and_detail_only_when_asked():
    import io

    from dobgen.app import progress

    for show, verbose in ((False, False), (True, False), (False, True)):
        buf = io.StringIO()
        with progress.reporting(progress.ConsoleReporter(show, verbose, stream=buf)):
            progress.stage("LMI synthesis")
            progress.detail("stage 1: optimal")
            with progress.bar("search", total=3) as advance:
                advance()
        text = buf.getvalue()
        assert ("LMI synthesis" in text) == (show or verbose)
        assert ("detail: stage 1: optimal" in text) == verbose
        assert ("dobgen: search" in text) == (show or verbose)
    # library default: nothing printed, nothing raised
    progress.stage("x")
    progress.detail("y")
    with progress.bar("z", 2) as advance:
        advance(2)


def test_collect_warnings_counts_numerical_warnings_once_each_kind():
    import warnings

    from scipy.linalg import LinAlgWarning

    from dobgen.app import progress

    rec = progress.RecordingReporter()
    with progress.reporting(rec), progress.collect_warnings() as got:
        for _ in range(3):
            warnings.warn("Solution may be inaccurate.", UserWarning, stacklevel=1)
        warnings.warn("ill-conditioned matrix", LinAlgWarning, stacklevel=1)
        warnings.warn("old API", DeprecationWarning, stacklevel=1)
    assert got.count == 4 and len(got.messages) == 2
    assert got.summary() == (
        "numerical warnings caught: 'UserWarning: Solution may be inaccurate.' and 1 other kind(s)"
    )
    assert [e for e in rec.events if e[0] == "detail"] == [
        ("detail", "UserWarning: Solution may be inaccurate."),
        ("detail", "LinAlgWarning: ill-conditioned matrix"),
    ]


def test_example_copies_a_spec_with_its_data_and_lists_the_rest(tmp_path):
    """`dobgen example NAME` writes the shipped files byte for byte into a new folder."""
    r = _cli("example")
    assert r.returncode == 0
    listed = [ln.split()[0] for ln in r.stdout.splitlines() if ln.strip()]
    shipped = sorted(p.stem for p in EXAMPLES.iterdir() if p.suffix in (".toml", ".ipynb"))
    assert listed == shipped
    out = tmp_path / "frd"
    r = _cli("example", "hdd_frd", "--out", out)
    assert r.returncode == 0, r.stderr
    for f in ("hdd_frd.toml", "hdd_frd.csv"):  # the spec and the data file it names
        assert (out / f).read_bytes() == (EXAMPLES / f).read_bytes()
    from dobgen.spec.parse import load_spec

    assert load_spec(out / "hdd_frd.toml").plant_frd.path == str((out / "hdd_frd.csv").resolve())
    r = _cli("example", "quickstart", "--out", tmp_path / "q")  # the notebook and its spec
    assert r.returncode == 0 and (tmp_path / "q" / "hdd.toml").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    r = _cli("example", "hdd", "--out", mine)  # a folder dobgen did not write: refused
    assert r.returncode == 9 and (mine / "notes.txt").read_text() == "keep"
    r = _cli("example", "nope", "--out", tmp_path / "n")
    assert r.returncode == 2 and "hdd_discrete" in r.stderr and not (tmp_path / "n").exists()


def test_codegen_multi_options_are_checked_before_work(tmp_path):
    from dobgen.cli.multi import parse_realization
    from dobgen.errors import UsageError

    assert parse_realization("sos") == "sos"
    assert parse_realization("do=modal, default=sos") == {"do": "modal", "default": "sos"}
    with pytest.raises(UsageError):
        parse_realization("do=modal,oops")
    (tmp_path / "do.npz").write_bytes(b"not an npz")
    r = _cli(
        "codegen-multi",
        "hdd_dual_stage",
        "--format",
        "q31",
        "--out",
        tmp_path / "o",
        "--do",
        tmp_path / "do.npz",
    )
    assert r.returncode == 4 and "--do" in r.stderr and not (tmp_path / "o").exists()
    r = _cli("codegen-multi", "hdd_dual_stage", "--format", "q15", "--out", tmp_path / "o")
    assert r.returncode == 2  # the multirate C is float32 or q31


def test_codegen_of_a_spec_says_design_it_first(tmp_path):
    r = _cli("codegen", EXAMPLES / "hdd.toml", "--format", "q31", "--out", tmp_path / "c")
    assert r.returncode == 4 and "design it first" in r.stderr and "dobgen design" in r.stderr
    assert not (tmp_path / "c").exists()
