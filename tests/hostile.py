"""Shared pieces of the hostile-input tests: the CLI runner, the watched folder, one build.

``dobgen`` runs the command line as a subprocess in its own session and fails the test on a
timeout (a hang), killing the whole process group; :func:`refused` asserts the specific exit
code, the words of the message and the absence of a traceback or an internal error;
:class:`Watched` snapshots the test folder outside ``--out`` (names, sizes, mtimes, bytes;
links not followed) and a sentinel folder that planted links point to.
"""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT
from dobgen.app.outdir import MARKER, STAGING_PREFIX

__all__ = [
    "CMD",
    "ENV",
    "SPECS",
    "TIMEOUT",
    "Watched",
    "built",
    "copy_codegen",
    "design_of",
    "dobgen",
    "limited_memory",
    "model_edit",
    "refused",
    "sha256_of",
    "signal_outcome",
    "signal_when_staging",
    "wait_for_handler",
    "special_file",
    "watched",
    "write_json",
]

SPECS = ROOT / "tests" / "specs"
EXE = ROOT / ".venv" / "bin" / "dobgen"
CMD = [str(EXE)] if EXE.exists() else [sys.executable, "-m", "dobgen"]
ENV = {
    **os.environ,
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "DOBGEN_PROGRESS": "0",
}
# seconds: a refusal takes the start-up time (2-3 s unloaded, 7-12 s measured at load 16 on
# 2 cores); a hang is a failure, never a wait, so the guard costs nothing when a case passes
TIMEOUT = 240


# ---------------------------------------------------------------------------
# helpers


def _snapshot(root: Path, skip: Path | None = None) -> dict:
    """Every entry under root (links not followed): kind, size, mtime and content hash."""
    out = {}
    for dirpath, dirs, names in os.walk(root, followlinks=False):
        d = Path(dirpath)
        if skip is not None and (d == skip or skip in d.parents):
            dirs[:] = []
            continue
        for n in dirs + names:
            p = d / n
            if skip is not None and p == skip:
                continue
            st = p.lstat()
            if p.is_symlink():
                out[str(p)] = ("link", os.readlink(p))
            elif p.is_file():
                out[str(p)] = (
                    "file",
                    st.st_size,
                    st.st_mtime_ns,
                    hashlib.sha256(p.read_bytes()).hexdigest(),
                )
            elif p.is_dir():
                out[str(p)] = ("dir", st.st_mtime_ns)
            else:
                out[str(p)] = ("special", st.st_mtime_ns)
    return out


def dobgen(
    *args, timeout: float = TIMEOUT, env: dict | None = None, **kw
) -> subprocess.CompletedProcess:
    """Run the CLI in its own session; a run past the timeout is killed and fails the test.

    ``env``: variables added to :data:`ENV` for this run.
    """
    p = subprocess.Popen(
        [*CMD, *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**ENV, **(env or {})},
        start_new_session=True,
        **kw,
    )
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        pytest.fail(f"dobgen {' '.join(map(str, args))}: no answer in {timeout} s (a hang)")
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def refused(r: subprocess.CompletedProcess, code: int, *words: str) -> None:
    """The run ended with ``code`` and a dobgen error naming ``words``, without a traceback."""
    text = r.stderr + r.stdout
    assert "Traceback" not in text and "internal error" not in text, text[-3000:]
    assert r.returncode == code, f"exit {r.returncode}, expected {code}:\n{text[-3000:]}"
    for w in words:
        assert w in text, f"{w!r} not in:\n{text[-3000:]}"


class Watched:
    """A test folder whose contents outside ``out`` must not change."""

    def __init__(self, root: Path):
        self.root = root
        self.sentinel = root / "sentinel"
        self.sentinel.mkdir()
        (self.sentinel / "precious.txt").write_text("years of work\n")
        (self.sentinel / "m4f").mkdir()
        (self.sentinel / "m4f" / "keep.o").write_text("not a build product\n")
        self.out = root / "out"
        self.before = None
        self.staged = set()

    def freeze(self):
        self.before = _snapshot(self.root, self.out)
        self.staged = {str(p) for p in self.root.rglob(STAGING_PREFIX + "*")}

    def unchanged(self):
        after = _snapshot(self.root, self.out)
        changed = sorted(
            k for k in set(self.before) | set(after) if self.before.get(k) != after.get(k)
        )
        assert not changed, f"touched outside --out: {changed[:10]}"
        left = [p.name for p in self.root.rglob(STAGING_PREFIX + "*") if str(p) not in self.staged]
        assert not left, f"temporary files left behind: {left}"


@pytest.fixture
def watched(tmp_path):
    return Watched(tmp_path)


_BUILT: dict = {}


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """One design (dcmotor, discrete) and its q31 controller, made once for the module."""
    if "root" in _BUILT:  # one build for every module that imports this fixture
        return _BUILT["root"]
    root = tmp_path_factory.mktemp("built")
    spec = root / "dcmotor.toml"
    shutil.copy(SPECS / "dcmotor_targets.toml", spec)
    r = dobgen("-q", "design", spec, "--out", root / "design", timeout=900)
    assert r.returncode == 0, r.stderr
    r = dobgen(
        "-q",
        "codegen",
        root / "design" / "design.json",
        "--format",
        "q31",
        "--out",
        root / "c",
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    _BUILT["root"] = root
    return root


def design_of(built) -> dict:
    return json.loads((built / "design" / "design.json").read_text())


def write_json(path: Path, data) -> Path:
    path.write_text(json.dumps(data, indent=1))
    return path


def copy_codegen(built, dest: Path) -> Path:
    shutil.copytree(built / "c", dest, symlinks=True)
    return dest


def model_edit(cdir: Path, edit) -> dict:
    m = json.loads((cdir / "model.json").read_text())
    edit(m)
    (cdir / "model.json").write_text(json.dumps(m, indent=1))
    return m


def limited_memory():  # /dev/zero read to the end must fail fast, not take the machine's memory
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))


def special_file(root: Path, kind: str, name: str) -> Path:
    if kind == "fifo":
        p = root / name
        os.mkfifo(p)
        return p
    if kind == "device":
        return Path("/dev/zero")
    p = root / name
    with open(p, "wb") as f:  # sparse: 100 MB of zeros without writing them
        f.truncate(100 << 20)
    return p


def sha256_of(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def signal_when_staging(watched: Watched, args: list, sig) -> subprocess.CompletedProcess:
    """Run ``dobgen *args``; send ``sig`` once a staging folder stays next to ``watched.out``."""
    p = subprocess.Popen(
        [*CMD, *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        start_new_session=True,
    )
    deadline = time.monotonic() + 900
    sent = False
    try:
        while p.poll() is None and time.monotonic() < deadline:
            seen = set(watched.root.glob(STAGING_PREFIX + "*"))
            time.sleep(0.05)
            if seen & set(watched.root.glob(STAGING_PREFIX + "*")):  # staging, not a probe
                # a run that ended meanwhile (a zombie takes a signal silently) is not signalled
                if os.waitid(os.P_PID, p.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is None:
                    os.kill(p.pid, sig)
                    sent = True
                break
        out, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
    assert sent, f"the run ended (exit {p.returncode}) before it could be signalled:\n{err}"
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def signal_outcome(r: subprocess.CompletedProcess, watched: Watched, sig, files=()) -> None:
    """The contract of a signal sent while a staging folder exists: exit 128 + signal with
    nothing written; or, when it landed while the complete output was being moved into place,
    exit 128 + signal saying so; or, when it landed after dobgen's work was done, the signal's
    default action (-signal). The output, when there is one, is complete (marker and checksums).
    Never exit 0, never a traceback, never a staging folder left."""
    assert r.returncode in (128 + sig, -sig), (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    assert not list(watched.root.glob(STAGING_PREFIX + "*"))
    if not watched.out.exists():
        assert r.returncode == 128 + sig and "nothing was written" in r.stderr, r.stderr
        watched.unchanged()
        return
    marker = json.loads((watched.out / MARKER).read_text())
    assert set(files) <= set(marker["files"])
    for name, e in marker["files"].items():
        assert hashlib.sha256((watched.out / name).read_bytes()).hexdigest() == e["sha256"]
    assert r.returncode == -sig or "after writing" in r.stderr, r.stderr


def wait_for_handler(pid: int, sig, limit_s: float = 600) -> None:
    """Wait until process ``pid`` catches ``sig`` (its handler is set: dobgen's run() began).

    A signal sent before that (while Python still imports, long on a loaded host) would end
    the process by the default action instead of dobgen's cleanup.
    """
    deadline = time.monotonic() + limit_s
    bit = 1 << (int(sig) - 1)
    while time.monotonic() < deadline:
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            return  # ended: the caller sees its exit code
        caught = next(x for x in status.splitlines() if x.startswith("SigCgt:"))
        if int(caught.split()[1], 16) & bit:
            return
        time.sleep(0.05)
    pytest.fail(f"process {pid} set no {signal.Signals(sig).name} handler in {limit_s} s")
