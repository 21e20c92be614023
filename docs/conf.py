"""Sphinx configuration of dobgen's documentation site.

Build it with ``sphinx-build -W --keep-going -n docs <out>`` (``pip install -e '.[docs]'``).
The pages are the markdown files of this folder (MyST); the API reference comes from the
numpydoc docstrings of the public API, the command-line reference from the click group, the
exit-code table from :mod:`dobgen.errors` and the quickstart notebook is executed at build
time (``DOBGEN_DOCS_EXECUTE=0`` renders it without outputs, for a quick look at the pages).
"""

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

from dobgen import __version__  # noqa: E402

project = "dobgen"
author = "dobgen contributors"
copyright = "dobgen contributors, BSD-3-Clause"
version = release = __version__

extensions = [
    "myst_nb",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx_click",
    "dobgen_docs",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "_ext", "Thumbs.db", ".DS_Store"]
nitpicky = True
# Types named in docstrings that come from other projects: no inventory of theirs is fetched
# (the build reaches no network), so they stay plain text instead of unresolved links.
nitpick_ignore_regex = [
    (r"py:(class|obj)", r"(numpy|np|control|matplotlib|pathlib|scipy|click|cvxpy|collections)\..*"),
]

# MyST: headings get anchors for links such as cli.md#exit-codes
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence", "dollarmath"]

# Notebooks: executed at build time in their own folder (the quickstart opens hdd.toml there)
nb_execution_mode = "force" if os.environ.get("DOBGEN_DOCS_EXECUTE", "1") != "0" else "off"
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# API reference: numpydoc renders the docstrings; signatures without annotations (the
# docstrings' Parameters sections state the types)
autodoc_typehints = "none"
autodoc_member_order = "bysource"
autodoc_preserve_defaults = True  # defaults as written (no machine path of a default folder)
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False

html_theme = "alabaster"
html_title = f"dobgen {version}"
html_static_path: list[str] = []
html_show_sourcelink = False
numpydoc_xref_param_type = True
numpydoc_xref_ignore = {
    "file",
    "of",
    "or",
    "to",
    "a",
    "an",
    "the",
    "them",
    "optional",
    "default",
    "shape",
    "array",
    "array_like",
    "LTI",
}
numpydoc_xref_aliases = {
    name: name
    for name in (
        "None",
        "bool",
        "True",
        "False",
        "int",
        "float",
        "str",
        "list",
        "tuple",
        "dict",
        "object",
        "callable",
        "complex",
        "bytes",
    )
}
# command lines in prose keep their "--" (no en dashes)
smartquotes = False
