"""Signals and output folders: a caught signal is never lost, and the exit says what was written.

Each case runs a small command through dobgen's ``run`` in a child process (no design: the
body writes two files through an output folder's staging), so that the moment of the signal
is exact: inside a library that swallows the exception, inside the final move while another
thread takes the delivery, and at every point of a run.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

CHILD = textwrap.dedent(
    """
    import os, signal, sys, threading, time
    import click
    from dobgen.app import outdir
    from dobgen.app.command import run

    out, mode = sys.argv[1], sys.argv[2]

    def body():
        od = outdir.prepare_output(out, "design")
        with od.staging() as tmp:
            (tmp / "design.json").write_text("{}\\n")
            if mode == "swallowed":  # a library that catches everything while it works
                try:
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(0.2)
                except BaseException:
                    pass
            if mode == "slow":
                print("staging", flush=True)
                time.sleep(float(sys.argv[3]))
            (tmp / "report.md").write_text("# report\\n")
        return 0

    if mode == "other-thread":  # the delivery lands while the final move is deferred
        real = os.rename

        def rename(a, b):
            t = threading.Thread(target=os.kill, args=(os.getpid(), signal.SIGTERM))
            t.start()
            t.join()
            real(a, b)
            sum(range(100000))  # bytecode: a pending handler would run here

        outdir.os.rename = rename

    @click.command()
    def main():
        run(body)

    main(args=[])
    """
)


def _child(tmp_path, mode, *extra, **kw):
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(tmp_path / "out"), mode, *map(str, extra)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "DOBGEN_PROGRESS": "0"},
        **kw,
    )


def _complete(out) -> bool:
    """The output folder holds both files and a marker that lists them."""
    marker = json.loads((out / ".dobgen-output").read_text())
    return sorted(marker["files"]) == ["design.json", "report.md"] and (
        (out / "report.md").read_text() == "# report\n"
    )


def _no_leftovers(tmp_path) -> bool:
    return sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_signal_whose_exception_is_swallowed_still_ends_the_run_without_output(tmp_path):
    p = _child(tmp_path, "swallowed")
    out, err = p.communicate(timeout=120)
    assert p.returncode == 143, err
    assert "terminated by SIGTERM; nothing was written" in err
    assert not (tmp_path / "out").exists() and _no_leftovers(tmp_path)


def test_a_signal_delivered_to_another_thread_during_the_move_waits_for_it(tmp_path):
    p = _child(tmp_path, "other-thread")
    out, err = p.communicate(timeout=120)
    assert p.returncode == 143, err
    assert _complete(tmp_path / "out")
    assert f"after writing {tmp_path / 'out'}/ (complete" in err, err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out"]  # no staging left


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
@pytest.mark.parametrize("delay", [0.0, 0.01, 0.019, 0.021, 0.03, 0.1])
def test_a_signal_at_any_moment_of_the_write_exits_128_plus_signal(tmp_path, sig, delay):
    """Sent ``delay`` after the staging folder is written to, around the end of the write and
    the move: exit 128 + signal with nothing written, or with the complete output and saying
    so; after dobgen's work is done (handlers restored) the signal's default action (-signal)
    with the complete output; never exit 0 while the process was alive to receive it."""
    p = _child(tmp_path, "slow", 0.02)
    assert p.stdout.readline() == "staging\n"
    time.sleep(delay)
    alive = os.waitid(os.P_PID, p.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is None
    os.kill(p.pid, sig)
    out, err = p.communicate(timeout=120)
    if not alive:  # ended before the signal: a normal run
        assert p.returncode == 0 and _complete(tmp_path / "out")
        return
    assert p.returncode in (128 + sig, -sig), err
    assert "Traceback" not in err
    if p.returncode == -sig:  # the work was done: killed while the interpreter finalized
        assert _complete(tmp_path / "out") and err == "", err
    elif (tmp_path / "out").exists():
        assert _complete(tmp_path / "out") and "after writing" in err, err
        assert sorted(x.name for x in tmp_path.iterdir()) == ["out"]
    else:
        assert "nothing was written" in err and _no_leftovers(tmp_path), err
