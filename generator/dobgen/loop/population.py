"""The loop that runs on a plant population: every member with and without the DO.

Every member's ZOH plant is closed with the design's discrete outer loop, with and
without the design's discrete DO, with the computation delay: the loop that runs.  For
each: stability (spectral radius), Ms, GM, PM, PES variance (exact, plant-input noise as in
``Design.sampled``), and the disturbance-set figures (:mod:`dobgen.loop.disturbances`: exact
stationary variances, runout by the DFT, PES 3-sigma / RPE / NRPE by simulation).  The
summary gives the worst case, the distribution (mean and percentiles over the stable
members) and the fraction stable, and the envelope of |S| over the population.

Everything reported here is evaluated on the listed members only: a population is a
sample of the uncertainty, not a guarantee between its members.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.app import progress
from dobgen.loop.analysis import disturbance_loop
from dobgen.loop.disturbances import DisturbanceSet, Figures, disturbance_set, figures
from dobgen.loop.outer import loop_gain
from dobgen.loop.sampled import SampledMetrics, running_controller, sampled_metrics
from dobgen.lti import StateSpace, siso
from dobgen.plant.population import Member
from dobgen.spec.schema import Spec

__all__ = [
    "Envelope",
    "MemberResult",
    "PopulationReport",
    "evaluate_member",
    "s_envelope",
    "summarize",
    "uncertainty_check",
    "verify_population",
]


ENVELOPE_POINTS = 400


UNCERTAINTY_POINTS = 4000


PERCENTILES = (50, 90, 95)


@dataclass(frozen=True)
class MemberResult:
    """One member's figures in the loop that runs, without and with the DO."""

    name: str
    params: tuple[tuple[str, float], ...]
    without: SampledMetrics
    with_do: SampledMetrics
    fig_without: Figures
    fig_with: Figures

    @property
    def pes_change_pct(self) -> float:
        if not (self.with_do.stable and self.without.stable):
            return float("inf")
        return 100.0 * (self.with_do.pes_var / self.without.pes_var - 1.0)

    @property
    def ms_increase_db(self) -> float:
        return self.with_do.ms_db - self.without.ms_db

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "params": dict(self.params),
            "without": self.without.as_dict(),
            "with": self.with_do.as_dict(),
            "figures_without": self.fig_without.as_dict(),
            "figures_with": self.fig_with.as_dict(),
            "pes_change_pct": self.pes_change_pct,
            "ms_increase_db": self.ms_increase_db,
        }


@dataclass(frozen=True, eq=False)
class Envelope:
    """The envelope (max and min over the members) of |S| in dB, without and with the DO."""

    freq_hz: np.ndarray
    s_max_without: np.ndarray  # dB
    s_max_with: np.ndarray
    s_min_without: np.ndarray
    s_min_with: np.ndarray
    s_nominal_without: np.ndarray
    s_nominal_with: np.ndarray


@dataclass(frozen=True, eq=False)
class PopulationReport:
    """Every member's result, the envelope of the sensitivity magnitude and the uncertainty
    check; ``summary()`` for the figures."""

    results: tuple[MemberResult, ...]
    channels: tuple[str, ...]
    has_runout: bool
    sectors_per_rev: int
    revolutions: int
    envelope: Envelope
    uncertainty: dict | None = None  # multiplicative uncertainty fitted from the members

    def summary(self) -> dict:
        return summarize(self.results)

    def as_dict(self) -> dict:
        return {
            "members": len(self.results),
            "channels": list(self.channels),
            "uncertainty": self.uncertainty,
            "sectors_per_rev": self.sectors_per_rev,
            "revolutions": self.revolutions,
            "summary": self.summary(),
            "results": [r.as_dict() for r in self.results],
        }


def _dist(values) -> dict:
    v = np.array([x for x in values if np.isfinite(x)], float)
    if not v.size:
        return {"n": 0}
    out = {"n": int(v.size), "mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}
    for p in PERCENTILES:
        out[f"p{p}"] = float(np.percentile(v, p))
    return out


def summarize(results) -> dict:
    """Worst case, distribution and fraction stable, with and without the DO."""
    n = len(results)
    out = {"members": n}
    for side, get, fig in (
        ("without", lambda r: r.without, lambda r: r.fig_without),
        ("with", lambda r: r.with_do, lambda r: r.fig_with),
    ):
        st = [r for r in results if get(r).stable]
        out[side] = {
            "stable": len(st),
            "fraction_stable": len(st) / n if n else float("nan"),
            "unstable_members": [r.name for r in results if not get(r).stable],
            "ms_db": _dist(get(r).ms_db for r in st),
            "gm_db": _dist(get(r).gm_db for r in st),
            "pm_deg": _dist(get(r).pm_deg for r in st),
            "pes_var": _dist(get(r).pes_var for r in st),
            "pes_3sigma_exact": _dist(fig(r).pes_3sigma_exact for r in st),
            "pes_3sigma_sim": _dist(fig(r).pes_3sigma_sim for r in st),
            "rpe_pp_sim": _dist(fig(r).rpe_pp_sim for r in st),
            "rro_pp_exact": _dist(fig(r).rro_pp_exact for r in st),
            "nrpe_3sigma_sim": _dist(fig(r).nrpe_3sigma_sim for r in st),
            "nrpe_3sigma_exact": _dist(fig(r).nrpe_3sigma_exact for r in st),
            "disturbance_var": _dist(fig(r).pes_var_exact for r in st),
        }
        worst = max(st, key=lambda r: get(r).ms_db, default=None)
        out[side]["worst_ms_member"] = worst.name if worst else None
        wp = max(st, key=lambda r: get(r).pes_var, default=None)
        out[side]["worst_pes_member"] = wp.name if wp else None
    all_stable = out["with"]["stable"] == n
    w0, w1 = out["without"], out["with"]
    out["all_stable_with_do"] = all_stable
    out["worst_ms_increase_db"] = (
        (w1["ms_db"]["max"] - w0["ms_db"]["max"]) if all_stable and n else float("inf")
    )
    out["worst_pes_change_pct"] = (
        100 * (w1["pes_var"]["max"] / w0["pes_var"]["max"] - 1)
        if all_stable and n
        else float("inf")
    )
    out["worst_disturbance_var_change_pct"] = (
        100 * (w1["disturbance_var"]["max"] / w0["disturbance_var"]["max"] - 1)
        if all_stable and n
        else float("inf")
    )
    out["per_member_pes_change_pct"] = _dist(r.pes_change_pct for r in results)
    out["per_member_ms_increase_db"] = _dist(
        r.ms_increase_db for r in results if r.with_do.stable and r.without.stable
    )
    return out


def evaluate_member(
    m: Member,
    C_d: StateSpace,
    K_d: StateSpace,
    delay: int,
    dset: DisturbanceSet,
    shaping: StateSpace | None = None,
    simulate: bool = True,
) -> MemberResult:
    """The loop that runs on one member, without and with the DO."""
    out = []
    for K in (None, K_d):
        sm = sampled_metrics(m.P_d, C_d, K, delay, shaping)
        fig = figures(
            m.P_d, running_controller(C_d, K, delay), dset, simulate_too=simulate and sm.stable
        )
        out += [sm, fig]
    return MemberResult(m.name, m.params, out[0], out[2], out[1], out[3])


def s_envelope(mem, C_d, K_d, delay, n: int = ENVELOPE_POINTS) -> Envelope:
    """The |S| envelope over the members ``mem`` on ``n`` log-spaced frequencies below Nyquist."""
    dt = C_d.dt
    f = np.geomspace(1.0, 0.5 / dt * (1 - 1e-6), n)
    w = 2 * np.pi * f
    rows0, rows1 = [], []
    for m in mem:
        for K, rows in ((None, rows0), (K_d, rows1)):
            L = loop_gain(m.P_d, running_controller(C_d, K, delay))
            rows.append(-20 * np.log10(np.abs(1 + siso(L, w))))
    a0, a1 = np.array(rows0), np.array(rows1)
    return Envelope(f, a0.max(0), a1.max(0), a0.min(0), a1.min(0), a0[0], a1[0])


def verify_population(
    mem,
    C_d: StateSpace,
    K_d: StateSpace,
    delay: int,
    spec: Spec,
    shaping: StateSpace | None = None,
    simulate: bool = True,
) -> PopulationReport:
    """Evaluate the controllers on every member (the nominal one first)."""
    dset = disturbance_set(spec)
    res = []
    with progress.bar("population", len(mem)) as advance:
        for m in mem:
            res.append(evaluate_member(m, C_d, K_d, delay, dset, shaping, simulate))
            advance()
    return PopulationReport(
        tuple(res),
        tuple(c.name for c in dset.channels),
        dset.runout is not None,
        dset.sectors_per_rev,
        dset.revolutions,
        s_envelope(mem, C_d, K_d, delay),
        uncertainty_check(mem, C_d, K_d, delay),
    )


def _unstable_poles(P_d: StateSpace) -> int:
    return int(np.sum(np.abs(P_d.poles()) >= 1.0)) if P_d.n else 0


def uncertainty_check(
    mem, C_d: StateSpace, K_d: StateSpace, delay: int, n: int = UNCERTAINTY_POINTS
) -> dict | None:
    """The multiplicative uncertainty |delta(w)| = max_i |P_i / P - 1| over the members (on a grid)
    and the robust-stability test max |delta T| < 1 on the nominal loop, with and without the DO.

    Passing it guarantees stability for every plant P (1 + Delta) with |Delta| <= |delta| at each
    grid frequency and the nominal plant's number of unstable poles: a set that contains the
    members (it is their envelope), checked on the grid only.  None for a single member.
    """
    if len(mem) < 2:
        return None
    nom = mem[0].P_d
    f = np.unique(
        np.concatenate(
            [
                np.geomspace(1.0, 0.5 / nom.dt * (1 - 1e-6), n),
                np.linspace(1.0, 0.5 / nom.dt * (1 - 1e-6), n),
            ]
        )
    )
    w = 2 * np.pi * f
    Pn = siso(nom, w)
    delta = np.max([np.abs(siso(m.P_d, w) / Pn - 1) for m in mem[1:]], axis=0)
    same = all(_unstable_poles(m.P_d) == _unstable_poles(nom) for m in mem[1:])
    out = {
        "grid_points": int(len(w)),
        "max_delta": float(delta.max()),
        "max_delta_hz": float(f[int(np.argmax(delta))]),
        "same_unstable_poles": same,
    }
    for side, K in (("without", None), ("with", K_d)):
        Cu = running_controller(C_d, K, delay)
        nominal_stable = disturbance_loop(nom, Cu).is_stable()
        L = siso(loop_gain(nom, Cu), w)
        dT = delta * np.abs(L / (1 + L))
        k = int(np.argmax(dT))
        out[side] = {
            "max_delta_T": float(dT[k]),
            "at_hz": float(f[k]),
            "robustly_stable": bool(dT[k] < 1 and same and nominal_stable),
        }
    return out
