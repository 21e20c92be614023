"""Hostile inputs through the command line: output folders, links, special files, sizes, signals.

Every case runs ``dobgen`` as a subprocess (tests/hostile.py) and asserts the specific exit
code (never 1, an internal error), no traceback, no hang (a timeout; a FIFO or a device given
as an input file is refused at once) and no file touched outside ``--out``.

Classes here: the ``.dobgen-output`` marker (paths outside the folder, a marker that is a link,
a folder, a FIFO, not JSON, deeply nested), links in place of files dobgen rewrites, links named
like staging folders or temporaries, the folders ``pil``, ``test`` and ``sil`` build in,
non-regular input files, sizes refused before work, malformed addresses, signals.  Tampered
files and malformed specs are in test_hostile_inputs.py; the same classes command by command
(every command with --out, test/sil/pil/prove folders, codegen-multi, the multi dispatch) in
test_hostile_commands.py.

A case whose fix is pending in a module owned elsewhere is a strict xfail naming the module and
the owner: it fails loudly once the fix lands (then the mark goes).  The long sets are marked
``slow``; every class keeps a fast case without the mark.
"""

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from conftest import ROOT
from dobgen.app.outdir import MARKER, STAGING_PREFIX
from hostile import (
    CMD,
    ENV,
    SPECS,
    built,
    copy_codegen,
    dobgen,
    limited_memory,
    model_edit,
    refused,
    sha256_of,
    signal_outcome,
    signal_when_staging,
    special_file,
    wait_for_handler,
    watched,
)

__all__ = ["built", "watched"]  # fixtures used here


# ---------------------------------------------------------------------------
# output folders: the marker is a claim to verify; links are never followed


def _marker(out: Path, files: dict) -> None:
    out.mkdir(exist_ok=True)
    (out / MARKER).write_text(json.dumps({"kind": "dobgen-output", "files": files}))


@pytest.mark.parametrize(
    "listed",
    [
        "../sentinel/precious.txt",
        "ABS",
        "x/../../sentinel/precious.txt",
        "./../sentinel/precious.txt",
    ],
)
def test_a_marker_listing_paths_outside_the_folder_is_refused_before_work(watched, listed):
    target = watched.sentinel / "precious.txt"
    listed = listed.replace("ABS", str(target))
    _marker(watched.out, {listed: {"by": "design", "sha256": sha256_of(target)}})
    watched.freeze()
    r = dobgen("design", SPECS / "dcmotor_targets.toml", "--out", watched.out)
    refused(r, 9, MARKER, "choose another --out")
    assert "LMI" not in r.stdout + r.stderr  # before any solve
    watched.unchanged()
    assert target.read_text() == "years of work\n"


@pytest.mark.parametrize("kind", ["symlink", "directory", "fifo", "not json", "deep"])
def test_a_marker_that_is_not_a_small_json_file_is_refused(watched, kind):
    watched.out.mkdir()
    m = watched.out / MARKER
    if kind == "symlink":
        m.symlink_to(watched.sentinel / "precious.txt")
    elif kind == "directory":
        m.mkdir()
    elif kind == "fifo":
        os.mkfifo(m)
    elif kind == "not json":
        m.write_bytes(b"\xff\xfe not json")
    else:
        m.write_text("[" * 200000 + "]" * 200000)
    watched.freeze()
    r = dobgen("design", SPECS / "dcmotor_targets.toml", "--out", watched.out)
    refused(r, 9, MARKER)
    watched.unchanged()
    assert sorted(p.name for p in watched.out.iterdir()) == [MARKER]


def test_a_link_in_place_of_a_file_dobgen_rewrites_is_refused(built, watched):
    out = copy_codegen(built, watched.out)
    (out / "model.json").unlink()
    (out / "model.json").symlink_to(watched.sentinel / "precious.txt")
    watched.freeze()
    r = dobgen("codegen", built / "design" / "design.json", "--format", "q31", "--out", out)
    refused(r, 9, "model.json (a symbolic link)")
    watched.unchanged()
    assert (out / "model.json").is_symlink()


def test_links_named_like_staging_or_marker_temporaries_are_never_followed(built, watched):
    out = copy_codegen(built, watched.out)
    for n in (MARKER + ".tmp", STAGING_PREFIX + "0", STAGING_PREFIX + "1.tmp"):
        (out / n).symlink_to(watched.sentinel / "precious.txt")
    (watched.root / (STAGING_PREFIX + "2")).symlink_to(watched.sentinel)
    watched.freeze()
    r = dobgen("-q", "codegen", built / "design" / "design.json", "--format", "q31", "--out", out)
    assert r.returncode == 0, r.stderr
    watched.unchanged()
    assert (out / "model.json").is_file() and not (out / "model.json").is_symlink()


def test_a_tampered_codegen_marker_cannot_make_a_rerun_delete_a_user_file(built, watched):
    out = copy_codegen(built, watched.out)
    m = json.loads((out / MARKER).read_text())
    m["files"]["../sentinel/precious.txt"] = {
        "by": "codegen",
        "sha256": sha256_of(watched.sentinel / "precious.txt"),
    }
    (out / MARKER).write_text(json.dumps(m))
    watched.freeze()
    r = dobgen("codegen", built / "design" / "design.json", "--format", "q15", "--out", out)
    refused(r, 9, "../sentinel/precious.txt")
    watched.unchanged()


# ---------------------------------------------------------------------------
# folders other commands build in: dobgen pil, test, sil


def test_pil_never_deletes_or_writes_through_a_link_in_its_folder(built, watched):
    cdir = copy_codegen(built, watched.out)  # the folder the command writes in
    (cdir / "pil").symlink_to(watched.sentinel)
    watched.freeze()
    r = dobgen("pil", cdir, "--target", "m4f")
    refused(r, 9, "symbolic link")
    watched.unchanged()


def test_pil_report_is_not_written_through_a_link(built, watched):
    cdir = copy_codegen(built, watched.out)  # the folder the command writes in
    (cdir / "pil_report.md").symlink_to(watched.sentinel / "precious.txt")
    watched.freeze()
    r = dobgen("pil", cdir, "--target", "m4f")
    refused(r, 9, "pil_report.md is a symbolic link")  # the folder is refused before any build
    watched.unchanged()
    assert (cdir / "pil_report.md").is_symlink() and not (cdir / "pil").exists()


def test_unity_build_refuses_a_link_in_the_folder(built, watched):
    cdir = copy_codegen(built, watched.out)  # the folder the command writes in
    (cdir / "build").symlink_to(watched.sentinel)
    watched.freeze()
    r = dobgen("test", cdir)
    refused(r, 9, "symbolic link")
    watched.unchanged()


def test_pil_with_an_unusual_controller_file_name_is_refused(built, watched):
    cdir = copy_codegen(built, watched.out)  # the folder the command writes in
    (cdir / "dcmotor_q31_vectors.h").rename(cdir / "odd_vectors.h")
    watched.freeze()
    r = dobgen("pil", cdir, "--target", "m4f")
    assert r.returncode in (5, 9), r.stderr
    refused(r, r.returncode)
    watched.unchanged()


def test_sil_refuses_a_traversing_controller_prefix(built, watched):
    cdir = copy_codegen(built, watched.out)  # the folder the command writes in
    evil = os.path.relpath(watched.sentinel / "evil", Path(os.environ.get("TMPDIR", "/tmp")) / "x")
    model_edit(cdir, lambda m: m.update(prefix=evil))
    watched.freeze()
    r = dobgen("sil", cdir, "--transport", "native", "--steps", "10")
    refused(r, 5, "model.json", "prefix")
    watched.unchanged()


# ---------------------------------------------------------------------------
# non-regular and oversized input files: refused at once, never read


@pytest.mark.parametrize("kind", ["fifo", "device", "huge"])
def test_codegen_refuses_a_design_json_that_is_not_a_regular_file(watched, kind):
    p = special_file(watched.root, kind, "design.json")
    watched.freeze()
    r = dobgen("codegen", p, "--format", "q31", "--out", watched.out)
    refused(r, 4, str(p))
    watched.unchanged()


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_spec_that_is_not_a_regular_file_is_refused_at_once(watched, kind):
    p = special_file(watched.root, kind, "spec.toml")
    watched.freeze()
    r = dobgen("design", p, "--out", watched.out, preexec_fn=limited_memory)
    refused(r, 8, "regular file")
    watched.unchanged()


def _frd_spec(root: Path, csv_text: str | None) -> Path:
    d = root / "in"
    d.mkdir(exist_ok=True)
    shutil.copy(ROOT / "examples" / "hdd_frd.toml", d / "spec.toml")
    if csv_text is None:
        os.mkfifo(d / "hdd_frd.csv")
    else:
        (d / "hdd_frd.csv").write_text(csv_text)
    return d / "spec.toml"


def test_an_frd_file_that_is_a_fifo_is_refused_at_once(watched):
    p = _frd_spec(watched.root, None)
    watched.freeze()
    r = dobgen("design", p, "--out", watched.out)
    refused(r, 8, "regular file")
    watched.unchanged()


# ---------------------------------------------------------------------------
# sizes refused before work; malformed addresses


def _values(n: int, scale: float) -> str:
    return ",".join(f"{scale * (k + 1):g}" for k in range(n))


def test_a_sweep_grid_of_a_million_points_is_refused_before_work(watched):
    watched.freeze()
    r = dobgen(
        "sweep",
        SPECS / "dcmotor_targets.toml",
        "--grid",
        "weight.base.bandwidth_hz=" + _values(1000, 0.01),
        "--grid",
        "weight.base.lower_db=" + _values(1000, -0.01),
        "--workers",
        "1",
        "--out",
        watched.out,
    )
    refused(r, 2, "grid")
    watched.unchanged()


@pytest.mark.parametrize(
    "address", ["tcp://localhost:99999999", "tcp://[::1", "::::", "tcp://:0/x?y"]
)
@pytest.mark.slow
def test_a_malformed_scheduler_address_is_a_usage_error(watched, address):
    watched.freeze()
    r = dobgen(
        "sweep",
        SPECS / "dcmotor_targets.toml",
        "--grid",
        "weight.base.bandwidth_hz=20,30",
        "--scheduler",
        address,
    )
    assert r.returncode in (2, 5), r.stderr
    refused(r, r.returncode, "scheduler")
    watched.unchanged()


def test_a_sweep_of_a_non_utf8_spec_is_a_spec_error(watched):
    p = watched.root / "spec.toml"
    p.write_bytes(
        (SPECS / "dcmotor_targets.toml").read_bytes().replace(b"DC motor", b"DC \xff motor")
    )
    watched.freeze()
    r = dobgen("sweep", p, "--grid", "weight.base.bandwidth_hz=20,30")
    refused(r, 8, "UTF-8")
    watched.unchanged()


def test_the_convex_method_at_its_maximum_sizes_is_refused_before_work(watched):
    def edit(t):
        t = t.replace("n_params = 20", "n_params = 200\nn_fir = 200")
        return t.replace("samples = 16", "samples = 100000")

    p = watched.root / "spec.toml"
    p.write_text(edit((ROOT / "examples" / "hdd_population.toml").read_text()))
    watched.freeze()
    r = dobgen("design", p, "--out", watched.out)
    refused(r, 8, "size")
    watched.unchanged()


# ---------------------------------------------------------------------------
# signals: SIGTERM / SIGINT during the write clean up like a failure


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
@pytest.mark.slow
def test_a_signal_during_the_write_leaves_no_output_and_no_leftovers(watched, sig):
    """During the write: exit 128 + signal, nothing written; see hostile.signal_outcome for a
    signal that lands during the final move or after the work. Never exit 0."""
    watched.freeze()
    r = signal_when_staging(
        watched, ["design", SPECS / "dcmotor_targets.toml", "--out", watched.out], sig
    )
    signal_outcome(r, watched, sig, ("design.json", "report.md"))


def test_sigterm_during_design_exits_143_without_leftovers(watched):
    watched.freeze()
    p = subprocess.Popen(
        [*CMD, "design", str(SPECS / "dcmotor_targets.toml"), "--out", str(watched.out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        start_new_session=True,
    )
    wait_for_handler(p.pid, signal.SIGTERM)  # dobgen's run() began (imports can take long)
    time.sleep(3)  # into the design's work
    os.kill(p.pid, signal.SIGTERM)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 143 and "Traceback" not in err, (p.returncode, err)
    watched.unchanged()
    assert not watched.out.exists()


def test_a_sweep_of_a_fifo_spec_is_refused_at_once(watched):
    p = special_file(watched.root, "fifo", "spec.toml")
    watched.freeze()
    r = dobgen("sweep", p, "--grid", "weight.base.bandwidth_hz=20,30")
    refused(r, 8, "regular file")
    watched.unchanged()


@pytest.mark.parametrize(
    "kind",
    [
        "fifo",
        "non-UTF-8",
    ],
)
def test_verify_refuses_a_population_file_that_is_not_a_regular_file(watched, kind):
    if kind == "fifo":
        pop = special_file(watched.root, "fifo", "pop.toml")
    else:
        pop = watched.root / "pop.toml"
        pop.write_bytes(b"# caf\xe9\n[population]\nloop_gain = 0.1\n")
    watched.freeze()
    r = dobgen("verify", SPECS / "dcmotor_targets.toml", "--population", pop, "--no-sim")
    refused(r, 8, "pop.toml")
    watched.unchanged()


def test_verify_of_a_fifo_target_is_refused_at_once(watched):
    p = special_file(watched.root, "fifo", "target")
    watched.freeze()
    r = dobgen("verify", p, "--spec", SPECS / "dcmotor_targets.toml")
    assert r.returncode in (4, 8), r.stderr
    refused(r, r.returncode, "regular file")
    watched.unchanged()
