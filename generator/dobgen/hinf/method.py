"""The paper's H-infinity (LMI) DO method behind the DO-method interface.

``synthesize(loop, spec)``: the weight bandwidth (searched when the spec asks for an Ms
limit over the loop that runs, or for a robust design over a population), eq. 16 in the
spec's domain, the two-stage LMI synthesis, the certificate, and for a continuous DO the
idealized continuous loop and the discretization that runs.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from dobgen.app import progress
from dobgen.balance import balanced
from dobgen.errors import DesignError
from dobgen.hinf.bandwidth import bandwidth_search, robust_bandwidth_search
from dobgen.hinf.certificate import Certificate, certify
from dobgen.hinf.genplant import GeneralizedPlant
from dobgen.hinf.lmi import Synthesis
from dobgen.hinf.problem import generalized_plant_of, ms_limit, synth, weights, with_bandwidth
from dobgen.loop.analysis import analyse
from dobgen.loop.method import ContinuousFigures, DoResult, register
from dobgen.loop.running import Loop
from dobgen.lti import c2d
from dobgen.spec.schema import Spec

__all__ = ["HinfDetail", "HinfMethod", "search_bandwidth"]


@dataclass(frozen=True, eq=False)
class HinfDetail:
    """What the H-infinity method did: the generalized plant, the LMI synthesis, the certificate."""

    G: GeneralizedPlant
    synthesis: Synthesis
    certificate: Certificate


def _with_ms_over_baseline(loop: Loop, spec: Spec) -> tuple[Spec, float | None]:
    """The spec with its Ms limit from the exact Ms of the loop without the DO, if it asks."""
    over = spec.synthesis.sensitivity_limit_over_baseline_db
    if over is None:
        return spec, None
    baseline = loop.metrics(None, shaped=False).ms_db
    sy = replace(spec.synthesis, sensitivity_limit_db=baseline + over)
    return replace(spec, synthesis=sy), baseline


def search_bandwidth(loop: Loop, spec: Spec) -> tuple[Spec, dict | None]:
    """The spec with the searched weight bandwidth (Ms limit or robust design), and the search."""
    spec, baseline = _with_ms_over_baseline(loop, spec)
    robust = spec.population is not None and spec.population.design == "robust"
    sy = spec.synthesis
    if not robust and (sy.sensitivity_limit_db is None or sy.sensitivity_limit_method == "lmi"):
        return spec, None
    if robust:  # largest bandwidth that holds on every population member
        w, search = robust_bandwidth_search(loop, spec)
    else:
        with progress.bar("weight bandwidth search (Ms limit)", total=9) as advance:
            w, trace = bandwidth_search(loop, spec, advance=advance)
        search = {
            "limit_db": sy.sensitivity_limit_db,
            "spec_bandwidth_hz": spec.weight.bandwidth_rad_s / 2 / np.pi,
            "chosen_bandwidth_hz": w / 2 / np.pi,
            "trials": trace,
        }
    if baseline is not None and "limit_db" in search:
        search["baseline_ms_db"] = baseline
        search["over_baseline_db"] = sy.sensitivity_limit_over_baseline_db
    return with_bandwidth(spec, w), search


def _certified(G: GeneralizedPlant, syn: Synthesis, spec: Spec) -> Certificate:
    progress.stage("certificate (bounded-real lemma, Riccati cross-check)")
    with warnings.catch_warnings():
        # the BRL bisection's points are verified numerically, not by the solver's word:
        # whether its stopping test passed is roundoff's (hdd_mslimit: 13 vs 11 such warnings)
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        cert = certify(G, syn, spec.synthesis.noise_for_riccati)
    progress.detail(
        f"certificate: solver status {cert.status}; Riccati cross-check: {cert.riccati_note}"
    )
    if not cert.closed_loop_stable:
        where = (
            f"spectral radius {cert.spectral_radius:.6f}"
            if G.dt
            else f"spectral abscissa {cert.spectral_abscissa:.3g} rad/s"
        )
        raise DesignError(f"the DO loop is unstable ({where})")
    if cert.verdict("synthesis bound") == "no":
        raise DesignError(
            f"certificate failed: synthesis bound gamma = {cert.gamma:.4f} but the norm recomputed "
            f"from the reconstructed DO is {cert.hinf_norm:.4f} (bounded-real-lemma bound "
            f"{cert.gamma_brl}; LMI status {cert.status}): the solver's answer is not trustworthy"
        )
    return cert


def _continuous(loop: Loop, syn: Synthesis) -> ContinuousFigures:
    P, C, fs = loop.plant.P, loop.outer.C, loop.fs
    without = analyse(P, C, None, fs)
    with_do = analyse(P, C, syn.K, fs)
    if not with_do.figures.stable:
        raise DesignError("the combined loop P with C and the DO is unstable")
    opt = None
    if syn.regularized and syn.K_opt is not None:
        try:
            opt = analyse(P, C, syn.K_opt, fs)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            opt = None
    return ContinuousFigures(without, with_do, opt)


@register
class HinfMethod:
    """``synthesis.method = "hinf"``: eq. 16 solved by the two-stage LMI synthesis."""

    name = "hinf"

    def synthesize(self, loop: Loop, spec: Spec) -> DoResult:
        spec, search = search_bandwidth(loop, spec)
        W, W_d = weights(spec)
        G = generalized_plant_of(loop, spec.synthesis.domain, W, W_d, ms_limit(spec))
        progress.stage(f"LMI synthesis ({G.dt and 'discrete' or 'continuous'}, two stages)")
        syn = synth(G, spec)
        for st in syn.stages:  # solver detail (--verbose)
            progress.detail(
                "LMI "
                + ", ".join(
                    f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in st.items()
                )
            )
        cert = _certified(G, syn, spec)
        cont = None
        if not G.dt:
            cont = _continuous(loop, syn)
            K_d = c2d(
                balanced(syn.K), loop.fs, spec.implementation.discretization, prewarp_rad_s=None
            )
        else:
            K_d = syn.K
        return DoResult(
            method=self.name,
            K=syn.K,
            K_d=K_d,
            W=W,
            W_d=W_d,
            checks=cert.verdicts,
            certificate=cert,
            figures={
                "gamma": syn.gamma,
                "gamma_opt": syn.gamma_opt,
                "stable": cert.closed_loop_stable,
            },
            detail=HinfDetail(G, syn, cert),
            gamma_bound=syn.gamma,
            continuous=cont,
            search=search,
            spec=spec,
        )
