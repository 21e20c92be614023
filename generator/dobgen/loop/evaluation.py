"""The loop that runs with a DO: its figures without and with the DO, checked two ways.

:func:`evaluate` closes a :class:`dobgen.loop.running.Loop` with a discrete DO and returns
a :class:`Sampled`: the exact figures (Ms, margins, PES variance) without and with the DO,
|S_with / S_without| at fixed frequencies, the sample-by-sample simulation of the same loop,
the attenuation of a sinusoid at each of the weight's narrowband peaks, and the two-way
checks of Ms and PES with their verdicts.  Whatever the DO method, the figures a design
reports as the loop that runs come from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dobgen.errors import DesignError
from dobgen.loop.method import UNKNOWN
from dobgen.loop.running import Loop
from dobgen.loop.sampled import (
    SampledMetrics,
    loop_warnings,
    outer_targets_check,
    pes_two_ways,
    running_outer_form,
    sensitivity_ratio_db,
    simulate_loop,
    time_domain_check,
)
from dobgen.lti import StateSpace, siso
from dobgen.spec.schema import Spec

__all__ = ["Sampled", "evaluate", "narrowband_checks"]


@dataclass(frozen=True, eq=False)
class Sampled:
    """The loop that runs with the DO ``K_d``, and its figures."""

    loop: Loop
    K_d: StateSpace
    without: SampledMetrics
    with_do: SampledMetrics
    s_ratio_db: dict
    time_domain: dict
    narrowband: tuple[dict, ...]
    checks: dict = field(default_factory=dict)  # two-way checks of Ms and PES, outer-loop targets
    warnings: tuple[str, ...] = ()

    @property
    def P_d(self) -> StateSpace:
        return self.loop.P_d

    @property
    def C_d(self) -> StateSpace:
        return self.loop.C_d

    @property
    def delay(self) -> int:
        return self.loop.delay

    @property
    def shaping(self) -> StateSpace | None:
        return self.loop.shaping

    @property
    def pes_improvement_pct(self) -> float:
        return 100.0 * (1.0 - self.with_do.pes_var / self.without.pes_var)

    @property
    def pes_established(self) -> bool:
        """The PES figures stand: the two ways agree, or the second way was not run (the check
        says so: verdict "not established", ``skipped``)."""
        c = self.checks.get("pes", {})
        return c.get("verdict", "yes") == "yes" or bool(c.get("skipped"))

    def as_dict(self) -> dict:
        fd = self.with_do.pes_var / self.without.pes_var
        wo, wi = self.without.as_dict(), self.with_do.as_dict()
        if not self.pes_established:  # a figure the two ways disagree on is not printed as known
            for d in (wo, wi):
                d["pes_var"] = d["pes_rms"] = float("nan")
        return {
            "delay_samples": self.delay,
            "without": wo,
            "with": wi,
            "pes_improvement_pct": self.pes_improvement_pct
            if self.pes_established
            else float("nan"),
            "ms_increase_db": self.with_do.ms_db - self.without.ms_db,
            "s_ratio_db": self.s_ratio_db,
            "time_domain": self.time_domain,
            "time_vs_frequency_ratio_error_pct": 100 * (self.time_domain["ratio"] / fd - 1),
            "narrowband": list(self.narrowband),
            "checks": self.checks,
            "warnings": list(self.warnings),
        }


def narrowband_checks(
    loop: Loop,
    K_d: StateSpace,
    peaks,
    W_d: StateSpace | None = None,
    gamma: float | None = None,
) -> tuple[dict, ...]:
    """Attenuation of a sinusoidal input disturbance at each W_peak frequency (loop that runs).

    Parameters
    ----------
    loop : Loop
    K_d : StateSpace
        The discrete DO.
    peaks : sequence of dobgen.spec.parse.PeakSpec
        The weight's narrowband peaks.
    W_d : StateSpace, optional
        The discrete weight; with ``gamma``, each row also says whether the H-inf bound
        gamma / |W| at the peak's frequency is met.
    gamma : float, optional
        The H-inf bound of the DO (None: the method gives none).
    """
    P_d, C_d, delay = loop.P_d, loop.C_d, loop.delay
    out = []
    fs = loop.fs
    for p in peaks:
        f = p.w_rad_s / (2 * np.pi)
        r = sensitivity_ratio_db(P_d, C_d, K_d, delay, (f,))[f"{f:g}"]
        N = 2**15
        k = np.arange(N)
        w = np.sin(2 * np.pi * f * k / fs)
        tail = slice(N // 2, N)
        y0 = simulate_loop(P_d, C_d, None, delay, w)["y"][tail]
        y1 = simulate_loop(P_d, C_d, K_d, delay, w)["y"][tail]
        amp = float(20 * np.log10(np.std(y1) / np.std(y0)))
        row = {"freq_hz": f, "weight_depth_db": p.depth_db, "s_ratio_db": r, "time_domain_db": amp}
        if gamma is not None and W_d is not None:
            # what the H-inf bound promises at the spec's frequency: |S_with / S_without| <= gamma /
            # |W|
            Wf = abs(siso(W_d, np.array([p.w_rad_s]))[0])
            row["target_db"] = float(20 * np.log10(gamma / Wf))
            row["met"] = bool(r <= row["target_db"] + 0.05)
        out.append(row)
    return tuple(out)


def _check_stable(loop: Loop, s0: SampledMetrics, s1: SampledMetrics, spec: Spec) -> None:
    if not s0.stable:
        raise DesignError(
            f"the sampled outer loop alone is unstable (spectral radius {s0.spectral_radius:.6f}); "
            f"implementation.outer_loop = {spec.implementation.outer_loop!r} does not survive "
            f"{loop.fs:g} Hz with delay {loop.delay}"
        )
    if not s1.stable:
        raise DesignError(
            f"the sampled loop with the DO is unstable (spectral radius {s1.spectral_radius:.6f}): "
            'the continuous DO does not survive implementation; use synthesis.domain = "discrete"'
        )


def _pes_check(s0: SampledMetrics, s1: SampledMetrics, td: dict) -> dict:
    """The two-ways PES check, or "not established" when the time-domain check was skipped
    (``td`` has a ``skipped`` key: the reason)."""
    if "skipped" not in td:
        return pes_two_ways(s0, s1, td)
    return {
        "verdict": UNKNOWN,
        "skipped": True,
        "detail": "impulse-response energy only; the time-domain simulation was "
        + str(td["skipped"]),
    }


def evaluate(
    loop: Loop,
    K_d: StateSpace,
    spec: Spec,
    W_d: StateSpace | None = None,
    gamma: float | None = None,
    time_domain: dict | None = None,
    two_way_checks: bool = True,
) -> Sampled:
    """The loop that runs with the discrete DO ``K_d``: figures, simulation and checks.

    Parameters
    ----------
    loop : Loop
    K_d : StateSpace
        The discrete DO that runs.
    spec : Spec
        The spec (weight peaks, outer-loop targets and form).
    W_d, gamma : optional
        The discrete weight and the DO's H-inf bound, for the narrowband targets.
    time_domain : dict, optional
        A simulation of this loop already run by the method (else it is run here); one with a
        ``skipped`` key (the reason) was not run: the PES check is then "not established".
    two_way_checks : bool
        Add the two-way Ms / PES checks, the outer-loop targets and the warnings.

    Raises
    ------
    DesignError
        When the loop that runs is unstable without or with the DO.
    """
    s0 = loop.metrics(None)
    s1 = loop.metrics(K_d)
    _check_stable(loop, s0, s1, spec)
    P_d, C_d, delay, sh = loop.P_d, loop.C_d, loop.delay, loop.shaping
    td = time_domain if time_domain is not None else time_domain_check(P_d, C_d, K_d, delay, sh)
    checks: dict = {}
    warnings: tuple[str, ...] = ()
    if two_way_checks:
        checks = {
            "ms_without": s0.ms_check,
            "ms_with": s1.ms_check,
            "pes": _pes_check(s0, s1, td),
        }
        ot = outer_targets_check(spec.outer_loop, s0)
        if ot is not None:
            checks["outer_targets"] = ot
        checks["outer_loop_form"] = running_outer_form(
            spec.implementation.outer_loop, loop.outer, loop.plant.Pn, loop.fs, delay, C_d
        )
        warnings = loop_warnings(s0, s1, checks)
    nb = narrowband_checks(loop, K_d, spec.weight.peaks, W_d, gamma)
    return Sampled(
        loop, K_d, s0, s1, sensitivity_ratio_db(P_d, C_d, K_d, delay), td, nb, checks, warnings
    )
