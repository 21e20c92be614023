"""Exact certificate that the saturation of a generated fixed-point controller never acts.

Reads the coefficient tables and rounding shifts from the generated ``<prefix>.c`` itself
(the row structure, which slots each row sums, from ``model.json``) and bounds every node
(row result, part output, and u = u_C - u_DO) for all time, for every input sequence with
|y| <= full scale, from the reset state, with exact integer arithmetic:

- each row is ``t_k = sum_j c_kj v_j / 2^s_k + e_k`` in output LSB, ``|e_k| <= 1/2`` (round to
  nearest; the saturation is what is to be shown inactive), so every node is an exact dyadic
  linear function of the past inputs and rounding errors;
- its l1 norm ``sum_m |c A^m b|`` is summed for ``m < N`` (integer vectors with P fractional
  bits and a rigorous bound of their accumulated error), each term rounded up to a float and
  summed with upward rounding;
- the tail ``m >= N`` is bounded by ``||c||_1 q / (1 - q) sum_{m<N} ||A^m b||_inf`` with
  ``q = ||A^N||_inf < 1`` computed exactly (A^N by repeated squaring of integers).

The node bound is certified when it stays below the saturation limit 2^(frac) - 1 (in LSB of
the node). A wrong coefficient or shift in the C changes the bound; one that lets a node
reach the limit fails the certificate.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from dobgen.errors import VerificationError

__all__ = ["BoundsResult", "certify_saturation", "parse_controller"]

N_START = 64
N_MAX = 8192
Q_TAIL = 2.0**-40  # ||A^N||_inf of the tail bound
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
    model = json.loads((cdir / "model.json").read_text())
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
    sh = max(0, v.bit_length() - 53)
    if v.bit_length() - e > 1020:
        return math.inf
    return max(math.ldexp(float((v >> sh) + 1), sh - e), TINY)  # never rounds down to 0


def _matmul(a, b):
    bt = list(zip(*b))
    return [[sum(x * y for x, y in zip(r, c)) for c in bt] for r in a]


def _power_norms(M: list[list[int]], D: int, n_max: int):
    """Yield (N, ||A^N||_inf) for N = 1, 2, 4, ... <= n_max, A = M / 2^D (upper bounds as floats),
    with exact integer repeated squaring."""
    P, e, N = M, D, 1
    while True:
        yield N, max((_up(sum(abs(v) for v in r), e) for r in P), default=0.0)
        if N >= n_max:
            return
        P, e, N = _matmul(P, P), 2 * e, 2 * N


def _horizon(A: list[list[int]], D: int) -> tuple[int, float, float]:
    """The smallest N = 2^k >= N_START with ||A^N||_inf <= Q_TAIL, that norm, and an upper bound
    K of ||A^i||_inf for every i < N (the product of max(1, ||A^(2^j)||) over j, since A^i is
    the product of the powers A^(2^j) of the binary digits of i). N = 0: no such N."""
    K, last = 1.0, math.inf
    for N, q in _power_norms(A, D, N_MAX):
        if N >= N_START and q <= Q_TAIL:
            return N, q, K
        # not decaying: unstable (fast growth) or marginal (no decay by N = 1024); a stable but
        # non-normal A may grow for a while first
        if q >= 1e12 or (N >= 1024 and q >= 1.0 and q >= last):
            return 0, q, K
        K = math.nextafter(K * max(1.0, q), math.inf)
        last = q
    return 0, last, K


def _part_bounds(part: dict, frac: int) -> tuple[list[float], int]:
    """Upper bounds of |slot| (in LSB of the slot, |y| <= 2^frac) for every row slot, and the
    horizon N used (0: no N <= N_MAX with ||A^N|| <= Q_TAIL, no bound).

    The impulse responses A^m b are carried with P fractional bits (floor after each product,
    an error below 2^-P per component and step); the accumulated error of step m is at most
    2^-P m K (K bounds ||A^i|| for i < N, see _horizon), added to every term (P is chosen so
    that it is negligible)."""
    n = part["n"]
    L = _affine(part)
    R = len(part["rows"])
    D = max((v.denominator.bit_length() - 1 for r in L for v in r), default=0)
    Li = _to_int(L, D)
    A = [[Li[s][j] for j in range(n)] for s in part["next"]]
    cols = [[Li[s][n + j] for s in part["next"]] for j in range(1 + R)]  # B (y), E (rounding)
    weight = [float(2**frac)] + [0.5] * R  # |y| <= 2^frac, |e| <= 1/2
    nodes = list(range(n + 1, n + 1 + R))
    C = [[Li[s][j] for j in range(n)] for s in nodes]
    direct = [sum(w * _up(Li[s][n + j], D) for j, w in enumerate(weight)) for s in nodes]
    if n == 0:
        return direct, 1
    N, q, K = _horizon(A, D)
    if N == 0:
        return [], 0
    P = max(D, int(math.log2(N) + math.log2(K)) + 120)
    c1 = [sum(_up(x, D) for x in c) for c in C]
    acc = [0.0] * len(nodes)
    vnorm = 0.0
    for j, w in enumerate(weight):
        v = [x << (P - D) for x in cols[j]]  # exact: b = cols / 2^D
        for m in range(N):
            # ||A^m b - v||_inf <= 2^-P sum_{i<m} ||A^i||_inf <= 2^-P m K
            lg = math.ceil(math.log2(m) + math.log2(K)) if m else 0
            err = 0.0 if m == 0 else max(math.ldexp(1.0, lg - P), TINY)
            for i, c in enumerate(C):
                t = _up(sum(x * y for x, y in zip(c, v)), P + D) + c1[i] * err
                acc[i] = math.nextafter(acc[i] + w * t, math.inf)
            vn = max(_up(x, P) for x in v) + err
            vnorm = math.nextafter(vnorm + w * vn, math.inf)
            v = [sum(x * y for x, y in zip(r, v)) >> D for r in A]
    tail_f = q / (1.0 - q) * (1 + 1e-12)
    out = [
        math.nextafter(direct[i] + acc[i] + c1[i] * tail_f * vnorm, math.inf) for i in range(len(C))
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
            N_MAX,
            f"no N <= {N_MAX} with ||A^N||_inf <= 2^-40 (a pole too close to the unit circle "
            "for this horizon): no certificate",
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
