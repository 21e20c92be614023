"""The DBC of a generated controller node, rendered from ``sil/controller.dbc.j2``.

Written by ``dobgen codegen`` next to the C (no cantools needed); cantools and any
other DBC tool read it.  ``y`` and ``u`` carry the spec's physical units
(``plant.output_unit``, ``plant.input_unit``) and the wire scaling of the format:
Q31/Q15 integers scaled by full scale / 2^frac, float32 as IEEE single.
"""

from __future__ import annotations

import jinja2

from dobgen._version import __version__
from dobgen.app.resources import sil_dir

__all__ = ["FRAC", "render_dbc"]

FRAC = {"q31": 31, "q15": 15}  # fraction bits of the fixed-point formats


def _g(x: float) -> str:
    return f"{float(x):.17g}"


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
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(sil_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    return env.get_template("controller.dbc.j2").render(ctx)
