"""Controller structures: how one discrete SISO part becomes a straight-line row program.

``Dense``: today's balanced state space, one full row per state.
``Modal``: real block diagonal (1x1 real poles, 2x2 blocks for complex pairs), each
block balanced on its own, so a lightly damped mode costs 8 multiply-accumulates.
``Sos``: a cascade of direct-form-I second-order sections (poles paired with the
nearest zeros, the section order with the lowest error estimate, near-ties decided by a
canonical rule, not by roundoff), one rounding per section.

Each structure builds a :class:`~dobgen.codegen.program.Program` in physical units; scaling,
quantization, bounds and C are common (program.py, numformat.py).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np
import scipy.signal as sig

from dobgen.balance import balancing_transform
from dobgen.canonical import canonical_roots, canonical_signs, rounded
from dobgen.codegen.program import (
    MIN_SHIFT,
    Program,
    Row,
    error_gains,
    l2_noise_gain,
    scale_program,
    slot_l1,
)
from dobgen.lti import StateSpace

__all__ = [
    "TIE_REL",
    "ORDER_TIE_LSB",
    "tolerant_order",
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
# costs within this (relative) of each other are ties: 1e7 x the roundoff of a cost, 1e3 x the
# spread of a design between BLAS kernels (1e-9), far below any difference that matters
TIE_REL = 1e-6
# structures whose q31 / q15 bounds are within one LSB are ties: the coefficient part of a bound
# moves by up to an LSB when a coefficient crosses a rounding boundary on another machine
ORDER_TIE_LSB = 1.0


def tolerant_order(values, rel: float = TIE_REL) -> list[int]:
    """Indices of ``values`` in increasing order, where values within ``rel`` (relative) of the
    smallest value of their run are a tie, kept in index order.

    A run starts at the smallest value not yet placed and takes every value within ``rel`` of
    it; so two machines whose values differ by far less than ``rel`` get the same order unless
    a value sits within roundoff of a run's edge (a chain of near-ties), which a tolerance of
    1e-6 against a spread of 1e-9 makes a one-in-a-thousand event per pair of values.
    """
    idx = sorted(range(len(values)), key=lambda i: (values[i], i))
    out: list[int] = []
    k = 0
    while k < len(idx):
        v0 = values[idx[k]]
        j = k
        while j < len(idx) and (
            values[idx[j]] == v0 or values[idx[j]] <= v0 + rel * abs(v0) + 1e-300
        ):
            j += 1
        out += sorted(idx[k:j])
        k = j
    return out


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
    tiny = 1e-9 * max(1.0, float(np.max(np.abs(lam)))) if lam.size else 0.0
    # by frequency, then radius, each to 9 digits (roundoff does not reorder two modes), then
    # the eigenvalue's own canonical position (the conjugate with positive imaginary part
    # first); a pole at roundoff distance from z = 0 has frequency 0, not the sign's 0 or pi
    order = sorted(
        range(len(lam)),
        key=lambda i: (
            rounded(abs(float(np.angle(lam[i])))) if abs(lam[i]) > tiny else 0.0,
            rounded(float(abs(lam[i]))),
            -rounded(float(lam[i].imag)),
            i,
        ),
    )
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
        # each state's sign fixed (an eigenvector's sign, a balanced block's signs: arbitrary)
        cb = canonical_signs(StateSpace(Ab, Bb, Cb, np.zeros((Cb.shape[0], Bb.shape[1]))))
        Ab, Bb, Cb = cb.A, cb.B, cb.C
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
        p.origin,
    )


def _canonical_sections(sos: np.ndarray) -> list[int]:
    """The sections in a canonical order (the order every permutation is numbered from): by
    the largest pole radius, then its frequency, each to 6 digits (a pole that another
    machine moves by 1e-9 keeps its place), then the given order."""

    def key(i):
        sec = sos[i]
        r = np.roots(sec[3:]) if sec[4] != 0 or sec[5] != 0 else np.zeros(1)
        r = complex(r[np.argmax(np.abs(r))])
        return (rounded(abs(r), 6), rounded(abs(float(np.angle(r))), 6), i)

    return sorted(range(len(sos)), key=key)


@dataclass(frozen=True)
class Sos:
    name: str = "sos"
    doc: str = "cascade of direct-form-I second-order sections, poles paired with the nearest zeros"

    def sections(self, g: StateSpace) -> np.ndarray:
        """The second-order sections (poles paired with their nearest zeros) in canonical
        order."""
        z, p, k = sig.ss2zpk(g.A, g.B, g.C, g.D)
        z = canonical_roots(z[np.isfinite(z)])  # a root at +-1e-17 is 0: no structure on roundoff
        p = canonical_roots(p)
        if k == 0 or not np.isfinite(k):
            raise StructureUnavailable("the part has zero gain")
        try:
            sos = sig.zpk2sos(z, p, k, pairing="nearest", analog=False)
        except ValueError as e:
            raise StructureUnavailable(f"pole/zero pairing failed ({e})") from None
        order = _canonical_sections(sos)
        if order[0] != 0:  # the gain (zpk2sos: on its first section) on the canonical first
            b = sos[0, :3]
            lead = b[np.flatnonzero(b)[0]]
            sos[0, :3] = b / lead
            sos[order[0], :3] = sos[order[0], :3] * lead
        return sos[order]

    def in_order(self, sos: np.ndarray, order: tuple[int, ...], fs: float) -> Program:
        """The cascade of ``sos`` in section order ``order`` (recorded as its origin)."""
        s = sos[list(order)]  # sections commute: the gain rides on whichever section carries it
        labels = []
        for sec in s:
            r = np.roots(sec[3:]) if sec[5] != 0 or sec[4] != 0 else np.zeros(1)
            r = r[np.argmax(np.abs(r))]
            labels.append(("poles " if sec[5] != 0 else "pole ") + _freq_label(complex(r), fs))
        return replace(_sos_program(s, fs, labels), origin=tuple(order))

    def orders(self, g: StateSpace, fs: float) -> list[Program]:
        """Every section order (at most 5! of them), same pairing (poles with their nearest
        zeros)."""
        sos = self.sections(g)
        nsec = len(sos)
        perms = (
            itertools.permutations(range(nsec))
            if nsec <= MAX_PERMUTED
            else (tuple(range(nsec)), tuple(range(nsec))[::-1])
        )
        return [self.in_order(sos, order, fs) for order in perms]

    def build(self, g: StateSpace, fs: float) -> Program:
        """The section order with the lowest output-error estimate: all orders ranked by the
        l2 noise gain (fast), the best few compared by the l1 rounding bound plus a smooth
        estimate of the coefficient-quantization bound (:func:`_order_cost`, in LSB, which
        scale alike for q31 and q15); near-ties (TIE_REL) go to the earlier in that ranking."""

        if g.n == 0:
            return Dense().build(g, fs)
        # near-ties rank as ties (tolerant_order: the permutation order decides, not roundoff)
        progs = self.orders(g, fs)
        l2 = [l2_noise_gain(q) for q in progs]
        ranked = [progs[i] for i in tolerant_order(l2)][:L1_FINALISTS]
        costs = []
        for p in ranked:
            l1 = slot_l1(p)
            if not l1.finite:
                break
            costs.append(_order_cost(p, l1))
        best = ranked[tolerant_order(costs)[0]] if costs else ranked[0]
        _check_tf(g, best, "the section cascade")
        return best


def _order_cost(p: Program, l1) -> float:
    """The key section orders are compared by, in q31 LSB of the output: the rounding bound
    plus a smooth estimate of the coefficient-quantization bound.

    The estimate takes each row's coefficients as off by half an LSB of its Q format (the LSB
    taken as the row's coefficient l1 norm times 2^-31 rather than the power of two above
    it), acting on nodes at full scale, through the row's l1 gain to the output. Unlike the
    quantized coefficients' own error (which jumps by up to an LSB when a coefficient crosses
    a rounding boundary on another machine), it is a smooth function of the design, so two
    machines rank the orders alike (ties within TIE_REL: the order's rank by noise gain)."""
    sp = scale_program(p, 1.0, float(l1.value[p.out, 0]), l1)
    gains = error_gains(sp.prog).value[0]
    rnd = 0.5 * float(np.sum(gains))
    coef = sum(
        0.5 * g * len(r.terms) * max(sum(abs(c) for _, c in r.terms), 2.0**MIN_SHIFT)
        for g, r in zip(gains, sp.prog.rows)
    )
    return rnd + float(coef)


STRUCTURES = {s.name: s for s in (Dense(), Modal(), Sos())}
