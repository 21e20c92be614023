"""Output directories never lose a user's file and cannot be turned against their user."""

import json
import os
import stat
import subprocess
import sys
import time

import pytest

from conftest import ROOT
from dobgen.app.outdir import (
    MARKER,
    STAGING_PREFIX,
    checked_folder,
    path_component,
    prepare_output,
    scratch_dir,
    write_file,
)
from dobgen.errors import OutputError

SPECS = ROOT / "tests" / "specs"


def _write(od, files):
    with od.staging() as tmp:
        for n, text in files.items():
            (tmp / n).parent.mkdir(parents=True, exist_ok=True)
            (tmp / n).write_text(text)


def _cli(*args, timeout=240):  # refusals take the start-up time (7-12 s at load 16): a hang guard
    return subprocess.run(
        [sys.executable, "-m", "dobgen.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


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
    with pytest.raises(
        OutputError, match="not empty and was not written by dobgen.*thesis.tex.*--force"
    ):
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
    assert not (out / "old_plot.png").exists()  # stale output of the same producer
    assert (out / "hdd_q31.c").read_text() == "c"  # another producer's file stays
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


@pytest.mark.parametrize(
    "bad, words",
    [("file/out", "is a file, not a directory"), ("file", "exists and is not a directory")],
)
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


@pytest.mark.parametrize(
    "out, words", [("/proc/dobgen-x", "not writable"), ("FILE/sub", "is a file")]
)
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


# ---------------------------------------------------------------------------
# the marker is a claim to verify; no link inside the folder is ever followed


def _sentinel(tmp_path):
    s = tmp_path / "sentinel"
    s.mkdir()
    (s / "precious.txt").write_text("keep me")
    return s


def _snapshot(d):
    return sorted(
        (str(p.relative_to(d)), p.lstat().st_mtime_ns, p.read_bytes() if p.is_file() else b"")
        for p in d.rglob("*")
    )


def _sha(text):
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()


@pytest.mark.parametrize(
    "name", ["../sentinel/precious.txt", "{abs}", "a/../../x", "./x", "a//b", "a\\..\\b", "x\n", ""]
)
def test_a_marker_listing_a_path_outside_the_folder_is_refused(tmp_path, name):
    sent = _sentinel(tmp_path)
    before = _snapshot(sent)
    out = tmp_path / "o"
    out.mkdir()
    name = name.replace("{abs}", str(sent / "precious.txt"))
    files = {name: {"by": "design", "sha256": _sha("keep me")}}
    (out / MARKER).write_text(json.dumps({"kind": "dobgen-output", "files": files}))
    with pytest.raises(OutputError, match="marker"):
        _write(prepare_output(out, "design"), {"design.json": "{}"})
    assert _snapshot(sent) == before
    assert sorted(p.name for p in out.iterdir()) == [MARKER]


@pytest.mark.parametrize("kind", ["symlink", "directory", "fifo", "huge", "binary", "deep"])
def test_a_marker_that_is_not_a_small_json_file_is_refused_without_leftovers(tmp_path, kind):
    sent = _sentinel(tmp_path)
    before = _snapshot(sent)
    out = tmp_path / "o"
    out.mkdir()
    m = out / MARKER
    if kind == "symlink":
        m.symlink_to(sent / "precious.txt")
    elif kind == "directory":
        m.mkdir()
    elif kind == "fifo":
        os.mkfifo(m)
    elif kind == "huge":
        m.write_text(" " * (2 << 20) + "{}")
    elif kind == "binary":
        m.write_bytes(b"\xff\xfe{")
    else:
        m.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(OutputError, match="marker"):
        _write(prepare_output(out, "design"), {"design.json": "{}"})
    assert _snapshot(sent) == before
    assert sorted(p.name for p in out.iterdir()) == [MARKER]  # no staging folder, no temporary


def test_a_symlinked_subfolder_is_never_written_through_or_deleted_through(tmp_path):
    sent = _sentinel(tmp_path)
    out = tmp_path / "o"
    _write(prepare_output(out, "design"), {"sub/a.txt": "1", "old.txt": "o"})
    # a tampered folder: sub -> sentinel, and the marker claims sentinel's file as its own
    import shutil

    shutil.rmtree(out / "sub")
    (out / "sub").symlink_to(sent)
    marker = json.loads((out / MARKER).read_text())
    marker["files"]["sub/precious.txt"] = {"by": "design", "sha256": _sha("keep me")}
    (out / MARKER).write_text(json.dumps(marker))
    before = _snapshot(sent)
    with pytest.raises(OutputError, match="sub/a.txt"):
        _write(prepare_output(out, "design"), {"sub/a.txt": "2"})
    assert _snapshot(sent) == before
    # writing other names works, and the stale claim through the link deletes nothing
    _write(prepare_output(out, "design"), {"new.txt": "n"})
    assert _snapshot(sent) == before and (out / "new.txt").read_text() == "n"


def test_a_symlink_in_place_of_a_file_dobgen_writes_is_refused(tmp_path):
    sent = _sentinel(tmp_path)
    out = tmp_path / "o"
    _write(prepare_output(out, "design"), {"design.json": "1"})
    (out / "design.json").unlink()
    (out / "design.json").symlink_to(sent / "precious.txt")
    before = _snapshot(sent)
    with pytest.raises(OutputError, match="symbolic link"):
        _write(prepare_output(out, "design"), {"design.json": "2"})
    assert _snapshot(sent) == before and (out / "design.json").is_symlink()


def test_a_symlinked_marker_temporary_or_staging_name_is_not_followed(tmp_path):
    sent = _sentinel(tmp_path)
    out = tmp_path / "o"
    _write(prepare_output(out, "design"), {"design.json": "1"})
    for n in (MARKER + ".tmp", STAGING_PREFIX + "x", STAGING_PREFIX + "x.tmp"):
        (out / n).symlink_to(sent / "precious.txt")
    (tmp_path / (STAGING_PREFIX + "y")).symlink_to(sent)
    before = _snapshot(sent)
    _write(prepare_output(out, "design"), {"design.json": "2"})
    _write(prepare_output(tmp_path / "new", "design"), {"design.json": "3"})
    assert _snapshot(sent) == before
    assert (out / "design.json").read_text() == "2" and (tmp_path / "new" / "design.json").exists()


def test_codegen_folder_helpers_refuse_links_and_special_files(tmp_path):
    sent = _sentinel(tmp_path)
    before = _snapshot(sent)
    c = tmp_path / "c"
    c.mkdir()
    (c / "model.json").write_text("{}")
    assert checked_folder(c) == c.resolve()
    (c / "pil").symlink_to(sent)
    with pytest.raises(OutputError, match="symbolic link"):
        checked_folder(c)
    with pytest.raises(OutputError, match="symbolic link or not a directory"):
        scratch_dir(c, "pil/m4f")
    with pytest.raises(OutputError, match="symbolic link or not a directory"):
        write_file(c, "pil/report.md", "x")
    (c / "pil").unlink()
    os.mkfifo(c / "build")
    with pytest.raises(OutputError, match="FIFO"):
        checked_folder(c)
    (c / "build").unlink()
    (c / "pil_report.md").symlink_to(sent / "precious.txt")
    write_file(c, "pil_report.md", "report")  # replaces the link, never writes its target
    assert (c / "pil_report.md").read_text() == "report" and not (c / "pil_report.md").is_symlink()
    d = scratch_dir(c, "pil/m4f")
    (d / "x.o").write_text("o")
    assert list(scratch_dir(c, "pil/m4f").iterdir()) == []
    assert _snapshot(sent) == before


@pytest.mark.parametrize(
    "name", ["../x", "a/b", "/etc/passwd", "..", ".hidden", "-rf", "a b", "", None, "x" * 129, "é"]
)
def test_names_from_input_files_are_single_safe_components(name):
    with pytest.raises(OutputError, match="cannot be used as a file name"):
        path_component(name, "controller prefix")
    assert path_component("hdd_discrete_q31", "prefix") == "hdd_discrete_q31"


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGHUP"])
def test_a_signal_while_staging_cleans_up_like_a_failure(tmp_path, sig):
    import signal

    out = tmp_path / "new" / "o"
    if signal.getsignal(getattr(signal, sig)) == signal.SIG_IGN:  # under nohup: ignored,
        with prepare_output(out, "design").staging() as tmp:  # as the caller asked
            (tmp / "half.json").write_text("{")
            os.kill(os.getpid(), getattr(signal, sig))
        assert (out / "half.json").exists()
        return
    with pytest.raises(KeyboardInterrupt):  # Terminated is a KeyboardInterrupt
        with prepare_output(out, "design").staging() as tmp:
            (tmp / "half.json").write_text("{")
            os.kill(os.getpid(), getattr(signal, sig))
            # another thread of the process (pytest-xdist's) may take the delivery and, on a
            # loaded host, set Python's flag only later: wait for the handler, interruptibly
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                time.sleep(0.01)
            raise AssertionError("the signal did not interrupt the write")
    assert list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # handlers restored


def test_a_signal_caught_earlier_in_the_process_does_not_end_a_later_write(tmp_path):
    """An interrupted call (a notebook's Ctrl-C) leaves nothing that stops the next one."""
    import signal

    with pytest.raises(KeyboardInterrupt):
        with prepare_output(tmp_path / "a", "design").staging():
            os.kill(os.getpid(), signal.SIGINT)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                time.sleep(0.01)
    with prepare_output(tmp_path / "b", "design").staging() as tmp:
        (tmp / "x.json").write_text("{}")
    assert (tmp_path / "b" / "x.json").read_text() == "{}"
    assert not (tmp_path / "a").exists()


def test_a_hard_link_to_a_user_file_is_replaced_not_written_through(tmp_path):
    sent = _sentinel(tmp_path)
    out = tmp_path / "o"
    _write(prepare_output(out, "design"), {"design.json": "keep me", "old.txt": "keep me"})
    for n in ("design.json", "old.txt"):  # same content, so the marker's hashes still match
        (out / n).unlink()
        os.link(sent / "precious.txt", out / n)
    before = _snapshot(sent)
    _write(prepare_output(out, "design"), {"design.json": "new"})
    assert (out / "design.json").read_text() == "new" and not (out / "old.txt").exists()
    assert _snapshot(sent) == before  # the rename replaced the entry; unlink removed only the link
