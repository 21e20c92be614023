"""The package version (one place; read by the package, the C headers and the DBC)."""

__all__ = ["__version__"]

__version__ = "0.1.0"
