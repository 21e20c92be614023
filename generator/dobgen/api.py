"""The Python API: spec -> design -> C -> verification, speaking python-control.

>>> import control, dobgen
>>> spec = dobgen.load_spec("examples/hdd.toml")
>>> d = dobgen.design(spec)                       # doctest: +SKIP
>>> K = d.do_ss()                                 # control.StateSpace   # doctest: +SKIP
>>> figs = dobgen.figures(d)                      # matplotlib figures   # doctest: +SKIP
>>> g = dobgen.codegen(d, "q31", "out/c")         # doctest: +SKIP
>>> dobgen.run_unity(g)                           # doctest: +SKIP

Every function validates its input with the same rules as the command line and raises a
:class:`dobgen.errors.DobgenError` subclass with a specific message.  Numerical warnings
of the solvers (ill-conditioned Lyapunov solves and the like) are caught inside: every
figure they feed is checked independently by the design's certificate.
"""

from __future__ import annotations

import copy
import hashlib
import json
import tempfile
import tomllib
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dobgen.errors import SpecError
from dobgen.interop import python_control as _control
from dobgen.interop import to_control

__all__ = [
    "to_control", "state_space_arrays", "load_spec", "spec_from", "design", "figures",
    "verify_population", "GeneratedCode", "codegen", "UnitySummary", "run_unity", "run_pil",
    "run_sil",
]  # fmt: skip


@contextmanager
def _quiet():
    """Numerical warnings stay inside the library (the certificate checks what they feed)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


# ---------------------------------------------------------------------------
# systems: python-control <-> dobgen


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


def _frd_file(frd) -> str:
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


def _ss_table(sys, what: str) -> dict:
    A, B, C, D = state_space_arrays(sys, what)
    if A.size == 0:
        raise SpecError(what, "expected a model with at least one state")
    return {"A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist()}


# ---------------------------------------------------------------------------
# specs


def load_spec(path: str | Path):
    """Read and validate a TOML design spec.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    dobgen.spec.parse.Spec

    Raises
    ------
    dobgen.errors.SpecError
        Naming the key path and what was expected.
    """
    from dobgen.spec.parse import load_spec as _load

    return _load(path)


def _set(data: dict, keys: list[str], value) -> None:
    for k in keys[:-1]:
        nxt = data.setdefault(k, {})
        if not isinstance(nxt, dict):
            raise SpecError(".".join(keys), f"{k} is not a table")
        data = nxt
    data[keys[-1]] = value


def spec_from(
    base: str | Path | dict | None = None,
    *,
    plant=None,
    nominal=None,
    weight_factor=None,
    **overrides,
):
    """A validated spec from a TOML file or dict, with python-control models and keyword overrides.

    Parameters
    ----------
    base : str, pathlib.Path, dict or None
        A spec file, a spec as a dict (the TOML's structure) or None (everything from the
        keywords).
    plant, nominal : LTI, optional
        The plant P and the nominal model Pn used by the outer-loop design, as
        ``control.StateSpace``/``control.TransferFunction``, a dobgen ``StateSpace``,
        ``(A, B, C, D)`` or ``(num, den)`` arrays, or a dict of ``A``..``D`` (continuous
        time, SISO, strictly proper).  They replace the base spec's plant sections; with
        ``plant`` the ``nominal`` must be given too (unless the base already has a
        state-space nominal).  ``plant`` may also be a measured
        ``control.FrequencyResponseData``: it becomes ``plant.frd`` (fitted by
        :mod:`dobgen.plant.frd`, options as ``plant__fit__max_error=...``; the nominal model
        given or fitted with ``plant__fit__nominal_order``).
    weight_factor : LTI, optional
        An extra factor of the weight: W = W_base * prod W_peak * weight_factor (the
        weight's base and peaks come from the spec).
    **overrides
        Spec keys, nested with double underscores: ``synthesis__domain="continuous"``,
        ``weight__base__bandwidth_hz=150``, ``name="mine"``.

    Returns
    -------
    dobgen.spec.parse.Spec

    Examples
    --------
    >>> import control
    >>> P = control.tf([4.84e4], [1, 407, 4.6e5])
    >>> spec = spec_from("examples/hdd.toml", plant=P, nominal=P)   # doctest: +SKIP
    """
    from dobgen.spec.parse import parse_spec, resolve_frd

    data, where = _spec_data(base)
    for key, value in overrides.items():
        _set(data, key.split("__"), value)
    p = data.setdefault("plant", {})
    if not isinstance(p, dict):
        raise SpecError("plant", "expected a table")
    _place_models(p, plant, nominal)
    if weight_factor is not None:
        w = data.setdefault("weight", {})
        w["factor"] = _ss_table(weight_factor, "weight_factor")
    sha = hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()
    spec = parse_spec(data, sha)
    return resolve_frd(spec, where.parent if where is not None else Path.cwd())


def _spec_data(base: str | Path | dict | None) -> tuple[dict, Path | None]:
    """The spec as a dict (a copy) and the file it came from (None: not from a file)."""
    where = None
    if base is None:
        data: dict = {}
    elif isinstance(base, dict):
        data = copy.deepcopy(base)
    elif not isinstance(base, (str, Path)):
        raise TypeError(
            f"spec_from: base must be a spec path, a dict or None, got {type(base).__name__}"
        )
    else:
        where = Path(base)
        try:
            data = tomllib.loads(where.read_text())
        except OSError as e:
            raise SpecError("<file>", f"cannot read {where}: {e.strerror}") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise SpecError("<file>", f"{where} is not valid TOML: {e}") from None
    return data, where


def _place_models(p: dict, plant, nominal) -> None:
    """Put the plant and nominal models given as objects into the ``[plant]`` table ``p``."""
    if plant is not None and isinstance(
        plant, _control().FrequencyResponseData
    ):  # measured: fitted by dobgen.plant.frd
        for k in ("sections", "nominal", "state_space"):
            p.pop(k, None)
        p["frd"] = _frd_file(plant)
        if (
            nominal is None
            and "nominal_state_space" not in p
            and "nominal_order" not in p.get("fit", {})
        ):
            raise SpecError(
                "nominal", "give the nominal model (nominal=...) or plant__fit__nominal_order"
            )
    elif plant is not None:
        for k in ("sections", "nominal", "frd", "fit", "state_space"):
            p.pop(k, None)
        p["state_space"] = _ss_table(plant, "plant")
        if nominal is None and "nominal_state_space" not in p:
            raise SpecError("nominal", "give the nominal model (nominal=...) with the plant")
    if nominal is not None:
        if "state_space" not in p and "frd" not in p:
            raise SpecError(
                "nominal", "a nominal model as an LTI object needs the plant as one too (plant=...)"
            )
        p.pop("nominal", None)
        p["nominal_state_space"] = _ss_table(nominal, "nominal")


# ---------------------------------------------------------------------------
# design, figures


def design(spec):
    """Design the DO for a spec (the paper's LMI synthesis in the spec's domain).

    Parameters
    ----------
    spec : dobgen.spec.parse.Spec, str or pathlib.Path
        A spec, or the path of a TOML spec.

    Returns
    -------
    dobgen.design.Design
        Immutable; ``do_ss()`` / ``controller_ss()`` give python-control systems,
        ``metrics()`` the figures, ``certificate`` the checks.

    Raises
    ------
    dobgen.errors.SpecError, dobgen.errors.DesignError
    """
    from dobgen.pipeline.design import design as _design
    from dobgen.spec.parse import Spec

    if isinstance(spec, (str, Path)):
        spec = load_spec(spec)
    if not isinstance(spec, Spec):
        raise TypeError(
            f"design: expected a Spec (dobgen.load_spec / spec_from) or a spec path, got "
            f"{type(spec).__name__}"
        )
    with _quiet():
        return _design(spec)


def figures(d) -> dict:
    """The design's figures (Bode of the loops, Nyquist, sensitivity, ...) as matplotlib figures.

    Parameters
    ----------
    d : dobgen.design.Design

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        Keys ``weights``, ``open_loops`` (Bode), ``nyquist``, ``sensitivity``, ``torque``,
        ``pes``.  Nothing is saved and no backend is chosen (``dobgen[plots]``).
    """
    from dobgen.pipeline.design import Design
    from dobgen.report.plots import figures as _figures

    if not isinstance(d, Design):
        raise TypeError(f"figures: expected a Design (dobgen.design), got {type(d).__name__}")
    with _quiet():
        return {k.removesuffix(".png"): f for k, f in _figures(d).items()}


def verify_population(d, spec=None, limit: int | None = None, simulate: bool = True):
    """Verify a design on a plant population: the loop that runs on every member, with and
    without the DO.

    Parameters
    ----------
    d : dobgen.design.Design
    spec : dobgen.spec.parse.Spec, optional
        A spec whose ``[population]`` (and ``[disturbance_set]``) are used (default: the
        design's own spec; without a population, the nominal member only).
    limit : int, optional
        Verify only the first ``limit`` members.
    simulate : bool
        Also simulate the disturbance set (PES 3-sigma, RPE, NRPE).

    Returns
    -------
    dobgen.verify.population.PopulationReport
        ``summary()``: worst case, distribution and fraction stable.
    """
    from dobgen.verify.population import verify_design

    with _quiet():
        return verify_design(d, spec, limit, simulate)


# ---------------------------------------------------------------------------
# code generation and verification


@dataclass(frozen=True)
class GeneratedCode:
    """Result of :func:`codegen`: where the C is and what codegen measured."""

    out: Path
    prefix: str
    fmt: str
    files: tuple[str, ...]
    figures: dict

    def __repr__(self) -> str:
        return f"<GeneratedCode {self.prefix} ({self.fmt}) in {self.out}: {len(self.files)} files>"


def codegen(
    design_or_json,
    fmt: str,
    out: str | Path,
    order: int | None = None,
    discretization: str | None = None,
) -> GeneratedCode:
    """Generate the C of a design in a number format.

    Parameters
    ----------
    design_or_json : dobgen.design.Design, str or pathlib.Path
        A design, or the path of a ``design.json`` written by ``dobgen design``.
    fmt : {"float32", "q31", "q15"}
    out : str or pathlib.Path
        Output directory (new, empty, or one dobgen wrote before).
    order : int, optional
        Balanced truncation of the DO to this order.
    discretization : {"zoh", "tustin"}, optional
        Re-discretize a continuous DO (default: the discrete DO the design evaluated).

    Returns
    -------
    GeneratedCode
        The C, Unity tests, Makefile, ``model.json`` and the DBC of the CAN node.
    """
    from dobgen.codegen.generate import generate
    from dobgen.errors import CodegenError
    from dobgen.pipeline.design import Design
    from dobgen.pipeline.design_json import write_json

    if order is not None and (isinstance(order, bool) or not isinstance(order, (int, np.integer))):
        raise CodegenError(f"order must be a whole number of states, got {order!r}")
    with _quiet():
        if isinstance(design_or_json, Design):
            with tempfile.TemporaryDirectory(prefix="dobgen-api-") as td:
                j = Path(td) / "design.json"
                write_json(design_or_json, j)
                g = generate(j, fmt, out, order, discretization)
        else:
            g = generate(design_or_json, fmt, out, order, discretization)
    return GeneratedCode(Path(out), g.prefix, g.fmt, tuple(g.files), g.figures)


@dataclass(frozen=True)
class UnitySummary:
    """Result of :func:`run_unity`: Unity tests, plain and under ASan/UBSan."""

    passed: int
    failed: int
    runs: tuple

    @property
    def ok(self) -> bool:
        return self.failed == 0 and self.passed > 0

    def __repr__(self) -> str:
        return f"<UnitySummary {self.passed} passed, {self.failed} failed>"


def _cdir(x) -> Path:
    return Path(x.out) if isinstance(x, GeneratedCode) else Path(x)


def run_unity(generated) -> UnitySummary:
    """Build and run the generated controller's Unity tests (host gcc, then ASan/UBSan).

    Parameters
    ----------
    generated : GeneratedCode, str or pathlib.Path
        :func:`codegen`'s result or its output directory.

    Returns
    -------
    UnitySummary
    """
    from dobgen.verify.unity import run_tests

    runs = run_tests(_cdir(generated))
    return UnitySummary(sum(r.passed for r in runs), sum(r.failed for r in runs), tuple(runs))


def run_pil(generated, targets=("m4f", "m0")) -> list:
    """Processor-in-the-loop on emulated Cortex-M cores (QEMU): bit-exact check and cycle counts.

    Parameters
    ----------
    generated : GeneratedCode, str or pathlib.Path
    targets : str or tuple of {"m4f", "m0"}

    Returns
    -------
    list of dobgen.verify.pil.PilResult
    """
    from dobgen.verify.pil import run_pil

    return run_pil(_cdir(generated), (targets,) if isinstance(targets, str) else tuple(targets))


def run_sil(
    generated,
    steps: int = 2000,
    inject: str | None = None,
    transport: str = "auto",
    out: str | Path | None = None,
    interface: str = "socketcan",
    channel: str = "vcan0",
    bitrate: int | None = None,
    node: str = "local",
) -> tuple[int, str]:
    """Software-in-the-loop: the generated node against the Python plant over CAN (``dobgen[sil]``).

    Parameters
    ----------
    generated : GeneratedCode, str, pathlib.Path or a list of them
    steps : int
        Steps per phase (DO on, then off).
    inject : str, optional
        Faults, e.g. ``"drop=0.02"``.
    transport : {"auto", "native", "vm"}
        For the virtual bus: natively where the kernel has CAN, else the SIL VM.
    out : str or pathlib.Path, optional
        Report directory.
    interface, channel, bitrate, node
        The bus (see :class:`dobgen.verify.sil.bus.BusConfig`).

    Returns
    -------
    (int, str)
        The exit code the CLI would give (0 ok, 5 mismatch, 6/7 faults detected/undetected)
        and the report text.
    """
    from dobgen.verify.sil.bus import BusConfig
    from dobgen.verify.sil.run import sil as _sil

    items = generated if isinstance(generated, (list, tuple)) else [generated]
    bus = BusConfig(interface, channel, bitrate, node).validate()
    return _sil(
        [str(_cdir(g)) for g in items],
        steps,
        inject,
        transport,
        str(out) if out else None,
        False,
        bus,
    )
