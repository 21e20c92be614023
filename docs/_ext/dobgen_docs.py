"""Sphinx directives that generate reference pages from the package itself.

``.. dobgen-members:: MODULE`` documents every name of ``MODULE.__all__`` (functions with
``autofunction``, classes with ``autoclass`` and their public members, other objects with
``autodata``); ``:skip: NAME ...`` leaves out names another page of the site documents, and
``:names: NAME ...`` documents only those.  ``.. dobgen-exit-codes::`` is the table of
:data:`dobgen.errors.EXIT_CODES` with the exception classes that map to each code.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective

__all__ = [
    "MembersDirective",
    "ExitCodesDirective",
    "dataclass_signature",
    "resolve_reexports",
    "setup",
]


NO_EXCEPTION = "(no exception: the command's own outcome)"


def _directive(obj) -> str:
    if inspect.isclass(obj):
        return "autoclass"
    if callable(obj):
        return "autofunction"
    return "autodata"


class _Generated(SphinxDirective):
    """A directive whose body is reStructuredText built from the package."""

    def lines(self) -> list[str]:
        raise NotImplementedError

    def run(self) -> list[nodes.Node]:
        node = nodes.container()
        text = StringList(self.lines(), source=f"<{self.name}>")
        self.state.nested_parse(text, self.content_offset, node)
        return node.children


class MembersDirective(_Generated):
    """Every name of a module's ``__all__``, each with its own autodoc entry."""

    required_arguments = 1
    option_spec = {"skip": directives.unchanged, "names": directives.unchanged}

    def lines(self) -> list[str]:
        name = self.arguments[0]
        module = importlib.import_module(name)
        skip = set(self.options.get("skip", "").split())
        only = self.options.get("names", "").split()
        members = only or [m for m in module.__all__ if not m.startswith("_")]
        out = [f".. currentmodule:: {name}", ""]
        for member in members:
            if member in skip:
                continue
            obj = getattr(module, member)
            out.append(f".. {_directive(obj)}:: {member}")
            if inspect.isclass(obj):
                out.append("   :members:")
                if issubclass(obj, BaseException):
                    out.append("   :show-inheritance:")
            out.append("")
        return out


class ExitCodesDirective(_Generated):
    """The exit-code table of :mod:`dobgen.errors`: code, meaning, exceptions."""

    def lines(self) -> list[str]:
        from dobgen import errors

        raised: dict[int, list[str]] = {}
        for member in errors.__all__:
            obj = getattr(errors, member)
            if inspect.isclass(obj) and issubclass(obj, errors.DobgenError):
                raised.setdefault(obj.exit_code, []).append(f":class:`~dobgen.errors.{member}`")
        out = [".. list-table::", "   :header-rows: 1", "   :widths: 8 62 30", ""]
        out += ["   * - code", "     - meaning", "     - raised as"]
        for code, meaning in sorted(errors.EXIT_CODES.items()):
            classes = ", ".join(raised.get(code, []))
            if not classes and code != errors.EXIT_OK:
                classes = NO_EXCEPTION
            out += [f"   * - {code}", f"     - {meaning}", f"     - {classes}"]
        return out


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        text = repr(f.default)
        return text if len(text) <= 20 and "<" not in text else "..."
    return "..."  # a default factory


def dataclass_signature(app, what, name, obj, options, signature, return_annotation):
    """A dataclass's signature from its fields, without annotations.

    The signature ``inspect`` gives a dataclass holds ``<factory>`` for a default factory,
    which Sphinx cannot parse; it then splits the annotations at their commas.
    """
    if what != "class" or not dataclasses.is_dataclass(obj):
        return None
    fields = [f for f in dataclasses.fields(obj) if f.init]
    args = [
        f.name
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        else f"{f.name}={_default(f)}"
        for f in fields
    ]
    return f"({', '.join(args)})", None


def _lookup(path: str):
    """The object a dotted path names (the longest importable module, then attributes)."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for attr in parts[i:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None


def _canonical(obj) -> str | None:
    """The name an object is documented under: ``dobgen.NAME`` for the package's API."""
    import dobgen

    for name in dobgen.__all__:
        if name != "__version__" and getattr(dobgen, name) is obj:
            return f"dobgen.{name}"
    if inspect.ismodule(obj):
        return obj.__name__
    module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    return f"{module}.{qualname}" if module and qualname else None


def resolve_reexports(app, env, node, contnode):
    """Resolve a Python name by the object it names, wherever that object is documented.

    Docstrings name a type or function by the path they import it from (``dobgen.api.load_design``,
    ``dobgen.spec.parse.Spec``, a bare ``StateSpace`` that the docstring's module imports); the
    reference documents it once, under its defining module (the package's API: under
    ``dobgen``).  A name that names no object, or an object the reference does not document,
    stays a warning.
    """
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip("~.")
    module = node.get("py:module") or ""
    candidates = [target] if "." in target else []
    candidates += [f"{module}.{target}", f"dobgen.api.{target}"] if module else []
    # a bare name in a docstring means what it means in the module that docstring is in
    source = str(node.source or "")
    if "." not in target and "docstring of " in source:
        owner = _lookup(source.rsplit("docstring of ", 1)[1].strip())
        home = getattr(owner, "__module__", None) if owner is not None else None
        candidates += [f"{home}.{target}"] if home else []
    domain = env.get_domain("py")
    for candidate in candidates:
        obj = _lookup(candidate)
        name = _canonical(obj) if obj is not None else None
        if name and name != target and name in domain.objects:
            return domain.resolve_xref(
                env, node["refdoc"], app.builder, node["reftype"], name, node, contnode
            )
    return None


def setup(app):
    """Register the directives, the dataclass signatures and the name resolution."""
    app.add_directive("dobgen-members", MembersDirective)
    app.add_directive("dobgen-exit-codes", ExitCodesDirective)
    app.connect("autodoc-process-signature", dataclass_signature, priority=400)  # before numpydoc
    app.connect("missing-reference", resolve_reexports)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
