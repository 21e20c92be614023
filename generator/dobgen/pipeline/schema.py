"""The versioned schemas of design.json and model.json, and the physical ranges checked on read.

``dobgen/schemas/design.schema.json`` (format_version 2) and ``model.schema.json``
(format_version 1) are JSON Schemas (draft 2020-12), validated with the ``jsonschema``
library: they fix the structure (every key a later stage reads, its type, enumerations,
string patterns, sizes).  What a schema cannot say is checked here: sample rate and full
scales within physical ranges, the sample time of every discrete system equal to
1/sample_rate_hz, matrices of consistent shapes with entries of bounded magnitude, three
distinct CAN identifiers, a low-pass disturbance with a positive corner, controller
programs that only read computed slots.

Reading goes through :func:`read_json`: a regular file only (a FIFO or device is refused at
once, never opened in a way that blocks), at most :data:`MAX_JSON_BYTES`, UTF-8, no
``NaN``/``Infinity`` tokens, no number literal that overflows to infinity, nesting at most
:data:`MAX_DEPTH` deep.  A file of another format_version is refused with the command that
regenerates it; there is no compatibility branch.
"""

from __future__ import annotations

import json
import math
import os
import stat
from functools import cache
from pathlib import Path

import jsonschema
import referencing
from jsonschema.exceptions import best_match

from dobgen.errors import CodegenError, DobgenError, VerificationError
from dobgen.spec.schema import FS_MAX_HZ, FS_MIN_HZ  # the spec's range: one definition

__all__ = [
    "DESIGN_VERSION",
    "FS_MAX_HZ",
    "FS_MIN_HZ",
    "FULL_SCALE_RANGE",
    "MAX_DEPTH",
    "MAX_ENTRY",
    "MAX_JSON_BYTES",
    "MODEL_VERSION",
    "check_design",
    "check_model",
    "load_model_json",
    "read_json",
    "schema",
    "schemas_dir",
]

SCHEMAS = {"design": "design.schema.json", "model": "model.schema.json"}
FULL_SCALE_RANGE = (1e-15, 1e15)  # y and u full scales (physical units)
MAX_ENTRY = 1e100  # larger matrix entries overflow the realizations (see the spec's MAX_COEF)
MAX_CORNER_RAD_S = 1e12
MAX_JSON_BYTES = 64 << 20
MAX_DEPTH = 32
DT_RTOL = 1e-9
MODEL_KIND = "dobgen-controller-model"
DESIGN_KIND = "dobgen-design"
MULTI_DESIGN_KIND = "dobgen-multi-design"  # dobgen.multi.design_file (its own schema and reader)
REGENERATE = {
    "design": "regenerate it from the spec with `dobgen design`",
    "model": "regenerate the folder with `dobgen codegen` from its design.json",
}
FIXED = {"q31": 31, "q15": 15}


def schemas_dir() -> Path:
    """The folder of the packaged schemas (``dobgen/schemas``)."""
    return Path(__file__).resolve().parent.parent / "schemas"


@cache
def schema(kind: str) -> dict:
    """The JSON Schema of ``kind`` (``design`` or ``model``) as a dict."""
    return json.loads((schemas_dir() / SCHEMAS[kind]).read_text(encoding="utf-8"))


def version(kind: str) -> int:
    """The format_version the schema of ``kind`` describes."""
    return int(schema(kind)["x-format-version"])


DESIGN_VERSION = 2
MODEL_VERSION = 1


@cache
def _validator(kind: str) -> jsonschema.protocols.Validator:
    resources = [(schema(k)["$id"], referencing.Resource.from_contents(schema(k))) for k in SCHEMAS]
    registry = referencing.Registry().with_resources(resources)
    cls = jsonschema.validators.validator_for(schema(kind))
    return cls(schema(kind), registry=registry)


# ---------------------------------------------------------------------------
# reading


def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number (dobgen writes non-finite figures as strings)")


def _finite_float(text: str) -> float:
    x = float(text)
    if not math.isfinite(x):
        raise ValueError(f"the number {text[:40]} overflows a double")
    return x


def _depth(data, limit: int) -> int:
    """Nesting depth of ``data`` (iterative: never a recursion error)."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        x, d = stack.pop()
        if isinstance(x, (dict, list)):
            deepest = max(deepest, d)
            if deepest > limit:
                return deepest
            stack.extend((v, d + 1) for v in (x.values() if isinstance(x, dict) else x))
    return deepest


def read_json(path: str | os.PathLike, error: type[DobgenError] = CodegenError) -> object:
    """The JSON document in ``path``, refused with ``error`` unless it is a sane regular file.

    Parameters
    ----------
    path : str or path-like
    error : type
        The dobgen error raised (its message names the file and the problem).

    Returns
    -------
    object
    """
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as e:
        raise error(f"cannot read {p}: {e.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{p} is not a regular file (a directory, FIFO, device or socket)")
        if st.st_size > MAX_JSON_BYTES:
            raise error(f"{p} is {st.st_size} bytes; dobgen reads at most {MAX_JSON_BYTES}")
        with os.fdopen(os.dup(fd), "rb") as f:
            raw = f.read(MAX_JSON_BYTES + 1)
    finally:
        os.close(fd)
    try:
        data = json.loads(
            raw.decode("utf-8"), parse_constant=_no_constant, parse_float=_finite_float
        )
    except UnicodeDecodeError:
        raise error(f"{p} is not a text (UTF-8) file") from None
    except RecursionError:
        raise error(f"{p} is nested too deeply (at most {MAX_DEPTH} levels)") from None
    except ValueError as e:  # JSONDecodeError is a ValueError; so are NaN/Infinity tokens
        raise error(f"{p} is not valid JSON: {e}") from None
    if _depth(data, MAX_DEPTH) > MAX_DEPTH:
        raise error(f"{p} is nested too deeply (at most {MAX_DEPTH} levels)")
    return data


def _path(parts) -> str:
    out = ""
    for q in parts:
        out += f"[{q}]" if isinstance(q, int) else (f".{q}" if out else str(q))
    return out or "(top level)"


def _check_schema(data: object, kind: str, where: str, error: type[DobgenError]) -> None:
    """Kind, format_version, then the JSON Schema (the best-matching error, by key path)."""
    kind_name = DESIGN_KIND if kind == "design" else MODEL_KIND
    what = "design file" if kind == "design" else "generated controller model"
    if kind == "design" and isinstance(data, dict) and data.get("kind") == MULTI_DESIGN_KIND:
        raise error(
            f"{where} is a multi-actuator design: its C comes from dobgen codegen-multi "
            f"hdd_dual_stage --do {where} --format q31 --out DIR, its checks from dobgen "
            f"verify {where} --spec SPEC"
        )
    if not isinstance(data, dict) or data.get("kind") != kind_name:
        raise error(f"{where} is not a dobgen {what} (missing kind = {kind_name!r})")
    v = data.get("format_version")
    if v != version(kind):
        shown = "none (an older dobgen)" if v is None else repr(v)[:40]
        raise error(
            f"{where} has format_version {shown}; this dobgen reads version {version(kind)}: "
            f"{REGENERATE[kind]}"
        )
    try:
        err = best_match(_validator(kind).iter_errors(data))
    except RecursionError:
        raise error(f"{where} is nested too deeply") from None
    if err is not None:
        hint = err.schema.get("x-message") if isinstance(err.schema, dict) else None
        shown = repr(err.instance)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        msg = f"expected {hint}, got {shown}" if hint else err.message[:200]
        raise error(f"{where}: {_path(err.absolute_path)}: {msg}")


# ---------------------------------------------------------------------------
# physical ranges and cross-field rules


def _in_range(x: float, lo: float, hi: float, label: str, unit: str, error) -> None:
    if not (math.isfinite(x) and lo <= x <= hi):
        raise error(f"{label} = {x!r}{unit} is outside the physical range {lo:g}..{hi:g}{unit}")


def _shape(m: list, label: str, error) -> tuple[int, int]:
    cols = {len(r) for r in m}
    if len(cols) > 1:
        raise error(f"{label} has rows of different lengths")
    for i, r in enumerate(m):
        for j, x in enumerate(r):
            if not abs(x) <= MAX_ENTRY:
                raise error(f"{label}[{i}][{j}] = {x!r} exceeds {MAX_ENTRY:g} in magnitude")
    return len(m), (cols.pop() if cols else 0)


def _check_system(g: dict, label: str, dt: float, error) -> None:
    """One state-space system: SISO shapes, bounded entries and the expected sample time."""
    n, na = _shape(g["A"], f"{label}.A", error)
    if n and na != n:
        raise error(f"{label}.A must be square, got {n}x{na}")
    nb = _shape(g["B"], f"{label}.B", error)
    nc = _shape(g["C"], f"{label}.C", error)
    if _shape(g["D"], f"{label}.D", error) != (1, 1):
        raise error(f"{label}.D must be 1x1 (single input, single output)")
    if n and (nb != (n, 1) or nc != (1, n)):
        raise error(
            f"{label}: B must be {n}x1 and C 1x{n}, got {nb[0]}x{nb[1]} and {nc[0]}x{nc[1]}"
        )
    got = float(g["dt"])
    if abs(got - dt) > DT_RTOL * max(dt, 1e-300):
        want = "0 (continuous)" if dt == 0 else f"1/sample_rate_hz = {dt!r} s"
        raise error(f"{label}.dt = {got!r} s must be {want}")


def _check_can(can: dict, where: str, error) -> None:
    ids = [can["sensor_id"], can["command_id"], can["control_id"]]
    if len(set(ids)) != 3:
        raise error(
            f"{where}: can: the three CAN identifiers must differ, got {[hex(i) for i in ids]}"
        )


def _check_disturbance(dist: dict, where: str, error) -> None:
    if dist["kind"] == "white":
        if dist["order"] != 0 or dist["corner_rad_s"] != 0:
            raise error(f"{where}: disturbance: a white disturbance has order 0 and corner 0")
        return
    if not 1 <= dist["order"] <= 4:
        raise error(
            f"{where}: disturbance.order must be 1..4 for a low-pass, got {dist['order']!r}"
        )
    _in_range(dist["corner_rad_s"], 1e-6, MAX_CORNER_RAD_S, f"{where}: disturbance.corner_rad_s",
              " rad/s", error)  # fmt: skip


def check_design(data: object, where: str = "design.json") -> dict:
    """``data`` if it is a design.json of this format with physical values, else CodegenError.

    Parameters
    ----------
    data : object
        The parsed document.
    where : str
        How the messages name it (the file path).

    Returns
    -------
    dict
    """
    err = CodegenError
    _check_schema(data, "design", where, err)
    assert isinstance(data, dict)
    fs = data["sample_rate_hz"]
    _in_range(fs, FS_MIN_HZ, FS_MAX_HZ, f"{where}: sample_rate_hz", " Hz", err)
    _in_range(data["input_full_scale"], *FULL_SCALE_RANGE, f"{where}: input_full_scale", "", err)
    ts = 1.0 / fs
    systems = data["systems"]
    for key, g in systems.items():
        discrete = key.endswith("_d") or (key == "C_DO" and data["domain"] == "discrete")
        _check_system(g, f"{where}: systems.{key}", ts if discrete else 0.0, err)
    _check_can(data["can"], where, err)
    _check_disturbance(data["disturbance"], where, err)
    return data


def _check_program(p: dict, label: str, fmt: str, error) -> None:
    n, rows = p["n"], p["rows"]
    slots = n + 1 + len(rows)
    if len(p["next_state"]) != n or any(s >= slots for s in p["next_state"]):
        raise error(f"{label}.next_state must list {n} slots below {slots}")
    if not n + 1 <= p["out"] < slots:
        raise error(f"{label}.out must be a computed slot {n + 1}..{slots - 1}, got {p['out']}")
    lim = 2.0 ** FIXED[fmt] if fmt in FIXED else 3.4e38
    for k, r in enumerate(rows):
        if len(r["src"]) != len(r["coef"]) or any(s >= n + 1 + k for s in r["src"]):
            raise error(f"{label}.rows[{k}] reads a slot before it is computed, or src/coef differ")
        if fmt in FIXED and ("rshift" not in r or any(not isinstance(c, int) for c in r["coef"])):
            raise error(f"{label}.rows[{k}]: a {fmt} row has integer coefficients and an rshift")
        if any(not abs(c) <= lim for c in r["coef"]):
            raise error(f"{label}.rows[{k}]: a coefficient exceeds the {fmt} range")


def check_model(data: object, where: str = "model.json") -> dict:
    """``data`` if it is a model.json of this format with physical values, else VerificationError.

    Parameters
    ----------
    data : object
        The parsed document.
    where : str
        How the messages name it (the file path).

    Returns
    -------
    dict
    """
    err = VerificationError
    _check_schema(data, "model", where, err)
    assert isinstance(data, dict)
    fs = data["fs"]
    _in_range(fs, FS_MIN_HZ, FS_MAX_HZ, f"{where}: fs", " Hz", err)
    for k in ("y_full_scale", "u_full_scale"):
        _in_range(data[k], *FULL_SCALE_RANGE, f"{where}: {k}", "", err)
    _check_system(data["P_d"], f"{where}: P_d", 1.0 / fs, err)
    _check_can(data["can"], where, err)
    _check_disturbance(data["disturbance"], where, err)
    if not data["prefix"].endswith("_" + data["format"]):
        raise err(f"{where}: prefix {data['prefix']!r} does not end in _{data['format']}")
    for key, p in data["program"].items():
        _check_program(p, f"{where}: program.{key}", data["format"], err)
    return data


def load_model_json(path: str | os.PathLike) -> dict:
    """Read and check the model.json of a generated controller (VerificationError if refused)."""
    return check_model(read_json(path, VerificationError), str(path))
