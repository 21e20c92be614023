"""C text of one controller part: its coefficient table and its straight-line body.

A part (outer loop C or DO, a row program of structures.py in a number format of
numformat.py) becomes one ``static const`` coefficient table (one commented line per row)
and unrolled multiply-accumulate statements with compile-time constant shifts.
"""

from __future__ import annotations

from dobgen.codegen.numformat import PartRun, get_format

__all__ = ["c_list", "c_float", "row_table", "c_part"]


def c_list(vals, per_line: int = 8) -> str:
    """``vals`` as the lines of a C initializer list, ``per_line`` values a line."""
    items = [str(v) for v in vals]
    lines = [
        "    " + ", ".join(items[i : i + per_line]) + "," for i in range(0, len(items), per_line)
    ]
    return "\n".join(lines) if lines else "    0"


def c_float(v: float) -> str:
    """A float32 C literal of ``v``."""
    return get_format("float32").literal(v)


def row_table(prog, q, fmt, names: list[str]) -> tuple[list[str], int]:
    """Coefficient-table lines of a row program: per row a comment (its sources, Q format and
    shift) and a line of its coefficients; and the number of coefficients.

    Parameters
    ----------
    prog : Program
        The row program as it runs (physical coefficients for float32).
    q : QuantizedProgram or None
        Its quantized coefficients and shifts (used only when ``fmt.fixed``).
    fmt : NumberFormat
        The number format (literals, Q format).
    names : list of str
        The C name of every slot a row reads (states, input, row results).
    """
    tab, base = [], 0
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
        base += len(row.terms)
    return tab, base


def c_part(key: str, r: PartRun, fmt, prefix: str) -> dict:
    """Coefficient table (one commented line per row) and the straight-line body of one part."""
    run = r.q if fmt.fixed else None
    prog = r.run
    n = prog.n
    table = f"{prefix}_{key}_k"
    names = [f"x{i}" for i in range(n)] + ["y"] + [f"t{k}" for k in range(len(prog.rows))]
    tab, total = row_table(prog, run, fmt, names)
    body, base = [], 0
    for i in range(n):
        body.append(f"const {fmt.ctype} x{i} = c->x{key}[{i}];   /* {prog.state_labels[i]} */")
    for k in range(len(prog.rows)):
        body.append(f"{fmt.ctype} t{k};")
    for k, row in enumerate(prog.rows):
        for j, (src, _) in enumerate(row.terms):
            body.append(fmt.c_mac(j == 0, f"{table}[{base + j}]", names[src]))
        if fmt.fixed:
            body.append(f"t{k} = {fmt.round_fn}(acc, {run.rshift(k)}u);")
        else:
            body.append(f"t{k} = acc;")
        base += len(row.terms)
    nexts = [names[s] for s in prog.next_state]
    return {
        "key": key,
        "table": table,
        "len": max(total, 1),
        "rows": "\n".join(tab) if tab else "    0",
        "body": body,
        "next": nexts,
        "out": names[prog.out],
        "n": n,
        "macs": prog.macs,
        "nrows": len(prog.rows),
    }
