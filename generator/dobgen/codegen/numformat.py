"""Number formats of the generated controller: one object per format (float32, q31, q15).

Each format knows its C types, how it turns a controller part (a row program, see
program.py) into the program that runs (quantized or float32 coefficients), the
analytic output-error bound of that program, the bit-exact (fixed) or
operation-order-exact (float32) Python model, and how one row is written in C.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.codegen.program import (
    L1,
    FixedState,
    Float32State,
    Program,
    QProgram,
    ScaledProgram,
    diff_l1,
    error_gains,
    l1_matrix,
    optimize_rounding,
    quantize_program,
    round_sat,
    scale_program,
)
from dobgen.errors import CodegenError

__all__ = [
    "EPS32",
    "NODE_MARGIN_ITER",
    "NODE_SLACK",
    "PartRun",
    "FixedFormat",
    "node_bounds",
    "Float32Format",
    "FORMATS",
    "get_format",
]

EPS32 = float(np.finfo(np.float32).eps)
NODE_MARGIN_ITER = 4
NODE_SLACK = 1e-8  # relative slack of the float64 l1 bounds (l1_matrix: rel_tol 1e-9)


@dataclass(frozen=True, eq=False)
class PartRun:
    """One controller part as the generated code runs it."""

    label: str  # "C" or "DO"
    phys: Program  # physical units, float64 coefficients
    scaled: ScaledProgram  # normalized (fixed formats) / physical (float32: unit scales)
    q: QProgram | None  # fixed formats: the integer program
    run: Program  # the float image of what runs (dequantized / float32-rounded)
    bounded: bool  # l1 bounds exist (no marginal or unstable mode)
    node_peak: float  # fixed: largest analytic node magnitude / full scale (rounding incl.)


def _c_float(v: float) -> str:
    s = f"{np.float32(v).item():.9g}"
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + "f"


@dataclass(frozen=True)
class FixedFormat:
    name: str
    frac: int
    ctype: str
    acc: str  # signed accumulator type (ramp product)
    row_acc: str  # accumulator of the generated rows
    round_fn: str  # C helper rounding a row accumulator
    fixed: bool = True

    def c_mac(self, first: bool, coef: str, src: str) -> str:
        """One multiply-accumulate of a generated row."""
        if self.name == "q31":
            return f"acc = dob_mac_q31({'0' if first else 'acc'}, {coef}, {src});"
        return f"acc {'=' if first else '+='} ({self.acc}){coef} * ({self.acc}){src};"

    @property
    def kern(self) -> str:
        return self.name

    @property
    def lsb(self) -> float:
        return 2.0**-self.frac

    def literal(self, v: int) -> str:
        v = int(v)
        if self.ctype == "int32_t":
            return f"({v + 1} - 1)" if v == -(2**31) else str(v)
        return str(v)

    def prepare(self, label: str, phys: Program, l1: L1, y_scale: float, u_scale: float) -> PartRun:
        """Scale every node by its l1 bound, quantize, and re-scale any node the quantized
        coefficients plus rounding could bring within the l1 sums' slack of full scale (so the
        saturation never acts, with a margin an exact computation can confirm).

        A node is re-scaled when its float64 bound exceeds ``1 - NODE_SLACK``; it is then
        scaled to ``NODE_TARGET`` of full scale (after the second round: one more bit of
        headroom, a factor 2, so the loop ends). The program is quantized again after every
        re-scaling: the integer program, its scaling and so its error bound always belong
        together."""
        sp = scale_program(phys, y_scale, u_scale, l1)
        if not l1.finite:
            raise CodegenError(
                f"{label}: no fixed-point scaling exists (a marginal or unstable mode: "
                "its impulse response does not decay)"
            )
        grow = np.ones(phys.nslots)
        rows = np.arange(phys.n + 1, phys.nslots)
        slack = self.node_slack
        for it in range(NODE_MARGIN_ITER + 1):
            q = optimize_rounding(sp, quantize_program(sp, self.frac))
            peak_nodes = node_bounds(q)
            peak = float(np.max(peak_nodes[rows]))
            over = [s for s in rows[peak_nodes[rows] > 1 - slack] if s != phys.out]
            if not over:
                break
            if it == NODE_MARGIN_ITER:
                raise CodegenError(
                    f"{label}: {len(over)} node(s) stay within {slack:.2g} of full scale after "
                    f"{NODE_MARGIN_ITER} re-scalings (largest {peak:.9f}): no margin for "
                    "saturation-free rounding"
                )
            for s in over:
                grow[s] *= peak_nodes[s] / (1 - 4 * slack) if it < 2 else 2.0
            sc = scale_program(phys, y_scale, u_scale, l1).scale * grow
            for _k in range(phys.n + 1):
                for i, src in enumerate(phys.next_state):
                    sc[i] = sc[src]
            sp = _rescaled(phys, sc)
        return PartRun(label, phys, sp, q, q.dequantized(), True, peak)

    @property
    def node_slack(self) -> float:
        """The relative slack of the float64 l1 node bounds (their tail tolerance and
        summation error are below 1e-8), and at least 16 LSB: the margin kept below full
        scale."""
        return max(16 * self.lsb, NODE_SLACK)

    def u_full_scale(self, ufs: float, margin: float, rc: list[tuple[float, float]]) -> float:
        """The full scale of u = u_C - u_DO so that the sum of the parts' l1 bounds (``ufs``
        is that sum times ``1 + margin``) plus their error bounds ``rc`` ((rounding,
        coefficient) in LSB of u, from :meth:`bound_lsb`) and 2 LSB (the DO ramp's rounding,
        the last LSB) stays below full scale: ``ufs`` itself while those errors fit in half
        the margin, else widened by them."""
        err = (sum(r + c for r, c in rc) + 2.0) * self.lsb
        if err <= margin / 2:
            return ufs
        if err >= 0.5:
            raise CodegenError(
                f"the output error bound ({err / self.lsb:.4g} LSB) is half the {self.name} "
                "range or more: no fixed-point scaling of u"
            )
        return ufs / (1 - err)

    def bound_lsb(self, r: PartRun) -> tuple[float, float]:
        """(rounding, coefficient quantization) bounds of |u - u_exact| in output LSB for
        |y| <= full scale."""
        rnd = 0.5 * float(np.sum(error_gains(r.run).value))
        coef = float(diff_l1(r.scaled.prog, r.run).value[0, 0]) / self.lsb
        return rnd, coef

    def model(self, r: PartRun):
        return FixedState(r.q)

    def round_ramp(self, ud: int, ramp: int, log2: int) -> int:
        if ramp >= (1 << log2):
            return ud
        if ramp == 0:
            return 0
        return round_sat(ud * ramp, log2, self.frac)

    def sub_sat(self, a, b):
        lim = 1 << self.frac
        return max(-lim, min(lim - 1, a - b))


def _rescaled(phys: Program, s: np.ndarray) -> ScaledProgram:
    n = phys.n
    coefs = [[c * s[src] / s[n + 1 + k] for src, c in r.terms] for k, r in enumerate(phys.rows)]
    return ScaledProgram(phys.with_coefficients(coefs), s, True, 0)


def node_bounds(q: QProgram) -> np.ndarray:
    """Analytic bound of |slot| / full scale for every slot of the integer program, |y| <= 1:
    l1 of the quantized response plus half an LSB per row through its l1 gain to the slot."""
    p = q.dequantized()
    A, B, Be, _, _, _, Cn, Dn = p.system()
    L = p.maps()
    De = L[:, p.n + 1 :]
    lin = l1_matrix(A, B, Cn, Dn).value[:, 0]
    err = l1_matrix(A, Be, Cn, De).value.sum(axis=1) * 0.5 * 2.0**-q.frac
    return lin + err


@dataclass(frozen=True)
class Float32Format:
    name: str = "float32"
    ctype: str = "float"
    acc: str = "float"
    row_acc: str = "float"
    fixed: bool = False
    frac: int | None = None

    def c_mac(self, first: bool, coef: str, src: str) -> str:
        """One multiply-accumulate of a generated row (dob_mac_f32: one VMLA on Cortex-M)."""
        if first:
            return f"acc = {coef} * {src};"
        return f"acc = dob_mac_f32(acc, {coef}, {src});"

    @property
    def kern(self) -> str:
        return "f32"

    def literal(self, v: float) -> str:
        return _c_float(v)

    def prepare(self, label: str, phys: Program, l1: L1, y_scale: float, u_scale: float) -> PartRun:
        sp = ScaledProgram(phys, l1.value[:, 0] * y_scale, l1.finite, l1.samples)
        run = phys.with_coefficients(
            [[float(np.float32(c)) for _, c in r.terms] for r in phys.rows]
        )
        return PartRun(label, phys, sp, None, run, l1.finite, float("nan"))

    def bound_abs(self, r: PartRun, y_scale: float, horizon: int | None) -> float:
        """|u_f32 - u_f64| bound in physical units (|y| <= y_scale): each row's float32 sum of m
        products errs by at most (m + 1) eps sum |c_j| |v_j| (coefficient rounding included);
        those errors reach the output through their l1 gains."""
        p = r.phys
        vmax = np.array(r.scaled.scale, float)
        vmax[p.n] = y_scale
        A, _, Be, C, _, De, _, _ = p.system()
        gains = l1_matrix(A, Be, C, De, horizon).value[0]
        per_row = np.array(
            [
                (len(row.terms) + 1)
                * EPS32
                / (1 - (len(row.terms) + 1) * EPS32)
                * sum(abs(c) * vmax[s] for s, c in row.terms)
                for row in p.rows
            ]
        )
        return float(gains @ per_row) * (1 + 1e-6)

    def model(self, r: PartRun):
        return Float32State(r.run)

    def round_ramp(self, ud, ramp: int, log2: int):
        if ramp >= (1 << log2):
            return ud
        return np.float32(ud * np.float32(ramp / (1 << log2)))

    def sub_sat(self, a, b):
        return np.float32(a - b)


FORMATS = {
    "float32": Float32Format(),
    "q31": FixedFormat("q31", 31, "int32_t", "int64_t", "dob_acc_q31_t", "dob_rnd_sat_acc_q31"),
    "q15": FixedFormat("q15", 15, "int16_t", "int32_t", "int32_t", "dob_rnd_sat_q15"),
}


def get_format(name: str):
    try:
        return FORMATS[name]
    except KeyError:
        raise CodegenError(f"unknown format {name!r}; valid: {', '.join(FORMATS)}") from None
