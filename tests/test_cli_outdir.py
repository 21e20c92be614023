"""Output directories never lose a user's file (issue 10 item 1)."""
import json
import os
import stat
import subprocess
import sys

import pytest

from dobgen.errors import OutputError
from dobgen.app.outdir import MARKER, prepare_output

from conftest import ROOT

SPECS = ROOT / "tests" / "specs"


def _write(od, files):
    with od.staging() as tmp:
        for n, text in files.items():
            (tmp / n).parent.mkdir(parents=True, exist_ok=True)
            (tmp / n).write_text(text)


def _cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "dobgen.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def test_new_directory_gets_normal_permissions_and_a_marker(tmp_path):
    out = tmp_path / "a" / "b"
    _write(prepare_output(out, "design"), {"design.json": "{}\n", "sub/x.txt": "x"})
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~_umask()
    assert stat.S_IMODE((out / "design.json").stat().st_mode) == 0o666 & ~_umask()
    marker = json.loads((out / MARKER).read_text())
    assert sorted(marker["files"]) == ["design.json", "sub/x.txt"]
    assert marker["files"]["design.json"]["by"] == "design"
    assert [p.name for p in tmp_path.iterdir()] == ["a"]  # no staging directory left behind


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_non_empty_foreign_directory_is_refused_and_untouched(tmp_path):
    (tmp_path / "thesis.tex").write_text("years of work")
    with pytest.raises(OutputError, match="not empty and was not written by dobgen.*thesis.tex.*--force"):
        prepare_output(tmp_path, "design")
    assert [p.name for p in tmp_path.iterdir()] == ["thesis.tex"]


def test_force_adds_files_but_never_overwrites_or_deletes_user_files(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "report.md").write_text("my own report")
    od = prepare_output(tmp_path, "design", force=True)
    with pytest.raises(OutputError, match="refusing to overwrite.*report.md.*did not write"):
        _write(od, {"design.json": "{}", "report.md": "dobgen's"})
    # nothing was moved: all-or-nothing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "report.md"]
    assert (tmp_path / "report.md").read_text() == "my own report"
    _write(od, {"design.json": "{}"})
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert (tmp_path / "design.json").exists() and (tmp_path / MARKER).exists()


def test_rerun_replaces_only_its_own_files_and_keeps_other_producers_and_edits(tmp_path):
    out = tmp_path / "o"
    _write(prepare_output(out, "design"), {"design.json": "1", "old_plot.png": "p"})
    _write(prepare_output(out, "codegen"), {"hdd_q31.c": "c"})
    (out / "my_notes.md").write_text("user file in a dobgen directory")
    _write(prepare_output(out, "design"), {"design.json": "2"})
    assert (out / "design.json").read_text() == "2"
    assert not (out / "old_plot.png").exists()           # stale output of the same producer
    assert (out / "hdd_q31.c").read_text() == "c"        # another producer's file stays
    assert (out / "my_notes.md").read_text() == "user file in a dobgen directory"
    # a dobgen file the user edited is theirs now: never overwritten
    (out / "design.json").write_text("edited by hand")
    with pytest.raises(OutputError, match="changed since dobgen wrote it"):
        _write(prepare_output(out, "design"), {"design.json": "3"})
    assert (out / "design.json").read_text() == "edited by hand"


def test_failure_inside_the_block_leaves_no_output(tmp_path):
    out = tmp_path / "new" / "parents" / "o"
    with pytest.raises(RuntimeError):
        with prepare_output(out, "design").staging() as tmp:
            (tmp / "half.json").write_text("{")
            raise RuntimeError("design failed")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bad, words", [("file/out", "is a file, not a directory"),
                                        ("file", "exists and is not a directory")])
def test_impossible_targets_are_refused(tmp_path, bad, words):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match=words):
        prepare_output(tmp_path / bad, "design")


def test_unwritable_target_is_refused_before_work():
    with pytest.raises(OutputError, match="not writable"):
        prepare_output("/proc/dobgen-out", "design")


def test_cli_spec_folder_as_out_keeps_the_spec(tmp_path):
    spec = tmp_path / "dcmotor.toml"
    spec.write_text((SPECS / "dcmotor_targets.toml").read_text())
    r = _cli("design", spec, "--out", tmp_path)
    assert r.returncode == 9, r.stderr
    assert "refusing to write into" in r.stderr and "dcmotor.toml" in r.stderr
    assert "Traceback" not in r.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["dcmotor.toml"]
    assert spec.read_text() == (SPECS / "dcmotor_targets.toml").read_text()


@pytest.mark.parametrize("out, words", [("/proc/dobgen-x", "not writable"), ("FILE/sub", "is a file")])
def test_cli_impossible_out_fails_before_the_design(tmp_path, out, words):
    f = tmp_path / "FILE"
    f.write_text("x")
    out = out.replace("FILE", str(f))
    r = _cli("design", SPECS / "dcmotor_targets.toml", "--out", out)
    assert r.returncode == 9 and words in r.stderr and "Traceback" not in r.stderr
    assert "LMI" not in r.stdout + r.stderr  # refused before any solve


def test_cli_codegen_refuses_a_foreign_directory(tmp_path):
    (tmp_path / "keep.c").write_text("int main(void) { return 0; }\n")
    r = _cli("codegen", tmp_path / "missing.json", "--format", "q31", "--out", tmp_path)
    assert r.returncode == 9 and "refusing to write into" in r.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["keep.c"]
