"""design.json: every matrix of P, Pn, C, W and C_DO, the certificate and the metrics.

Written by :func:`write_json`; read by :func:`load_design_json`, which checks it against
the versioned schema and the physical ranges of :mod:`dobgen.pipeline.schema` before any
later stage uses a value.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from dobgen.errors import CodegenError, SpecError
from dobgen.lti import StateSpace
from dobgen.pipeline.design import FORMAT_VERSION, Design
from dobgen.pipeline.schema import check_design, read_json
from dobgen.spec.parse import check_name

__all__ = [
    "KIND",
    "REQUIRED_SYSTEMS",
    "check_design_data",
    "design_to_dict",
    "load_design_json",
    "system",
    "write_json",
]

KIND = "dobgen-design"


def _clean(x):
    """JSON-safe copy: non-finite floats as strings, numpy scalars as Python numbers."""
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (list, dict)):
        return _clean(x.item())
    return x


def design_to_dict(d: Design, baselines=None) -> dict:
    """The design.json document of ``d`` (JSON-safe; non-finite figures as strings)."""
    sp = d.spec
    return _clean(
        {
            "kind": KIND,
            "format_version": FORMAT_VERSION,
            "name": sp.name,
            "description": sp.description,
            "spec_sha256": sp.sha256,
            "sample_rate_hz": sp.sample_rate_hz,
            "input_full_scale": sp.input_full_scale,
            "units": {"y": sp.units.output, "u": sp.units.input},
            "systems": {
                "P": d.plant.P.to_dict(),
                "Pn": d.plant.Pn.to_dict(),
                "C": d.outer.C.to_dict(),
                "W": d.W.to_dict(),
                "C_DO": d.synthesis.K.to_dict(),
                "P_d": d.sampled.loop.P_d.to_dict(),
                "C_d": d.sampled.loop.C_d.to_dict(),
                "C_DO_d": d.sampled.K_d.to_dict(),
            },
            "domain": d.domain,
            "can": {
                "sensor_id": d.spec.can.sensor_id,
                "command_id": d.spec.can.command_id,
                "control_id": d.spec.can.control_id,
            },
            "disturbance": {
                "kind": d.spec.disturbance.kind,
                "corner_rad_s": d.spec.disturbance.corner_rad_s,
                "order": d.spec.disturbance.order,
            },
            "delay_samples": d.sampled.loop.delay,
            "discretization": d.spec.implementation.discretization,
            "outer_loop_form": d.spec.implementation.outer_loop,
            "outer_loop": {
                "K": d.outer.K.tolist(),
                "L": d.outer.L.tolist(),
                "controller_poles": [p.as_dict() for p in d.outer.controller_poles],
                "estimator_poles": [p.as_dict() for p in d.outer.estimator_poles],
            },
            "certificate": d.certificate.as_dict(),
            "metrics": d.metrics(),
            "stage1_metrics": d.with_do_opt.as_dict() if d.with_do_opt else None,
            "baselines": baselines,
            "convex": d.convex.as_dict() if getattr(d, "convex", None) is not None else None,
            "population": d.population.as_dict()
            if getattr(d, "population", None) is not None
            else None,
            "codegen": sp.codegen.as_dict(),  # the spec's [codegen] keys (codegen's defaults)
        }
    )


def write_json(d: Design, path: Path, baselines=None) -> None:
    """Write ``d`` as design.json (sorted keys, one-space indent: byte-stable)."""
    path.write_text(json.dumps(design_to_dict(d, baselines), indent=1, sort_keys=True) + "\n")


REQUIRED_SYSTEMS = ("P_d", "C_d", "C_DO_d", "C_DO")


def load_design_json(path: str | Path) -> dict:
    """Read a design.json and check it against its schema and physical ranges.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict

    Raises
    ------
    CodegenError
        Naming the file and the field: not a regular file, too large, not UTF-8, NaN or
        Infinity tokens, another format_version (regenerate it with ``dobgen design``), a
        missing, mistyped, non-finite or out-of-range value, a wrong shape: never a
        traceback later.
    """
    data = read_json(path, CodegenError)
    where = str(path)
    if not isinstance(data, dict) or data.get("kind") != KIND:
        check_design(data, where)  # raises, naming what the file is (a multi-actuator design)
        raise CodegenError(f"{where} is not a dobgen design file (missing kind = {KIND!r})")
    if data.get("format_version") == FORMAT_VERSION:
        check_design_data(data, where)
    return check_design(data, where)


def _num(
    data: dict, dotted: str, where: str, positive: bool = False, allow_inf: bool = False
) -> float:
    v = data
    for k in dotted.split("."):
        if not isinstance(v, dict) or k not in v:
            raise CodegenError(f"{where}: {dotted} is missing")
        v = v[k]
    if allow_inf and v in ("inf", "-inf"):
        return float(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CodegenError(f"{where}: {dotted} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise CodegenError(f"{where}: {dotted} must be positive, got {v!r}")
    return float(v)


def _matrix(v, label: str, rows: int | None, cols: int | None) -> tuple[int, int]:
    if not isinstance(v, list) or not all(isinstance(r, list) for r in v):
        raise CodegenError(f"{label} must be a list of rows of numbers")
    if rows is not None and len(v) != rows:
        raise CodegenError(f"{label} must have {rows} rows, got {len(v)}")
    n_cols = len(v[0]) if v else (cols or 0)
    for i, r in enumerate(v):
        if len(r) != (cols if cols is not None else n_cols):
            raise CodegenError(
                f"{label}[{i}] must have {cols if cols is not None else n_cols} entries, "
                f"got {len(r)}"
            )
        for j, x in enumerate(r):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise CodegenError(f"{label}[{i}][{j}] must be a finite number, got {x!r}")
    return len(v), n_cols


def check_design_data(data: dict, where: str = "design.json") -> None:
    """Check the fields of a design.json that later stages read (see :func:`load_design_json`)."""
    try:
        check_name(data.get("name"))
    except SpecError as e:
        raise CodegenError(f"{where}: name: {e.message}") from None
    _num(data, "sample_rate_hz", where, positive=True)
    _num(data, "input_full_scale", where, positive=True)
    if data.get("domain") not in ("discrete", "continuous"):
        raise CodegenError(
            f"{where}: domain must be 'discrete' or 'continuous', got {data.get('domain')!r}"
        )
    if data.get("delay_samples", 0) not in (0, 1) or isinstance(data.get("delay_samples", 0), bool):
        raise CodegenError(
            f"{where}: delay_samples must be 0 or 1, got {data.get('delay_samples')!r}"
        )
    if not isinstance(data.get("spec_sha256", ""), str):
        raise CodegenError(f"{where}: spec_sha256 must be a string")
    _num(data, "certificate.gamma", where)
    _num(data, "certificate.hinf_norm", where)
    metrics = data.get("metrics")
    if not (isinstance(metrics, dict) and metrics.get("pes_improvement_pct") == "nan"):
        _num(data, "metrics.pes_improvement_pct", where)
    systems = data.get("systems")
    if not isinstance(systems, dict):
        raise CodegenError(f"{where}: systems is missing")
    for key in REQUIRED_SYSTEMS:
        if key not in systems:
            raise CodegenError(f"{where}: systems.{key} is missing")
    for key, g in systems.items():
        lab = f"{where}: systems.{key}"
        if not isinstance(g, dict) or not all(k in g for k in "ABCD"):
            raise CodegenError(f"{lab} must have A, B, C, D")
        n, _ = _matrix(g["A"], f"{lab}.A", None, None)
        if g["A"] and len(g["A"][0]) != n:
            raise CodegenError(f"{lab}.A must be square, got {n}x{len(g['A'][0])}")
        p, m = _matrix(g["D"], f"{lab}.D", None, None)
        if (p, m) != (1, 1):
            raise CodegenError(f"{lab}.D must be 1x1 (single input, single output), got {p}x{m}")
        if n:
            _matrix(g["B"], f"{lab}.B", n, 1)
            _matrix(g["C"], f"{lab}.C", 1, n)
        dt = g.get("dt", 0.0)
        if (
            isinstance(dt, bool)
            or not isinstance(dt, (int, float))
            or not math.isfinite(dt)
            or dt < 0
        ):
            raise CodegenError(f"{lab}.dt must be a finite number >= 0, got {dt!r}")
    can = data.get("can", {})
    if not isinstance(can, dict) or any(
        isinstance(can.get(k, 0), bool)
        or not isinstance(can.get(k, 0), int)
        or not 0 <= can.get(k, 0) <= 0x7FF
        for k in ("sensor_id", "command_id", "control_id")
    ):
        raise CodegenError(f"{where}: can identifiers must be 11-bit integers")


def system(data: dict, key: str) -> StateSpace:
    """The state-space system ``systems[key]`` of a checked design.json."""
    return StateSpace.from_dict(data["systems"][key])
