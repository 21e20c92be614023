"""Python model of a generated controller, stepped sample by sample exactly like its C.

The same object serves the Unity/PIL test vectors (built from the codegen objects) and
the SIL harness (rebuilt from ``model.json``): fixed formats are bit-exact, float32
follows the C's left-to-right single-precision evaluation.
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.numformat import get_format
from dobgen.codegen.program import FixedState, Float32State, Program, QProgram, Row

__all__ = ["program_to_dict", "program_from_dict", "ControllerModel", "controller_model"]


def program_to_dict(p: Program, coef=None, rshift=None) -> dict:
    return {
        "n": p.n,
        "next_state": list(p.next_state),
        "out": p.out,
        "rows": [
            {
                "src": [s for s, _ in r.terms],
                "coef": list(coef[k])
                if coef is not None
                else [float(np.float32(c)) for _, c in r.terms],
                **({"rshift": int(rshift[k])} if rshift is not None else {}),
                "label": r.label,
            }
            for k, r in enumerate(p.rows)
        ],
    }


def program_from_dict(d: dict, frac: int | None):
    rows = tuple(
        Row(
            tuple((int(s), float(c) if frac is None else 0.0) for s, c in zip(r["src"], r["coef"])),
            r.get("label", ""),
        )
        for r in d["rows"]
    )
    p = Program(int(d["n"]), rows, tuple(d["next_state"]), int(d["out"]), ("",) * int(d["n"]))
    if frac is None:
        return p
    return QProgram(
        p,
        tuple(tuple(int(c) for c in r["coef"]) for r in d["rows"]),
        tuple(frac - int(r["rshift"]) for r in d["rows"]),
        frac,
    )


class ControllerModel:
    """u = u_C - g u_DO; g ramps between 0 and 1 over 2^ramp_log2 samples when the DO is
    switched."""

    def __init__(self, fmt: str, parts: dict, ramp_log2: int, y_full_scale: float):
        self.fmt = get_format(fmt)
        self.parts = parts  # {"C": Program | QProgram, "DO": ...}
        self.ramp_log2 = ramp_log2
        self.yfs = y_full_scale
        self.enabled = True
        self.reset()
        self.ramp = 1 << ramp_log2

    def reset(self):
        self.state = {
            k: (FixedState(p) if isinstance(p, QProgram) else Float32State(p))
            for k, p in self.parts.items()
        }

    def _clamp(self, y):
        if self.fmt.fixed:
            lim = 1 << self.fmt.frac
            return max(-lim, min(lim - 1, int(y)))
        y = np.float32(y)
        return np.float32(min(max(y, np.float32(-self.yfs)), np.float32(self.yfs)))

    def step_all(self, y):
        y = self._clamp(y)
        uc = self.state["C"].step(y)
        ud = self.state["DO"].step(y)
        full = 1 << self.ramp_log2
        self.ramp = min(full, self.ramp + 1) if self.enabled else max(0, self.ramp - 1)
        u = self.fmt.sub_sat(uc, self.fmt.round_ramp(ud, self.ramp, self.ramp_log2))
        return u, uc, ud

    def step(self, y):
        """SIL interface: (u, saturated)."""
        u, _, _ = self.step_all(y)
        if self.fmt.fixed:
            lim = 1 << self.fmt.frac
            return int(u), u in (lim - 1, -lim)
        return float(u), False

    def run(self, y: np.ndarray, en: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = np.zeros((3, len(y)), dtype=np.int64 if self.fmt.fixed else np.float64)
        for k in range(len(y)):
            self.enabled = bool(en[k])
            out[:, k] = self.step_all(y[k])
        return out[0], out[1], out[2]


def controller_model(model: dict) -> ControllerModel:
    """The model of a generated controller from its ``model.json``."""
    fmt = get_format(model["format"])
    parts = {k: program_from_dict(v, fmt.frac) for k, v in model["program"].items()}
    return ControllerModel(
        model["format"], parts, int(model["do_ramp_log2"]), float(model["y_full_scale"])
    )
