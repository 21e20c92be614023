"""The design pipeline: spec -> plant and outer loop -> weight -> generalized plant ->
synthesis -> certificate -> analysis.  ``design(spec)`` returns one immutable result.

The DO is synthesized in the spec's domain (``synthesis.domain``): ``continuous``
(the paper's method, eq. 16 on the continuous loop) or ``discrete`` (eq. 16 on the
ZOH plant at the sample rate, the discrete outer loop, the Tustin weight and the
optional computation delay).  Whatever the domain, the loop that runs (plant ZOH,
discrete controllers, delay) is evaluated: ``Design.sampled``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dobgen.app import progress
from dobgen.loop.analysis import LoopMetrics, analyse
from dobgen.hinf.certificate import Certificate, certify
from dobgen.errors import DesignError
from dobgen.hinf.genplant import GeneralizedPlant, close_loop, generalized_plant
from dobgen.lti import StateSpace, c2d, hinf_norm, siso, tf2ss
from dobgen.loop.outer import OuterLoop, check_crossover, design_outer_loop, discrete_outer_loop
from dobgen.plant.build import PlantModels, build_plant
from dobgen.loop.sampled import SampledMetrics, sampled_metrics, sensitivity_ratio_db, time_domain_check
from dobgen.balance import balanced
from dobgen.spec.parse import Spec
from dobgen.hinf.lmi import Synthesis, synthesize
from dobgen.hinf.weights import build_weight, discrete_weight

FORMAT_VERSION = 2


@dataclass(frozen=True, eq=False)
class Sampled:
    """The loop that runs."""
    P_d: StateSpace
    C_d: StateSpace
    K_d: StateSpace
    delay: int
    shaping: StateSpace | None
    without: SampledMetrics
    with_do: SampledMetrics
    s_ratio_db: dict
    time_domain: dict
    narrowband: tuple[dict, ...]
    checks: dict = field(default_factory=dict)      # two-way checks of Ms and PES, outer-loop targets
    warnings: tuple[str, ...] = ()

    @property
    def pes_improvement_pct(self) -> float:
        return 100.0 * (1.0 - self.with_do.pes_var / self.without.pes_var)

    @property
    def pes_established(self) -> bool:
        return self.checks.get("pes", {}).get("verdict", "yes") == "yes"

    def as_dict(self) -> dict:
        fd = self.with_do.pes_var / self.without.pes_var
        wo, wi = self.without.as_dict(), self.with_do.as_dict()
        if not self.pes_established:   # a figure the two ways disagree on is not printed as known
            for d in (wo, wi):
                d["pes_var"] = d["pes_rms"] = float("nan")
        return {
            "delay_samples": self.delay,
            "without": wo, "with": wi,
            "pes_improvement_pct": self.pes_improvement_pct if self.pes_established else float("nan"),
            "ms_increase_db": self.with_do.ms_db - self.without.ms_db,
            "s_ratio_db": self.s_ratio_db,
            "time_domain": self.time_domain,
            "time_vs_frequency_ratio_error_pct": 100 * (self.time_domain["ratio"] / fd - 1),
            "narrowband": list(self.narrowband),
            "checks": self.checks,
            "warnings": list(self.warnings),
        }


@dataclass(frozen=True, eq=False, repr=False)
class Design:
    spec: Spec
    plant: PlantModels
    outer: OuterLoop
    W: StateSpace
    G: GeneralizedPlant
    synthesis: Synthesis
    certificate: Certificate
    without: LoopMetrics | None      # continuous analysis (continuous designs)
    with_do: LoopMetrics | None
    with_do_opt: LoopMetrics | None  # the stage-1 (near-optimal) DO, for the report
    sampled: Sampled
    ms_search: dict | None = None   # the weight-bandwidth search behind an Ms limit
    convex: object | None = None    # synthesis.method = "convex": dobgen.convex.convex.ConvexResult
    population: object | None = None  # spec with [population]: dobgen.verify.population.PopulationReport
    frd_check: dict | None = None     # plant.frd: the loop on the measured points (dobgen.plant.frd.evaluate_on_data)

    @property
    def domain(self) -> str:
        return self.spec.synthesis.domain

    def do_ss(self, sampled: bool = False):
        """The DO as a :class:`control.StateSpace` (plant output y -> u_DO; the plant input is u_C - u_DO).

        Parameters
        ----------
        sampled : bool
            False: the DO in the design's domain (continuous for the paper's method);
            True: the discrete DO that runs (the one ``codegen`` implements).
        """
        from dobgen.api import to_control
        return to_control(self.sampled.K_d if sampled else self.synthesis.K)

    def controller_ss(self, sampled: bool = False):
        """The outer-loop controller C as a :class:`control.StateSpace` (y -> u_C).

        Parameters
        ----------
        sampled : bool
            False: in the design's domain; True: the discrete controller that runs.
        """
        from dobgen.api import to_control
        return to_control(self.sampled.C_d if sampled or self.domain == "discrete" else self.outer.C)

    def plant_ss(self, nominal: bool = False):
        """The plant P (or the nominal model Pn) as a continuous :class:`control.StateSpace`."""
        from dobgen.api import to_control
        return to_control(self.plant.Pn if nominal else self.plant.P)

    def __repr__(self) -> str:
        cont = self.continuous_pes_improvement_pct
        idealized = "" if cont is None else f", idealized continuous loop {-cont:+.1f} %"
        return (f"<Design {self.spec.name}: {self.domain}, gamma {self.synthesis.gamma:.4f}, DO order "
                f"{self.synthesis.K.n}, PES variance {-self.pes_improvement_pct:+.1f} % in the loop that runs"
                f"{idealized}>")

    @property
    def pes_improvement_pct(self) -> float:
        """The headline PES change: always the loop that runs (plant ZOH, discrete controllers, delay)."""
        return self.sampled.pes_improvement_pct

    @property
    def continuous_pes_improvement_pct(self) -> float | None:
        """The idealized continuous loop (continuous designs only; the paper's Table 2 figure)."""
        if self.with_do is None:
            return None
        return 100.0 * (1.0 - self.with_do.pes_var / self.without.pes_var)

    def metrics(self) -> dict:
        s = self.sampled
        # the headline figures are those of the loop that runs, whatever the design domain
        keys = ("fc_hz", "gm_db", "pm_deg", "fs_hz", "ms_db", "mt_db", "pes_var")
        sd = s.as_dict()
        wo = {k: sd["without"][k] for k in keys}
        wi = {k: sd["with"][k] for k in keys}
        cont = None
        if self.with_do is not None:
            cont = {"without": self.without.as_dict(), "with": self.with_do.as_dict(),
                    "pes_improvement_pct": self.continuous_pes_improvement_pct}
        return {
            "domain": self.domain,
            "gamma": self.synthesis.gamma,
            "gamma_opt": self.synthesis.gamma_opt,
            "stable": bool(self.certificate.closed_loop_stable and s.with_do.stable
                           and (self.with_do is None or self.with_do.figures.stable)),
            "without": wo,
            "with": wi,
            "pes_improvement_pct": sd["pes_improvement_pct"],
            "continuous": cont,
            "sampled": sd,
            "ms_search": self.ms_search,
            "measured_data": self.frd_check,
        }


def disturbance_shaping(spec: Spec) -> StateSpace | None:
    """Discrete filter that shapes unit white noise into the spec's plant-input disturbance."""
    d = spec.disturbance
    if d.kind == "white":
        return None
    num, den = np.array([1.0]), np.array([1.0])
    for _ in range(d.order):
        den = np.polymul(den, [1.0 / d.corner_rad_s, 1.0])
    return c2d(tf2ss(num, den), spec.sample_rate_hz, "zoh")


def narrowband_checks(spec: Spec, P_d, C_d, K_d, delay, gamma: float | None = None) -> tuple[dict, ...]:
    """Attenuation of a sinusoidal input disturbance at each W_peak frequency (sampled loop), and
    (given gamma) whether it meets the bound gamma / |W| at the spec's frequency."""
    from dobgen.loop.sampled import simulate_loop
    out = []
    fs = spec.sample_rate_hz
    for p in spec.weight.peaks:
        f = p.w_rad_s / (2 * np.pi)
        r = sensitivity_ratio_db(P_d, C_d, K_d, delay, (f,))[f"{f:g}"]
        N = 2 ** 15
        k = np.arange(N)
        w = np.sin(2 * np.pi * f * k / fs)
        tail = slice(N // 2, N)
        y0 = simulate_loop(P_d, C_d, None, delay, w)["y"][tail]
        y1 = simulate_loop(P_d, C_d, K_d, delay, w)["y"][tail]
        amp = float(20 * np.log10(np.std(y1) / np.std(y0)))
        row = {"freq_hz": f, "weight_depth_db": p.depth_db, "s_ratio_db": r, "time_domain_db": amp}
        if gamma is not None:
            # what the H-inf bound promises at the spec's frequency: |S_with / S_without| <= gamma / |W|
            Wf = abs(siso(discrete_weight(spec.weight, fs), np.array([p.w_rad_s]))[0])
            row["target_db"] = float(20 * np.log10(gamma / Wf))
            row["met"] = bool(r <= row["target_db"] + 0.05)
        out.append(row)
    return tuple(out)


def _synth(G, spec: Spec) -> Synthesis:
    sy = spec.synthesis
    return synthesize(G, sy.solver, sy.regularize, sy.gamma_relax, sy.xy_margin,
                      sy.pole_radius if G.dt else None)


def _ms_limit(spec: Spec):
    """The Ms bound as an LMI channel (sensitivity_limit_method = "lmi"), else None."""
    v = spec.synthesis.sensitivity_limit_db
    if v is None or spec.synthesis.sensitivity_limit_method != "lmi":
        return None
    return 10 ** (v / 20)


def _with_bandwidth(spec: Spec, w: float) -> Spec:
    from dataclasses import replace
    return replace(spec, weight=replace(spec.weight, bandwidth_rad_s=w))


def bandwidth_search(spec: Spec, pieces, steps: int = 7, advance=lambda n=1: None) -> tuple[float, list[dict]]:
    """Largest W_base bandwidth whose DO keeps the sampled loop's Ms within the limit.

    The weight's bandwidth is the lever that trades PES against Ms; Ms is evaluated
    exactly on the loop that runs.  Bisection on log(wB) over [wB / 8, 4 wB].
    """
    pm, ol, W, P_d, C_d, W_d, delay = pieces
    limit = spec.synthesis.sensitivity_limit_db
    fs = spec.sample_rate_hz
    trace = []

    def trial(w):
        advance()  # progress: one of steps + 2 syntheses
        sp = _with_bandwidth(spec, w)
        Wc = build_weight(sp.weight)
        if spec.synthesis.domain == "continuous":
            G = generalized_plant(pm.P, ol.C, Wc)
        else:
            G = generalized_plant(P_d, C_d, discrete_weight(sp.weight, fs), bool(delay))
        try:
            syn = _synth(G, sp)
        except DesignError as e:
            trace.append({"bandwidth_hz": w / 2 / np.pi, "error": str(e)})
            return None
        T = close_loop(G, syn.K)
        if not T.is_stable() or hinf_norm(T)[0] > syn.gamma * (1 + 1e-6):
            trace.append({"bandwidth_hz": w / 2 / np.pi, "error": "reconstructed DO fails its bound"})
            return None
        K_d = syn.K if G.dt else c2d(balanced(syn.K), fs, spec.implementation.discretization)
        m = sampled_metrics(P_d, C_d, K_d, delay)
        trace.append({"bandwidth_hz": w / 2 / np.pi, "ms_db": m.ms_db, "pes_var": m.pes_var, "stable": m.stable})
        return m if m.stable else None

    w0 = spec.weight.bandwidth_rad_s
    # never above 0.8 x Nyquist: the discrete weight cannot represent a bandwidth near fs / 2
    lo, hi = np.log(w0 / 8), min(np.log(4 * w0), np.log(0.8 * np.pi * fs))
    m = trial(np.exp(lo))
    if m is None or m.ms_db > limit:
        got = f"{m.ms_db:.2f} dB" if m is not None else "no stable DO"
        raise DesignError(f"synthesis.sensitivity_limit_db = {limit:g} dB is not reachable: even with the "
                          f"weight bandwidth at {np.exp(lo) / 2 / np.pi:.1f} Hz the DO gives Ms {got}")
    m = trial(np.exp(hi))
    if m is not None and m.ms_db <= limit:
        return float(np.exp(hi)), trace
    for _ in range(steps):
        mid = (lo + hi) / 2
        m = trial(np.exp(mid))
        if m is not None and m.ms_db <= limit:
            lo = mid
        else:
            hi = mid
    return float(np.exp(lo)), trace


def design_pieces(spec: Spec):
    """Plant, outer loop (continuous and discrete), weights and delay: shared by design and baselines."""
    progress.stage("plant and outer loop")
    pm = build_plant(spec)
    ol = design_outer_loop(pm.P, pm.Pn, spec.outer_loop)
    check_crossover(ol, spec.sample_rate_hz)
    W = build_weight(spec.weight)
    fs = spec.sample_rate_hz
    delay = spec.implementation.delay_samples
    P_d = c2d(pm.P, fs, "zoh")
    C_d = discrete_outer_loop(ol, pm.Pn, fs, spec.implementation.outer_loop, delay)
    W_d = discrete_weight(spec.weight, fs)   # each section prewarped at its own frequency
    return pm, ol, W, P_d, C_d, W_d, delay


def design(spec: Spec, population_check: bool = True) -> Design:
    """The design; with a ``[population]`` (and ``population_check``) also verified on every member."""
    from dobgen.app.threads import limited_threads
    with limited_threads():  # BLAS/OpenMP pinned for the solves (DOBGEN_THREADS; 1 by default)
        d = _design(spec)
    from dataclasses import replace
    if spec.plant_frd is not None:
        from dobgen.plant.frd import evaluate_on_data
        d = replace(d, frd_check=evaluate_on_data(d))
    if spec.population is None or not population_check:
        return d

    from dobgen.verify.population import verify_design
    return replace(d, population=verify_design(d, spec))


def _design(spec: Spec) -> Design:
    if spec.synthesis.method == "convex":
        from dobgen.convex.convex import convex_design
        return convex_design(spec)
    pieces = design_pieces(spec)
    search = None
    baseline = None
    if spec.synthesis.sensitivity_limit_over_baseline_db is not None:   # Ms limit from the exact baseline
        from dataclasses import replace as _replace
        _, _, _, P_d0, C_d0, _, delay0 = pieces
        baseline = sampled_metrics(P_d0, C_d0, None, delay0).ms_db
        limit = baseline + spec.synthesis.sensitivity_limit_over_baseline_db
        spec = _replace(spec, synthesis=_replace(spec.synthesis, sensitivity_limit_db=limit))
    robust = spec.population is not None and spec.population.design == "robust"
    if robust or (spec.synthesis.sensitivity_limit_db is not None and spec.synthesis.sensitivity_limit_method != "lmi"):
        if robust:  # issue 13: largest bandwidth that holds on every population member
            from dobgen.hinf.bandwidth import robust_bandwidth_search
            w, search = robust_bandwidth_search(spec, pieces)
        else:
            with progress.bar("weight bandwidth search (Ms limit)", total=9) as advance:
                w, trace = bandwidth_search(spec, pieces, advance=advance)
            search = {"limit_db": spec.synthesis.sensitivity_limit_db,
                      "spec_bandwidth_hz": spec.weight.bandwidth_rad_s / 2 / np.pi,
                      "chosen_bandwidth_hz": w / 2 / np.pi, "trials": trace}
        spec = _with_bandwidth(spec, w)
        pm, ol, _, P_d, C_d, _, delay = pieces
        W = build_weight(spec.weight)
        W_d = discrete_weight(spec.weight, spec.sample_rate_hz)
        if search is not None and baseline is not None and "limit_db" in search:
            search["baseline_ms_db"] = baseline
            search["over_baseline_db"] = spec.synthesis.sensitivity_limit_over_baseline_db
    else:
        pm, ol, W, P_d, C_d, W_d, delay = pieces
    fs = spec.sample_rate_hz
    if spec.synthesis.domain == "continuous":
        G = generalized_plant(pm.P, ol.C, W, ms_limit=_ms_limit(spec))
    else:
        G = generalized_plant(P_d, C_d, W_d, bool(delay), ms_limit=_ms_limit(spec))
    progress.stage(f"LMI synthesis ({G.dt and 'discrete' or 'continuous'}, two stages)")
    syn = _synth(G, spec)
    for st in syn.stages:  # solver detail (--verbose)
        progress.detail("LMI " + ", ".join(f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}"
                                           for k, v in st.items()))
    progress.stage("certificate (bounded-real lemma, Riccati cross-check)")
    cert = certify(G, syn, spec.synthesis.noise_for_riccati)
    progress.detail(f"certificate: solver status {cert.status}; Riccati cross-check: {cert.riccati_note}")
    if not cert.closed_loop_stable:
        where = (f"spectral radius {cert.spectral_radius:.6f}" if G.dt else
                 f"spectral abscissa {cert.spectral_abscissa:.3g} rad/s")
        raise DesignError(f"the DO loop is unstable ({where})")
    if cert.verdict("synthesis bound") == "no":
        raise DesignError(f"certificate failed: synthesis bound gamma = {cert.gamma:.4f} but the norm recomputed "
                          f"from the reconstructed DO is {cert.hinf_norm:.4f} (bounded-real-lemma bound "
                          f"{cert.gamma_brl}; LMI status {cert.status}): the solver's answer is not trustworthy")
    without = with_do = opt = None
    if not G.dt:
        without = analyse(pm.P, ol.C, None, fs)
        with_do = analyse(pm.P, ol.C, syn.K, fs)
        if not with_do.figures.stable:
            raise DesignError("the combined loop P with C and the DO is unstable")
        if syn.regularized and syn.K_opt is not None:
            try:
                opt = analyse(pm.P, ol.C, syn.K_opt, fs)
            except (ValueError, ArithmeticError, np.linalg.LinAlgError):
                opt = None
        K_d = c2d(balanced(syn.K), fs, spec.implementation.discretization,
                  prewarp_rad_s=None)
    else:
        K_d = syn.K
    progress.stage("analysis of the loop that runs")
    shaping = disturbance_shaping(spec)
    s0 = sampled_metrics(P_d, C_d, None, delay, shaping)
    s1 = sampled_metrics(P_d, C_d, K_d, delay, shaping)
    if not s0.stable:
        raise DesignError(f"the sampled outer loop alone is unstable (spectral radius {s0.spectral_radius:.6f}); "
                          f"implementation.outer_loop = {spec.implementation.outer_loop!r} does not survive "
                          f"{fs:g} Hz with delay {delay}")
    if not s1.stable:
        raise DesignError(f"the sampled loop with the DO is unstable (spectral radius {s1.spectral_radius:.6f}): "
                          "the continuous DO does not survive implementation; use synthesis.domain = \"discrete\"")
    td = time_domain_check(P_d, C_d, K_d, delay, shaping)
    from dobgen.loop.sampled import loop_warnings, outer_targets_check, pes_two_ways
    checks = {"ms_without": s0.ms_check, "ms_with": s1.ms_check, "pes": pes_two_ways(s0, s1, td)}
    ot = outer_targets_check(spec.outer_loop, s0)
    if ot is not None:
        checks["outer_targets"] = ot
    from dobgen.loop.sampled import running_outer_form
    checks["outer_loop_form"] = running_outer_form(spec.implementation.outer_loop, ol, pm.Pn, fs, delay, C_d)
    sampled = Sampled(P_d, C_d, K_d, delay, shaping, s0, s1, sensitivity_ratio_db(P_d, C_d, K_d, delay), td,
                      narrowband_checks(spec, P_d, C_d, K_d, delay, gamma=syn.gamma), checks,
                      loop_warnings(s0, s1, checks))
    return Design(spec, pm, ol, W, G, syn, cert, without, with_do, opt, sampled, search)


def compare_baselines(spec: Spec, d: Design) -> list[dict]:
    """Every DO variant in the same sampled loop (same plant, outer loop, delay, disturbance)."""
    from dobgen.loop.baselines import conventional_do
    # the design's own pieces (its plant, outer loop, weight and loop that runs): nothing recomputed
    pm, ol, W = d.plant, d.outer, d.W
    P_d, C_d, delay = d.sampled.P_d, d.sampled.C_d, d.sampled.delay
    fs = spec.sample_rate_hz
    W_d = discrete_weight(d.spec.weight, fs)
    spec = d.spec
    sh = d.sampled.shaping
    rows = []

    def add(label, whole=None, K=None, note=""):
        m = sampled_metrics(P_d, whole if whole is not None else C_d, K, delay, sh)
        rows.append({"label": label, "note": note, **m.as_dict()})

    add("no DO")
    wq = spec.baselines.conventional_q_rad_s or 1.5 * 2 * np.pi * d.sampled.without.fc_hz
    add("conventional DO (Fig. 1)", whole=conventional_do(C_d, pm.Pn, wq, fs),
        note=f"binomial Q, bandwidth {wq / 2 / np.pi:.0f} Hz, Tustin")
    if d.domain == "continuous":
        Kc, gc = d.synthesis.K, d.synthesis.gamma
    else:
        sc = _synth(generalized_plant(pm.P, ol.C, W, ms_limit=_ms_limit(spec)), spec)
        Kc, gc = sc.K, sc.gamma
    add("continuous optimal DO, Tustin", K=c2d(balanced(Kc), fs, "tustin"), note=f"gamma {gc:.4f} (continuous)")
    add("continuous optimal DO, ZOH", K=c2d(balanced(Kc), fs, "zoh"), note=f"gamma {gc:.4f} (continuous)")
    if d.domain == "discrete" and d.convex is None:
        Kd, gd = d.synthesis.K, d.synthesis.gamma
    else:
        sd = _synth(generalized_plant(P_d, C_d, W_d, bool(delay), ms_limit=_ms_limit(spec)), spec)
        Kd, gd = sd.K, sd.gamma
    add("discrete optimal DO", K=Kd, note=f"gamma {gd:.4f} (discrete, delay {delay})")
    from dobgen.convex.convex import convex_baseline
    for label, K, note in convex_baseline(d):    # the other synthesis method, same loop
        add(label, K=K, note=note)
    base = rows[0]["pes_var"]
    for r in rows:
        r["pes_change_pct"] = 100 * (r["pes_var"] / base - 1) if r["stable"] else float("inf")
    return rows
