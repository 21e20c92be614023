"""Exact certificate that the saturation of a generated fixed-point controller never acts.

Reads the coefficient tables and rounding shifts from the generated ``<prefix>.c`` itself
(the row structure, which slots each row sums, from ``model.json``) and bounds every node
(row result, part output, and u = u_C - u_DO) for all time, for every input sequence with
|y| <= full scale, from the reset state:

- each row is ``t_k = sum_j c_kj v_j / 2^s_k + e_k`` in output LSB, ``|e_k| <= 1/2`` (round to
  nearest; the saturation is what is to be shown inactive), so every node is an exact dyadic
  linear function of the past inputs and rounding errors, with state matrix A (exact);
- **contraction certificate** (the tail and every error term rest on it): a rational
  symmetric P and a dyadic q < 1 with ``q^2 P - A' P A`` and P positive definite, checked
  exactly in integer arithmetic (Bareiss elimination: every leading principal minor > 0,
  Sylvester's criterion). Then ``||A^k x||_P <= q^k ||x||_P`` for every x and k, and
  ``sum_{k>=0} |c A^k x| <= ||c||_{P^-1} ||x||_P / (1 - q)`` (Cauchy-Schwarz in the P inner
  product; ``||c||_{P^-1}^2 = c P^-1 c`` from an exact bordered determinant). P comes from a
  floating-point Lyapunov solve, but only the exact check decides: a poor P fails, it cannot
  pass wrongly;
- the l1 norm from y (weight: full scale) is summed exactly for m < N with integer vectors
  (P_BITS fractional bits beyond the coefficients', floor after each product: an error below
  one unit per component and step, propagated to the sum through the contraction bound);
  the tail ``m >= N`` is ``||c||_{P^-1} ||A^N b||_P / (1 - q)``. N grows until that tail is
  below 2^-40 of full scale, so a pole near z = 1 only costs more steps (no fixed horizon
  limit, up to N_MAX);
- the l1 norms from the rounding errors (weight 1/2 LSB) are summed in float64 for the same
  N with a rigorous bound of every rounding (componentwise ``gamma_n |A| |w|`` per product,
  carried to the sum by the same contraction bound) plus the same tail: those terms enter
  at 2^-frac of the y terms, so float64 accuracy is ample there.

This is sound for any stable A, including slow and non-normal ones: the only facts used are
the exactly checked matrix inequality and the triangle inequality; floats appear only in
terms that are rounded up (``_up``, an inflation by 2^-40 of short float expressions, each
of relative error far below that).

The node bound is certified when it stays below the saturation limit 2^(frac) - 1 (in LSB of
the node). A wrong coefficient or shift in the C changes the bound; one that lets a node
reach the limit fails the certificate.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from dobgen.errors import VerificationError
from dobgen.pipeline.schema import load_model_json

__all__ = ["BoundsResult", "certify_saturation", "parse_controller"]

N_START = 64
N_MAX = 1 << 17  # longest exact partial sum (a pole at |z| = 0.9995 needs about 2^16)
N_CHECK = 256  # steps between two evaluations of the tail bound
TAIL = 2.0**-40  # the tail (in full-scale units) at which the partial sums stop
P_BITS = 128  # fractional bits of the exact iterate beyond the coefficients'
U = 2.0**-53  # unit roundoff of float64
INFL = 1 + 2.0**-40  # inflation of a short float expression (relative error << 2^-40)
TINY = 5e-324  # the smallest positive float: an upper bound of any positive underflow
FRAC = {"q31": 31, "q15": 15}


@dataclass(frozen=True)
class BoundsResult:
    nodes: int
    certified: bool
    worst_node: str
    worst_bound: float  # largest bound / saturation limit (< 1: certified)
    horizon: int  # N of the exact partial sums
    detail: str


def _tables(text: str, prefix: str) -> dict[str, list[int]]:
    out = {}
    for key in ("c", "d"):
        m = re.search(rf"{prefix}_{key}_k\[\d+\] DOB_ALIGNED\(8\) = \{{(.*?)\}};", text, re.S)
        if m is None:
            raise VerificationError(f"{prefix}.c: coefficient table {prefix}_{key}_k not found")
        body = re.sub(r"/\*.*?\*/", "", m.group(1), flags=re.S)
        body = re.sub(r"\((-?\d+) - 1\)", lambda g: str(int(g.group(1)) - 1), body)
        out[key] = [int(v) for v in re.findall(r"-?\d+", body)]
    return out


def _shifts(text: str, marker: str, end: str | None) -> list[int]:
    a = text.index(marker)
    b = text.index(end, a) if end else len(text)
    return [int(s) for s in re.findall(r"t\d+ = dob_rnd_sat\w*\(acc, (\d+)u\);", text[a:b])]


def parse_controller(cdir: Path, prefix: str) -> dict:
    """The parts as the C runs them: rows (sources, integer coefficients, shift) from the .c."""
    text = (cdir / f"{prefix}.c").read_text()
    model = load_model_json(cdir / "model.json")
    tabs = _tables(text, prefix)
    step = text[text.index(f"{prefix}_step({prefix}_t *c") :]
    shifts = {
        "c": _shifts(step, "/* outer loop C */", "/* disturbance observer */"),
        "d": _shifts(step, "/* disturbance observer */", "c->u_do = ud;"),
    }
    parts = {}
    for key, name in (("c", "C"), ("d", "DO")):
        p = model["program"][name]
        coefs, rows, base = tabs[key], [], 0
        if len(shifts[key]) != len(p["rows"]):
            raise VerificationError(
                f"{prefix}.c: {len(shifts[key])} rounded rows in the {name} part, "
                f"model.json has {len(p['rows'])}"
            )
        for k, r in enumerate(p["rows"]):
            m = len(r["src"])
            rows.append((list(r["src"]), coefs[base : base + m], shifts[key][k]))
            base += m
        parts[name] = {
            "n": int(p["n"]),
            "next": list(p["next_state"]),
            "out": int(p["out"]),
            "rows": rows,
        }
    return parts


def _affine(part: dict) -> list[list[Fraction]]:
    """Every slot as a vector over (x_0 .. x_{n-1}, y, e_0 .. e_{R-1})."""
    n, R = part["n"], len(part["rows"])
    width = n + 1 + R
    L = [[Fraction(int(i == s)) for i in range(width)] for s in range(n + 1)]
    for k, (src, coef, sh) in enumerate(part["rows"]):
        v = [Fraction(0)] * width
        for s, c in zip(src, coef):
            f = Fraction(c, 1 << sh)
            v = [a + f * b for a, b in zip(v, L[s])]
        v[n + 1 + k] += 1
        L.append(v)
    return L


def _to_int(rows: list[list[Fraction]], D: int) -> list[list[int]]:
    return [[int(v * (1 << D)) for v in r] for r in rows]


def _up(v: int, e: int) -> float:
    """An upper bound of |v| * 2^-e as a float."""
    v = abs(v)
    if v == 0:
        return 0.0
    if v.bit_length() - e > 1020:
        return math.inf
    if v.bit_length() <= 53:  # exact in binary64, unless the result is subnormal
        r = math.ldexp(float(v), -e)
        return r if r >= 2.0**-1000 else max(math.nextafter(r, math.inf), TINY)
    sh = v.bit_length() - 53
    return max(math.ldexp(float((v >> sh) + 1), sh - e), TINY)  # never rounds down to 0


def _matmul(a, b):
    bt = list(zip(*b))
    return [[sum(x * y for x, y in zip(r, c)) for c in bt] for r in a]


def _gamma(n: int) -> float:
    """gamma_n = n u / (1 - n u), rounded up: the relative error bound of an n-term float
    dot product (Higham, Accuracy and Stability, 3.1)."""
    return n * U / (1 - n * U) * INFL


def _pos_def(M: list[list[int]]) -> bool:
    """Exactly: is the symmetric integer matrix M positive definite (fraction-free Bareiss
    elimination; its pivots are the leading principal minors)."""
    a = [list(r) for r in M]
    prev = 1
    for k in range(len(a)):
        p = a[k][k]
        if p <= 0:
            return False
        for i in range(k + 1, len(a)):
            for j in range(k + 1, len(a)):
                a[i][j] = (a[i][j] * p - a[i][k] * a[k][j]) // prev  # exact (Bareiss)
        prev = p
    return True


def _dual_norms(Pi: list[list[int]], C: list[list[int]]) -> list[Fraction]:
    """c P^-1 c for every row c of C, exactly: Bareiss on [[P, C'], [C, 0]] eliminates the
    n pivots of P (P positive definite), leaving det(P) (0 - C P^-1 C') in the lower block."""
    n = len(Pi)
    a = [list(r) + [c[i] for c in C] for i, r in enumerate(Pi)]
    a += [list(c) + [0] * len(C) for c in C]
    prev = 1
    for k in range(n):
        p = a[k][k]
        for i in range(k + 1, len(a)):
            for j in range(k + 1, len(a)):
                a[i][j] = (a[i][j] * p - a[i][k] * a[k][j]) // prev
        prev = p
    return [Fraction(-a[n + i][n + i], prev) for i in range(len(C))]


@dataclass(frozen=True)
class Contraction:
    """``q^2 P - A' P A`` and P positive definite, checked exactly (P = ``Pi``, integers)."""

    Pi: list[list[int]]
    q: float  # dyadic, exact
    sqrt_lmax: float  # upper bound of sqrt(lambda_max(P)) (Gershgorin)
    cdual: list[float]  # upper bounds of ||c||_{P^-1} for every node row c


def _sqrt_up(v: Fraction) -> float:
    """An upper bound of sqrt(v) for an exact rational v >= 0."""
    if v <= 0:
        return 0.0
    try:
        f = float(v)
    except OverflowError:
        return math.inf
    if f < 2.0**-1000:  # underflow: v < 2^-1000 (plus rounding), so sqrt(v) < 2^-499
        return 2.0**-499
    return math.sqrt(f) * INFL


def _contraction(A: list[list[int]], D: int, C: list[list[int]]) -> Contraction | None:
    """A quadratic contraction certificate for A = ``A`` / 2^D, or None (not stable, or no
    candidate P passed the exact check)."""
    n = len(A)
    Af = np.array([[float(Fraction(x, 1 << D)) for x in r] for r in A])
    rho = float(np.max(np.abs(np.linalg.eigvals(Af))))
    if not rho < 1 - 2.0**-36:
        return None
    for frac_q in (0.5, 0.75, 0.875):
        qn = math.ceil((rho + frac_q * (1 - rho)) * 2**40)
        if qn >= 2**40:
            return None
        try:
            with warnings.catch_warnings():  # an ill-conditioned solve: the exact check decides
                warnings.simplefilter("ignore", sla.LinAlgWarning)
                Pf = sla.solve_discrete_lyapunov(Af.T * (2**40 / qn), np.eye(n))
        except (ValueError, np.linalg.LinAlgError):
            return None
        Pf = (Pf + Pf.T) / 2
        big = float(np.max(np.abs(Pf)))
        if not math.isfinite(big) or big <= 0:
            return None
        e = 60 - math.frexp(big)[1]
        Pi = [
            [round(math.ldexp(float(Pf[min(i, j), max(i, j)]), e)) for j in range(n)]
            for i in range(n)
        ]
        PA = _matmul(Pi, A)
        At = [list(c) for c in zip(*A)]
        APA = _matmul(At, PA)
        M = [
            [qn * qn * (Pi[i][j] << 2 * D) - (APA[i][j] << 80) for j in range(n)] for i in range(n)
        ]
        if _pos_def(Pi) and _pos_def(M):
            lmax = max(sum(abs(v) for v in r) for r in Pi)
            cd = [_sqrt_up(v / (1 << 2 * D)) for v in _dual_norms(Pi, C)]
            return Contraction(Pi, qn / 2**40, math.sqrt(lmax) * INFL, cd)
    return None


def _pnorm(con: Contraction, v: list[int], e: int) -> float:
    """Upper bound of ||v / 2^e||_P (exact quadratic form)."""
    quad = sum(x * sum(p * y for p, y in zip(r, v)) for x, r in zip(v, con.Pi))
    return _sqrt_up(Fraction(quad, 1 << (2 * e)))


def _y_column(A, D, C, b, con: Contraction) -> tuple[list[float], int]:
    """Upper bounds of sum_{m>=0} |c A^m b| (every node row c, b = ``b`` / 2^D) and the
    horizon N of the exact partial sum (then the certified tail)."""
    P = D + P_BITS
    Asp = [[(j, a) for j, a in enumerate(r) if a] for r in A]
    Csp = [[(j, c) for j, c in enumerate(r) if c] for r in C]
    v = [x << P_BITS for x in b]  # A^m b * 2^P, floored after each product
    acc = [0] * len(C)  # sum |c v| * 2^(P + D), exact
    w = 1.0 / (1 - con.q) * INFL
    err_step = con.sqrt_lmax * math.sqrt(len(A)) * 2.0**-P * INFL  # ||floor error||_P per step
    m = 0
    while True:
        for i, c in enumerate(Csp):
            acc[i] += abs(sum(x * v[j] for j, x in c))
        v = [sum(a * v[j] for j, a in r) >> D for r in Asp]
        m += 1
        if m % N_CHECK == 0 or m >= N_MAX:
            vn = _pnorm(con, v, P) + m * err_step  # ||A^m b||_P
            tail = max(cd * w * vn for cd in con.cdual)
            if (m >= N_START and tail <= TAIL) or m >= N_MAX:
                break
    out = []
    for i, cd in enumerate(con.cdual):
        prop = cd * w * m * err_step  # the floor errors, carried to the sum
        out.append((_up(acc[i], P + D) + prop + cd * w * vn) * INFL)
    return out, m


def _e_columns(A, D, C, E, con: Contraction, N: int) -> list[float]:
    """Upper bounds of sum_j sum_{m>=0} |c A^m e_j| for every node row c over the columns
    e_j (= ``E`` / 2^D), float64 partial sums of N steps with every rounding bounded."""
    n = len(A)
    Af = np.array([[float(Fraction(x, 1 << D)) for x in r] for r in A])
    Cf = np.array([[float(Fraction(x, 1 << D)) for x in r] for r in C]).reshape(len(C), n)
    W = np.array([[float(Fraction(x, 1 << D)) for x in col] for col in E]).reshape(-1, n).T
    aA, aC = np.abs(Af), np.abs(Cf)
    g = _gamma(n + 2)
    S = np.zeros(len(C))
    dsum = U * float(np.sum(np.linalg.norm(W, axis=0)))  # b converted to float64
    for _ in range(N):
        S += np.sum(np.abs(Cf @ W) + g * (aC @ np.abs(W)), axis=1)
        # |fl(Af W) - A W| <= gamma_{n+1} |Af| |W| (+ underflow: n^2 2^-1074 per column)
        dsum += (
            float(np.sum(np.linalg.norm(g * (aA @ np.abs(W)), axis=0))) + n * n * W.shape[1] * TINY
        )
        W = Af @ W
    S = S * (1 + _gamma(N + n + 4))
    w = 1.0 / (1 - con.q) * INFL
    wn = float(np.sum(np.linalg.norm(W, axis=0))) * INFL
    return [
        (float(S[i]) + cd * w * con.sqrt_lmax * (2 * dsum + wn)) * INFL
        for i, cd in enumerate(con.cdual)
    ]


def _part_bounds(part: dict, frac: int) -> tuple[list[float], int]:
    """Upper bounds of |slot| (in LSB of the slot, |y| <= 2^frac) for every row slot, and the
    horizon N used (0: no contraction certificate, no bound)."""
    n = part["n"]
    L = _affine(part)
    R = len(part["rows"])
    D = max((v.denominator.bit_length() - 1 for r in L for v in r), default=0)
    Li = _to_int(L, D)
    nodes = list(range(n + 1, n + 1 + R))
    weight = [float(2**frac)] + [0.5] * R  # |y| <= 2^frac, |e| <= 1/2
    direct = [sum(w * _up(Li[s][n + j], D) for j, w in enumerate(weight)) for s in nodes]
    if n == 0:
        return direct, 1
    A = [[Li[s][j] for j in range(n)] for s in part["next"]]
    cols = [[Li[s][n + j] for s in part["next"]] for j in range(1 + R)]  # B (y), E (rounding)
    C = [[Li[s][j] for j in range(n)] for s in nodes]
    con = _contraction(A, D, C)
    if con is None:
        return [], 0
    yb, N = _y_column(A, D, C, cols[0], con)
    eb = _e_columns(A, D, C, cols[1:], con, N)
    out = [
        math.nextafter((direct[i] + weight[0] * yb[i] + 0.5 * eb[i]) * INFL, math.inf)
        for i in range(len(nodes))
    ]
    return out, N


def certify_saturation(cdir: str | Path, prefix: str, fmt: str) -> BoundsResult:
    """Certify that no row, no part output and not u can reach the saturation limit."""
    cdir = Path(cdir)
    parts = parse_controller(cdir, prefix)
    frac = FRAC[fmt]
    lim = (2**frac - 1) / 2**frac  # the largest value, in full-scale units
    res = {k: _part_bounds(p, frac) for k, p in parts.items()}
    N = max(h for _, h in res.values())
    if any(h == 0 and parts[k]["n"] for k, (_, h) in res.items()):
        return BoundsResult(
            0,
            False,
            "-",
            math.inf,
            0,
            "no contraction certificate q^2 P - A' P A > 0 with q < 1 passed the exact check "
            "(an unstable or marginal mode): no certificate",
        )
    names, vals = [], []
    for key, (b, _) in res.items():
        for k, v in enumerate(b):
            names.append(f"{key} row {k}")
            vals.append(v / 2**frac)
    # u = u_C - u_DO (the DO ramp product rounds to nearest: at most 1/2 LSB more)
    uc = res["C"][0][parts["C"]["out"] - parts["C"]["n"] - 1]
    ud = res["DO"][0][parts["DO"]["out"] - parts["DO"]["n"] - 1]
    names.append("u = u_C - u_DO")
    vals.append((uc + ud + 0.5) / 2**frac)
    i = max(range(len(vals)), key=lambda j: vals[j])
    return BoundsResult(
        len(vals),
        vals[i] <= lim,
        names[i],
        vals[i] / lim,
        N,
        f"largest node bound {vals[i]:.9f} of full scale ({names[i]}); limit {lim:.9f}",
    )
