"""LTI models given to the API: python-control objects, arrays, dicts, measured responses.

:func:`state_space_arrays` turns any accepted form of a continuous SISO system into
``(A, B, C, D)``; the spec tables and the measured-data file of :func:`dobgen.api.spec_from`
are built from them.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from dobgen.errors import SpecError
from dobgen.interop import python_control as _control

__all__ = ["state_space_arrays", "ss_table", "frd_file"]


def state_space_arrays(sys: Any, what: str = "system") -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of a continuous SISO system given in any of the accepted forms.

    Parameters
    ----------
    sys : control.StateSpace, control.TransferFunction, dobgen.lti.StateSpace, tuple or dict
        A python-control LTI object, a dobgen state space, ``(A, B, C, D)`` arrays,
        ``(num, den)`` polynomial coefficients in s (highest power first), or a dict with
        keys ``A``, ``B``, ``C``, ``D`` (``scipy.io.loadmat`` of a MATLAB model).
    what : str
        Name used in error messages (``"plant"``, ``"nominal"``).

    Returns
    -------
    tuple of numpy.ndarray
    """
    if isinstance(sys, dict) and {"A", "B", "C", "D"} <= set(sys):
        sys = tuple(sys[k] for k in "ABCD")  # e.g. scipy.io.loadmat of a MATLAB model
    parts = _plain_arrays(sys, what)
    if isinstance(parts, tuple):  # a SISO state space: no python-control needed
        return parts
    return _control_arrays(sys, parts, what)


def _plain_arrays(sys: Any, what: str) -> tuple | list | None:
    """(A, B, C, D) of a dobgen state space or SISO arrays; the parsed arrays (a list) when
    python-control is needed to convert them; None for any other object."""
    from dobgen.lti import StateSpace

    if isinstance(sys, StateSpace):
        if sys.dt:
            raise SpecError(
                what, "expected a continuous-time model (dt = 0); dobgen discretizes it itself"
            )
        return tuple(np.array(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    if isinstance(sys, (tuple, list)) and len(sys) in (2, 4):
        try:
            parts = [np.atleast_1d(np.asarray(m, float)) for m in sys]
        except (TypeError, ValueError):
            raise SpecError(what, "expected numeric arrays (A, B, C, D) or (num, den)") from None
        if not all(np.all(np.isfinite(m)) for m in parts):
            raise SpecError(what, "non-finite (NaN or inf) coefficients")
        if len(sys) == 4 and all(m.ndim <= 2 for m in parts):
            A, B, C, D = (np.atleast_2d(m) for m in parts)
            if (
                A.shape[0] == A.shape[1]
                and B.shape == (A.shape[0], 1)
                and C.shape == (1, A.shape[0])
                and D.shape == (1, 1)
            ):
                return A, B, C, D
        return parts
    return None


def _control_arrays(sys: Any, parts: list | None, what: str) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of a python-control object, or of arrays converted by python-control."""
    control = _control()
    if parts is not None:
        if len(sys) == 2:
            sys = control.tf(parts[0], parts[1])
        else:
            A, B, C, D = (np.atleast_2d(m) for m in parts)
            sys = control.ss(A, B, C, D)
    if isinstance(sys, control.TransferFunction):
        coefs = [np.asarray(c, complex) for row in (*sys.num, *sys.den) for c in row]
        if not all(np.all(np.isfinite(c)) for c in coefs):  # slycot's conversion hangs on NaN
            raise SpecError(what, "non-finite (NaN or inf) coefficients in the transfer function")
        try:
            sys = control.ss(sys)
        except ValueError as e:  # non-proper
            raise SpecError(
                what,
                f"cannot be realized as a state space ({e}): dobgen needs a strictly proper model",
            ) from None
    if not isinstance(sys, control.StateSpace):
        raise SpecError(
            what,
            f"expected a control.StateSpace/TransferFunction, a dobgen StateSpace, (A, B, C, D) "
            f"or (num, den); got {type(sys).__name__}",
        )
    if sys.dt not in (0, None) and sys.dt is not False:
        raise SpecError(
            what, "expected a continuous-time model (dt = 0); dobgen discretizes it itself"
        )
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise SpecError(
            what,
            f"expected a single-input single-output model, got {sys.ninputs} inputs and "
            f"{sys.noutputs} outputs",
        )
    out = tuple(np.array(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    if not all(np.all(np.isfinite(m)) for m in out):
        raise SpecError(what, "non-finite (NaN or inf) entries in the state-space matrices")
    return out


def frd_file(frd) -> str:
    """A control.FrequencyResponseData written (content-addressed) into the cache as .npz.

    The path is what ``plant.frd`` names.
    """
    from dobgen.app.resources import cache_dir

    if frd.ninputs != 1 or frd.noutputs != 1:
        raise SpecError(
            "plant", f"expected a SISO frequency response, got {frd.ninputs}x{frd.noutputs}"
        )
    w = np.asarray(frd.omega, float)
    H = np.asarray(
        getattr(frd, "frdata", None) if hasattr(frd, "frdata") else frd.fresp, complex
    ).reshape(-1, w.size)[0]
    from dobgen.plant.frd import _from_columns

    _from_columns(
        {"freq_rad_s": w, "response": H}, "plant (control.FrequencyResponseData)"
    )  # refused up front
    h = hashlib.sha256(w.tobytes() + H.tobytes()).hexdigest()[:16]
    d = cache_dir() / "frd"
    f = d / f"{h}.npz"
    try:
        d.mkdir(parents=True, exist_ok=True)
        if not f.exists():
            with tempfile.NamedTemporaryFile(dir=d, suffix=".npz", delete=False) as tmp:
                np.savez(tmp, freq_rad_s=w, response=H)
            Path(tmp.name).replace(f)
    except OSError as e:
        from dobgen.app.resources import CACHE_ENV

        raise SpecError(
            "plant",
            f"cannot store the measured response in the cache {d}: {e.strerror or e} "
            f"(set ${CACHE_ENV} to a writable directory)",
        ) from None
    return str(f)


def _sample_time(sys: Any, what: str) -> float:
    """The sample time of a discrete model (0.0: continuous)."""
    from dobgen.lti import StateSpace

    if isinstance(sys, StateSpace):
        return float(sys.dt or 0.0)
    dt = getattr(sys, "dt", None)
    if dt is True:
        raise SpecError(
            what, "a discrete model needs its sample time (dt = True leaves it unspecified)"
        )
    return float(dt) if isinstance(dt, (int, float)) and dt else 0.0


def _as_continuous(sys: Any) -> Any:
    """The same realization with dt = 0 (the sample time is recorded separately)."""
    from dobgen.lti import StateSpace

    if isinstance(sys, StateSpace):
        return StateSpace(sys.A, sys.B, sys.C, sys.D)
    control = _control()
    g = sys if isinstance(sys, control.StateSpace) else control.ss(sys)
    return control.ss(g.A, g.B, g.C, g.D)


def ss_table(sys, what: str, discrete_ok: bool = False) -> dict:
    """The spec table (A, B, C, D; and dt for a discrete model when ``discrete_ok``).

    A discrete model (a python-control or dobgen system with a sample time) is accepted with
    ``discrete_ok`` (the plant and the nominal model): its sample time is written as ``dt``
    and the spec check requires it to be 1 / sample_rate_hz.
    """
    dt = _sample_time(sys, what) if discrete_ok else 0.0
    A, B, C, D = state_space_arrays(_as_continuous(sys) if dt else sys, what)
    if A.size == 0:
        raise SpecError(what, "expected a model with at least one state")
    out = {"A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist()}
    if dt:
        out["dt"] = dt
    return out


#
