"""dobgen: optimal disturbance observer design, embedded C generation and host verification.

The public API (see :mod:`dobgen.api`)::

    spec = dobgen.load_spec("hdd.toml")        # or dobgen.spec_from(..., plant=control.tf(...))
    d = dobgen.design_from(control.tf(...), fs=10e3, crossover_hz=500)   # plant first
    d = dobgen.design(spec)                    # d.do_ss(), d.controller_ss(): control.StateSpace
    figs = dobgen.figures(d)                   # matplotlib figures (Bode, Nyquist, ...)
    g = dobgen.codegen(d, "q31", "out/c")      # C, Unity tests, Makefile, DBC
    dobgen.run_unity(g); dobgen.run_pil(g); dobgen.run_sil(g)

Heavy modules load on first use: ``import dobgen`` stays fast.  ``dobgen.design`` and
``dobgen.codegen`` are the API functions; their modules are imported by name
(``from dobgen.pipeline.design import Design``).
"""

import sys as _sys
import types as _types

from dobgen._version import __version__

__all__ = [
    "__version__",
    "load_spec",
    "spec_from",
    "design",
    "design_from",
    "load_design",
    "loops",
    "figures",
    "codegen",
    "run_unity",
    "run_pil",
    "run_sil",
    "to_control",
    "verify_population",
]
_API = frozenset(__all__) - {"__version__"}


def __getattr__(name):
    if name in _API:
        from dobgen import api

        return getattr(api, name)
    raise AttributeError(f"module 'dobgen' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))


class _Package(_types.ModuleType):
    """Keeps ``dobgen.design``/``dobgen.codegen`` the API functions when their modules load."""

    def __setattr__(self, name, value):
        if name in _API and isinstance(value, _types.ModuleType):
            return  # the submodule stays in sys.modules; the package attribute stays the function
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Package
