"""Python models of the generated controllers, stepped one sample at a time, and the plant.

Fixed point: the bit-exact integer model (same rounding and saturation as the C).
float32: the C kernel's sequential single-precision accumulation, emulated with
numpy float32 scalars in the same order (gcc -std=c99 does not contract to FMA).
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.cmodel import controller_model as program_model
from dobgen.verify.sil.fixedpoint import FRAC, QMatrix, row_step

__all__ = ["FixedController", "Float32Controller", "controller_model", "Plant"]


class FixedController:
    def __init__(self, model: dict):
        self.frac = FRAC[model["format"]]
        self.parts = {}
        for k, p in model["parts"].items():
            self.parts[k] = (
                QMatrix(
                    np.array(p["ab"], np.int64).reshape(p["n"], p["n"] + 1),
                    np.array(p["ab_shift"], int),
                ),
                QMatrix(
                    np.array(p["cd"], np.int64).reshape(1, p["n"] + 1), np.array(p["cd_shift"], int)
                ),
                p["n"],
            )
        self.reset()
        self.enabled = True

    def reset(self):
        self.x = {k: np.zeros(n, np.int64) for k, (_, _, n) in self.parts.items()}

    def step(self, y: int) -> tuple[int, bool]:
        lim = 2**self.frac
        y = max(-lim, min(lim - 1, int(y)))
        out = {}
        for k, (ab, cd, _n) in self.parts.items():
            v = np.append(self.x[k], y)
            out[k] = int(row_step(cd, v, self.frac)[0])
            self.x[k] = row_step(ab, v, self.frac)
        u = max(-lim, min(lim - 1, out["C"] - out["DO"])) if self.enabled else out["C"]
        return u, u in (lim - 1, -lim)


class Float32Controller:
    def __init__(self, model: dict):
        self.parts = {
            k: (
                np.array(p["ab"], np.float32).reshape(p["n"], p["n"] + 1),
                np.array(p["cd"], np.float32).reshape(1, p["n"] + 1),
                p["n"],
            )
            for k, p in model["parts"].items()
        }
        self.reset()
        self.enabled = True

    def reset(self):
        self.x = {k: [np.float32(0)] * n for k, (_, _, n) in self.parts.items()}

    @staticmethod
    def _rows(M, v):
        out = []
        for r in M:
            acc = np.float32(0)
            for a, b in zip(r, v):
                acc = np.float32(acc + np.float32(a * b))
            out.append(acc)
        return out

    def step(self, y: float) -> tuple[float, bool]:
        y = np.float32(y)
        out = {}
        for k, (ab, cd, _n) in self.parts.items():
            v = self.x[k] + [y]
            out[k] = self._rows(cd, v)[0]
            self.x[k] = self._rows(ab, v)
        u = np.float32(out["C"] - out["DO"]) if self.enabled else out["C"]
        return float(u), False


def controller_model(model: dict):
    if "program" in model:  # straight-line row programs (dobgen.cmodel: the model the C tests use)
        return program_model(model)
    return Float32Controller(model) if model["format"] == "float32" else FixedController(model)


class Plant:
    """The ZOH plant in float64; y is quantized to the wire format.

    One sample is one matrix-vector product: ``[x'; y'] = G [x; v]`` with
    ``G = [[A, B], [C A, C B]]``, where ``v`` is the disturbance plus the applied input (the
    computation delay, if any, is the caller's).  The bus loop and the Python reference both
    step this object, so their outputs agree to the bit.
    """

    def __init__(self, model: dict):
        P = model["P_d"]
        n = len(P["A"])
        A = np.array(P["A"], float).reshape(n, n)
        B = np.array(P["B"], float).reshape(n, 1)
        C = np.array(P["C"], float).reshape(1, n)
        self.n = n
        self.G = np.block([[A, B], [C @ A, C @ B]])
        self.fmt = model["format"]
        self.frac = FRAC.get(self.fmt)
        self.yfs, self.ufs = model["y_full_scale"], model["u_full_scale"]
        self.delay = model["delay"]
        if self.frac is not None:
            self.lim = 2**self.frac
            self.qscale = self.lim / self.yfs
            self.uscale = self.ufs / self.lim
        self.reset()

    def reset(self):
        """State zero, output zero."""
        self.z = np.zeros(self.n + 1)

    def output(self) -> float:
        """The present output y = C x."""
        return float(self.z[-1])

    def step(self, v: float) -> float:
        """x <- A x + B v; returns the new output."""
        z = self.z
        z[-1] = v
        self.z = z = self.G @ z
        return float(z[-1])

    def quantize_y(self, y: float):
        """y on the wire: float32, or the fixed-point integer (rounded, saturated)."""
        if self.frac is None:
            return float(np.float32(y))
        q = y * self.qscale
        lim = self.lim
        if q >= lim - 0.5 or q != q:
            return lim - 1
        if q < -lim:
            return -lim
        return round(q)

    def u_physical(self, u) -> float:
        """The command on the wire in the plant's input unit."""
        return float(u) if self.frac is None else float(u) * self.uscale
