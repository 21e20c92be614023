"""The Python API: spec -> design -> C -> verification, speaking python-control.

>>> import control, dobgen
>>> spec = dobgen.load_spec("examples/hdd.toml")
>>> d = dobgen.design(spec)                       # doctest: +SKIP
>>> K = d.do_ss()                                 # control.StateSpace   # doctest: +SKIP
>>> figs = dobgen.figures(d)                      # matplotlib figures   # doctest: +SKIP
>>> g = dobgen.codegen(d, "q31", "out/c")         # doctest: +SKIP
>>> dobgen.run_unity(g).ok                        # doctest: +SKIP
>>> d = dobgen.design_from(control.tf([4.84e4], [1, 407, 4.6e5]), fs=10e3, crossover_hz=500)
...                                               # doctest: +SKIP

Every function validates its input with the same rules as the command line and raises a
:class:`dobgen.errors.DobgenError` subclass with a specific message.  Numerical warnings
of the solvers (ill-conditioned Lyapunov solves and the like) are caught inside: every
figure they feed is checked independently by the design's certificate.  ``models`` turns
python-control objects and arrays into spec tables, ``verification`` holds code generation
and the Unity, PIL and SIL runs.
"""

from __future__ import annotations

import copy
import hashlib
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

from dobgen.api.models import frd_file, ss_table, state_space_arrays
from dobgen.api.verification import (
    GeneratedCode,
    Verification,
    codegen,
    codegen_multi,
    run_pil,
    run_sil,
    run_unity,
)
from dobgen.app.progress import quiet_warnings as _quiet
from dobgen.errors import SpecError
from dobgen.interop import python_control as _control
from dobgen.interop import to_control

__all__ = [
    "to_control", "state_space_arrays", "load_spec", "spec_from", "design", "design_from",
    "load_design", "SavedDesign", "loops", "figures", "verify_population", "GeneratedCode",
    "codegen", "codegen_multi", "Verification", "run_unity", "run_pil", "run_sil",
]  # fmt: skip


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
        ``(A, B, C, D)`` or ``(num, den)`` arrays, or a dict of ``A``, ``B``, ``C``, ``D`` (SISO,
        strictly proper; continuous time, or a discrete (identified) model whose sample time
        is 1 / ``sample_rate_hz``: dobgen takes the continuous model whose ZOH it is).
        They replace the base spec's plant sections; with
        ``plant`` the ``nominal`` must be given too (unless the base already has a
        state-space nominal).  ``plant`` may also be a measured
        ``control.FrequencyResponseData``: it becomes ``plant.frd`` (fitted by
        ``dobgen.plant.frd``, options as ``plant__fit__max_error=...``; the nominal model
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
        w["factor"] = ss_table(weight_factor, "weight_factor")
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
        p["frd"] = frd_file(plant)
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
        p["state_space"] = ss_table(plant, "plant", discrete_ok=True)
        if nominal is None and "nominal_state_space" not in p:
            raise SpecError("nominal", "give the nominal model (nominal=...) with the plant")
    if nominal is not None:
        if "state_space" not in p and "frd" not in p:
            raise SpecError(
                "nominal", "a nominal model as an LTI object needs the plant as one too (plant=...)"
            )
        p.pop("nominal", None)
        p["nominal_state_space"] = ss_table(nominal, "nominal", discrete_ok=True)


# ---------------------------------------------------------------------------
# design, figures


def design(spec, *, fast: bool = False):
    """Design the DO for a spec (the paper's LMI synthesis in the spec's domain).

    Parameters
    ----------
    spec : dobgen.spec.parse.Spec, str or pathlib.Path
        A spec, or the path of a TOML spec.
    fast : bool
        Skip the limit-of-performance solve and the time-domain check of the PES variance
        (``dobgen design --fast``): the same DO and figures, those checks "not established
        (skipped by --fast)" in ``warnings`` and the report.

    Returns
    -------
    dobgen.pipeline.design.Design
        Immutable; ``loop()`` gives the loop that runs as python-control systems in
        python-control's negative-feedback convention (``L = -P (C - K) z^-delay``, so
        ``control.feedback(d.loop().L)`` is T), ``do_ss()`` / ``controller_ss()`` the DO and
        C (C carries the feedback's minus sign), ``metrics()`` the figures, ``certificate``
        the checks (``certificate.ok``), ``warnings`` every doubt the terminal prints.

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
        return _design(spec, fast=fast)


def design_from(
    plant,
    nominal=None,
    *,
    fs: float,
    crossover_hz: float,
    phase_margin_deg: float = 45.0,
    gain_margin_db: float | None = None,
    sensitivity_peak_db: float | None = None,
    weight_bandwidth_hz: float | None = None,
    delay_samples: int = 1,
    method: str = "hinf",
    name: str = "design",
    fast: bool = False,
    **overrides,
):
    """Design a DO for a plant in one call: the spec is built from the arguments.

    The outer loop is designed to the targets (crossover, phase margin; gain margin and Ms if
    given) by the pole search; the DO is synthesized for the loop that runs (discrete, ZOH
    plant, ``delay_samples`` of computation delay).  Defaults: weight W_base of eq. 4 with
    0 dB / -14 dB and a first-order corner at ``crossover_hz / 5`` (``weight_bandwidth_hz``),
    H-infinity method (``method="convex"`` for the convex DO), one sample of delay.

    Parameters
    ----------
    plant : LTI
        The plant P, in any form :func:`spec_from` takes (``control.TransferFunction``,
        ``control.StateSpace``, arrays, a measured ``control.FrequencyResponseData``);
        SISO, strictly proper, continuous time or discrete with ``dt = 1 / fs`` (an
        identified model at the sample rate; another rate is a spec error).
    nominal : LTI, optional
        The nominal model Pn of the outer-loop design (default: the plant itself).
    fs : float
        Sample rate (Hz).
    crossover_hz, phase_margin_deg, gain_margin_db, sensitivity_peak_db : float
        Outer-loop targets.
    weight_bandwidth_hz : float, optional
        Corner of the weight W_base (default ``crossover_hz / 5``).
    delay_samples : int
        Computation delay of the loop that runs, in samples (default 1).
    method : {"hinf", "convex"}
        The DO method (default "hinf").
    name : str
        The design's name (C identifier prefix; default "design").
    fast : bool
        As :func:`design`.
    **overrides
        Further spec keys, nested with double underscores (``weight__base__lower_db=-20``).

    Returns
    -------
    dobgen.pipeline.design.Design

    Examples
    --------
    >>> import control, dobgen
    >>> P = control.tf([4.84e4], [1, 407, 4.6e5])
    >>> d = dobgen.design_from(P, fs=10e3, crossover_hz=500)   # doctest: +SKIP
    """
    targets = {"method": "targets", "crossover_hz": crossover_hz}
    targets["phase_margin_deg"] = phase_margin_deg
    if gain_margin_db is not None:
        targets["gain_margin_db"] = gain_margin_db
    if sensitivity_peak_db is not None:
        targets["sensitivity_peak_db"] = sensitivity_peak_db
    bw = weight_bandwidth_hz if weight_bandwidth_hz is not None else crossover_hz / 5
    data = {
        "name": name,
        "sample_rate_hz": fs,
        "outer_loop": targets,
        "weight": {"base": {"upper_db": 0.0, "lower_db": -14.0, "bandwidth_hz": bw, "order": 1}},
        "synthesis": {"domain": "discrete", "method": method},
        "implementation": {"delay_samples": delay_samples},
    }
    if nominal is None and not isinstance(plant, _control().FrequencyResponseData):
        nominal = plant
    return design(spec_from(data, plant=plant, nominal=nominal, **overrides), fast=fast)


@dataclass(frozen=True, eq=False)
class SavedDesign:
    """A design.json read back (:func:`load_design`): its figures, certificate and systems.

    It is what the file holds, not the full :class:`~dobgen.pipeline.design.Design` (the
    loop analysis is not re-run); :func:`codegen` takes it like the file's path.
    """

    path: Path
    data: dict

    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def metrics(self) -> dict:
        return self.data["metrics"]

    @property
    def certificate(self) -> dict:
        return self.data["certificate"]

    def system(self, key: str):
        """One of the stored systems as a ``control.StateSpace``: ``P``, ``Pn``, ``C``,
        ``C_DO``, ``W`` (continuous), ``P_d``, ``C_d``, ``C_DO_d`` (discrete)."""
        from dobgen.lti import StateSpace

        g = self.data["systems"].get(key)
        if g is None:
            raise KeyError(f"{key!r}: design.json has {', '.join(sorted(self.data['systems']))}")
        return to_control(StateSpace(g["A"], g["B"], g["C"], g["D"], g.get("dt") or 0.0))

    def __repr__(self) -> str:
        return f"<SavedDesign {self.name} from {self.path}>"


def load_design(path: str | Path) -> SavedDesign:
    """Read a design.json written by ``dobgen design`` (checked against its schema).

    Parameters
    ----------
    path : str or pathlib.Path
        A design.json written by ``dobgen design``.

    Returns
    -------
    SavedDesign

    Raises
    ------
    dobgen.errors.CodegenError
        The file is refused (not a design.json of this version, malformed, out of range).
    """
    from dobgen.pipeline.design_json import load_design_json

    return SavedDesign(Path(path), load_design_json(path))


def loops(d, with_do: bool = True) -> dict:
    """The loop that runs as python-control systems: ``d.loop(with_do).as_dict()``.

    Sign convention: ``L`` is the open loop of python-control's negative feedback,
    ``L = -P (C - K) z^-delay`` (the plant input is u = (C - K) y, delayed; C carries the
    minus sign), so ``control.feedback(L)`` is T = L / (1 + L), ``S`` = 1 / (1 + L) (its peak
    is dobgen's Ms) and ``PS`` = P / (1 + L) (plant-input disturbance to PES).
    ``control.stability_margins(L, method="frd")`` gives dobgen's GM and PM (the worst gain
    crossover); see :class:`dobgen.pipeline.control_loop.LoopSystems` for why not the default
    polynomial method.

    Parameters
    ----------
    d : dobgen.pipeline.design.Design
    with_do : bool
        The loop with the DO (default) or the outer loop alone.

    Returns
    -------
    dict of str to control.StateSpace
        ``L``, ``S``, ``T``, ``PS``, discrete at the design's sample time, with named signals.
    """
    return d.loop(with_do).as_dict()


def figures(d) -> dict:
    """The design's figures (Bode of the loops, Nyquist, sensitivity, ...) as matplotlib figures.

    Parameters
    ----------
    d : dobgen.pipeline.design.Design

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
    d : dobgen.pipeline.design.Design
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
