"""The DO-method interface: ``synthesize(loop, spec) -> DoResult``, and the method registry.

A DO method takes the loop that runs (:class:`dobgen.loop.running.Loop`) and the spec and
returns a :class:`DoResult`: the DO in the design's domain and the discrete DO that runs,
the checks the method ran with their verdicts, its headline figures and a method-specific
detail object that the report renders.  The pipeline evaluates the loop that runs with
the DO, whatever the method; nothing downstream looks inside ``detail`` except the
method's own report section.

Methods register themselves by name (``synthesis.method`` of the spec)::

    @register
    class MyMethod:
        name = "mine"
        def synthesize(self, loop, spec) -> DoResult: ...

so that a method is added without touching the others (the H-infinity method in
:mod:`dobgen.hinf.method`, the convex one in :mod:`dobgen.convex.method`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from dobgen.errors import DesignError
from dobgen.loop.analysis import LoopMetrics
from dobgen.loop.running import Loop
from dobgen.lti import StateSpace
from dobgen.spec.schema import Spec

__all__ = [
    "NO",
    "UNKNOWN",
    "YES",
    "Check",
    "ContinuousFigures",
    "DoMethod",
    "DoResult",
    "method",
    "methods",
    "checks_ok",
    "register",
    "synthesize",
]

YES, NO, UNKNOWN = "yes", "no", "not established"


@dataclass(frozen=True)
class Check:
    """One check a method ran: its verdict is yes, no or not established."""

    name: str
    verdict: str  # yes | no | not established
    detail: str = ""

    def as_dict(self) -> dict:
        return {"check": self.name, "verdict": self.verdict, "detail": self.detail}


def checks_ok(checks) -> bool:
    """Every check ran and passed: each verdict is "yes" (a "not established" is not)."""
    return all(c.verdict == YES for c in checks)


@dataclass(frozen=True, eq=False)
class ContinuousFigures:
    """The idealized continuous loop (methods that design a continuous DO)."""

    without: LoopMetrics
    with_do: LoopMetrics
    reference: LoopMetrics | None = None  # e.g. a near-optimal stage the report shows beside


@dataclass(frozen=True, eq=False)
class DoResult:
    """What a DO method returns.

    Attributes
    ----------
    method : str
        The method's registered name.
    K : StateSpace
        The DO (y -> u_DO; the plant input is u_C - u_DO) in the design's domain.
    K_d : StateSpace
        The discrete DO that runs (the one code generation implements).
    W : StateSpace
        The continuous performance weight the DO is reported against (the paper's W).
    W_d : StateSpace
        Its discrete form at the sample rate (the shipped, per-section prewarped weight).
    checks : tuple of Check
        Every check the method ran, with its verdict.
    certificate : object
        The method's certificate: ``closed_loop_stable``, ``gamma``, ``hinf_norm`` and
        ``as_dict()``, design.json's certificate object.
    figures : dict
        Headline figures: ``gamma`` (the weighted cost ||W (w - u_DO)||inf of the DO, a
        bound for methods that minimize it) and ``gamma_opt``.
    detail : object
        Method-specific result (rendered by the method's report section).
    gamma_bound : float or None
        The H-inf bound the method guarantees (None: it guarantees none); the narrowband
        targets gamma / ``|W|`` are checked against it.
    continuous : ContinuousFigures or None
        The idealized continuous loop, for a DO designed in continuous time.
    search : dict or None
        A weight-bandwidth search behind the DO (Ms limit, robust population search).
    time_domain : dict or None
        A simulation of the loop that runs the method already made (else the pipeline runs it).
    two_way_checks : bool
        Whether the pipeline adds the two-way Ms / PES checks of the loop that runs.
    spec : Spec or None
        The spec as the method used it (e.g. with the weight bandwidth a search chose);
        None: the spec it was given.
    """

    method: str
    K: StateSpace
    K_d: StateSpace
    W: StateSpace
    W_d: StateSpace
    checks: tuple[Check, ...]
    certificate: object
    figures: dict
    detail: object = None
    gamma_bound: float | None = None
    continuous: ContinuousFigures | None = None
    search: dict | None = None
    time_domain: dict | None = None
    two_way_checks: bool = True
    spec: Spec | None = None

    @property
    def all_passed(self) -> bool:
        """No check failed (a "not established" verdict is not a failure)."""
        return all(c.verdict != NO for c in self.checks)

    @property
    def ok(self) -> bool:
        """Every check ran and passed (each verdict "yes")."""
        return checks_ok(self.checks)


@runtime_checkable
class DoMethod(Protocol):
    """A DO synthesis method."""

    name: str

    def synthesize(self, loop: Loop, spec: Spec) -> DoResult: ...


_REGISTRY: dict[str, DoMethod] = {}


def register(cls_or_obj):
    """Register a method (a class with ``name`` and ``synthesize``, or an instance); returns it."""
    obj = cls_or_obj() if isinstance(cls_or_obj, type) else cls_or_obj
    if not isinstance(obj, DoMethod):
        raise TypeError(
            f"{cls_or_obj!r} is not a DO method (needs name and synthesize(loop, spec))"
        )
    _REGISTRY[obj.name] = obj
    return cls_or_obj


def methods() -> tuple[str, ...]:
    """Names of the registered methods."""
    return tuple(sorted(_REGISTRY))


def method(name: str) -> DoMethod:
    """The registered method ``name``."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise DesignError(
            f"synthesis.method = {name!r} is not a registered DO method "
            f"(registered: {', '.join(methods()) or 'none'})"
        ) from None


def synthesize(loop: Loop, spec: Spec) -> DoResult:
    """The DO of the spec's method (``spec.synthesis.method``) for the loop that runs."""
    return method(spec.synthesis.method).synthesize(loop, spec)
