"""Python models of the generated controllers, stepped one sample at a time, and the plant.

The controller is the bit-exact model of its straight-line program
(:mod:`dobgen.codegen.cmodel`, the model the generated Unity tests use); the plant is the
ZOH model in float64 with the wire quantization of the format.
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.cmodel import controller_model as program_model

__all__ = ["controller_model", "Plant"]

FRAC = {"q31": 31, "q15": 15}  # fraction bits of the fixed-point wire formats


def controller_model(model: dict):
    """The bit-exact model of a generated controller (its straight-line program, model.json)."""
    return program_model(model)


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
