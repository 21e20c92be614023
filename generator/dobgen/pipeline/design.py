"""The design pipeline: spec -> the loop that runs -> the DO method -> the loop with the DO.

``design(spec)`` builds the loop that runs (:func:`dobgen.loop.running.build_loop`), asks the
spec's DO method (``synthesis.method``, :mod:`dobgen.loop.method`) for the DO, evaluates the
loop that runs with it (:func:`dobgen.loop.evaluation.evaluate`) and, with a
``[population]``, on every member; it returns one immutable :class:`Design`.

Whatever the method and the synthesis domain, the headline figures are those of the loop
that runs (plant ZOH, discrete controllers, delay): ``Design.sampled``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from dobgen.app import progress
from dobgen.app.threads import limited_threads
from dobgen.balance import balanced
from dobgen.convex.method import convex_baseline
from dobgen.convex.synthesis import ConvexResult
from dobgen.hinf.method import HinfDetail
from dobgen.hinf.problem import generalized_plant_of, ms_limit, synth
from dobgen.interop import to_control
from dobgen.loop.analysis import LoopMetrics
from dobgen.loop.baselines import conventional_do
from dobgen.loop.data import evaluate_on_data
from dobgen.loop.evaluation import Sampled, evaluate, narrowband_checks
from dobgen.loop.method import DoResult, synthesize
from dobgen.loop.outer import OuterLoop
from dobgen.loop.population import PopulationReport, verify_population
from dobgen.loop.running import build_loop, disturbance_shaping
from dobgen.lti import StateSpace, c2d
from dobgen.pipeline.control_loop import DesignLoop, LoopSystems
from dobgen.pipeline.verdicts import FAST_NOTE, Verdicts, verdicts
from dobgen.plant.build import PlantModels
from dobgen.plant.population import members
from dobgen.spec.schema import Spec

__all__ = [
    "FAST_SKIPS",
    "FORMAT_VERSION",
    "Design",
    "LoopSystems",
    "Sampled",
    "SynthesisSummary",
    "compare_baselines",
    "design",
    "disturbance_shaping",
    "narrowband_checks",
]

FORMAT_VERSION = 2
# what ``fast`` leaves out (the figures a design reports do not depend on either)
FAST_SKIPS = ("the limit-of-performance solve", "the time-domain check of the PES variance")


@dataclass(frozen=True)
class SynthesisSummary:
    """The DO and its weighted cost, for a method that is not the LMI synthesis."""

    K: StateSpace
    gamma: float
    gamma_opt: float


@dataclass(frozen=True, eq=False, repr=False)
class Design:
    """A designed DO: the spec, the loop that runs, the method's result, the loop with the DO.

    Attributes
    ----------
    spec : Spec
        The spec as the method used it (with the weight bandwidth a search chose).
    loop : DesignLoop
        The loop that runs: its attributes (``P_d``, ``C_d``, ``delay``, ...) are the loop
        without the DO; ``loop()`` gives the loop with the DO as python-control systems in
        python-control's negative-feedback convention, ``L = -P (C - K) z^-delay``
        (``control.feedback(d.loop().L)`` is dobgen's closed loop T).
    do : DoResult
        The DO method's result (``do.method``, ``do.K``, ``do.K_d``, ``do.checks``, ``do.detail``).
    sampled : Sampled
        The loop that runs with the DO, checked two ways.
    population : PopulationReport or None
        The loop that runs on every member of the spec's ``[population]``.
    frd_check : dict or None
        The loop on the measured points of ``plant.frd``.
    fast : bool
        Designed with ``fast``: the limit-of-performance solve and the time-domain check
        were skipped (the PES two-ways check is "not established (skipped by --fast)").
    """

    spec: Spec
    loop: DesignLoop
    do: DoResult
    sampled: Sampled
    population: PopulationReport | None = None
    frd_check: dict | None = None
    fast: bool = False

    # -- the loop and the DO ------------------------------------------------------------

    @property
    def domain(self) -> str:
        return self.spec.synthesis.domain

    @property
    def plant(self) -> PlantModels:
        return self.loop.plant

    @property
    def outer(self) -> OuterLoop:
        return self.loop.outer

    @property
    def W(self) -> StateSpace:
        """The continuous performance weight."""
        return self.do.W

    @property
    def without(self) -> LoopMetrics | None:
        """The idealized continuous loop without the DO (a continuous DO only)."""
        return self.do.continuous.without if self.do.continuous else None

    @property
    def with_do(self) -> LoopMetrics | None:
        """The idealized continuous loop with the DO (a continuous DO only)."""
        return self.do.continuous.with_do if self.do.continuous else None

    @property
    def with_do_opt(self) -> LoopMetrics | None:
        """The continuous loop with the method's reference DO (the LMI's stage 1), if any."""
        return self.do.continuous.reference if self.do.continuous else None

    @property
    def ms_search(self) -> dict | None:
        """The weight-bandwidth search behind the DO (Ms limit or robust population), if any."""
        return self.do.search

    # -- the method's own records (design.json's certificate, convex and C_DO entries) -----

    @property
    def certificate(self):
        """The method's certificate (``as_dict()``: design.json's certificate object)."""
        return self.do.certificate

    @property
    def synthesis(self):
        """The LMI synthesis of an H-inf design; else the DO and its weighted cost."""
        if isinstance(self.do.detail, HinfDetail):
            return self.do.detail.synthesis
        return SynthesisSummary(self.do.K, self.do.figures["gamma"], self.do.figures["gamma_opt"])

    @property
    def G(self):
        """The generalized plant of an H-inf design (None for other methods)."""
        return self.do.detail.G if isinstance(self.do.detail, HinfDetail) else None

    @property
    def convex(self):
        """The convex synthesis record of a convex design (None for other methods)."""
        return self.do.detail if isinstance(self.do.detail, ConvexResult) else None

    # -- what the design must say loudly ----------------------------------------------------

    @cached_property
    def verdicts(self) -> Verdicts:
        """The certificate's verdict counts, the targets missed on the loop that runs and every
        doubt: what ``dobgen design`` prints (``verdicts.lines``), computed once."""
        s = self.sampled
        skipped = self.skipped
        ratio = s.with_do.pes_var / s.without.pes_var
        return verdicts(self.do.checks, s.checks, s.K_d, skipped, ratio)

    @property
    def skipped(self) -> tuple[str, ...]:
        """What ``fast`` left out: the limit-of-performance solve, and the time-domain check
        unless the DO method ran its own (the convex certificate does)."""
        if not self.fast:
            return ()
        return FAST_SKIPS[:1] + (FAST_SKIPS[1:] if self.sampled.time_domain.get("skipped") else ())

    @property
    def warnings(self) -> tuple[str, ...]:
        """Every doubt about the design, one sentence each (empty: every check ran and
        passed, every outer-loop target is met on the loop that runs, the DO is stable):
        certificate checks failed or not established, loop checks not established (also
        those ``fast`` skipped), targets missed on the loop that runs, an unstable DO.  The
        same facts as the lines ``dobgen design`` prints (one function computes both)."""
        return self.verdicts.warnings

    # -- python-control views ------------------------------------------------------------

    def do_ss(self, sampled: bool = False):
        """The DO K as a :class:`control.StateSpace` (plant output y -> u_DO; the plant input is
        u_C - u_DO).

        Sign convention: the loop that runs is python-control's negative feedback around
        ``L = -P (C - K) z^-delay``; ``loop()`` gives L, S, T closed that way.

        Parameters
        ----------
        sampled : bool
            False: the DO in the design's domain (continuous for the paper's method);
            True: the discrete DO that runs (the one ``codegen`` implements).
        """
        return to_control(self.sampled.K_d if sampled else self.do.K)

    def controller_ss(self, sampled: bool = False):
        """The outer-loop controller C as a :class:`control.StateSpace` (y -> u_C).

        Sign convention: C carries the minus sign of the feedback (u_C = C y is added to the
        plant input), so python-control's negative-feedback open loop is ``-P C`` (with the
        DO: ``-P (C - K) z^-delay``, ``loop().L``); ``control.feedback(P * C)`` is not this
        loop.

        Parameters
        ----------
        sampled : bool
            False: in the design's domain; True: the discrete controller that runs.
        """
        return to_control(self.loop.C_d if sampled or self.domain == "discrete" else self.outer.C)

    def plant_ss(self, nominal: bool = False):
        """The plant P (or the nominal model Pn) as a continuous :class:`control.StateSpace`
        (plant input u -> y; the loop's sign convention is in ``controller_ss`` and
        ``loop()``)."""
        return to_control(self.plant.Pn if nominal else self.plant.P)

    def __repr__(self) -> str:
        cont = self.continuous_pes_improvement_pct
        idealized = "" if cont is None else f", idealized continuous loop {-cont:+.1f} %"
        return (
            f"<Design {self.spec.name}: {self.domain}, gamma {self.do.figures['gamma']:.4f}, DO "
            "order "
            f"{self.do.K.n}, PES variance {-self.pes_improvement_pct:+.1f} % in the loop that runs"
            f"{idealized}>"
        )

    # -- figures -----------------------------------------------------------------------

    @property
    def pes_improvement_pct(self) -> float:
        """The headline PES change: always the loop that runs (plant ZOH, discrete controllers,
        delay)."""
        return self.sampled.pes_improvement_pct

    @property
    def continuous_pes_improvement_pct(self) -> float | None:
        """The idealized continuous loop (continuous designs only; the paper's Table 2 figure)."""
        if self.with_do is None:
            return None
        return 100.0 * (1.0 - self.with_do.pes_var / self.without.pes_var)

    def metrics(self) -> dict:
        """The figures (design.json's ``metrics``): ``without`` / ``with`` the DO on the loop
        that runs, ``fc_hz`` (first gain crossover going down), ``gm_db``, ``pm_deg`` (the
        phase margin at the worst gain crossover: least ``|PM|``, python-control's rule; every
        table of report.md says so), ``ms_db``, ``mt_db``, ``pes_var``."""
        s = self.sampled
        # the headline figures are those of the loop that runs, whatever the design domain
        keys = ("fc_hz", "gm_db", "pm_deg", "fs_hz", "ms_db", "mt_db", "pes_var")
        sd = s.as_dict()
        wo = {k: sd["without"][k] for k in keys}
        wi = {k: sd["with"][k] for k in keys}
        cont = None
        if self.with_do is not None:
            cont = {
                "without": self.without.as_dict(),
                "with": self.with_do.as_dict(),
                "pes_improvement_pct": self.continuous_pes_improvement_pct,
            }
        fig = self.do.figures
        return {
            "domain": self.domain,
            "gamma": fig["gamma"],
            "gamma_opt": fig["gamma_opt"],
            "stable": bool(
                fig["stable"]
                and s.with_do.stable
                and (self.with_do is None or self.with_do.figures.stable)
            ),
            "without": wo,
            "with": wi,
            "pes_improvement_pct": sd["pes_improvement_pct"],
            "continuous": cont,
            "sampled": sd,
            "ms_search": self.ms_search,
            "measured_data": self.frd_check,
        }


def _design(spec: Spec, fast: bool = False) -> Design:
    loop = build_loop(spec)
    do = synthesize(loop, spec)
    spec = do.spec if do.spec is not None else spec
    td = do.time_domain if do.time_domain is not None else (_SKIPPED_TD if fast else None)
    progress.stage("analysis of the loop that runs")
    sampled = evaluate(
        loop, do.K_d, spec, do.W_d, do.gamma_bound, td, two_way_checks=do.two_way_checks
    )
    return Design(spec, DesignLoop.of(loop, sampled.K_d, spec.name), do, sampled, fast=fast)


_NAN = float("nan")
# a time-domain check not run (fast): evaluate() then makes the PES check "not established"
_SKIPPED_TD = {
    "samples": 0,
    "period": 0,
    "input": f"none ({FAST_NOTE})",
    "skipped": FAST_NOTE,
    "var_without": _NAN,
    "var_with": _NAN,
    "ratio": _NAN,
}


def design(spec: Spec, population_check: bool = True, fast: bool = False) -> Design:
    """The design; with a ``[population]`` (and ``population_check``) also verified on every
    member.

    Parameters
    ----------
    spec : Spec
    population_check : bool
        Verify a ``[population]`` on every member.
    fast : bool
        Skip the limit-of-performance solve (report) and the time-domain check of the loop
        that runs: the DO and every figure are the same; the PES two-ways check is "not
        established (skipped by --fast)".
    """
    with limited_threads():  # BLAS/OpenMP pinned for the solves (DOBGEN_THREADS; 1 by default)
        d = _design(spec, fast)
    if spec.plant_frd is not None:
        d = replace(d, frd_check=evaluate_on_data(d))
    if spec.population is None or not population_check:
        return d
    s = d.sampled
    return replace(
        d,
        population=verify_population(
            members(spec), s.loop.C_d, s.K_d, s.loop.delay, spec, s.loop.shaping
        ),
    )


def compare_baselines(spec: Spec, d: Design) -> list[dict]:
    """Every DO variant in the same sampled loop (same plant, outer loop, delay, disturbance)."""
    # the design's own pieces (its plant, outer loop, weight and loop that runs): nothing recomputed
    loop, s = d.loop, d.sampled
    C_d, delay = loop.C_d, loop.delay
    fs = loop.fs
    spec = d.spec
    rows = []

    def add(label, whole=None, K=None, note=""):
        m = (loop if whole is None else replace(loop, C_d=whole)).metrics(K)
        rows.append({"label": label, "note": note, **m.as_dict()})

    add("no DO")
    wq = spec.baselines.conventional_q_rad_s or 1.5 * 2 * np.pi * s.without.fc_hz
    add("conventional DO (Fig. 1)", whole=conventional_do(C_d, loop.plant.Pn, wq, fs),
        note=f"binomial Q, bandwidth {wq / 2 / np.pi:.0f} Hz, Tustin")  # fmt: skip
    W, W_d = d.do.W, d.do.W_d
    if d.domain == "continuous":
        Kc, gc = d.do.K, d.do.figures["gamma"]
    else:
        sc = synth(generalized_plant_of(loop, "continuous", W, W_d, ms_limit(spec)), spec)
        Kc, gc = sc.K, sc.gamma
    note = f"gamma {gc:.4f} (continuous)"
    add("continuous optimal DO, Tustin", K=c2d(balanced(Kc), fs, "tustin"), note=note)
    add("continuous optimal DO, ZOH", K=c2d(balanced(Kc), fs, "zoh"), note=note)
    if d.domain == "discrete" and d.G is not None:
        Kd, gd = d.do.K, d.do.figures["gamma"]
    else:
        sd = synth(generalized_plant_of(loop, "discrete", W, W_d, ms_limit(spec)), spec)
        Kd, gd = sd.K, sd.gamma
    add("discrete optimal DO", K=Kd, note=f"gamma {gd:.4f} (discrete, delay {delay})")
    for label, K, note in convex_baseline(s, spec, d.convex):  # the convex method, same loop
        add(label, K=K, note=note)
    base = rows[0]["pes_var"]
    for r in rows:
        r["pes_change_pct"] = 100 * (r["pes_var"] / base - 1) if r["stable"] else float("inf")
    return rows
