"""The package's structure: import graph, floors, module and function sizes.

Every module of ``generator/dobgen`` is parsed with :mod:`ast` (nothing is imported).  The
checks:

- no import circle between the package's modules (imports inside functions count too);
- no module importing a floor above its own (the floors are listed in ``FLOORS``; ``multi/``
  is a stage of its own over ``foundation`` .. ``convex``, imported only from ``pipeline`` up);
- imports of the package's own modules inside functions only where start-up time needs them
  (the ``cli`` package, ``api.py`` and the lazy attributes of ``dobgen/__init__.py``);
- every module declares ``__all__``;
- no module over 600 lines and no function over 80 lines;
- README.md's layout table is the one ``scripts/layout_table.py`` generates.

Run as a script to write the current violations grouped by folder::

    python tests/test_structure.py [--write FILE]
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "generator" / "dobgen"

# Floors, lowest first; a module may import its own floor and the ones below.
FLOORS: tuple[tuple[str, ...], ...] = (
    ("errors", "lti", "balance", "interop", "_version", "canonical", "_data", "schemas"),
    ("app",),
    ("spec",),
    ("plant",),
    ("loop",),
    ("hinf",),
    ("convex",),
    ("multi",),
    ("pipeline",),
    ("codegen",),
    ("verify",),
    ("report",),
    ("api", "__init__"),
    ("cli", "__main__"),
)
# multi/ is a stage of its own beside the single-actuator ones: placed over convex and under
# pipeline, it may use foundation .. convex and only pipeline and above may use it.
# the command line and the API load the stages on first use (start-up time); so do the lazy
# attributes of the package itself (``dobgen.design`` etc.)
LAZY_IMPORTS_ALLOWED = {"cli", "api", "__init__"}
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


@dataclass(frozen=True)
class Edge:
    """One import of a package module by another."""

    src: str
    dst: str
    line: int
    in_function: bool


def module_name(path: Path) -> str:
    """``generator/dobgen/loop/outer.py`` -> ``dobgen.loop.outer``."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    """Every module of the package by dotted name."""
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def stage(mod: str) -> str:
    """The stage (top-level folder or foundation module) a module belongs to."""
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def floor(mod: str) -> int | None:
    """Index of the module's floor in ``FLOORS`` (``None``: the module is in no floor)."""
    st = stage(mod)
    for i, names in enumerate(FLOORS):
        if st in names:
            return i
    return None


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The longest known module that ``name`` names or lies in."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


class _Imports(ast.NodeVisitor):
    def __init__(self, mod: str, is_pkg: bool, known: dict[str, Path]):
        self.mod, self.is_pkg, self.known = mod, is_pkg, known
        self.depth = 0
        self.edges: list[Edge] = []

    def _function(self, node: ast.AST) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def _add(self, target: str, line: int) -> None:
        dst = _resolve(target, self.known)
        if dst is not None and dst != self.mod and dst.startswith("dobgen"):
            self.edges.append(Edge(self.mod, dst, line, self.depth > 0))

    def visit_Import(self, node: ast.Import) -> None:
        for a in node.names:
            if a.name == "dobgen" or a.name.startswith("dobgen."):
                self._add(a.name, node.lineno)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            base = self.mod.split(".")
            base = base[: len(base) - node.level + (1 if self.is_pkg else 0)]
            pkg = ".".join(base + ([node.module] if node.module else []))
        else:
            pkg = node.module or ""
        if pkg != "dobgen" and not pkg.startswith("dobgen."):
            return
        for a in node.names:
            full = f"{pkg}.{a.name}"
            self._add(full if full in self.known else pkg, node.lineno)


def import_edges() -> list[Edge]:
    """Every import of a package module by a package module."""
    known = modules()
    out: list[Edge] = []
    for mod, path in known.items():
        v = _Imports(mod, path.name == "__init__.py", known)
        v.visit(ast.parse(path.read_text(), str(path)))
        out += v.edges
    return sorted(set(out), key=lambda e: (e.src, e.line, e.dst))


def circles(edges: list[Edge]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    graph: dict[str, set[str]] = defaultdict(set)
    for e in edges:
        graph[e.src].add(e.dst)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def floor_violations(edges: list[Edge]) -> list[str]:
    """Imports of a floor above the importer's, and modules in no floor."""
    out = []
    for mod in modules():
        if floor(mod) is None:
            out.append(f"{mod}: in no floor (add its stage to FLOORS)")
    for e in edges:
        fs, fd = floor(e.src), floor(e.dst)
        if fs is None or fd is None:
            continue
        s, d = stage(e.src), stage(e.dst)
        if fd > fs:
            out.append(f"{e.src}:{e.line} imports {e.dst} (floor {d!r} is above {s!r})")
    return out


def lazy_imports(edges: list[Edge]) -> list[str]:
    """In-function imports of the package's modules outside the allowed modules."""
    return [
        f"{e.src}:{e.line} imports {e.dst} inside a function"
        for e in edges
        if e.in_function and stage(e.src) not in LAZY_IMPORTS_ALLOWED
    ]


def _is_docstring_only(tree: ast.Module) -> bool:
    body = tree.body
    return all(isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant) for n in body)


def missing_all() -> list[str]:
    """Modules without ``__all__`` (docstring-only packages and ``__main__`` need none)."""
    out = []
    for mod, path in modules().items():
        tree = ast.parse(path.read_text(), str(path))
        if path.name == "__main__.py" or _is_docstring_only(tree):
            continue
        names = {
            t.id
            for n in tree.body
            if isinstance(n, (ast.Assign, ast.AnnAssign))
            for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
            if isinstance(t, ast.Name)
        }
        if "__all__" not in names:
            out.append(f"{mod}: no __all__")
    return out


def size_violations() -> list[str]:
    """Modules over ``MAX_MODULE_LINES`` lines and functions over ``MAX_FUNCTION_LINES``."""
    out = []
    for mod, path in modules().items():
        text = path.read_text()
        n = len(text.splitlines())
        if n > MAX_MODULE_LINES:
            out.append(f"{mod}: {n} lines (at most {MAX_MODULE_LINES})")
        for node in ast.walk(ast.parse(text, str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    out.append(
                        f"{mod}:{node.lineno} {node.name}() {length} lines "
                        f"(at most {MAX_FUNCTION_LINES})"
                    )
    return out


def all_violations() -> dict[str, list[str]]:
    """Every violation, by check."""
    edges = import_edges()
    return {
        "circles": [f"{c[0]}: a circle among " + ", ".join(c) for c in circles(edges)],
        "floors": floor_violations(edges),
        "in-function imports": lazy_imports(edges),
        "__all__": missing_all(),
        "sizes": size_violations(),
    }


# ---------------------------------------------------------------------------- tests


def test_the_checker_sees_imports_and_circles():
    """The parser finds top-level and in-function imports, and the circle finder a cycle."""
    edges = import_edges()
    src = {(e.src, e.dst) for e in edges}
    assert ("dobgen.balance", "dobgen.lti") in src  # a top-level import
    assert any(e.in_function and e.src == "dobgen.cli.design" for e in edges)  # cli loads lazily
    fake = [Edge("a", "b", 1, False), Edge("b", "c", 1, True), Edge("c", "a", 1, False)]
    assert circles(fake + [Edge("c", "d", 1, False)]) == [["a", "b", "c"]]
    assert floor("dobgen.loop.outer") > floor("dobgen.plant.frd") > floor("dobgen.errors")


def test_no_import_circle():
    found = circles(import_edges())
    assert not found, "import circles among:\n" + "\n".join(", ".join(c) for c in found)


def test_no_module_imports_a_floor_above():
    found = floor_violations(import_edges())
    assert not found, "\n".join(found)


def test_in_function_imports_only_in_cli_and_api():
    found = lazy_imports(import_edges())
    assert not found, "\n".join(found)


def test_every_module_declares_all():
    found = missing_all()
    assert not found, "\n".join(found)


def test_module_and_function_sizes():
    found = size_violations()
    assert not found, "\n".join(found)


def test_readme_layout_table_is_the_generated_one():
    """README.md's layout table is what scripts/layout_table.py builds from the folders."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import layout_table
    finally:
        sys.path.pop(0)
    got = layout_table.readme_table((ROOT / "README.md").read_text())
    assert got is not None, "README.md has no generated layout table (scripts/layout_table.py)"
    assert got == layout_table.table(), "run: python scripts/layout_table.py --write"
    for folder in ("spec", "plant", "loop", "pipeline"):  # every stage folder has a row
        assert f"`generator/dobgen/{folder}/`" in got


def _report() -> str:
    by_folder: dict[str, list[str]] = defaultdict(list)
    total = 0
    for check, items in all_violations().items():
        for item in items:
            mod = item.split(":")[0].split(" ")[0]
            by_folder[stage(mod) if mod.startswith("dobgen") else "(several)"].append(
                f"  [{check}] {item}"
            )
            total += 1
    lines = [f"{total} structure violations (tests/test_structure.py), by folder", ""]
    for folder in sorted(by_folder):
        lines += [f"{folder}: {len(by_folder[folder])}"] + by_folder[folder] + [""]
    return "\n".join(lines)


if __name__ == "__main__":
    text = _report()
    if len(sys.argv) == 3 and sys.argv[1] == "--write":
        Path(sys.argv[2]).write_text(text)
    print(text)
