"""C text of the blocks of a multirate controller: coefficient tables and straight-line rows.

Every block becomes one ``static const`` coefficient table (one commented line per row) and a
braced straight-line body that reads its states from the instance (``c->x_<block>``) once,
computes its rows for every step of the PES sample (a multirate filter: m steps, unrolled, the
states kept in locals between them) with compile-time constant shifts, and writes its states
back once.

Q31 rounding: a row whose analytic magnitude bound (numformat.node_bounds: quantized
coefficients and every rounding included, |input| <= full scale) stays below full scale cannot
saturate, so it is rounded by the cheaper non-saturating helper (the same value as the model's
saturating rounding); nodes that see a marginal mode (no bound; multi_marginal.py) and shifts
above 32 keep the saturating one.
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.emit import c_list, row_table
from dobgen.codegen.multi_compile import BlockRun
from dobgen.codegen.multi_marginal import node_bounds_split
from dobgen.codegen.numformat import node_bounds

__all__ = ["c_block", "c_list", "c_residual", "fast_rows", "FAST_MARGIN"]

#: a row rounds without saturation when its bound is at most 1 - FAST_MARGIN of full scale
#: (one LSB: the largest Q31 value, the same test numformat applies to every node)
FAST_MARGIN = 2.0**-31


def fast_rows(b: BlockRun, fmt) -> list[bool]:
    """Per row: True when the non-saturating rounding is exact (see the module docstring)."""
    prog = b.part.run
    if not fmt.fixed or fmt.name != "q31":
        return [False] * len(prog.rows)
    q = b.part.q
    nb = node_bounds(q) if b.bounded else node_bounds_split(q)
    out = []
    for k in range(len(prog.rows)):
        slot = prog.n + 1 + k
        out.append(
            bool(q.rshift(k) <= 32 and np.isfinite(nb[slot]) and nb[slot] <= 1.0 - FAST_MARGIN)
        )
    return out


def c_block(
    b: BlockRun, fmt, prefix: str, srcs: list[str], dsts: list[str], rnd_fast: str = ""
) -> dict:
    """Table and body of block ``b``: step r reads ``srcs[r]``; ``dsts[r]`` is the statement
    that uses its output (a format string, ``{}`` the output)."""
    prog, q = b.part.run, b.part.q
    n = prog.n
    table = f"{prefix}_{b.name}_k"
    base_names = [f"x{i}" for i in range(n)] + ["y"] + [f"t{k}" for k in range(len(prog.rows))]
    tab, total = row_table(prog, q, fmt, base_names)
    fast = fast_rows(b, fmt)
    body = []
    for i in range(n):
        label = prog.state_labels[i] if i < len(prog.state_labels) else ""
        body.append(f"const {fmt.ctype} x{i}_0 = c->x_{b.name}[{i}];   /* {label} */")
    states = [f"x{i}_0" for i in range(n)]
    for r, (src, dst) in enumerate(zip(srcs, dsts)):
        names = states + [f"y_{r}"] + [f"t{k}_{r}" for k in range(len(prog.rows))]
        body.append(f"const {fmt.ctype} y_{r} = {src};")
        base = 0
        for k, row in enumerate(prog.rows):
            for j, (s, _) in enumerate(row.terms):
                body.append(fmt.c_mac(j == 0, f"{table}[{base + j}]", names[s]))
            if fmt.fixed:
                fn = rnd_fast if fast[k] and rnd_fast else fmt.round_fn
                body.append(f"const {fmt.ctype} t{k}_{r} = {fn}(acc, {q.rshift(k)}u);")
            else:
                body.append(f"const {fmt.ctype} t{k}_{r} = acc;")
            base += len(row.terms)
        states = [names[s] for s in prog.next_state]
        body.append(dst.format(names[prog.out]))
    for i in range(n):
        body.append(f"c->x_{b.name}[{i}] = {states[i]};")
    return {
        "name": b.name,
        "table": table,
        "len": max(total, 1),
        "rows": "\n".join(tab) or "    0",
        "body": body,
        "n": n,
        "nx": max(n, 1),
        "macs": prog.macs,
        "nrows": len(prog.rows),
        "structure": b.structure,
        "role": b.role,
        "steps": b.steps,
        "channel": b.channel,
        "fast_rows": sum(fast),
    }


def c_residual(b, fmt, prefix: str, clamp: list[str] | None) -> dict:
    """Table and body of the residual DO (multi_mimo.MimoDO): output rows, the commands
    ``v_j = add(v_j, ramped(d_j))`` (float32: clamped at ``clamp[j]``), then the state rows.

    Every row reads the old states from the instance, and a state's next value is stored as
    soon as no later row reads the old one (in modal form: right after its own block), so
    no value lives across many rows (the same arithmetic, in the same order)."""
    table = f"{prefix}_do_k"
    N, n = b.N, b.n

    def name(s: int) -> str:
        return f"x{s}" if s < N else ("e" if s == N else f"v[{s - N - 1}]")

    def operand(s: int) -> str:
        return f"c->x_do[{s}]" if s < N else name(s)

    last = [n - 1] * N  # the last row that reads each old state
    for k, (src, _) in enumerate(b.rows):
        for s in src:
            if s < N:
                last[s] = max(last[s], k)
    stored_after = {}
    for i in range(N):  # state i's next value (row n + i) is stored after both
        stored_after.setdefault(max(last[i], n + i), []).append(i)
    tab, body, base = [], [], 0
    res = [f"d{j}" for j in range(n)] + [f"n{i}" for i in range(N)]
    for k, (src, cs) in enumerate(b.rows):
        what = f"d{k} (injection {k})" if k < n else f"n{k - n} (state {k - n} next)"
        note = f"in Q{b.rshift[k]}, result >> {b.rshift[k]}" if fmt.fixed else "physical units"
        tab.append(f"    /* row {k}: {what} <- [{', '.join(name(s) for s in src)}] ({note}) */")
        tab.append("    " + (", ".join(fmt.literal(c) for c in cs) or "0") + ",")
        if not src:
            body.append(f"const {fmt.ctype} {res[k]} = 0;")
        for j, s in enumerate(src):
            body.append(fmt.c_mac(j == 0, f"{table}[{base + j}]", operand(s)))
        if src:
            rnd = "acc"
            if fmt.fixed:
                fn = f"{prefix}_rnd" if b.fast and b.fast[k] else fmt.round_fn
                rnd = f"{fn}(acc, {b.rshift[k]}u)"
            body.append(f"const {fmt.ctype} {res[k]} = {rnd};")
        base += len(src)
        if k == n - 1:
            for j in range(n):
                body.append(f"v[{j}] = {prefix}_add(v[{j}], {prefix}_ramped(c, d{j}));")
                if clamp is not None:
                    body.append(
                        f"v[{j}] = (v[{j}] > {clamp[j]}) ? {clamp[j]} : "
                        f"((v[{j}] < -{clamp[j]}) ? -{clamp[j]} : v[{j}]);"
                    )
        for i in stored_after.get(k, []):
            body.append(f"c->x_do[{i}] = n{i};")
    return {
        "name": "do",
        "table": table,
        "len": max(base, 1),
        "rows": "\n".join(tab),
        "body": body,
        "nx": max(N, 1),
        "n": N,
        "macs": b.macs,
        "nrows": len(b.rows),
        "structure": "dense (residual form)",
        "role": "do",
        "steps": 1,
    }
