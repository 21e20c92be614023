"""Hostile inputs through every command: the same classes as test_hostile.py, command by command.

Every command that writes ``--out`` (design, codegen, example, tradeoff, verify, sweep, sil,
codegen-multi) refuses a marker that lists a path outside its folder before any work; a
folder re-written by the same command replaces its own files (never writes through a link, a
FIFO or a hard link to a user's file); the folders ``test``, ``sil``, ``pil`` and ``prove``
work in are checked for links, special files and a tampered model.json before any build;
non-regular files given to ``verify`` and ``codegen-multi`` are refused at once; SIGTERM
during ``codegen`` cleans up like a failure.  Each case asserts the specific exit code, no
traceback, no hang and nothing touched outside ``--out`` (tests/hostile.py).

A case whose fix is pending in a module owned elsewhere is a strict xfail naming the module.
"""

import json
import os
import signal

import pytest

from conftest import ROOT
from dobgen.app.outdir import MARKER
from hostile import (
    SPECS,
    built,
    copy_codegen,
    dobgen,
    model_edit,
    refused,
    sha256_of,
    signal_outcome,
    signal_when_staging,
    special_file,
    watched,
    write_json,
)

__all__ = ["built", "watched"]  # fixtures used here

SPEC = SPECS / "dcmotor_targets.toml"


# ---------------------------------------------------------------------------
# every command with --out: a marker listing a path outside the folder is refused before work


def _argv(command: str, built, out) -> list:
    design_json = built / "design" / "design.json"
    return {
        "design": ["design", SPEC, "--out", out],
        "codegen": ["codegen", design_json, "--format", "q31", "--out", out],
        "example": ["example", "hdd", "--out", out],
        "tradeoff": ["tradeoff", SPEC, "--out", out],
        "verify": ["verify", ROOT / "examples" / "hdd_population.toml", "--no-sim", "--out", out],
        "sweep": ["sweep", SPEC, "--grid", "weight.base.bandwidth_hz=20,30", "--out", out],
        "sil": ["sil", built / "c", "--steps", "10", "--out", out],
        "codegen-multi": ["codegen-multi", "hdd_dual_stage", "--format", "q31", "--out", out],
    }[command]


@pytest.mark.parametrize(
    "command",
    ["design", "codegen", "example", "tradeoff", "verify", "sweep", "sil", "codegen-multi"],
)
def test_every_command_refuses_a_marker_listing_a_path_outside_its_folder(built, watched, command):
    target = watched.sentinel / "precious.txt"
    watched.out.mkdir()
    entry = {"by": command.split("-")[0], "sha256": sha256_of(target)}
    write_json(
        watched.out / MARKER,
        {"kind": "dobgen-output", "files": {"../sentinel/precious.txt": entry}},
    )
    watched.freeze()
    r = dobgen(*_argv(command, built, watched.out))
    refused(r, 9, MARKER, "choose another --out")
    watched.unchanged()
    assert target.read_text() == "years of work\n"
    assert sorted(p.name for p in watched.out.iterdir()) == [MARKER]


# ---------------------------------------------------------------------------
# a re-run replaces its own files: never through a link, a FIFO or a hard link


def _example(watched):
    r = dobgen("-q", "example", "hdd", "--out", watched.out)
    assert r.returncode == 0, r.stderr
    return watched.out / "hdd.toml"


@pytest.mark.parametrize("kind", ["symlink", "fifo"])
def test_a_rerun_refuses_a_link_or_fifo_in_place_of_its_own_file(watched, kind):
    own = _example(watched)
    own.unlink()
    if kind == "symlink":
        own.symlink_to(watched.sentinel / "precious.txt")
    else:
        os.mkfifo(own)
    watched.freeze()
    r = dobgen("example", "hdd", "--out", watched.out)
    refused(r, 9, "hdd.toml", "symbolic link" if kind == "symlink" else "not a regular file")
    watched.unchanged()
    assert own.is_symlink() if kind == "symlink" else not own.is_file()


def test_a_rerun_replaces_a_hard_link_instead_of_writing_into_the_users_file(watched):
    own = _example(watched)
    own.unlink()
    target = watched.sentinel / "precious.txt"
    os.link(target, own)  # the marker's hash now matches the user's file: dobgen's by claim
    data = json.loads((watched.out / MARKER).read_text())
    data["files"]["hdd.toml"]["sha256"] = sha256_of(target)
    write_json(watched.out / MARKER, data)
    watched.freeze()
    r = dobgen("-q", "example", "hdd", "--out", watched.out)
    assert r.returncode == 0, r.stderr
    assert target.read_text() == "years of work\n" and os.stat(target).st_nlink == 1
    watched.unchanged()
    assert own.read_text() == (ROOT / "examples" / "hdd.toml").read_text()


# ---------------------------------------------------------------------------
# folders that test, sil, pil and prove work in: checked before any build


def test_dobgen_test_refuses_a_fifo_in_its_folder_at_once(built, watched):
    cdir = copy_codegen(built, watched.out)
    os.mkfifo(cdir / "build")
    watched.freeze()
    r = dobgen("test", cdir)
    refused(r, 9, "build", "not a regular file")
    watched.unchanged()


def test_dobgen_test_runs_a_fresh_build_not_a_planted_binary(built, watched):
    cdir = copy_codegen(built, watched.out)
    (cdir / "build").mkdir()
    planted = cdir / "build" / "test_dcmotor_q31"
    planted.write_text("#!/bin/sh\necho PLANTED; echo '1 Tests 0 Failures 0 Ignored'\n")
    planted.chmod(0o755)
    os.utime(planted, (4e9, 4e9))  # newer than every source: make would not rebuild it
    watched.freeze()
    r = dobgen("test", cdir, timeout=600)
    assert r.returncode == 0, r.stderr + r.stdout
    assert "PLANTED" not in r.stdout + r.stderr  # the generated suite ran, not the planted one
    assert planted.read_bytes()[:4] == b"\x7fELF"  # rebuilt from the folder's sources
    watched.unchanged()


def test_sil_refuses_a_link_in_its_folder_before_any_build(built, watched):
    cdir = copy_codegen(built, watched.out)
    (cdir / "build").symlink_to(watched.sentinel)
    watched.freeze()
    r = dobgen("sil", cdir, "--transport", "native", "--steps", "10")
    refused(r, 9, "symbolic link")
    watched.unchanged()
    assert not (watched.sentinel / "sil_node").exists()


def test_sil_removes_its_work_folder_when_the_run_fails(built, watched, tmp_path_factory):
    cdir = copy_codegen(built, watched.out)
    tmp = tmp_path_factory.mktemp("tmpdir")  # outside the watched folder: its mtime changes
    watched.freeze()
    r = dobgen("sil", cdir, "--transport", "native", "--steps", "10", env={"TMPDIR": str(tmp)})
    assert r.returncode in (0, 5), r.stderr  # 5 where the kernel has no SocketCAN
    refused(r, r.returncode)
    assert not list(tmp.iterdir())  # jobs, results and DBC files gone on every exit
    watched.unchanged()


@pytest.mark.parametrize("command", ["sil", "pil"])
def test_sil_and_pil_refuse_a_tampered_model_json_before_any_build(built, watched, command):
    cdir = copy_codegen(built, watched.out)
    model_edit(cdir, lambda m: m.update(fs=1e300))
    watched.freeze()
    args = ["--steps", "10", "--transport", "native"] if command == "sil" else ["--target", "m0"]
    r = dobgen(command, cdir, *args)
    refused(r, 5, "model.json", "fs")
    watched.unchanged()
    assert not (cdir / "build").exists() and not (cdir / "pil").exists()


def test_prove_with_an_unusual_controller_file_name_is_refused(built, watched):
    cdir = copy_codegen(built, watched.out)
    (cdir / "dcmotor_q31_vectors.h").rename(cdir / "odd_vectors.h")
    (cdir / "dcmotor_q31.c").rename(cdir / "odd.c")
    watched.freeze()
    r = dobgen("prove", cdir)
    assert r.returncode in (5, 9), r.stderr
    refused(r, r.returncode)
    watched.unchanged()


@pytest.mark.slow
def test_prove_refuses_a_fifo_in_its_folder_at_once(built, watched):
    cdir = copy_codegen(built, watched.out)
    (cdir / "dcmotor_q31.h").unlink()
    os.mkfifo(cdir / "dcmotor_q31.h")
    watched.freeze()
    r = dobgen("prove", cdir)
    refused(r, 9, "not a regular file")
    watched.unchanged()


# ---------------------------------------------------------------------------
# non-regular and tampered inputs of verify and codegen-multi


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_verify_refuses_a_spec_or_target_that_is_not_a_regular_file(built, watched, kind):
    p = special_file(watched.root, kind, "spec.toml")
    watched.freeze()
    r = dobgen("verify", built / "design" / "design.json", "--spec", p)
    refused(r, 8, "regular file")
    r = dobgen("verify", p, "--spec", SPEC)
    refused(r, 8, "regular file")
    watched.unchanged()


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_tradeoff_refuses_a_spec_that_is_not_a_regular_file_at_once(watched, kind):
    p = special_file(watched.root, kind, "spec.toml")
    watched.freeze()
    r = dobgen("tradeoff", p, "--out", watched.out)
    refused(r, 8, "regular file")
    watched.unchanged()
    assert not watched.out.exists()


def test_sil_refuses_two_folders_of_one_controller_before_any_build(built, watched):
    a = copy_codegen(built, watched.out / "a")
    b = copy_codegen(built, watched.out / "b")
    watched.freeze()
    r = dobgen("sil", a, b, "--steps", "10")
    refused(r, 2, "dcmotor_q31")  # their DBC and candump files would overwrite each other
    watched.unchanged()
    assert not (a / "build").exists() and not (b / "build").exists()


def _npz(path, **kw):
    import numpy as np

    d = {
        "A": np.eye(1) * 0.5,
        "B": np.ones((1, 1)),
        "C": np.ones((2, 1)),
        "D": np.zeros((2, 1)),
        "dt": 1 / 50400,  # the benchmark's ts
    }
    np.savez(path, **{**d, **kw})
    return path


@pytest.mark.parametrize("kind", ["fifo", "nan", "huge"])
def test_codegen_multi_refuses_a_do_file_it_cannot_use(watched, kind):
    import numpy as np

    if kind == "fifo":
        p = special_file(watched.root, "fifo", "do.npz")
    else:
        p = _npz(watched.root / "do.npz", A=np.array([[np.nan if kind == "nan" else 1e300]]))
    watched.freeze()
    args = ["codegen-multi", "hdd_dual_stage", "--format", "q31", "--out", watched.out]
    r = dobgen(*args, "--do", p)
    refused(r, 4, "--do")
    watched.unchanged()
    assert not watched.out.exists()


def test_codegen_multi_refuses_a_problem_with_a_huge_entry(watched):
    g = {"A": [[1e300]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]], "dt": 1e-4}
    f = {"A": [[0.2]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]], "dt": 5e-5}
    p = write_json(
        watched.root / "problem.json",
        {"ts": 1e-4, "m": 2, "channels": ["vcm", "pzt"], "outer": [g, g], "filters": [f, None]},
    )
    watched.freeze()
    r = dobgen("codegen-multi", p, "--format", "q31", "--out", watched.out)
    refused(r, 4, "outer controller")
    watched.unchanged()


# ---------------------------------------------------------------------------
# signals


@pytest.mark.slow
def test_sigterm_during_codegen_leaves_no_output_and_no_leftovers(built, watched):
    watched.freeze()
    args = ["codegen", built / "design" / "design.json", "--format", "q31", "--out", watched.out]
    r = signal_when_staging(watched, args, signal.SIGTERM)
    signal_outcome(r, watched, signal.SIGTERM, ("codegen.json",))


# ---------------------------------------------------------------------------
# the multi-actuator dispatch of verify, sweep and codegen


@pytest.mark.parametrize("command", ["verify", "sweep"])
def test_a_spec_nested_too_deeply_is_a_spec_error_for_the_multi_dispatch(watched, command):
    p = watched.root / "deep.toml"
    p.write_text("a = " + "[" * 100000 + "]" * 100000 + "\n")
    watched.freeze()
    args = ["--grid", "weight.base.bandwidth_hz=20"] if command == "sweep" else []
    r = dobgen(command, p, *args)
    refused(r, 8, "deep.toml", "deep")
    watched.unchanged()


def test_codegen_of_a_multi_actuator_design_json_names_codegen_multi(watched):
    p = write_json(watched.root / "design.json", {"kind": "dobgen-multi-design"})
    watched.freeze()
    r = dobgen("codegen", p, "--format", "q31", "--out", watched.out)
    refused(r, 4, "multi-actuator design", "dobgen codegen-multi")
    watched.unchanged()
    assert not watched.out.exists()


@pytest.mark.slow
def test_a_multi_actuator_sweep_of_a_billion_seed_sets_is_refused_before_work(watched):
    watched.freeze()
    spec = ROOT / "examples" / "hdd_dual_stage.toml"
    r = dobgen("sweep", spec, "--population", 10**9, "--workers", 1)
    assert r.returncode in (2, 8), r.stderr
    refused(r, r.returncode, "population")
    watched.unchanged()
