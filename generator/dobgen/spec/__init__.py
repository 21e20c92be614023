"""The design spec: TOML read into one validated, immutable ``Spec``, every error naming its key.

``schema`` holds the dataclasses (rad/s throughout), ``reader`` the typed readers of a TOML
table, ``sections``/``tables``/``population`` the parsers of each table, ``checks`` the checks
over the whole spec (names, problem sizes, sampling, plant variations) made before any work,
and ``parse`` the entry points :func:`load_spec` and :func:`parse_spec`.
"""

from dobgen.spec.parse import load_spec, parse_spec
from dobgen.spec.schema import Spec

__all__ = ["Spec", "load_spec", "parse_spec"]
