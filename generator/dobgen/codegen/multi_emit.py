"""C text of the blocks of a multirate controller: coefficient tables and straight-line rows.

Every block becomes one ``static const`` coefficient table (one commented line per row) and a
braced straight-line body that reads its states from the instance (``c->x_<block>``), computes
its rows with compile-time constant shifts and writes its states back.
"""

from __future__ import annotations

from dobgen.codegen.multi_compile import BlockRun

__all__ = ["c_block", "c_list"]


def c_list(vals, per_line: int = 8) -> str:
    items = [str(v) for v in vals]
    lines = [
        "    " + ", ".join(items[i : i + per_line]) + "," for i in range(0, len(items), per_line)
    ]
    return "\n".join(lines) if lines else "    0"


def c_block(b: BlockRun, fmt, prefix: str, src: str, dst: str) -> dict:
    """Table and body of block ``b``: input expression ``src``, output assigned to ``dst``."""
    prog = b.part.run
    q = b.part.q
    n = prog.n
    table = f"{prefix}_{b.name}_k"
    names = [f"x{i}" for i in range(n)] + ["y"] + [f"t{k}" for k in range(len(prog.rows))]
    tab, body, base = [], [f"const {fmt.ctype} y = {src};"], 0
    for i in range(n):
        label = prog.state_labels[i] if i < len(prog.state_labels) else ""
        body.append(f"const {fmt.ctype} x{i} = c->x_{b.name}[{i}];   /* {label} */")
    for k in range(len(prog.rows)):
        body.append(f"{fmt.ctype} t{k};")
    for k, row in enumerate(prog.rows):
        if fmt.fixed:
            vals = [fmt.literal(v) for v in q.coef[k]]
            note = f"in Q{fmt.frac - q.shift[k]}, result >> {q.rshift(k)}"
        else:
            vals = [fmt.literal(c) for _, c in row.terms]
            note = "physical units"
        srcs = ", ".join(names[s] for s, _ in row.terms)
        tab.append(f"    /* row {k}: t{k} = {row.label} <- [{srcs}] ({note}) */")
        tab.append("    " + ", ".join(vals) + ",")
        for j, (s, _) in enumerate(row.terms):
            body.append(fmt.c_mac(j == 0, f"{table}[{base + j}]", names[s]))
        body.append(f"t{k} = {fmt.round_fn}(acc, {q.rshift(k)}u);" if fmt.fixed else f"t{k} = acc;")
        base += len(row.terms)
    for i, s in enumerate(prog.next_state):
        body.append(f"c->x_{b.name}[{i}] = {names[s]};")
    body.append(f"{dst} = {names[prog.out]};")
    return {
        "name": b.name,
        "table": table,
        "len": max(base, 1),
        "rows": "\n".join(tab) or "    0",
        "body": body,
        "n": n,
        "nx": max(n, 1),
        "macs": prog.macs,
        "nrows": len(prog.rows),
        "structure": b.structure,
        "role": b.role,
        "steps": b.steps,
    }
