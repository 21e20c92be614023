"""Python models of the generated controllers, stepped one sample at a time, and the plant.

Fixed point: the bit-exact integer model (same rounding and saturation as the C).
float32: the C kernel's sequential single-precision accumulation, emulated with
numpy float32 scalars in the same order (gcc -std=c99 does not contract to FMA).
"""
from __future__ import annotations

import numpy as np

from dobgen.verify.sil.fixedpoint import FRAC, QMatrix, row_step


class FixedController:
    def __init__(self, model: dict):
        self.frac = FRAC[model["format"]]
        self.parts = {}
        for k, p in model["parts"].items():
            self.parts[k] = (QMatrix(np.array(p["ab"], np.int64).reshape(p["n"], p["n"] + 1),
                                     np.array(p["ab_shift"], int)),
                             QMatrix(np.array(p["cd"], np.int64).reshape(1, p["n"] + 1), np.array(p["cd_shift"], int)),
                             p["n"])
        self.reset()
        self.enabled = True

    def reset(self):
        self.x = {k: np.zeros(n, np.int64) for k, (_, _, n) in self.parts.items()}

    def step(self, y: int) -> tuple[int, bool]:
        lim = 2 ** self.frac
        y = max(-lim, min(lim - 1, int(y)))
        out = {}
        for k, (ab, cd, n) in self.parts.items():
            v = np.append(self.x[k], y)
            out[k] = int(row_step(cd, v, self.frac)[0])
            self.x[k] = row_step(ab, v, self.frac)
        u = max(-lim, min(lim - 1, out["C"] - out["DO"])) if self.enabled else out["C"]
        return u, u in (lim - 1, -lim)


class Float32Controller:
    def __init__(self, model: dict):
        self.parts = {k: (np.array(p["ab"], np.float32).reshape(p["n"], p["n"] + 1),
                          np.array(p["cd"], np.float32).reshape(1, p["n"] + 1), p["n"])
                      for k, p in model["parts"].items()}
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
        for k, (ab, cd, n) in self.parts.items():
            v = self.x[k] + [y]
            out[k] = self._rows(cd, v)[0]
            self.x[k] = self._rows(ab, v)
        u = np.float32(out["C"] - out["DO"]) if self.enabled else out["C"]
        return float(u), False


def controller_model(model: dict):
    if "program" in model:   # straight-line row programs (dobgen.codegen.cmodel: the model the C tests use)
        from dobgen.codegen.cmodel import controller_model as program_model
        return program_model(model)
    return Float32Controller(model) if model["format"] == "float32" else FixedController(model)


class Plant:
    """The ZOH plant with the computation delay, in float64; y is quantized to the wire format."""

    def __init__(self, model: dict):
        P = model["P_d"]
        n = len(P["A"])
        self.A = np.array(P["A"]).reshape(n, n)
        self.B = np.array(P["B"]).reshape(n, 1)[:, 0]
        self.C = np.array(P["C"]).reshape(1, n)[0]
        self.fmt = model["format"]
        self.frac = FRAC.get(self.fmt)
        self.yfs, self.ufs = model["y_full_scale"], model["u_full_scale"]
        self.delay = model["delay"]
        self.reset()

    def reset(self):
        self.x = np.zeros(self.A.shape[0])
        self.u_prev = 0.0

    def output(self) -> float:
        return float(self.C @ self.x)

    def quantize_y(self, y: float):
        if self.fmt == "float32":
            return float(np.float32(y))
        lim = 2 ** self.frac
        return int(max(-lim, min(lim - 1, np.round(y / self.yfs * lim))))

    def u_physical(self, u) -> float:
        return float(u) if self.fmt == "float32" else float(u) * self.ufs / 2 ** self.frac

    def advance(self, w: float, u_phys: float):
        applied = self.u_prev if self.delay else u_phys
        self.u_prev = u_phys
        self.x = self.A @ self.x + self.B * (w + applied)
