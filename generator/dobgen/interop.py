"""dobgen's state-space systems as python-control systems (an optional extra,
``dobgen[control]``)."""

from __future__ import annotations

import numpy as np

from dobgen.errors import MissingExtra
from dobgen.lti import StateSpace

__all__ = ["python_control", "to_control"]


def python_control():
    """The python-control module, or :class:`MissingExtra` naming the extra that brings it."""
    try:
        import control
    except ImportError:
        raise MissingExtra("python-control models", "control", "control") from None
    return control


def to_control(sys: StateSpace):
    """A dobgen :class:`~dobgen.lti.StateSpace` as a :class:`control.StateSpace`.

    Parameters
    ----------
    sys : dobgen.lti.StateSpace

    Returns
    -------
    control.StateSpace
        Continuous when ``sys.dt == 0``, else discrete with the same sample time.
    """
    control = python_control()
    dt = sys.dt if sys.dt else 0
    return control.ss(np.array(sys.A), np.array(sys.B), np.array(sys.C), np.array(sys.D), dt)
