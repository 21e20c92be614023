"""Python model of a generated multirate controller, stepped exactly like its C.

Fixed formats are bit-exact (integer rows, round-to-nearest-ties-up with saturation, saturating
sums); float32 follows the C's left-to-right single-precision evaluation. The order of the
blocks is the C's: every outer controller, every DO channel at ts, then for each of the m
sub-steps every multirate filter and DO channel at ts / m.
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.multi_compile import Compiled
from dobgen.codegen.program import FixedState, Float32State

__all__ = ["MultiModel"]


class MultiModel:
    """``step(e)`` returns the ``m x n`` command block; ``enabled`` switches the DO (ramped)."""

    def __init__(self, comp: Compiled, ramp_log2: int):
        self.c = comp
        self.fmt = comp.fmt
        self.ramp_log2 = ramp_log2
        self.enabled = True
        self.ramp = 1 << ramp_log2
        self.reset()

    def reset(self):
        mk = (
            (lambda b: FixedState(b.part.q))
            if self.fmt.fixed
            else (lambda b: Float32State(b.part.run))
        )
        self.state = {b.name: mk(b) for b in self.c.blocks}

    def _clamp(self, e):
        if self.fmt.fixed:
            lim = 1 << self.fmt.frac
            return max(-lim, min(lim - 1, int(e)))
        e = np.float32(e)
        fs = np.float32(self.c.spec.e_full_scale)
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
        spec, st = self.c.spec, self.state
        m, ch = spec.m, spec.channels
        v = [st[f"cd_{c}"].step(e) for c in ch]
        has_do = spec.do is not None
        if has_do and not spec.do_fast:
            v = [self._add(v[j], self._ramped(st[f"do_{c}"].step(e))) for j, c in enumerate(ch)]
        u = []
        for _ in range(m):
            row = []
            for j, c in enumerate(ch):
                f = st.get(f"fm_{c}")
                x = f.step(v[j]) if f is not None else v[j]
                if has_do and spec.do_fast:
                    x = self._add(x, self._ramped(st[f"do_{c}"].step(e)))
                row.append(x)
            u.append(row)
        return u

    def run(self, e: np.ndarray, en: np.ndarray) -> np.ndarray:
        """(N, m, n) commands for the inputs ``e`` with the DO switch ``en`` per sample."""
        spec = self.c.spec
        out = np.zeros((len(e), spec.m, spec.n), dtype=np.int64 if self.fmt.fixed else np.float32)
        for k in range(len(e)):
            self.enabled = bool(en[k])
            out[k] = self.step(e[k])
        return out
