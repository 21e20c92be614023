"""The DBC of a generated controller node, rendered from ``sil/controller.dbc.j2`` (one
actuator) or ``sil/multi_controller.dbc.j2`` (n actuators, m command sub-steps).

Written by ``dobgen codegen`` next to the C (no cantools needed); cantools and any
other DBC tool read it.  ``y`` and ``u`` carry the spec's physical units
(``plant.output_unit``, ``plant.input_unit``) and the wire scaling of the format:
Q31/Q15 integers scaled by full scale / 2^frac, float32 as IEEE single.
"""

from __future__ import annotations

import jinja2

from dobgen._version import __version__
from dobgen.app.resources import sil_dir

__all__ = ["FRAC", "render_dbc", "render_multi_dbc", "MULTI_CAN"]

FRAC = {"q31": 31, "q15": 15}  # fraction bits of the fixed-point formats


def _g(x: float) -> str:
    return f"{float(x):.17g}"


def _env() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(sil_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def _signal(fs: float, fmt: str, unit: str) -> dict:
    """Scale, range and unit of one 32-bit value signal at full scale ``fs``."""
    if fmt == "float32":
        return {"scale": "1", "min": "0", "max": "0", "unit": unit, "fs": _g(fs)}
    frac = FRAC[fmt]
    return {
        "scale": _g(fs / 2**frac),
        "min": _g(-fs),
        "max": _g(fs * (1 - 2.0**-frac)),
        "unit": unit,
        "fs": _g(fs),
    }


#: CAN identifiers of a multirate node: sensor, control, and the first command frame (channel j
#: sends on ``command_id + j``)
MULTI_CAN = {"sensor_id": 0x100, "command_id": 0x110, "control_id": 0x102}


def render_multi_dbc(fig: dict, can: dict | None = None, units: dict | None = None) -> str:
    """DBC text for a multirate controller node (``multi.json`` of ``dobgen codegen-multi``).

    Parameters
    ----------
    fig : dict
        ``multi.json``: ``prefix``, ``format``, ``channels``, ``m``, ``ts``, ``e_full_scale``,
        ``u_full_scale`` (one per channel).
    can : dict, optional
        ``sensor_id``, ``command_id`` (channel 0; channel j uses ``command_id + j``) and
        ``control_id``; :data:`MULTI_CAN` by default.
    units : dict, optional
        Physical units: ``"e"`` for the PES and one per channel name (e.g. ``{"e": "m",
        "vcm": "A"}``); a missing unit is written as "".

    Returns
    -------
    str
    """
    can = dict(MULTI_CAN, **(can or {}))
    units = units or {}
    fmt = fig["format"]
    chans = list(fig["channels"])
    commands = [
        dict(_signal(float(fs), fmt, units.get(c, "")), id=can["command_id"] + j, name=c)
        for j, (c, fs) in enumerate(zip(chans, fig["u_full_scale"]))
    ]
    ctx = {
        "version": __version__,
        "prefix": fig["prefix"],
        "fmt": fmt,
        "n": len(chans),
        "m": int(fig["m"]),
        "ts": _g(fig["ts"]),
        "sensor_id": can["sensor_id"],
        "control_id": can["control_id"],
        "sign": "+" if fmt == "float32" else "-",
        "e": _signal(float(fig["e_full_scale"]), fmt, units.get("e", "")),
        "commands": commands,
    }
    return _env().get_template("multi_controller.dbc.j2").render(ctx)


def render_dbc(model: dict) -> str:
    """DBC text for a controller model (the dict codegen writes as ``model.json``).

    Parameters
    ----------
    model : dict
        Needs ``prefix``, ``format``, ``can`` (three identifiers), ``y_full_scale``,
        ``u_full_scale`` and optionally ``units`` (``{"y": str, "u": str}``).

    Returns
    -------
    str
    """
    fmt = model["format"]
    yfs, ufs = float(model["y_full_scale"]), float(model["u_full_scale"])
    units = model.get("units") or {}
    ctx = {
        "version": __version__,
        "prefix": model["prefix"],
        "fmt": fmt,
        "sensor_id": model["can"]["sensor_id"],
        "command_id": model["can"]["command_id"],
        "control_id": model["can"]["control_id"],
        "y_unit": units.get("y", ""),
        "u_unit": units.get("u", ""),
        "y_fs": _g(yfs),
        "u_fs": _g(ufs),
    }
    if fmt == "float32":
        ctx.update(sign="+", y_scale="1", u_scale="1", y_min="0", y_max="0", u_min="0", u_max="0")
    else:
        frac = FRAC[fmt]
        ctx.update(
            sign="-",
            y_scale=_g(yfs / 2**frac),
            u_scale=_g(ufs / 2**frac),
            y_min=_g(-yfs),
            y_max=_g(yfs * (1 - 2.0**-frac)),
            u_min=_g(-ufs),
            u_max=_g(ufs * (1 - 2.0**-frac)),
        )
    return _env().get_template("controller.dbc.j2").render(ctx)
