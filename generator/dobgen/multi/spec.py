"""TOML description of a multi-actuator, multirate problem (format: docs/dual_stage.md).

``load(path)`` parses with tomllib and validates everything before any long work: every
error is a :class:`SpecError` naming the key.  Paths inside the file are relative to it.
``is_multi`` tells a multi-actuator document (a ``plant.actuators`` table) from a
single-actuator spec, ``data_files`` lists the files a document names (for copying an
example with its data), ``targets`` reads the optional ``[targets]`` table.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np

from dobgen.errors import SpecError
from dobgen.lti import StateSpace, tf2ss
from dobgen.multi.benchmark import load_rro
from dobgen.multi.modal import ModalActuator, ModeTable
from dobgen.multi.problem import Case, NoiseSource, Problem
from dobgen.multi.ssact import StateSpaceActuator
from dobgen.spec.reader import read_regular

__all__ = [
    "load",
    "parse",
    "design_options",
    "is_multi",
    "data_files",
    "read_doc",
    "targets",
    "TARGET_KEYS",
    "METHODS",
    "design_method",
    "hinf_options",
]

#: the largest multi-actuator spec or data file read (bytes)
MAX_FILE_BYTES = 16 << 20
#: [targets]: worst_ratio (worst-case 3 sigma with / without the DO), max_ms_increase_db
TARGET_KEYS = ("worst_ratio", "max_ms_increase_db")


def _get(d: dict, key: str, path: str, kind=None, default=...):
    if key not in d:
        if default is ...:
            raise SpecError(f"{path}.{key}", "missing")
        return default
    v = d[key]
    if kind is float and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if kind is not None and not isinstance(v, kind):
        raise SpecError(f"{path}.{key}", f"must be {kind.__name__} (got {type(v).__name__})")
    return v


def _floats(v, path: str) -> list:
    if not isinstance(v, list) or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in v
    ):
        raise SpecError(path, "must be a list of numbers")
    return [float(x) for x in v]


def _actuator(name: str, d: dict, base: Path) -> ModalActuator | StateSpaceActuator:
    """A sum of modes (``modes``) or a continuous state space (``state_space``: inline A, B,
    C, D or ``file`` + ``key``)."""
    path = f"plant.actuators.{name}"
    stroke = _get(d, "stroke", path, float, None)
    if ("modes" in d) == ("state_space" in d):
        raise SpecError(path, "give one of 'modes' (a sum of modes) or 'state_space'")
    if "state_space" in d:
        g = _system(_get(d, "state_space", path, dict), f"{path}.state_space", base, 0.0)
        if g.dt:
            raise SpecError(f"{path}.state_space", f"must be continuous (got dt = {g.dt:g})")
        return StateSpaceActuator(name, g, stroke)
    modes = _get(d, "modes", path, dict)
    table = ModeTable(
        *(
            tuple(_floats(_get(modes, k, f"{path}.modes"), f"{path}.modes.{k}"))
            for k in ("f_hz", "zeta", "kappa")
        )
    )
    return ModalActuator(
        name,
        table,
        _get(d, "gain", path, float, 1.0),
        _get(d, "normalize_dc", path, bool, False),
        stroke,
    )


def _system(d: dict, path: str, base: Path, dt: float) -> StateSpace:
    """A discrete system: ``file`` + ``key`` (JSON with A, B, C, D, dt), or inline A B C D
    (``A`` empty or absent: a static gain D) with ``dt`` (default: the required rate)."""
    if "file" in d:
        f = base / _get(d, "file", path, str)
        try:
            data = json.loads(read_regular(f, f"{path}.file", MAX_FILE_BYTES).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise SpecError(f"{path}.file", f"cannot read {f}: {exc}") from None
        key = _get(d, "key", path, str)
        if key not in data:
            raise SpecError(f"{path}.key", f"{key!r} not in {f.name} ({', '.join(data)})")
        d = dict(data[key])
    try:
        D = np.atleast_2d(np.array(d["D"], float))
        A = np.array(d.get("A", []), float)
        if A.size == 0:
            return StateSpace(
                np.zeros((0, 0)),
                np.zeros((0, D.shape[1])),
                np.zeros((D.shape[0], 0)),
                D,
                float(d.get("dt", dt)),
            )
        return StateSpace(
            A, np.array(d["B"], float), np.array(d["C"], float), D, float(d.get("dt", dt))
        )
    except (KeyError, ValueError, TypeError) as exc:
        raise SpecError(path, f"not a state space (A, B, C, D, dt): {exc}") from None


def _noise(d: dict, i: int) -> NoiseSource:
    path = f"disturbances.noise[{i}]"
    name = _get(d, "name", path, str)
    amp = _get(d, "amp", path, float, 1.0)
    entry = _get(d, "entry", path, str)
    if "mode" in d:
        g, z, f = _floats(d["mode"], f"{path}.mode")
        w = 2 * np.pi * f
        mag = np.sqrt(abs(g) / w) or 1.0
        filt = StateSpace(
            [[0.0, w], [-w, -2 * z * w]], [[0.0], [mag]], [[g / (w * mag), 0.0]], [[0.0]]
        )
    elif "sections" in d:
        secs = _get(d, "sections", path, list)
        parts = [
            tf2ss(
                _floats(s.get("num"), f"{path}.sections[{k}].num"),
                _floats(s.get("den"), f"{path}.sections[{k}].den"),
            )
            for k, s in enumerate(secs)
        ]
        filt = parts[0]
        for g in parts[1:]:
            filt = _series(filt, g)
        filt = StateSpace(
            filt.A,
            filt.B,
            filt.C * _get(d, "gain", path, float, 1.0),
            filt.D * _get(d, "gain", path, float, 1.0),
        )
    else:
        raise SpecError(path, "needs 'mode' = [g, zeta, f_hz] or 'sections' = [{num, den}, ...]")
    return NoiseSource(name, filt, entry, amp)


def _series(a: StateSpace, b: StateSpace) -> StateSpace:
    A = np.block([[a.A, np.zeros((a.n, b.n))], [b.B @ a.C, b.A]])
    return StateSpace(A, np.vstack([a.B, b.B @ a.D]), np.hstack([b.D @ a.C, b.C]), b.D @ a.D)


def _cases(pop: dict, names: list) -> tuple[tuple, int]:
    raw = _get(pop, "cases", "population", list)
    cases = []
    for i, c in enumerate(raw):
        path = f"population.cases[{i}]"
        extra = set(c) - set(names) - {"name"}
        if extra:
            raise SpecError(
                path,
                f"unknown actuator(s) {', '.join(sorted(extra))}; the plant has {', '.join(names)}",
            )
        fac = tuple(tuple(_floats(c.get(n, [1.0, 1.0, 1.0]), f"{path}.{n}")) for n in names)
        cases.append(Case(str(c.get("name", f"case{i + 1}")), fac))
    nominal = pop.get("nominal", cases[0].name if cases else "")
    idx = [c.name for c in cases].index(nominal) if nominal in [c.name for c in cases] else -1
    if idx < 0:
        raise SpecError("population.nominal", f"{nominal!r} is not a case name")
    return tuple(cases), idx


def parse(doc: dict, base: Path) -> Problem:
    """A :class:`Problem` from a parsed TOML document (see the module docstring)."""
    drive = _get(doc, "drive", "", dict)
    ts = _get(drive, "ts", "drive", float)
    acts_d = _get(_get(doc, "plant", "", dict), "actuators", "plant", dict)
    names = list(acts_d)
    acts = tuple(_actuator(n, d, base) for n, d in acts_d.items())
    ctrl = _get(doc, "controllers", "", dict)
    mr = _get(doc, "multirate", "", dict)
    m = _get(mr, "m", "multirate", int)
    filt = _get(mr, "filters", "multirate", dict)
    for what, d in (("controllers", ctrl), ("multirate.filters", filt)):
        if set(d) != set(names):
            raise SpecError(
                what,
                f"actuators {', '.join(sorted(d))} do not match the plant's "
                f"{', '.join(names)} (one per actuator, same names)",
            )
    controllers = tuple(_system(ctrl[n], f"controllers.{n}", base, ts) for n in names)
    filters = tuple(_system(filt[n], f"multirate.filters.{n}", base, ts / m) for n in names)
    cases, nominal = _cases(_get(doc, "population", "", dict), names)
    dist = _get(doc, "disturbances", "", dict)
    noises = tuple(_noise(d, i) for i, d in enumerate(_get(dist, "noise", "disturbances", list)))
    rro = np.zeros(1)
    if "rro_file" in dist:
        rro = load_rro(base / dist["rro_file"], _get(dist, "rro_scale", "disturbances", float, 1.0))
    return Problem(
        acts,
        controllers,
        filters,
        ts,
        m,
        _get(drive, "n_fine", "drive", int, 20),
        cases,
        noises,
        rro,
        _get(drive, "track_pitch", "drive", float),
        nominal,
        {
            "name": drive.get("name", ""),
            "design": dict(doc.get("design", {})),
            "targets": dict(doc.get("targets", {})),
        },
    )


def read_doc(path) -> dict:
    """The parsed TOML document of ``path`` (a regular UTF-8 file of bounded size)."""
    path = Path(path)
    raw = read_regular(path, str(path), MAX_FILE_BYTES)
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise SpecError(str(path), f"not UTF-8 text: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(str(path), f"not valid TOML: {exc}") from None
    except RecursionError:
        raise SpecError(str(path), "nested too deeply to be a spec") from None


def load(path) -> Problem:
    """Read and validate a TOML problem file."""
    path = Path(path)
    doc = read_doc(path)
    p = parse(doc, path.parent)
    design_options(p)
    targets(p)
    return p


def is_multi(doc: dict) -> bool:
    """True for a multi-actuator document (it has a ``plant.actuators`` table)."""
    plant = doc.get("plant")
    return isinstance(plant, dict) and isinstance(plant.get("actuators"), dict)


def data_files(doc: dict) -> list[str]:
    """The files a multi-actuator document names, in order of first mention: the actuators'
    ``state_space.file``, the controllers' and filters' ``file``, ``disturbances.rro_file``
    and ``drive.notice`` (the data's licence)."""
    names = []
    acts = doc.get("plant", {}).get("actuators", {})
    if isinstance(acts, dict):
        names += [
            a["state_space"].get("file")
            for a in acts.values()
            if isinstance(a, dict) and isinstance(a.get("state_space"), dict)
        ]
    for table in (doc.get("controllers"), doc.get("multirate", {}).get("filters")):
        if isinstance(table, dict):
            names += [d.get("file") for d in table.values() if isinstance(d, dict)]
    names += [doc.get("disturbances", {}).get("rro_file"), doc.get("drive", {}).get("notice")]
    out = []
    for n in names:
        if isinstance(n, str) and n not in out:
            out.append(n)
    return out


def targets(p: Problem) -> dict:
    """The ``[targets]`` table (keys :data:`TARGET_KEYS`, positive numbers), checked."""
    d = p.meta.get("targets", {})
    bad = set(d) - set(TARGET_KEYS)
    if bad:
        raise SpecError(
            "targets",
            f"unknown key(s) {', '.join(sorted(bad))}; allowed: {', '.join(TARGET_KEYS)}",
        )
    for k, v in d.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            raise SpecError(f"targets.{k}", f"must be a positive number (got {v!r})")
    return {k: float(v) for k, v in d.items()}


_DESIGN_INT = ("n_fir", "repeat", "fixed_point", "refine", "n_log", "max_cuts")
_DESIGN_FLOAT = ("ms_margin_db", "stroke_k", "effort_factor")
#: [design] keys that are not convex options: the method and the H-inf table
_DESIGN_OTHER = ("method", "hinf")
#: [design] method: the convex (Youla) DO or the paper's H-inf DO
METHODS = ("convex", "hinf")
_HINF_FLOAT = ("upper_db", "lower_db", "bandwidth_hz", "effort")
_HINF_INT = ("order", "model_order")


def design_options(p: Problem) -> dict:
    """The [design] table as keyword arguments for :class:`dobgen.multi.convex.Options`,
    checked (integers >= 0, ``n_fir`` and ``repeat`` >= 1; positive numbers); ``method``
    and the ``[design.hinf]`` table are checked too (:func:`design_method`,
    :func:`hinf_options`) and not returned."""
    d = p.meta.get("design", {})
    allowed = _DESIGN_INT + _DESIGN_FLOAT + _DESIGN_OTHER
    bad = set(d) - set(allowed)
    if bad:
        raise SpecError(
            "design",
            f"unknown key(s) {', '.join(sorted(bad))}; allowed: {', '.join(sorted(allowed))}",
        )
    design_method(p)
    hinf_options(p)
    out = {}
    for k, v in d.items():
        if k in _DESIGN_OTHER:
            continue
        if k in _DESIGN_INT:
            low = 1 if k in ("n_fir", "repeat", "n_log") else 0
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise SpecError(f"design.{k}", f"must be an integer >= {low} (got {v!r})")
            out[k] = v
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise SpecError(f"design.{k}", f"must be a positive number (got {v!r})")
            out[k] = float(v)
    return out


def design_method(p: Problem) -> str:
    """``[design] method``: ``"convex"`` (default) or ``"hinf"``."""
    m = p.meta.get("design", {}).get("method", "convex")
    if m not in METHODS:
        raise SpecError("design.method", f"must be one of {', '.join(METHODS)} (got {m!r})")
    return m


def _peaks(v) -> tuple:
    path = "design.hinf.peaks"
    if not isinstance(v, list):
        raise SpecError(path, "must be a list of [f_hz, zeta, depth_db]")
    out = []
    for i, pk in enumerate(v):
        f, z, dep = (_floats(pk, f"{path}[{i}]") + [None, None, None])[:3]
        if dep is None or len(pk) != 3 or not (f > 0 and z > 0):
            raise SpecError(f"{path}[{i}]", "must be [f_hz > 0, zeta > 0, depth_db]")
        out.append((f, z, dep))
    return tuple(out)


def hinf_options(p: Problem) -> dict:
    """The ``[design.hinf]`` table as keyword arguments for
    :class:`dobgen.multi.hinf.HinfOptions`, checked: ``upper_db``, ``lower_db`` (numbers),
    ``bandwidth_hz``, ``effort`` (> 0), ``order``, ``model_order`` (integers >= 1), ``peaks``
    (a list of ``[f_hz, zeta, depth_db]``)."""
    d = p.meta.get("design", {}).get("hinf", {})
    if not isinstance(d, dict):
        raise SpecError("design.hinf", "must be a table")
    allowed = _HINF_FLOAT + _HINF_INT + ("peaks",)
    bad = set(d) - set(allowed)
    if bad:
        raise SpecError(
            "design.hinf",
            f"unknown key(s) {', '.join(sorted(bad))}; allowed: {', '.join(sorted(allowed))}",
        )
    out = {}
    for k, v in d.items():
        if k == "peaks":
            out[k] = _peaks(v)
        elif k in _HINF_INT:
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise SpecError(f"design.hinf.{k}", f"must be an integer >= 1 (got {v!r})")
            out[k] = v
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise SpecError(f"design.hinf.{k}", f"must be a number (got {v!r})")
            if k in ("bandwidth_hz", "effort") and not v > 0:
                raise SpecError(f"design.hinf.{k}", f"must be > 0 (got {v!r})")
            out[k] = float(v)
    return out
