"""BLAS/OpenMP thread pinning for the solves.

The LMI, Lyapunov and Riccati solves are small dense problems: extra BLAS threads only
contend (on 2 cores ``design hdd_discrete`` took 30 s with the default thread count and
19 s with one).  dobgen therefore runs them with one thread unless told otherwise:
``--threads N`` on the command line, or the environment variable ``DOBGEN_THREADS``
(``0`` or ``auto``: leave the libraries' own default).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

from dobgen.errors import UsageError

__all__ = ["ENV", "DEFAULT", "thread_count", "limited_threads"]

ENV = "DOBGEN_THREADS"
DEFAULT = 1


def thread_count(value: int | str | None = None) -> int | None:
    """The thread limit to apply: ``value``, else ``$DOBGEN_THREADS``, else 1; None = no limit."""
    src = "--threads"
    if value is None:
        value = os.environ.get(ENV)
        src = ENV
    if value is None or value == "":
        return DEFAULT
    if isinstance(value, str) and value.strip().lower() == "auto":
        return None
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise UsageError(
            src, f"expected a whole number of threads (or 'auto'), got {value!r}"
        ) from None
    if n < 0 or n > 1024:
        raise UsageError(src, f"expected 0..1024 threads (0 = library default), got {n}")
    return None if n == 0 else n


@contextlib.contextmanager
def limited_threads(value: int | str | None = None) -> Iterator[int | None]:
    """Limit BLAS and OpenMP thread pools for the block (see :func:`thread_count`)."""
    n = thread_count(value)
    if n is None:
        yield None
        return
    import numpy  # noqa: F401  (load the BLAS the limit applies to)
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=n):
        yield n
