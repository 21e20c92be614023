"""Hostile input files through the command line: tampered design.json and model.json, bad specs.

design.json and model.json are checked on read against their versioned schemas and physical
ranges (dobgen.pipeline.schema) by every command: infinite or huge entries, zero, negative or
string disturbance corners, strings where numbers or units belong, units that would inject a
frame into the DBC or close a C comment, absurd or tiny sample rates, a rate that is not the
systems' rate, duplicate or 29-bit CAN ids, traversing names, oversized or ragged matrices,
older formats, deep nesting, non-UTF-8 text.  Specs: deep TOML nesting, non-UTF-8, scalars
where tables belong, non-finite harmonics and flutter, sample rates out of range, DBC
injection, duplicate CAN ids, FRD data with extreme frequencies.  Each case asserts the
specific exit code, no traceback and nothing touched outside ``--out`` (tests/hostile.py).
"""

import json
import os
import shutil
from pathlib import Path

import pytest

from conftest import ROOT
from hostile import SPECS, built, design_of, dobgen, refused, watched, write_json

__all__ = ["built", "watched"]  # fixtures used here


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
    d = design_of(built)
    edit(d)
    text = json.dumps(d, indent=1)
    if text_edit is not None:
        text = text_edit(text)
    p = tmp_path / "in" / "design.json"
    p.parent.mkdir()
    p.write_bytes(text.encode("utf-8", "surrogateescape"))
    return p


@pytest.mark.parametrize("case", sorted(TAMPERED))
@pytest.mark.slow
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
    assert m["format_version"] == MODEL_VERSION
    assert check_model(m)["prefix"] == "dcmotor_q31"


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
    from dobgen.pipeline.schema import load_model_json

    m = json.loads((built / "c" / "model.json").read_text())
    MODEL_TAMPERED[case][0](m)
    p = write_json(tmp_path / "model.json", m)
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
SPEC_PENDING: dict[str, str] = {}  # case -> the pending fix and its owner (none today)


@pytest.mark.parametrize(
    "case",
    [
        pytest.param(c, marks=pytest.mark.xfail(strict=True, reason=SPEC_PENDING[c]))
        if c in SPEC_PENDING
        else c
        for c in sorted(SPEC_CASES)
    ],
)
@pytest.mark.slow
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


def _frd_spec(root: Path, csv_text: str | None) -> Path:
    d = root / "in"
    d.mkdir(exist_ok=True)
    shutil.copy(ROOT / "examples" / "hdd_frd.toml", d / "spec.toml")
    if csv_text is None:
        os.mkfifo(d / "hdd_frd.csv")
    else:
        (d / "hdd_frd.csv").write_text(csv_text)
    return d / "spec.toml"


@pytest.mark.parametrize("freq", ["1e300", "1e-300", "inf", "nan"])
@pytest.mark.slow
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
