"""design.json of a multi-actuator DO design: contents, JSON Schema, checks on read.

``kind`` is ``"dobgen-multi-design"`` and ``format_version`` :data:`FORMAT_VERSION`; the
structure is fixed by :func:`schema` (JSON Schema draft 2020-12, validated with
``jsonschema``).  What a schema cannot say is checked by :func:`check`: the DO's matrices of
consistent shapes and finite entries, its rate equal to the problem's ``ts``, no
feedthrough from the commands, one figure row per case.  The file holds no timestamp, no
path of the machine and no timing: the same spec designs to the same bytes.

The spec is recorded by its file name and SHA-256 (and those of its data files), so a
reader can tell whether a spec given with the design is the one it was designed from.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import jsonschema
import numpy as np

from dobgen._version import __version__
from dobgen.errors import DobgenError, SpecError
from dobgen.lti import StateSpace
from dobgen.multi.figures import Figures
from dobgen.multi.reduce import export_do
from dobgen.spec.reader import read_regular

__all__ = [
    "FORMAT_VERSION",
    "KIND",
    "MAX_BYTES",
    "MAX_ENTRY",
    "MAX_ORDER",
    "check_system",
    "schema",
    "figures_row",
    "spec_record",
    "build",
    "dumps",
    "check",
    "read",
    "do_system",
]

KIND = "dobgen-multi-design"
FORMAT_VERSION = 1
MAX_BYTES = 64 << 20
#: the largest matrix entry accepted (larger ones overflow the realizations)
MAX_ENTRY = 1e100
#: the largest DO order accepted on read (the multirate C is meant for a few hundred states)
MAX_ORDER = 400
_NUM = {"type": ["number", "null"]}
_MAT = {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}


def _obj(props: dict, required=None) -> dict:
    return {
        "type": "object",
        "properties": props,
        "required": list(props) if required is None else required,
    }


def _figure_schema() -> dict:
    return _obj(
        {
            "case": {"type": "string"},
            "stable": {"type": "boolean"},
            "radius": {"type": "number"},
            "three_sigma_pct": _NUM,
            "pes_three_sigma_pct": _NUM,
            "ms_db": _NUM,
            "ms_hz": _NUM,
            "act_sigma_nm": {"type": "object", "additionalProperties": _NUM},
            "act_peak_bound_nm": {"type": "object", "additionalProperties": _NUM},
        }
    )


def _do_schema() -> dict:
    return _obj(
        {
            "kind": {"const": "multi_actuator_do"},
            "dt": {"type": "number", "exclusiveMinimum": 0},
            "rate_hz": {"type": "number"},
            "inputs": {"type": "array", "items": {"type": "string"}},
            "outputs": {"type": "array", "items": {"type": "string"}},
            "order": {"type": "integer", "minimum": 0},
            "reduced_from": {"type": ["integer", "null"]},
            "A": _MAT,
            "B": _MAT,
            "C": _MAT,
            "D": _MAT,
            "note": {"type": "string"},
        }
    )


def _verdict_schemas() -> tuple[dict, dict]:
    check_row = _obj(
        {
            "name": {"type": "string"},
            "verdict": {"enum": ["yes", "no", "not established"]},
            "detail": {"type": "string"},
        }
    )
    target = _obj(
        {
            "name": {"type": "string"},
            "value": _NUM,
            "target": {"type": "number"},
            "met": {"type": ["boolean", "null"]},
            "detail": {"type": "string"},
        }
    )
    return check_row, target


def schema() -> dict:
    """The JSON Schema of a multi-actuator design.json."""
    fig = _figure_schema()
    check_row, target = _verdict_schemas()
    top = {
        "kind": {"const": KIND},
        "format_version": {"const": FORMAT_VERSION},
        "dobgen_version": {"type": "string"},
        "name": {"type": "string"},
        "spec": _obj(
            {
                "file": {"type": "string"},
                "sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
                "data_sha256": {"type": "object", "additionalProperties": {"type": "string"}},
            }
        ),
        "ts": {"type": "number", "exclusiveMinimum": 0},
        "m": {"type": "integer", "minimum": 1},
        "n_fine": {"type": "integer", "minimum": 1},
        "track_pitch": {"type": "number", "exclusiveMinimum": 0},
        "actuators": {
            "type": "array",
            "minItems": 1,
            "items": _obj({"name": {"type": "string"}, "stroke_m": _NUM}),
        },
        "cases": {"type": "array", "minItems": 1, "items": {"type": "string"}},
        "nominal": {"type": "string"},
        "options": {"type": "object"},
        "do": _do_schema(),
        "without_do": {"type": "array", "items": fig},
        "with_do": {"type": "array", "items": fig},
        "worst": _obj(
            {
                "without_do": _obj({"case": {"type": "string"}, "three_sigma_pct": _NUM}),
                "with_do": _obj({"case": {"type": ["string", "null"]}, "three_sigma_pct": _NUM}),
                "ratio": _NUM,
            }
        ),
        "checks": {"type": "array", "items": check_row},
        "targets": {"type": "array", "items": target},
        "rounds": {"type": "integer", "minimum": 0},
        "notes": {"type": "array", "items": {"type": "string"}},
    }
    out = _obj(top)
    out["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    out["title"] = "dobgen multi-actuator design.json"
    return out


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def figures_row(case: str, f: Figures) -> dict:
    """One case's exact figures as plain data (None where a figure does not exist)."""
    return {
        "case": case,
        "stable": bool(f.stable),
        "radius": float(f.radius),
        "three_sigma_pct": _num(f.three_sigma_pct),
        "pes_three_sigma_pct": _num(f.pes_three_sigma_pct),
        "ms_db": _num(f.ms_db),
        "ms_hz": _num(f.ms_hz),
        "act_sigma_nm": {k: _num(v * 1e9) for k, v in sorted(f.act_sigma.items())},
        "act_peak_bound_nm": {k: _num(v * 1e9) for k, v in sorted(f.act_peak_bound.items())},
    }


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def spec_record(spec_path, data_names) -> dict:
    """File name and SHA-256 of the spec and of every data file it names."""
    spec_path = Path(spec_path)
    rec = {"file": spec_path.name, "sha256": "", "data_sha256": {}}
    rec["sha256"] = _sha(read_regular(spec_path, str(spec_path), MAX_BYTES))
    for n in data_names:
        f = spec_path.parent / n
        if f.is_file():
            rec["data_sha256"][n] = _sha(read_regular(f, n, MAX_BYTES))
    return rec


def _worst(rows) -> dict:
    vals = [(r["three_sigma_pct"], r["case"]) for r in rows]
    if any(v is None for v, _ in vals):
        return {"case": None, "three_sigma_pct": None}
    v, c = max(vals)
    return {"case": c, "three_sigma_pct": v}


def build(p, d, checks, targets, spec: dict, options: dict) -> dict:
    """The design.json contents of design ``d`` of problem ``p`` (see the module docstring)."""
    names = [c.name for c in p.cases]
    without = [figures_row(n, f) for n, f in zip(names, d.base)]
    with_ = [figures_row(n, f) for n, f in zip(names, d.figures)]
    w0, w1 = _worst(without), _worst(with_)
    ratio = None
    if w1["three_sigma_pct"] is not None and w0["three_sigma_pct"]:
        ratio = w1["three_sigma_pct"] / w0["three_sigma_pct"]
    return {
        "kind": KIND,
        "format_version": FORMAT_VERSION,
        "dobgen_version": __version__,
        "name": str(p.meta.get("name", "")),
        "spec": spec,
        "ts": float(p.ts),
        "m": int(p.m),
        "n_fine": int(p.n_fine),
        "track_pitch": float(p.track_pitch),
        "actuators": [{"name": a.name, "stroke_m": a.stroke_m} for a in p.actuators],
        "cases": names,
        "nominal": names[p.nominal],
        "options": {k: options[k] for k in sorted(options)},
        "do": export_do(d.do, p.names),
        "without_do": without,
        "with_do": with_,
        "worst": {"without_do": w0, "with_do": w1, "ratio": ratio},
        "checks": list(checks),
        "targets": list(targets),
        "rounds": int(d.rounds),
        "notes": [str(n) for n in d.notes],
    }


def dumps(doc: dict) -> str:
    """The file's text: sorted keys, one space indent, a final newline (deterministic)."""
    return json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n"


def _shape(m, label, error):
    a = np.asarray(m, float)
    if a.ndim != 2 and a.size:
        raise error(f"{label}: not a matrix")
    if not np.all(np.isfinite(a)):
        raise error(f"{label}: non-finite entries")
    if a.size and np.max(np.abs(a)) > MAX_ENTRY:
        raise error(f"{label}: an entry above {MAX_ENTRY:g} in magnitude")
    return a.reshape(a.shape if a.ndim == 2 else (0, 0))


def check(data, where: str = "design.json", error: type[DobgenError] = SpecError) -> dict:
    """Validate ``data`` (schema, then the checks of the module docstring); returns it."""

    def fail(msg):
        return error(where, msg) if error is SpecError else error(f"{where}: {msg}")

    if not isinstance(data, dict) or data.get("kind") != KIND:
        raise fail(f"not a multi-actuator design (kind {KIND!r} expected)")
    if data.get("format_version") != FORMAT_VERSION:
        raise fail(
            f"format_version {data.get('format_version')!r}; this dobgen reads "
            f"{FORMAT_VERSION}: design it again with dobgen design SPEC --out DIR"
        )
    err = jsonschema.exceptions.best_match(
        jsonschema.Draft202012Validator(schema()).iter_errors(data)
    )
    if err is not None:
        path = ".".join(str(x) for x in err.absolute_path) or "(top)"
        raise fail(f"at {path}: {err.message}")
    n = len(data["actuators"])
    do = data["do"]
    A, B = _shape(do["A"], "do.A", fail), _shape(do["B"], "do.B", fail)
    C, D = _shape(do["C"], "do.C", fail), _shape(do["D"], "do.D", fail)
    k = A.shape[0]
    if k > MAX_ORDER:
        raise fail(f"do: {k} states; at most {MAX_ORDER} (reduce it first)")
    if A.shape != (k, k) or B.shape != (k, n + 1) or C.shape != (n, k) or D.shape != (n, n + 1):
        raise fail(
            f"do: shapes A {A.shape}, B {B.shape}, C {C.shape}, D {D.shape} do not fit "
            f"{n} actuators (inputs e and {n} commands, {n} outputs)"
        )
    if np.any(D[:, 1:] != 0):
        raise fail("do.D: feedthrough from the commands (the DO must not have one)")
    if abs(do["dt"] - data["ts"]) > 1e-9 * data["ts"]:
        raise fail(f"do.dt {do['dt']} is not the PES period ts {data['ts']}")
    for key in ("without_do", "with_do"):
        if [r["case"] for r in data[key]] != data["cases"]:
            raise fail(f"{key}: one row per case, in the order of 'cases'")
    return data


def read(path, error: type[DobgenError] = SpecError) -> dict:
    """Read and check a multi-actuator design.json (a regular UTF-8 file, no NaN tokens)."""

    def no_constant(name):
        raise ValueError(f"{name} is not a JSON number")

    raw = read_regular(path, str(path), MAX_BYTES)
    try:
        data = json.loads(raw.decode("utf-8"), parse_constant=no_constant)
    except (UnicodeDecodeError, ValueError) as exc:
        msg = f"not valid JSON: {exc}"
        raise (error(str(path), msg) if error is SpecError else error(f"{path}: {msg}")) from None
    return check(data, str(path), error)


def check_system(g: StateSpace, where: str, error: type[DobgenError]) -> StateSpace:
    """A DO given as matrices (an .npz): finite entries of bounded size, dt finite > 0, at
    most :data:`MAX_ORDER` states; ``error(message)`` otherwise."""
    for name in ("A", "B", "C", "D"):
        m = np.asarray(getattr(g, name), float)
        if not np.all(np.isfinite(m)):
            raise error(f"{where}: {name} has non-finite entries")
        if m.size and np.max(np.abs(m)) > MAX_ENTRY:
            raise error(f"{where}: {name} has an entry above {MAX_ENTRY:g} in magnitude")
    if not (math.isfinite(g.dt) and g.dt > 0):
        raise error(f"{where}: dt must be finite and > 0 (got {g.dt})")
    if g.n > MAX_ORDER:
        raise error(f"{where}: {g.n} states; at most {MAX_ORDER} (reduce it first)")
    return g


def do_system(data: dict) -> StateSpace:
    """The DO of a checked design.json as a StateSpace at ts."""
    do = data["do"]
    n = len(data["actuators"])
    k = len(do["A"])
    A = np.asarray(do["A"], float).reshape(k, k)
    B = np.asarray(do["B"], float).reshape(k, n + 1)
    C = np.asarray(do["C"], float).reshape(n, k)
    return StateSpace(A, B, C, np.asarray(do["D"], float).reshape(n, n + 1), float(do["dt"]))
