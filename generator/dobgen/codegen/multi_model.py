"""Python model of a generated multirate controller, stepped exactly like its C.

Fixed formats are bit-exact (integer rows, round-to-nearest-ties-up with saturation, saturating
sums); float32 follows the C's left-to-right single-precision evaluation. The order of the
blocks is the C's: every outer controller, every DO channel at ts, then for each of the m
sub-steps every multirate filter and DO channel at ts / m.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from dobgen.codegen.cmodel import program_from_dict
from dobgen.codegen.multi_compile import Compiled
from dobgen.codegen.multi_mimo import MimoState
from dobgen.codegen.numformat import get_format
from dobgen.codegen.program import FixedState, Float32State

__all__ = ["MultiModel"]


class MultiModel:
    """``step(e)`` returns the ``m x n`` command block; ``enabled`` switches the DO (ramped).

    ``parts`` maps every block name (``cd_<ch>``, ``do_<ch>``, ``fm_<ch>``) to its integer
    program (QProgram, fixed formats) or its float32 program; ``do`` is None, ``"ts"``,
    ``"ts/m"`` or ``"res"`` (the residual DO ``mimo``, see multi_mimo.py, whose commands are
    clamped at ``v_scale``)."""

    def __init__(
        self,
        fmt: str,
        channels,
        m: int,
        e_full_scale: float,
        do,
        parts: dict,
        ramp_log2: int,
        mimo=None,
        v_scale=None,
    ):
        self.fmt = get_format(fmt)
        self.channels, self.m, self.efs, self.do = tuple(channels), int(m), float(e_full_scale), do
        self.parts = parts
        self.mimo = mimo
        self.v_lim = None if v_scale is None else [np.float32(x) for x in v_scale]
        self.ramp_log2 = ramp_log2
        self.enabled = True
        self.ramp = 1 << ramp_log2
        self.reset()

    @classmethod
    def from_compiled(cls, comp: Compiled, ramp_log2: int) -> MultiModel:
        fixed = comp.fmt.fixed
        parts = {b.name: (b.part.q if fixed else b.part.run) for b in comp.blocks}
        spec = comp.spec
        do = None if spec.do is None else ("ts/m" if spec.do_fast else "ts")
        if comp.mimo is not None:
            do = "res"
        return cls(
            comp.fmt.name,
            spec.channels,
            spec.m,
            spec.e_full_scale,
            do,
            parts,
            ramp_log2,
            comp.mimo,
            comp.v_scale,
        )

    @classmethod
    def from_json(cls, d: dict) -> MultiModel:
        """The model of a generated controller from its ``multi.json``."""
        frac = get_format(d["format"]).frac
        parts = {b["name"]: program_from_dict(b["program"], frac) for b in d["blocks"]}
        r = d.get("residual_do")
        mimo = (
            None
            if r is None
            else SimpleNamespace(
                N=r["N"],
                n=r["n"],
                fixed=frac is not None,
                rshift=tuple(r["rshift"]),
                rows=tuple((tuple(x["src"]), tuple(x["coef"])) for x in r["rows"]),
            )
        )
        return cls(
            d["format"],
            d["channels"],
            d["m"],
            d["e_full_scale"],
            d["do"],
            parts,
            int(d["do_ramp_log2"]),
            mimo,
            d["v_full_scale"],
        )

    def reset(self):
        fixed = self.fmt.fixed
        self.state = {
            k: (FixedState(p) if fixed else Float32State(p)) for k, p in self.parts.items()
        }
        self.mstate = None if self.mimo is None else MimoState(self.mimo, self.fmt.frac)

    def _clamp_v(self, j: int, v):
        """The residual DO's commands: q31 saturates at full scale already; float32 clamps."""
        if self.fmt.fixed:
            return v
        lim = self.v_lim[j]
        return np.float32(min(max(v, -lim), lim))

    def _clamp(self, e):
        if self.fmt.fixed:
            lim = 1 << self.fmt.frac
            return max(-lim, min(lim - 1, int(e)))
        e = np.float32(e)
        fs = np.float32(self.efs)
        return np.float32(min(max(e, -fs), fs))

    def _add(self, a, b):
        if self.fmt.fixed:
            lim = 1 << self.fmt.frac
            return max(-lim, min(lim - 1, a + b))
        return np.float32(a + b)

    def _ramped(self, d):
        return self.fmt.round_ramp(d, self.ramp, self.ramp_log2)

    def step(self, e) -> list:
        e = self._clamp(e)
        full = 1 << self.ramp_log2
        self.ramp = min(full, self.ramp + 1) if self.enabled else max(0, self.ramp - 1)
        st, m, ch = self.state, self.m, self.channels
        v = [st[f"cd_{c}"].step(e) for c in ch]
        if self.do == "ts":
            v = [self._add(v[j], self._ramped(st[f"do_{c}"].step(e))) for j, c in enumerate(ch)]
        elif self.do == "res":
            d = self.mstate.outputs(e)
            v = [self._clamp_v(j, self._add(v[j], self._ramped(d[j]))) for j in range(len(ch))]
            self.mstate.update(e, v)
        u = []
        for _ in range(m):
            row = []
            for j, c in enumerate(ch):
                f = st.get(f"fm_{c}")
                x = f.step(v[j]) if f is not None else v[j]
                if self.do == "ts/m":
                    x = self._add(x, self._ramped(st[f"do_{c}"].step(e)))
                row.append(x)
            u.append(row)
        return u

    def run(self, e: np.ndarray, en: np.ndarray) -> np.ndarray:
        """(N, m, n) commands for the inputs ``e`` with the DO switch ``en`` per sample."""
        out = np.zeros(
            (len(e), self.m, len(self.channels)), dtype=np.int64 if self.fmt.fixed else np.float32
        )
        for k in range(len(e)):
            self.enabled = bool(en[k])
            out[k] = self.step(e[k])
        return out
