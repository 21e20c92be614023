"""Hostile inputs, as a careless or malicious user would give them, through the command line.

Every case runs ``dobgen`` as a subprocess and asserts: the specific exit code (never 1, an
internal error), no Python traceback on stderr, no hang (each run has a timeout; a FIFO or a
device given as an input file is refused at once), and no file touched outside ``--out``
(the whole test folder outside the output directory, a sentinel folder that planted links
point to included, is snapshotted before and compared after: names, sizes, mtimes, bytes).

Classes: output folders (markers, links, staging names), traversal through names taken from
input files, tampered design.json and model.json (non-finite, mistyped, out-of-range values,
DBC injection, older formats), non-regular and oversized input files, deep nesting, non-UTF-8
files, malformed spec tables, sizes refused before work, and signals.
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
TIMEOUT = 240  # seconds: a refusal takes the start-up time; a hang is a failure, never a wait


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


def dobgen(*args, timeout: float = TIMEOUT, **kw) -> subprocess.CompletedProcess:
    """Run the CLI in its own session; a run past the timeout is killed and fails the test."""
    p = subprocess.Popen(
        [*CMD, *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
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

    def freeze(self):
        self.before = _snapshot(self.root, self.out)

    def unchanged(self):
        after = _snapshot(self.root, self.out)
        changed = sorted(
            k for k in set(self.before) | set(after) if self.before.get(k) != after.get(k)
        )
        assert not changed, f"touched outside --out: {changed[:10]}"
        left = [p.name for p in self.root.rglob(STAGING_PREFIX + "*")]
        assert not left, f"temporary files left behind: {left}"


@pytest.fixture
def watched(tmp_path):
    return Watched(tmp_path)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """One design (dcmotor, discrete) and its q31 controller, made once for the module."""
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
    return root


def _design(built) -> dict:
    return json.loads((built / "design" / "design.json").read_text())


def _write_json(path: Path, data) -> Path:
    path.write_text(json.dumps(data, indent=1))
    return path


def _copy_codegen(built, dest: Path) -> Path:
    shutil.copytree(built / "c", dest, symlinks=True)
    return dest


def _model_edit(cdir: Path, edit) -> dict:
    m = json.loads((cdir / "model.json").read_text())
    edit(m)
    (cdir / "model.json").write_text(json.dumps(m, indent=1))
    return m


# ---------------------------------------------------------------------------
# output folders: the marker is a claim to verify; links are never followed


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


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
    _marker(watched.out, {listed: {"by": "design", "sha256": _sha(target)}})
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
    r = dobgen("design", SPECS / "dcmotor_targets.toml", "--out", watched.out, timeout=120)
    refused(r, 9, MARKER)
    watched.unchanged()
    assert sorted(p.name for p in watched.out.iterdir()) == [MARKER]


def test_a_link_in_place_of_a_file_dobgen_rewrites_is_refused(built, watched):
    out = _copy_codegen(built, watched.out)
    (out / "model.json").unlink()
    (out / "model.json").symlink_to(watched.sentinel / "precious.txt")
    watched.freeze()
    r = dobgen("codegen", built / "design" / "design.json", "--format", "q31", "--out", out)
    refused(r, 9, "model.json (a symbolic link)")
    watched.unchanged()
    assert (out / "model.json").is_symlink()


def test_links_named_like_staging_or_marker_temporaries_are_never_followed(built, watched):
    out = _copy_codegen(built, watched.out)
    for n in (MARKER + ".tmp", STAGING_PREFIX + "0", STAGING_PREFIX + "1.tmp"):
        (out / n).symlink_to(watched.sentinel / "precious.txt")
    (watched.root / (STAGING_PREFIX + "2")).symlink_to(watched.sentinel)
    watched.freeze()
    r = dobgen("-q", "codegen", built / "design" / "design.json", "--format", "q31", "--out", out)
    assert r.returncode == 0, r.stderr
    watched.unchanged()
    assert (out / "model.json").is_file() and not (out / "model.json").is_symlink()


def test_a_tampered_codegen_marker_cannot_make_a_rerun_delete_a_user_file(built, watched):
    out = _copy_codegen(built, watched.out)
    m = json.loads((out / MARKER).read_text())
    m["files"]["../sentinel/precious.txt"] = {
        "by": "codegen",
        "sha256": _sha(watched.sentinel / "precious.txt"),
    }
    (out / MARKER).write_text(json.dumps(m))
    watched.freeze()
    r = dobgen("codegen", built / "design" / "design.json", "--format", "q15", "--out", out)
    refused(r, 9, "../sentinel/precious.txt")
    watched.unchanged()


# ---------------------------------------------------------------------------
# folders other commands build in: dobgen pil, test, sil


@pytest.mark.xfail(
    strict=True,
    reason="pil builds in CDIR/pil/<target> through links (verify/pil.py: "
    "scratch_dir), requested from cproof",
)
def test_pil_never_deletes_or_writes_through_a_link_in_its_folder(built, watched):
    cdir = _copy_codegen(built, watched.root / "c")
    (cdir / "pil").symlink_to(watched.sentinel)
    watched.freeze()
    r = dobgen("pil", cdir, "--target", "m4f")
    refused(r, 9, "symbolic link")
    watched.unchanged()


@pytest.mark.xfail(
    strict=True,
    reason="pil_report.md written through a link (cli.py pil_cmd: "
    "outdir.write_file), requested from low",
)
def test_pil_report_is_not_written_through_a_link(built, watched):
    cdir = _copy_codegen(built, watched.root / "c")
    (cdir / "pil_report.md").symlink_to(watched.sentinel / "precious.txt")
    watched.freeze()
    r = dobgen("pil", cdir, "--target", "m4f", timeout=900)
    assert r.returncode in (0, 5, 9) and "Traceback" not in r.stderr, r.stderr
    watched.unchanged()


@pytest.mark.xfail(
    strict=True,
    reason="dobgen test builds through a link (verify/unity.py run_tests: "
    "outdir.checked_folder), requested from cproof",
)
def test_unity_build_refuses_a_link_in_the_folder(built, watched):
    cdir = _copy_codegen(built, watched.root / "c")
    (cdir / "build").symlink_to(watched.sentinel)
    watched.freeze()
    r = dobgen("test", cdir)
    refused(r, 9, "symbolic link")
    watched.unchanged()


@pytest.mark.xfail(
    strict=True,
    reason="a controller prefix from a tampered model.json becomes a path "
    "(pil.py rsplit): IndexError, requested from cproof",
)
def test_pil_with_an_unusual_controller_file_name_is_refused(built, watched):
    cdir = _copy_codegen(built, watched.root / "c")
    (cdir / "dcmotor_q31_vectors.h").rename(cdir / "odd_vectors.h")
    watched.freeze()
    r = dobgen("pil", cdir, "--target", "m4f")
    assert r.returncode in (5, 9), r.stderr
    refused(r, r.returncode)
    watched.unchanged()


@pytest.mark.xfail(
    strict=True,
    reason="sil writes <prefix>.dbc from an unchecked model.json "
    "(verify/sil/run.py sil: schema.load_model_json), requested from sil",
)
def test_sil_refuses_a_traversing_controller_prefix(built, watched):
    cdir = _copy_codegen(built, watched.root / "c")
    evil = os.path.relpath(watched.sentinel / "evil", Path(os.environ.get("TMPDIR", "/tmp")) / "x")
    _model_edit(cdir, lambda m: m.update(prefix=evil))
    watched.freeze()
    r = dobgen("sil", cdir, "--transport", "native", "--steps", "10")
    refused(r, 5, "model.json", "prefix")
    watched.unchanged()


# ---------------------------------------------------------------------------
# tampered design.json: refused on read by every command (exit 4), before any work

INJECT = 'A" plant\nBO_ 1 evil: 8 plant\n SG_ x : 0|8@1+ (1,0) [0|255] "'


def _set(path: str, value):
    def edit(d):
        *keys, last = path.split(".")
        for k in keys:
            d = d[k] if not k.isdigit() else d[int(k)]
        d[last] = value

    return edit


TAMPERED = {
    "infinite literal": (
        lambda d: None,
        lambda t: t.replace('"input_full_scale": 1.0', '"input_full_scale": 1e999'),
        "overflows",
    ),
    "Infinity token": (
        lambda d: None,
        lambda t: t.replace('"input_full_scale": 1.0', '"input_full_scale": Infinity'),
        "Infinity is not a JSON number",
    ),
    "infinite matrix entry": (
        lambda d: d["systems"]["C_DO_d"]["A"][0].__setitem__(0, "inf"),
        None,
        "systems.C_DO_d.A[0][0]",
    ),
    "huge matrix entry": (
        lambda d: d["systems"]["C_DO_d"]["A"][0].__setitem__(0, 1e200),
        None,
        "exceeds",
    ),
    "zero low-pass corner": (
        _set("disturbance", {"kind": "lowpass", "corner_rad_s": 0.0, "order": 2}),
        None,
        "disturbance.corner_rad_s",
    ),
    "negative corner": (
        _set("disturbance", {"kind": "lowpass", "corner_rad_s": -5.0, "order": 2}),
        None,
        "disturbance.corner_rad_s",
    ),
    "string corner": (
        _set("disturbance", {"kind": "lowpass", "corner_rad_s": "100", "order": 2}),
        None,
        "disturbance.corner_rad_s",
    ),
    "order 9 low-pass": (
        _set("disturbance", {"kind": "lowpass", "corner_rad_s": 100.0, "order": 9}),
        None,
        "disturbance.order",
    ),
    "number where a unit belongs": (_set("units.y", 5), None, "units.y"),
    "list where a unit belongs": (_set("units.u", ["A"]), None, "units.u"),
    "unit injecting a DBC frame": (_set("units.u", INJECT), None, "units.u", "printable"),
    "unit closing a C comment": (_set("units.y", "rad */ int x; /*"), None, "units.y"),
    "tiny sample rate": (_set("sample_rate_hz", 1e-300), None, "sample_rate_hz"),
    "absurd sample rate": (_set("sample_rate_hz", 1e300), None, "sample_rate_hz"),
    "sample rate not the systems' rate": (
        lambda d: d.update(sample_rate_hz=2 * d["sample_rate_hz"]),
        None,
        ".dt",
    ),
    "string sample rate": (_set("sample_rate_hz", "10000"), None, "sample_rate_hz"),
    "boolean full scale": (_set("input_full_scale", True), None, "input_full_scale"),
    "absurd full scale": (_set("input_full_scale", 1e300), None, "input_full_scale"),
    "duplicate CAN ids": (
        _set("can", {"sensor_id": 256, "command_id": 256, "control_id": 258}),
        None,
        "CAN identifiers must differ",
    ),
    "29-bit CAN id": (_set("can.sensor_id", 0x1FFFFFFF), None, "11-bit"),
    "negative dt": (_set("systems.C_d.dt", -1.0), None, "systems.C_d.dt"),
    "delay 7": (_set("delay_samples", 7), None, "delay_samples"),
    "unknown domain": (_set("domain", "quantum"), None, "domain"),
    "traversing name": (_set("name", "../../sentinel/evil"), None, "name"),
    "200 states": (
        lambda d: d["systems"]["C_DO_d"].update(
            A=[[0.0] * 200] * 200, B=[[0.0]] * 200, C=[[0.0] * 200]
        ),
        None,
        "systems.C_DO_d.",
        "at most 64",
    ),
    "ragged matrix": (lambda d: d["systems"]["C_DO_d"]["A"].append([1.0]), None, "C_DO_d"),
    "missing system": (lambda d: d["systems"].pop("C_DO_d"), None, "C_DO_d"),
    "older format": (
        _set("format_version", 1),
        None,
        "format_version 1",
        "regenerate it from the spec with `dobgen design`",
    ),
    "no format_version": (
        lambda d: d.pop("format_version"),
        None,
        "format_version none",
        "regenerate it from the spec with `dobgen design`",
    ),
    "not an object": (lambda d: None, lambda t: "[" + t + "]", "not a dobgen design file"),
    "deep nesting": (
        lambda d: None,
        lambda t: t.replace('"baselines": null', '"baselines": ' + "[" * 100000 + "]" * 100000),
        "nested too deeply",
    ),
    "moderate nesting": (
        lambda d: None,
        lambda t: t.replace('"baselines": null', '"baselines": ' + "[" * 200 + "]" * 200),
        "nested too deeply",
    ),
    "non-UTF-8 text": (
        lambda d: None,
        lambda t: t.replace('"description": "', '"description": "\udcff'),
        "not a text (UTF-8) file",
    ),
}


def _tampered(built, tmp_path, case) -> Path:
    edit, text_edit, *_ = TAMPERED[case]
    d = _design(built)
    edit(d)
    text = json.dumps(d, indent=1)
    if text_edit is not None:
        text = text_edit(text)
    p = tmp_path / "in" / "design.json"
    p.parent.mkdir()
    p.write_bytes(text.encode("utf-8", "surrogateescape"))
    return p


@pytest.mark.parametrize("case", sorted(TAMPERED))
def test_codegen_refuses_a_tampered_design_json(built, watched, case):
    p = _tampered(built, watched.root, case)
    watched.freeze()
    r = dobgen("codegen", p, "--format", "q31", "--out", watched.out)
    refused(r, 4, *TAMPERED[case][2:])
    watched.unchanged()
    assert not watched.out.exists()


@pytest.mark.parametrize("case", ["infinite literal", "tiny sample rate", "older format"])
def test_verify_refuses_a_tampered_design_json(built, watched, case):
    p = _tampered(built, watched.root, case)
    spec = ROOT / "examples" / "hdd_population.toml"
    watched.freeze()
    r = dobgen("verify", p, "--spec", spec, "--out", watched.out)
    refused(r, 4, *TAMPERED[case][2:])
    watched.unchanged()


# ---------------------------------------------------------------------------
# non-regular and oversized input files: refused at once, never read


def _special(root: Path, kind: str, name: str) -> Path:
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


@pytest.mark.parametrize("kind", ["fifo", "device", "huge"])
def test_codegen_refuses_a_design_json_that_is_not_a_regular_file(watched, kind):
    p = _special(watched.root, kind, "design.json")
    watched.freeze()
    r = dobgen("codegen", p, "--format", "q31", "--out", watched.out, timeout=120)
    refused(r, 4, str(p))
    watched.unchanged()


@pytest.mark.parametrize("case", sorted(TAMPERED))
def test_a_tampered_design_json_is_refused_on_read(built, tmp_path, case):
    """The same cases in process: load_design_json, which every command reading one calls."""
    from dobgen.errors import CodegenError
    from dobgen.pipeline.design_json import load_design_json

    p = _tampered(built, tmp_path, case)
    with pytest.raises(CodegenError) as e:
        load_design_json(p)
    for w in TAMPERED[case][2:]:
        assert w in str(e.value), str(e.value)


def test_the_schemas_accept_what_dobgen_writes_and_name_their_version(built):
    from dobgen.pipeline.design import FORMAT_VERSION
    from dobgen.pipeline.design_json import load_design_json
    from dobgen.pipeline.schema import DESIGN_VERSION, MODEL_VERSION, check_model, schema, version

    assert version("design") == DESIGN_VERSION == FORMAT_VERSION
    assert version("model") == MODEL_VERSION
    assert schema("design")["properties"]["format_version"]["const"] == FORMAT_VERSION
    assert load_design_json(built / "design" / "design.json")["name"] == "dcmotor"
    m = json.loads((built / "c" / "model.json").read_text())
    m.setdefault("format_version", MODEL_VERSION)  # written by codegen once it records the version
    assert check_model(m)["prefix"] == "dcmotor_q31"


@pytest.mark.xfail(
    strict=True,
    reason="model.json carries no format_version yet (codegen/generate.py "
    "model_d), requested from cproof",
)
def test_codegen_writes_a_model_json_its_readers_accept(built):
    from dobgen.pipeline.schema import load_model_json

    assert load_model_json(built / "c" / "model.json")["prefix"] == "dcmotor_q31"


# ---------------------------------------------------------------------------
# tampered model.json (read by pil, sil and the SIL harness)

MODEL_TAMPERED = {
    "traversing prefix": (lambda m: m.update(prefix="../../sentinel/evil_q31"), "prefix"),
    "absolute prefix": (lambda m: m.update(prefix="/tmp/evil_q31"), "prefix"),
    "unit injecting a DBC frame": (lambda m: m["units"].update(u=INJECT), "units.u"),
    "duplicate CAN ids": (
        lambda m: m["can"].update(command_id=m["can"]["sensor_id"]),
        "must differ",
    ),
    "CAN id out of range": (lambda m: m["can"].update(control_id=4096), "11-bit"),
    "absurd rate": (lambda m: m.update(fs=1e300), "fs"),
    "rate not the plant's": (lambda m: m.update(fs=m["fs"] * 3), "P_d.dt"),
    "zero full scale": (lambda m: m.update(y_full_scale=0.0), "y_full_scale"),
    "row reads a later slot": (
        lambda m: m["program"]["C"]["rows"][0]["src"].__setitem__(0, 99),
        "rows[0]",
    ),
    "coefficient beyond q31": (
        lambda m: m["program"]["C"]["rows"][0]["coef"].__setitem__(0, 2**40),
        "exceeds the q31 range",
    ),
    "float coefficient in q31": (
        lambda m: m["program"]["DO"]["rows"][0]["coef"].__setitem__(0, 0.5),
        "integer coefficients",
    ),
    "string delay": (lambda m: m.update(delay="1"), "delay"),
    "older format": (lambda m: m.update(format_version=0), "format_version 0", "`dobgen codegen`"),
}


@pytest.mark.parametrize("case", sorted(MODEL_TAMPERED))
def test_a_tampered_model_json_is_refused_on_read(built, tmp_path, case):
    from dobgen.errors import VerificationError
    from dobgen.pipeline.schema import MODEL_VERSION, load_model_json

    m = json.loads((built / "c" / "model.json").read_text())
    m.setdefault("format_version", MODEL_VERSION)
    MODEL_TAMPERED[case][0](m)
    p = _write_json(tmp_path / "model.json", m)
    with pytest.raises(VerificationError) as e:
        load_model_json(p)
    for w in MODEL_TAMPERED[case][1:]:
        assert w in str(e.value), str(e.value)


# ---------------------------------------------------------------------------
# the spec: non-regular files, nesting, encodings, tables, ranges (exit 8, before work)


def _spec(root: Path, edit=lambda t: t) -> Path:
    p = root / "in" / "spec.toml"
    p.parent.mkdir(exist_ok=True)
    p.write_text(edit((SPECS / "dcmotor_targets.toml").read_text()))
    return p


def _top(line: str):
    return lambda t: t.replace("sample_rate_hz = 10000.0", "sample_rate_hz = 10000.0\n" + line)


_DSET = "\n[disturbance_set]\nforce_noise = 1.0\nrevolutions = 5\nsectors_per_rev = 89\n"
SPEC_CASES = {
    "deep array nesting": (_top("notes = " + "[" * 50000 + "]" * 50000), "spec"),
    "deep table nesting": (_top("x = " + "{a = " * 5000 + "1" + "}" * 5000), "spec"),
    "non-UTF-8 file": (lambda t: t.replace("DC motor", "DC \udcff motor"), "UTF-8"),
    "scalar where [population] belongs": (_top("population = 3"), "population"),
    "list where [population] belongs": (_top("population = [1, 2]"), "population"),
    "scalar where population.sections belongs": (
        lambda t: t + "\n[population]\nloop_gain = 0.1\nsections = 5\n",
        "population.sections",
    ),
    "table where population.loop_gain belongs": (
        lambda t: t + "\n[population]\nloop_gain = {a = 1}\n",
        "population.loop_gain",
    ),
    "NaN runout amplitude": (
        lambda t: t + _DSET + "[disturbance_set.runout]\nharmonics = [[1, nan, 0.0]]\n",
        "harmonics",
    ),
    "infinite runout phase": (
        lambda t: t + _DSET + "[disturbance_set.runout]\nharmonics = [[1, 1e-3, inf]]\n",
        "harmonics",
    ),
    "infinite harmonic": (
        lambda t: t + _DSET + "[disturbance_set.runout]\nharmonics = [[inf, 1e-3, 0.0]]\n",
        "harmonics",
    ),
    "NaN flutter frequency": (
        lambda t: (
            t + "\n[disturbance_set]\nforce_noise = 1.0\n[[disturbance_set.flutter]]\n"
            "freq_hz = nan\nzeta = 0.02\namplitude = 1e-3\n"
        ),
        "flutter",
    ),
    "absurd sample rate": (
        lambda t: t.replace("sample_rate_hz = 10000.0", "sample_rate_hz = 1e300"),
        "sample_rate_hz",
    ),
    "tiny sample rate": (
        lambda t: t.replace("sample_rate_hz = 10000.0", "sample_rate_hz = 1e-300"),
        "sample_rate",
    ),
    "unit injecting a DBC frame": (
        lambda t: t.replace("[plant]", '[plant]\nu_unit = "V\\" x"'),
        "u_unit",
    ),
    "duplicate CAN ids": (
        lambda t: t + "\n[can]\nsensor_id = 5\ncommand_id = 5\ncontrol_id = 6\n",
        "CAN identifiers must differ",
    ),
}
_RECURSION = (
    "TOML nesting hits the recursion limit (spec load_spec: RecursionError), requested from low"
)
_HARMONICS = "non-finite runout harmonics accepted (spec/tables.py), requested from low"
SPEC_PENDING = {
    "deep array nesting": _RECURSION,
    "deep table nesting": _RECURSION,
    "NaN runout amplitude": _HARMONICS,
    "infinite runout phase": _HARMONICS,
    "absurd sample rate": "sample_rate_hz has no physical range (FS_MAX_HZ), requested from low",
}


@pytest.mark.parametrize(
    "case",
    [
        pytest.param(c, marks=pytest.mark.xfail(strict=True, reason=SPEC_PENDING[c]))
        if c in SPEC_PENDING
        else c
        for c in sorted(SPEC_CASES)
    ],
)
def test_design_refuses_a_malformed_spec_before_work(watched, case):
    edit, *words = SPEC_CASES[case]
    p = watched.root / "in" / "spec.toml"
    p.parent.mkdir()
    text = edit((SPECS / "dcmotor_targets.toml").read_text())
    p.write_bytes(text.encode("utf-8", "surrogateescape"))
    watched.freeze()
    r = dobgen("design", p, "--out", watched.out)
    refused(r, 8, *words)
    assert "LMI" not in r.stdout + r.stderr
    watched.unchanged()
    assert not watched.out.exists()


def _limited_memory():  # /dev/zero read to the end must fail fast, not take the machine's memory
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))


@pytest.mark.parametrize(
    "kind",
    [
        pytest.param(
            k,
            marks=pytest.mark.xfail(
                strict=True,
                reason="the spec is read without a "
                "regular-file check (spec load_spec), requested from low",
            ),
        )
        for k in ("fifo", "device")
    ],
)
def test_a_spec_that_is_not_a_regular_file_is_refused_at_once(watched, kind):
    p = _special(watched.root, kind, "spec.toml")
    watched.freeze()
    r = dobgen("design", p, "--out", watched.out, timeout=60, preexec_fn=_limited_memory)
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


@pytest.mark.xfail(
    strict=True,
    reason="the FRD file is read without a regular-file check (plant/frd.py), requested from low",
)
def test_an_frd_file_that_is_a_fifo_is_refused_at_once(watched):
    p = _frd_spec(watched.root, None)
    watched.freeze()
    r = dobgen("design", p, "--out", watched.out, timeout=60)
    refused(r, 8, "regular file")
    watched.unchanged()


@pytest.mark.parametrize("freq", ["1e300", "1e-300", "inf", "nan"])
def test_an_frd_with_extreme_frequencies_is_refused(watched, freq):
    rows = (ROOT / "examples" / "hdd_frd.csv").read_text().splitlines()
    head = [r for r in rows if not r[:1].isdigit()]
    data = [r for r in rows if r[:1].isdigit()]
    data[len(data) // 2] = f"{freq},-20.0,-3.0"
    p = _frd_spec(watched.root, "\n".join(head + data) + "\n")
    watched.freeze()
    r = dobgen("design", p, "--out", watched.out, timeout=300)
    refused(r, 8, "frd")
    watched.unchanged()


# ---------------------------------------------------------------------------
# sizes refused before work; malformed addresses


def _values(n: int, scale: float) -> str:
    return ",".join(f"{scale * (k + 1):g}" for k in range(n))


@pytest.mark.xfail(
    strict=True,
    reason="no size guard on the sweep grid (verify/sweep.py run_sweep), requested from core",
)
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
        timeout=90,
    )
    refused(r, 2, "grid")
    watched.unchanged()


@pytest.mark.parametrize(
    "address", ["tcp://localhost:99999999", "tcp://[::1", "::::", "tcp://:0/x?y"]
)
def test_a_malformed_scheduler_address_is_a_usage_error(watched, address):
    watched.freeze()
    r = dobgen(
        "sweep",
        SPECS / "dcmotor_targets.toml",
        "--grid",
        "weight.base.bandwidth_hz=20,30",
        "--scheduler",
        address,
        timeout=120,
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
    r = dobgen("sweep", p, "--grid", "weight.base.bandwidth_hz=20,30", timeout=120)
    refused(r, 8, "UTF-8")
    watched.unchanged()


@pytest.mark.xfail(
    strict=True,
    reason="no size guard on the convex problem at its maximum sizes "
    "(convex/convex.py, before the solve), requested from core",
)
def test_the_convex_method_at_its_maximum_sizes_is_refused_before_work(watched):
    def edit(t):
        t = t.replace("n_params = 20", "n_params = 200\nn_fir = 200")
        return t.replace("samples = 16", "samples = 100000")

    p = watched.root / "spec.toml"
    p.write_text(edit((ROOT / "examples" / "hdd_population.toml").read_text()))
    watched.freeze()
    r = dobgen("design", p, "--out", watched.out, timeout=90)
    refused(r, 8, "size")
    watched.unchanged()


# ---------------------------------------------------------------------------
# signals: SIGTERM / SIGINT during the write clean up like a failure


def _signal_when_staging(watched, sig) -> subprocess.CompletedProcess:
    p = subprocess.Popen(
        [*CMD, "design", str(SPECS / "dcmotor_targets.toml"), "--out", str(watched.out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        start_new_session=True,
    )
    deadline = time.monotonic() + 900
    sent = False
    while p.poll() is None and time.monotonic() < deadline:
        if any(watched.root.glob(STAGING_PREFIX + "*")):
            os.kill(p.pid, sig)
            sent = True
            break
        time.sleep(0.01)
    out, err = p.communicate(timeout=300)
    assert sent, f"the design ended (exit {p.returncode}) before a staging folder was seen:\n{err}"
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_the_write_leaves_no_output_and_no_leftovers(watched, sig):
    watched.freeze()
    r = _signal_when_staging(watched, sig)
    assert r.returncode in (130, 128 + sig), r.stderr
    assert "Traceback" not in r.stderr
    watched.unchanged()
    assert not watched.out.exists()


@pytest.mark.xfail(
    strict=True,
    reason="SIGTERM outside the write kills the process (exit -15) and "
    "maps to 130 inside it (cli.py run: clean_on_signals, Terminated -> 143), "
    "requested from low",
)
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
    time.sleep(8)
    os.kill(p.pid, signal.SIGTERM)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 143 and "Traceback" not in err, (p.returncode, err)
    watched.unchanged()
    assert not watched.out.exists()
