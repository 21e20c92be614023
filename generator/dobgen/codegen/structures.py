"""Controller structures: how one discrete SISO part becomes a straight-line row program.

``Dense``: today's balanced state space, one full row per state.
``Modal``: real block diagonal (1x1 real poles, 2x2 blocks for complex pairs), each
block balanced on its own, so a lightly damped mode costs 8 multiply-accumulates.
``Sos``: a cascade of direct-form-I second-order sections (poles paired with the
nearest zeros, the section order with the lower rounding-noise gain of the two
classic orders), one rounding per section.

Each structure builds a :class:`~dobgen.codegen.program.Program` in physical units; scaling,
quantization, bounds and C are common (program.py, numformat.py).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.signal as sig

from dobgen.balance import balancing_transform
from dobgen.canonical import canonical_roots, rounded
from dobgen.codegen.program import (
    Program,
    Row,
    diff_l1,
    error_gains,
    l2_noise_gain,
    quantize_program,
    scale_program,
    slot_l1,
)
from dobgen.lti import StateSpace

__all__ = [
    "MODAL_MAX_COND",
    "SOS_MAX_REL_ERR",
    "MAX_PERMUTED",
    "L1_FINALISTS",
    "StructureUnavailable",
    "Dense",
    "Modal",
    "Sos",
    "STRUCTURES",
]

MODAL_MAX_COND = 1e8
SOS_MAX_REL_ERR = 1e-7
MAX_PERMUTED = 5  # section orders tried exhaustively up to this many sections
L1_FINALISTS = 40  # orders compared by their l1 rounding bound


class StructureUnavailable(Exception):
    """This structure cannot represent the part (the reason is the message)."""


def _freq_label(z: complex, fs: float) -> str:
    f = abs(np.angle(z)) * fs / (2 * np.pi)
    return f"{f:.0f} Hz, |z| {abs(z):.5f}"


def _check_tf(g: StateSpace, p: Program, what: str) -> None:
    A, B, _, C, D, _, _, _ = p.system()
    w = np.linspace(1e-3, np.pi, 512)
    z = np.exp(1j * w)

    def fr(A, B, C, D):
        n = A.shape[0]
        return np.array(
            [
                (C @ np.linalg.solve(zz * np.eye(n) - A, B))[0, 0] + D[0, 0] if n else D[0, 0]
                for zz in z
            ]
        )

    G, H = fr(g.A, g.B, g.C, g.D), fr(A, B, C, D)
    err = float(np.max(np.abs(G - H)) / max(np.max(np.abs(G)), 1e-300))
    if not err < SOS_MAX_REL_ERR:
        raise StructureUnavailable(
            f"{what} does not reproduce the transfer function (relative error {err:.2g})"
        )


@dataclass(frozen=True)
class Dense:
    name: str = "dense"
    doc: str = "balanced state space, full rows"

    def build(self, g: StateSpace, fs: float) -> Program:
        n = g.n
        rows = [
            Row(tuple((j, float(g.C[0, j])) for j in range(n)) + ((n, float(g.D[0, 0])),), "output")
        ]
        for i in range(n):
            rows.append(
                Row(
                    tuple((j, float(g.A[i, j])) for j in range(n)) + ((n, float(g.B[i, 0])),),
                    f"x{i}+ (balanced state {i})",
                )
            )
        return Program(
            n,
            tuple(rows),
            tuple(n + 2 + i for i in range(n)),
            n + 1,
            tuple(f"balanced state {i}" for i in range(n)),
        )


def _modal_blocks(g: StateSpace) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, complex]]:
    lam, V = np.linalg.eig(g.A)
    order = np.argsort(np.abs(np.angle(lam)) + 1e-9 * np.arange(len(lam)))
    cols, sizes, poles, used = [], [], [], set()
    for i in order:
        if i in used:
            continue
        used.add(i)
        if abs(lam[i].imag) <= 1e-12 * max(1.0, abs(lam[i])):
            cols.append(V[:, i].real[:, None])
            sizes.append(1)
            poles.append(complex(lam[i].real, 0))
        else:
            j = min(
                (j for j in order if j not in used), key=lambda j: abs(lam[j] - np.conj(lam[i]))
            )
            used.add(j)
            v = V[:, i] if lam[i].imag > 0 else V[:, j]
            cols.append(np.column_stack([v.real, v.imag]))
            sizes.append(2)
            poles.append(complex(lam[i].real, abs(lam[i].imag)))
    T = np.hstack(cols) if cols else np.zeros((0, 0))
    cond = np.linalg.cond(T) if g.n else 1.0
    if not cond < MODAL_MAX_COND:
        raise StructureUnavailable(
            f"the poles are (nearly) repeated: modal basis condition number {cond:.2g}"
        )
    Ti = np.linalg.inv(T)
    A, B, C = Ti @ g.A @ T, Ti @ g.B, g.C @ T
    out, k = [], 0
    for sz, z in zip(sizes, poles):
        Ab, Bb, Cb = A[k : k + sz, k : k + sz], B[k : k + sz], C[:, k : k + sz]
        if sz == 2:
            Ab = np.array([[z.real, z.imag], [-z.imag, z.real]])  # exact rotation form of the pair
            try:
                Tb = balancing_transform(Ab, Bb, Cb, True)
                Tbi = np.linalg.inv(Tb)
                Ab, Bb, Cb = Tbi @ Ab @ Tb, Tbi @ Bb, Cb @ Tb
            except (np.linalg.LinAlgError, ValueError):
                pass
        out.append((Ab, Bb, Cb, z))
        k += sz
    return out


@dataclass(frozen=True)
class Modal:
    name: str = "modal"
    doc: str = "real block diagonal (2x2 blocks per complex pair, balanced within blocks)"

    def build(self, g: StateSpace, fs: float) -> Program:
        blocks = _modal_blocks(g) if g.n else []
        n = g.n
        rows = []
        out_terms = []
        labels = []
        nexts = []
        k = 0
        for Ab, Bb, Cb, z in blocks:
            sz = Ab.shape[0]
            what = "real pole" if sz == 1 else "mode"
            for i in range(sz):
                terms = tuple((k + j, float(Ab[i, j])) for j in range(sz) if Ab[i, j] != 0.0)
                rows.append(
                    Row(terms + ((n, float(Bb[i, 0])),), f"x{k + i}+ ({what} {_freq_label(z, fs)})")
                )
                labels.append(f"{what} {_freq_label(z, fs)}")
                out_terms += [(k + i, float(Cb[0, i]))]
            k += sz
        rows.insert(0, Row(tuple(out_terms) + ((n, float(g.D[0, 0])),), "output"))
        nexts = tuple(n + 2 + i for i in range(n))
        p = Program(n, tuple(rows), nexts, n + 1, tuple(labels))
        _check_tf(g, p, "the modal form")
        return p


def _sos_program(sos: np.ndarray, fs: float, labels: list[str]) -> Program:
    """DF1 cascade: w_k = b0 v + b1 v1 + b2 v2 - a1 w1 - a2 w2, v the previous section's output."""
    # state layout: input history (2), then each section's output history (2)
    nsec = len(sos)
    n = 2 * (nsec + 1)
    rows = []
    # slots: states 0..n-1, y = n, rows n+1..
    in_slot, in_h = n, (0, 1)
    for k, s in enumerate(sos):
        b0, b1, b2, a0, a1, a2 = s / s[3]
        w_h = (2 * (k + 1), 2 * (k + 1) + 1)
        terms = [(in_slot, b0), (in_h[0], b1), (in_h[1], b2), (w_h[0], -a1), (w_h[1], -a2)]
        rows.append(
            Row(tuple((src, float(c)) for src, c in terms if c != 0.0), f"section {k}: {labels[k]}")
        )
        in_slot, in_h = n + 1 + k, w_h
    nexts = [n, 0]
    for k in range(nsec):
        nexts += [n + 1 + k, 2 * (k + 1)]
    state_labels = ["y[k-1]", "y[k-2]"]
    for k in range(nsec):
        state_labels += [f"w{k}[k-1]", f"w{k}[k-2]"]
    return _prune(Program(n, tuple(rows), tuple(nexts), n + nsec, tuple(state_labels)))


def _prune(p: Program) -> Program:
    """Drop states nothing reads (e.g. the second delay of a first-order section)."""
    n = p.n
    need = set()
    for r in p.rows:
        need |= {s for s, _ in r.terms if s < n}
    changed = True
    while changed:
        changed = False
        for i in list(need):
            s = p.next_state[i]
            if s < n and s not in need:
                need.add(s)
                changed = True
    keep = sorted(need)
    if len(keep) == n:
        return p
    m = len(keep)
    remap = {old: new for new, old in enumerate(keep)}

    def slot(s):
        if s < n:
            return remap[s]
        return s - n + m

    rows = tuple(Row(tuple((slot(s), c) for s, c in r.terms), r.label) for r in p.rows)
    return Program(
        m,
        rows,
        tuple(slot(p.next_state[i]) for i in keep),
        slot(p.out),
        tuple(p.state_labels[i] for i in keep),
    )


@dataclass(frozen=True)
class Sos:
    name: str = "sos"
    doc: str = "cascade of direct-form-I second-order sections, poles paired with the nearest zeros"

    def orders(self, g: StateSpace, fs: float) -> list[Program]:
        """Every section order (at most 5! of them), same pairing (poles with their nearest
        zeros)."""
        z, p, k = sig.ss2zpk(g.A, g.B, g.C, g.D)
        z = canonical_roots(z[np.isfinite(z)])  # a root at +-1e-17 is 0: no structure on roundoff
        p = canonical_roots(p)
        if k == 0 or not np.isfinite(k):
            raise StructureUnavailable("the part has zero gain")
        try:
            sos = sig.zpk2sos(z, p, k, pairing="nearest", analog=False)
        except ValueError as e:
            raise StructureUnavailable(f"pole/zero pairing failed ({e})") from None
        nsec = len(sos)
        perms = (
            itertools.permutations(range(nsec))
            if nsec <= MAX_PERMUTED
            else (tuple(range(nsec)), tuple(range(nsec))[::-1])
        )
        out = []
        for order in perms:
            s = sos[list(order)]  # sections commute: the gain rides on whichever section carries it
            labels = []
            for sec in s:
                r = np.roots(sec[3:]) if sec[5] != 0 or sec[4] != 0 else np.zeros(1)
                r = r[np.argmax(np.abs(r))]
                labels.append(("poles " if sec[5] != 0 else "pole ") + _freq_label(complex(r), fs))
            out.append(_sos_program(s, fs, labels))
        return out

    def build(self, g: StateSpace, fs: float) -> Program:
        """The section order with the lowest output-error bound: all orders ranked by the l2
        noise gain (fast), the best few compared by the l1 bound the code generator uses
        (rounding plus coefficient quantization, both in units of the format's LSB, which
        scale alike for q31 and q15)."""

        if g.n == 0:
            return Dense().build(g, fs)
        # near-ties rank as ties (stable sort: the permutation order decides, not roundoff)
        ranked = sorted(self.orders(g, fs), key=lambda q: rounded(l2_noise_gain(q)))[:L1_FINALISTS]
        best, cost = ranked[0], np.inf
        for p in ranked:
            l1 = slot_l1(p)
            if not l1.finite:
                break
            sp = scale_program(p, 1.0, float(l1.value[p.out, 0]), l1)
            q = quantize_program(sp, 31)
            c = (
                0.5 * float(np.sum(error_gains(sp.prog).value))
                + float(diff_l1(sp.prog, q.dequantized()).value[0, 0]) * 2.0**31
            )
            if rounded(c) < rounded(cost):
                best, cost = p, c
        _check_tf(g, best, "the section cascade")
        return best


STRUCTURES = {s.name: s for s in (Dense(), Modal(), Sos())}
