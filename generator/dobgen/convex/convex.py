"""Convex DO synthesis in the loop that runs: the best LTI add-on DO for hard constraints.

Every closed-loop map of the loop that runs is affine in the Youla parameter Q of
:mod:`dobgen.convex.youla` (``T_ij(Q) = T_ij + T_iv Q T_{y_m j}``), and Q is searched in a finite
orthonormal basis, ``Q = sum_k theta_k B_k``.  So

* variances (the objective, the output-noise and PES caps) are exact discrete H2 norms of
  affine maps: ``||h_0 + H theta||^2`` with ``h_0`` and the columns of ``H`` the impulse
  responses of the map without the DO and of the map through each basis function (summed
  until the state has decayed by 1e-12; a QR factor keeps the quadratic small and exact);
* magnitude bounds are second-order cones on a dense frequency grid: ``|S| <= Ms``,
  ``|T| <= Mt``, ``|K S| <= ...``, ``|S / S_0| <= r`` at given frequencies, the robust-Ms
  condition ``|S| + Ms |delta| |T| <= Ms`` for a multiplicative uncertainty ``|delta|``,
  and, per listed plant variant ``P_i = P (1 + Delta_i)``, the condition
  ``|S| <= M_i Re(conj(u_i) (1 + T Delta_i))`` with ``u_i`` the unit phase of
  ``1 + T Delta_i`` at the previous iterate: an inner (safe) approximation of
  ``|S_i| = |S| / |1 + T Delta_i| <= M_i``, exact at the reference and refined twice.

The problem is solved with cvxpy (Clarabel by default), scaled so that every coefficient
acts O(1) on the sensitivity; between grid points the bounds are re-checked on a 10x
denser grid and violated frequencies are added (a cutting-plane refinement).  The DO is
``K = Q (1 + G Q)^-1`` (exact), balanced-truncated to the lowest order that keeps the
certified figures, and every figure is re-evaluated on the realized DO in the loop that
runs (:func:`dobgen.loop.sampled.sampled_metrics`, an independent path from the affine maps).

Output noise: white noise ``n`` at the plant output (sensor noise, or any output
disturbance); its "output-noise variance" is the variance of the position error signal it
causes, ``y_m = S n`` (the PES the servo measures).  ``convex.sensor_noise`` adds it, with
its standard deviation, to the objective: the PES of the spec's whole disturbance model.

Objective (``convex.objective``, one :class:`PesObjective` / :class:`DisturbanceSetObjective`
carries what it changes: the solve, the order-reduction test, the report): ``"pes"`` is the
weighted sum above; ``"disturbance_set"`` is the exact stationary PES variance of the spec's
``[disturbance_set]`` (:mod:`dobgen.loop.disturbances`: force and sensor noise, flutter, each
``sum ||T_entry F_i||_2^2``, plus the steady-state repeatable-runout error power, ``|S|^2`` at
its harmonics by Parseval), i.e. ``(PES 3-sigma / 3)^2``.  With a disturbance set, its PES
3-sigma is also a hard cap (``convex.pes_3sigma_max`` absolute, or ``pes_3sigma_cap_pct``
against the loop without the DO), re-checked exactly on the realized DO.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from dobgen.errors import DesignError
from dobgen.lti import StateSpace, freqresp, output_variance, series, siso
from dobgen.convex.youla import N, U, V, W, Y, YM, Basis, RunningLoop, do_from_q, fir_basis, inner_basis, kautz_basis, \
    laguerre_basis, running_loop

NOISE_OUT = YM           # output-noise variance: the measured position error S n
REFINE_ROUNDS = 4        # grid refinements after the first solve
VARIANT_ROUNDS = 2       # re-linearizations of the per-variant Ms conditions ...
VARIANT_ACTIVE_DB = 0.1  # ... when one is within this of its bound at the solution
VARIANT_STRIDE = 3       # per-member conditions on every 3rd solve-grid point (+ every violated point)
CHECK_TOL_DB = 0.01      # a-posteriori check: violation allowed between grid points
REDUCE_MS_DB = 0.05      # order reduction may cost this much Ms ...
REDUCE_PES = 0.01        # ... and this fraction of PES


def db(x):
    return 20 * np.log10(np.abs(x))


# ---------------------------------------------------------------------------
# frequency grid and affine maps


def frequency_grid(P_d: StateSpace, n: int, f_lo: float = 0.5) -> np.ndarray:
    """Angular frequencies (rad/s) up to Nyquist: log and linear halves, plus points packed
    around the plant's lightly damped poles (where |S| and the variants change fastest)."""
    fs = 1.0 / P_d.dt
    nyq = fs / 2 * (1 - 1e-6)
    f = np.concatenate([np.geomspace(f_lo, nyq, int(0.6 * n)), np.linspace(f_lo, nyq, int(0.4 * n))])
    extra = []
    for p in P_d.poles():
        if p.imag <= 0 or abs(p) < 0.2:
            continue
        s = np.log(p) * fs
        wn = abs(s)
        zeta = -s.real / wn
        if zeta < 0.2:
            f0 = wn / (2 * np.pi)
            extra.append(f0 * (1 + max(zeta, 1e-3) * np.linspace(-8, 8, 33)))
    if extra:
        f = np.concatenate([f] + extra)
    f = np.unique(f[(f > 0) & (f < fs / 2)])
    return 2 * np.pi * f


@dataclass(frozen=True, eq=False)
class FreqMap:
    """value(theta) = a + M theta on the grid (complex)."""
    a: np.ndarray
    M: np.ndarray

    def value(self, theta):
        return self.a + self.M @ theta


def freq_map(loop: RunningLoop, basis: Basis, i: int, j: int, w: np.ndarray, Bw=None) -> FreqMap:
    Bw = basis.freq(w) if Bw is None else Bw
    a = siso(loop.map(i, j), w)
    h = siso(loop.map(i, V), w) * siso(loop.map(YM, j), w)
    return FreqMap(a, h[:, None] * Bw)


def _impulse(g: StateSpace, rel: float = 1e-12, max_steps: int = 400_000) -> np.ndarray:
    """Impulse response (steps x outputs) of a stable single-input discrete system, until the
    state has decayed by ``rel`` from its peak."""
    x = g.B[:, 0].copy()
    rows = [g.D[:, 0].copy()]
    peak = float(np.max(np.abs(x))) or 1.0
    for k in range(max_steps):
        rows.append(g.C @ x)
        x = g.A @ x
        m = float(np.max(np.abs(x)))
        peak = max(peak, m)
        if k > 20 and m < rel * peak:
            return np.array(rows)
    raise DesignError("an impulse response of the convex problem does not decay (loop near instability)")


@dataclass(frozen=True, eq=False)
class H2Map:
    """||h_0 + H theta||^2 = ||R theta + r||^2 + rest (exact discrete H2 of an affine map)."""
    R: np.ndarray
    r: np.ndarray
    rest: float
    base: float          # the value at theta = 0 (no DO)

    def value(self, theta):
        e = self.R @ theta + self.r
        return float(e @ e + self.rest)


def _impulse_matrix(loop: RunningLoop, basis: Basis, i: int, j: int, shaping: StateSpace | None = None):
    """Impulse responses (steps x (m + 1)) of map (i, j) through each basis function, and without the DO."""
    t0 = loop.map(i, j)
    h = series(loop.map(YM, j), loop.map(i, V), basis.functions())
    if shaping is not None:
        t0, h = series(shaping, t0), series(shaping, h)
    # one system, one input, outputs [basis responses..., the map without DO]
    A = np.block([[h.A, np.zeros((h.n, t0.n))], [np.zeros((t0.n, h.n)), t0.A]])
    B = np.vstack([h.B, t0.B])
    C = np.block([[h.C, np.zeros((h.C.shape[0], t0.n))], [np.zeros((1, h.n)), t0.C]])
    D = np.vstack([h.D, t0.D])
    return _impulse(StateSpace(A, B, C, D, h.dt))


def h2_map(loop: RunningLoop, basis: Basis, i: int, j: int, shaping: StateSpace | None = None) -> H2Map:
    Himp = _impulse_matrix(loop, basis, i, j, shaping)
    Rf = np.linalg.qr(Himp, mode="r")
    m = basis.size
    R = Rf[:m, :m]
    r = Rf[:m, m]
    rest = float(Rf[m, m] ** 2) if Rf.shape[0] > m else 0.0
    return H2Map(R, r, rest, float(Himp[:, m] @ Himp[:, m]))


_SIGNAL = {"y": Y, "y_m": YM, "u": U, "w": W, "n": N}    # names of dobgen.loop.disturbances' Entry.youla


@dataclass(frozen=True, eq=False)
class DisturbanceSetMap:
    """PES variance of a disturbance set, exact and quadratic in theta: the H2 maps of its
    stochastic channels (T_entry F_i) plus the runout's steady-state error power (a FreqMap of
    sqrt(c_k) S(w_k) at its harmonics, c_k the Parseval weights of one revolution)."""
    ds: object                      # dobgen.loop.disturbances.DisturbanceSet
    channels: tuple[H2Map, ...]
    runout: FreqMap | None
    base: float                     # the variance without the DO
    rro_e0: np.ndarray | None = None    # steady-state runout error per sector: e0 + E theta (real, linear)
    rro_E: np.ndarray | None = None
    nrpe: H2Map | None = None           # expected NRPE variance over the revolutions (rotating media)

    def value(self, theta) -> float:
        v = sum(m.value(theta) for m in self.channels)
        return float(v + (np.sum(np.abs(self.runout.value(theta)) ** 2) if self.runout is not None else 0.0))

    def expr(self, cp, x, scale):
        J = sum(cp.sum_squares((m.R * scale[None, :]) @ x + m.r) + m.rest for m in self.channels)
        return J + cp.sum_squares(_socs(cp, self.runout, x, scale)) if self.runout is not None else J


def nrpe_map(loop: RunningLoop, basis: Basis, ds) -> H2Map:
    """Expected NRPE variance of ``ds.revolutions`` revolutions of ``ds.sectors_per_rev`` sectors
    as a quadratic in theta (the quadratic form of :func:`dobgen.loop.disturbances.nrpe_variance`):
    per channel, with H the impulse responses and C_k = H[:-kN]' H[kN:],
    G = C_0 - (C_0 + sum_{0<k<R} (1 - k/R) (C_k + C_k')) / R; G = L L' gives ||L' [theta; 1]||^2."""
    R, Ns = ds.revolutions, ds.sectors_per_rev
    m = basis.size
    G = np.zeros((m + 1, m + 1))
    for c in ds.channels:
        H = _impulse_matrix(loop, basis, _SIGNAL[c.entry.youla[0]], _SIGNAL[c.entry.youla[1]], c.shaping)
        C0 = H.T @ H
        acc = np.zeros_like(C0)
        for k in range(1, R):
            if k * Ns >= len(H):
                break
            Ck = H[: len(H) - k * Ns].T @ H[k * Ns:]
            acc += (1 - k / R) * (Ck + Ck.T)
        G += C0 - (C0 + acc) / R
    lam, V = np.linalg.eigh((G + G.T) / 2)
    Lt = (V * np.sqrt(np.maximum(lam, 0.0))[None, :]).T
    return H2Map(Lt[:, :m], Lt[:, m], 0.0, float(G[m, m]))


def disturbance_set_map(loop: RunningLoop, basis: Basis, ds, nrpe: bool = False) -> DisturbanceSetMap:
    """The :class:`DisturbanceSetMap` of ``ds`` (a :class:`dobgen.loop.disturbances.DisturbanceSet`);
    ``nrpe``: with its NRPE quadratic (needs ``ds.sectors_per_rev``)."""
    nm = nrpe_map(loop, basis, ds) if nrpe else None
    maps = tuple(h2_map(loop, basis, _SIGNAL[c.entry.youla[0]], _SIGNAL[c.entry.youla[1]], c.shaping)
                 for c in ds.channels)
    base = float(sum(m.base for m in maps))
    ro = None
    if ds.runout is not None:
        n = len(ds.runout)
        X = np.fft.rfft(ds.runout)
        k = np.arange(len(X))
        c = np.where((k == 0) | (2 * k == n), 1.0, 2.0) * np.abs(X) ** 2 / n ** 2   # mean(e^2) = sum c_k |S_k|^2
        keep = c > 1e-24 * np.max(c)
        if np.any(keep):
            fm = freq_map(loop, basis, YM, N, 2 * np.pi * k[keep] / (n * loop.sys.dt))
            sq = np.sqrt(c[keep])
            ro = FreqMap(fm.a * sq, fm.M * sq[:, None])
            base += float(np.sum(np.abs(ro.a) ** 2))
            Xa = np.zeros(len(X), complex)
            XM = np.zeros((len(X), basis.size), complex)
            Xa[keep], XM[keep] = X[keep] * fm.a, X[keep, None] * fm.M
            return DisturbanceSetMap(ds, maps, ro, base, np.fft.irfft(Xa, n), np.fft.irfft(XM, n, axis=0), nm)
    return DisturbanceSetMap(ds, maps, ro, base, nrpe=nm)


# ---------------------------------------------------------------------------
# the problem


@dataclass(frozen=True)
class Bounds:
    """Every hard bound in absolute, linear units (None: not imposed)."""
    ms: float
    mt: float | None = None
    noise: float | None = None        # output-noise variance
    pes: float | None = None          # PES variance (the spec's plant-input disturbance)
    effort: float | None = None       # peak |u / n|
    effort_var: float | None = None   # variance of u under the plant-input disturbance
    dset_var: float | None = None     # PES variance under the disturbance set ((3-sigma cap / 3)^2)
    rro_pp: float | None = None       # peak-to-peak steady-state error of the repeatable runout
    nrpe_var: float | None = None     # expected NRPE variance ((3-sigma cap / 3)^2)
    rejection: tuple[tuple[float, float], ...] = ()     # (w rad/s, max |S / S_0|)
    delta: float = 0.0                # multiplicative uncertainty |delta| (low frequency) ...
    delta_hf: float | None = None     # ... to this at high frequency, weight (d0 + d_hf s/wc) / (1 + s/wc)
    delta_wc: float = 0.0
    variant_ms: tuple[float, ...] = ()

    def tightened(self, margin_db: float) -> "Bounds":
        k = 10 ** (-margin_db / 20)
        kv = k * k
        return replace(self, ms=self.ms * k, mt=self.mt * k if self.mt else None,
                       noise=self.noise * kv if self.noise else None, pes=self.pes * kv if self.pes else None,
                       effort=self.effort * k if self.effort else None,
                       effort_var=self.effort_var * kv if self.effort_var else None,
                       dset_var=self.dset_var * kv if self.dset_var else None,
                       rro_pp=self.rro_pp * k if self.rro_pp else None,
                       nrpe_var=self.nrpe_var * kv if self.nrpe_var else None,
                       rejection=tuple((w, r * k) for w, r in self.rejection),
                       variant_ms=tuple(m * k for m in self.variant_ms))


@dataclass(frozen=True)
class Baseline:
    """The loop that runs without the DO."""
    pes: float
    noise: float
    ms: float            # linear
    effort: float        # peak |u / n| (linear)
    variant_ms: tuple[float, ...]
    u_var: float = 0.0   # variance of u under the plant-input disturbance
    dset_var: float | None = None   # PES variance under the disturbance set (None: no set)


@dataclass(frozen=True, eq=False)
class Problem:
    loop: RunningLoop
    basis: Basis
    shaping: StateSpace | None
    variants: tuple[StateSpace, ...]
    delta_w: np.ndarray | None        # |delta(w)| of the uncertainty fitted from the variants, or None
    pes: H2Map
    noise: H2Map
    narrow: tuple[tuple[float, FreqMap], ...]   # (w, y/w map at w) per narrowband term
    base: Baseline
    peaks_w: tuple[float, ...]
    u_var: H2Map | None = None        # u under the plant-input disturbance
    dset: DisturbanceSetMap | None = None   # the spec's [disturbance_set], or None
    objective: "PesObjective | DisturbanceSetObjective | None" = None


@dataclass(frozen=True, eq=False)
class Solution:
    theta: np.ndarray
    status: str
    solve_time_s: float
    setup_time_s: float
    objective: float
    pes: float
    noise: float
    grid_points: int
    rounds: int
    residuals: dict


@dataclass(frozen=True)
class PesObjective:
    """``convex.objective = "pes"``: weight_pes x PES (plant-input disturbance + convex.sensor_noise)
    + weight_noise x output noise + narrowband_weight x the weight's peaks, each against the
    loop without the DO."""
    name: str = "pes"
    figure: str = "pes_var"       # the do_figures entry the order reduction keeps within 1 %

    def expr(self, cp, prob: "Problem", cs, x, scale, ep, en):
        pes, noi = prob.pes, prob.noise
        sn2 = cs.sensor_noise ** 2
        J = 0
        if cs.weight_pes > 0 or sn2 > 0:
            # the spec's disturbance model at the measured output: plant-input disturbance + sensor noise
            base = pes.base + sn2 * noi.base
            J = J + (cs.weight_pes if cs.weight_pes > 0 else 1.0) * (
                cp.sum_squares(ep) + pes.rest + sn2 * (cp.sum_squares(en) + noi.rest)) / base
        if cs.weight_noise > 0:
            J = J + cs.weight_noise * (cp.sum_squares(en) + noi.rest) / noi.base
        if cs.narrowband_weight > 0:
            for wk, fm in prob.narrow:
                a0 = abs(fm.a[0]) ** 2
                J = J + cs.narrowband_weight * cp.sum_squares(_socs(cp, fm, x, scale)) / a0
        return J

    def normalized(self, prob: "Problem", theta) -> float:
        return prob.pes.value(theta) / prob.base.pes

    def describe(self, cs) -> str:
        obj = ["PES variance of the plant-input disturbance" + (f" + sensor noise (std {cs.sensor_noise:g})"
                                                                 if cs.sensor_noise else "")]
        if cs.weight_noise:
            obj.append(f"{cs.weight_noise:g} x output-noise variance")
        if cs.narrowband_weight:
            obj.append(f"{cs.narrowband_weight:g} x narrowband terms at the weight's peaks")
        return " + ".join(obj)


@dataclass(frozen=True)
class DisturbanceSetObjective:
    """``convex.objective = "disturbance_set"``: the exact PES variance of the spec's
    ``[disturbance_set]`` (stochastic channels + repeatable runout), against the loop without the DO."""
    name: str = "disturbance_set"
    figure: str = "dset_var"

    def expr(self, cp, prob: "Problem", cs, x, scale, ep, en):
        return prob.dset.expr(cp, x, scale) / prob.dset.base

    def normalized(self, prob: "Problem", theta) -> float:
        return prob.dset.value(theta) / prob.dset.base

    def describe(self, cs) -> str:
        return "PES variance of the disturbance set ([disturbance_set]: force and sensor noise, flutter, runout)"


OBJECTIVES = {o.name: o for o in (PesObjective(), DisturbanceSetObjective())}


def spec_disturbance_set(spec):
    """The spec's ``[disturbance_set]`` as a :class:`dobgen.loop.disturbances.DisturbanceSet`, or None."""
    if getattr(spec, "disturbance_set", None) is None:
        return None
    from dobgen.loop.disturbances import disturbance_set
    return disturbance_set(spec)


def make_basis(loop: RunningLoop, cs) -> Basis:
    dt = loop.sys.dt
    if cs.basis == "fir":
        return fir_basis(cs.n_params, dt)
    if cs.basis == "laguerre":
        a = cs.laguerre_pole
        if a == 0.0:
            fc = _crossover_hz(loop)
            a = float(np.exp(-2 * np.pi * fc * dt))
        return laguerre_basis(cs.n_params, a, dt)
    return kautz_basis(loop, cs.n_params, cs.n_fir, cs.pole_repeat, max_hz=0.25 / dt)


def _crossover_hz(loop: RunningLoop) -> float:
    from dobgen.loop.figures import loop_figures
    from dobgen.loop.outer import loop_gain
    from dobgen.loop.sampled import running_controller
    f = loop_figures(loop_gain(loop.P_d, running_controller(loop.C_d, None, loop.delay)))
    return float(f.fc_hz)


def _variant_ms(P_i, C_d, delay) -> float:
    from dobgen.loop.sampled import sampled_metrics
    m = sampled_metrics(P_i, C_d, None, delay)
    if not m.stable:
        raise DesignError(f"a plant variant is unstable with the outer loop alone (spectral radius "
                          f"{m.spectral_radius:.6f}): no DO can be required to keep its Ms")
    return 10 ** (m.ms_db / 20)


def build_problem(loop: RunningLoop, cs, variants=(), shaping=None, peaks_w=(), basis: Basis | None = None,
                  dset=None) -> Problem:
    """Everything of the convex problem that does not depend on the bounds.  ``dset``: the
    spec's disturbance set (:func:`spec_disturbance_set`), needed by objective "disturbance_set"
    and the PES 3-sigma caps."""
    from dobgen.loop.sampled import sampled_metrics
    objective = OBJECTIVES[getattr(cs, "objective", "pes")]
    if dset is None and (objective.name == "disturbance_set" or any(
            getattr(cs, k, None) is not None for k in ("pes_3sigma_max", "pes_3sigma_cap_pct", "rro_pp_max",
                                                        "nrpe_3sigma_max"))):
        raise DesignError("convex.objective = \"disturbance_set\", the PES 3-sigma and the runout caps need "
                          "the spec's [disturbance_set]")
    basis = make_basis(loop, cs) if basis is None else basis
    pes = h2_map(loop, basis, Y, W, shaping)
    noise = h2_map(loop, basis, NOISE_OUT, N)
    m0 = sampled_metrics(loop.P_d, loop.C_d, None, loop.delay)
    wd = frequency_grid(loop.P_d, 10 * cs.grid_points)
    effort0 = float(np.max(np.abs(siso(loop.map(U, N), wd))))
    vms = tuple(_variant_ms(P, loop.C_d, loop.delay) for P in variants)
    delta_w = None
    if cs.uncertainty_from_population and variants:
        delta_w = wd, np.max([np.abs(siso(P, wd) / siso(loop.P_d, wd) - 1) for P in variants], axis=0)
    narrow = tuple((w, freq_map(loop, basis, Y, W, np.array([w]))) for w in peaks_w)
    u_var = h2_map(loop, basis, U, W, shaping)
    dm = disturbance_set_map(loop, basis, dset, getattr(cs, "nrpe_3sigma_max", None) is not None) \
        if dset is not None else None
    return Problem(loop, basis, shaping, tuple(variants), delta_w, pes, noise, narrow,
                   Baseline(pes.base, noise.base, 10 ** (m0.ms_db / 20), effort0, vms, u_var.base,
                            dm.base if dm is not None else None), tuple(peaks_w), u_var, dm, objective)


def bounds_from_spec(prob: Problem, cs) -> Bounds:
    b = prob.base
    ms = 10 ** (cs.ms_max_db / 20) if cs.ms_max_db is not None else b.ms * 10 ** (cs.ms_delta_db / 20)
    vd = cs.variant_ms_delta_db
    s3 = getattr(cs, "pes_3sigma_max", None)
    if getattr(cs, "pes_3sigma_cap_pct", None) is not None:
        s3 = 3 * np.sqrt(b.dset_var) * (1 + cs.pes_3sigma_cap_pct / 100)
    return Bounds(
        ms=ms, mt=10 ** (cs.mt_max_db / 20) if cs.mt_max_db is not None else None,
        noise=b.noise * (1 + cs.noise_cap_pct / 100) if cs.noise_cap_pct is not None else None,
        pes=b.pes * (1 + cs.pes_cap_pct / 100) if cs.pes_cap_pct is not None else None,
        effort=b.effort * 10 ** (cs.effort_delta_db / 20) if cs.effort_delta_db is not None else None,
        effort_var=b.u_var * (1 + cs.effort_var_cap_pct / 100) if getattr(cs, "effort_var_cap_pct", None) is not None
        else None,
        dset_var=(s3 / 3) ** 2 if s3 is not None else None,
        rro_pp=getattr(cs, "rro_pp_max", None),
        nrpe_var=(cs.nrpe_3sigma_max / 3) ** 2 if getattr(cs, "nrpe_3sigma_max", None) is not None else None,
        rejection=tuple((r.w_rad_s, 10 ** (r.max_db / 20)) for r in cs.rejection),
        delta=cs.uncertainty, delta_hf=cs.uncertainty_hf, delta_wc=cs.uncertainty_corner_rad_s,
        variant_ms=tuple(m * 10 ** (vd / 20) for m in b.variant_ms) if vd is not None else ())


def uncertainty_weight(b: Bounds, w: np.ndarray) -> np.ndarray:
    """|delta(w)| of the spec's multiplicative uncertainty weight (physical frequency w, rad/s)."""
    if b.delta_hf is None:
        return np.full(len(w), b.delta)
    s = 1j * w / b.delta_wc
    return np.abs((b.delta + b.delta_hf * s) / (1 + s))


def _delta_on(prob: Problem, b: Bounds, w: np.ndarray) -> np.ndarray:
    d = uncertainty_weight(b, w)
    if prob.delta_w is not None:
        wd, dv = prob.delta_w
        d = np.maximum(d, np.interp(w, wd, dv))
    return d


class _Eval:
    """Frequency data of the problem on one grid (shared by the solve and the checks)."""

    def __init__(self, prob: Problem, w: np.ndarray):
        self.w = w
        lp, bs = prob.loop, prob.basis
        Bw = bs.freq(w)
        F = freqresp(lp.sys, w)                                  # every map of the loop at once

        def fm(i, j):
            return FreqMap(F[:, i, j], (F[:, i, V] * F[:, YM, j])[:, None] * Bw)
        self.S = fm(YM, N)
        tyn = fm(Y, N)
        self.T = FreqMap(-tyn.a, -tyn.M)                         # T = 1 - S = -T_yn
        self.U = fm(U, N)
        self.R = FreqMap(np.ones(len(w), complex), F[:, YM, V][:, None] * Bw)   # S / S_0 = 1 + G Q
        Pw = siso(lp.P_d, w)
        self.Delta = [siso(P, w) / Pw - 1 for P in prob.variants]


def _socs(cp, fm: FreqMap, x, scale, sel=None):
    """(2 x k) stacked real and imaginary parts of fm on the selected grid points."""
    a, M = (fm.a, fm.M) if sel is None else (fm.a[sel], fm.M[sel])
    Ms = M * scale[None, :]
    return cp.vstack([Ms.real @ x + a.real, Ms.imag @ x + a.imag])


def _solve_once(prob: Problem, cs, b: Bounds, ev: "_Eval", refs, solver: str, vidx: np.ndarray | None = None):
    import cvxpy as cp
    t0 = time.perf_counter()
    w = ev.w
    m = prob.basis.size
    # scaling: theta = scale * x, each column acts with unit RMS on the sensitivity
    scale = 1.0 / np.maximum(np.sqrt(np.mean(np.abs(ev.S.M) ** 2, axis=0)), 1e-300)
    x = cp.Variable(m)
    cons = []
    Snorm = cp.norm(_socs(cp, ev.S, x, scale), 2, axis=0)
    delta = _delta_on(prob, b, w)
    if np.any(delta > 0):
        Tnorm = cp.norm(_socs(cp, ev.T, x, scale), 2, axis=0)
        cons.append(Snorm + b.ms * cp.multiply(delta, Tnorm) <= b.ms)
    else:
        cons.append(Snorm <= b.ms)
    if b.mt is not None:
        cons.append(cp.norm(_socs(cp, ev.T, x, scale), 2, axis=0) <= b.mt)
    if b.effort is not None:
        sc = 1.0 / prob.base.effort
        cons.append(cp.norm(_socs(cp, FreqMap(ev.U.a * sc, ev.U.M * sc), x, scale), 2, axis=0) <= b.effort * sc)
    for wr, r in b.rejection:
        fr = freq_map(prob.loop, prob.basis, YM, N, np.array([wr]))
        s0 = abs(fr.a[0])
        cons.append(cp.norm(_socs(cp, FreqMap(fr.a / s0, fr.M / s0), x, scale), 2, axis=0) <= r)
    vi = np.arange(len(w)) if vidx is None else vidx     # grid points of the per-member conditions
    Sv = Snorm[vi] if vidx is not None else Snorm
    for k, (D, mi) in enumerate(zip(ev.Delta, b.variant_ms)):
        # |S| <= M_i Re(conj(u) (1 + (1 - S) Delta)),  u = phase of the same at the reference
        u, Dk = refs[k][vi], D[vi]
        c0 = np.conj(u) * (1 + (1 - ev.S.a[vi]) * Dk)
        c1 = -(np.conj(u) * Dk)[:, None] * ev.S.M[vi] * scale[None, :]
        cons.append(Sv <= mi * (c1.real @ x + c0.real))
    if cs.do_stability == "enforce":
        cons.append((ev.R.M * scale[None, :]).real @ x + 1.0 >= 0.02)
    # variances (normalized by the loop without the DO)
    pes, noi = prob.pes, prob.noise
    ep = (pes.R * scale[None, :]) @ x + pes.r
    en = (noi.R * scale[None, :]) @ x + noi.r
    if b.noise is not None:
        cap = b.noise - noi.rest
        if cap <= 0:
            return None, "infeasible", time.perf_counter() - t0, 0.0, scale
        cons.append(cp.norm(en / np.sqrt(noi.base)) <= np.sqrt(cap / noi.base))
    if b.pes is not None:
        cap = b.pes - pes.rest
        if cap <= 0:
            return None, "infeasible", time.perf_counter() - t0, 0.0, scale
        cons.append(cp.norm(ep / np.sqrt(pes.base)) <= np.sqrt(cap / pes.base))
    if b.effort_var is not None:
        uv = prob.u_var
        cap = b.effort_var - uv.rest
        if cap <= 0:
            return None, "infeasible", time.perf_counter() - t0, 0.0, scale
        cons.append(cp.norm(((uv.R * scale[None, :]) @ x + uv.r) / np.sqrt(uv.base)) <= np.sqrt(cap / uv.base))
    if b.dset_var is not None:
        cons.append(prob.dset.expr(cp, x, scale) / prob.dset.base <= b.dset_var / prob.dset.base)
    if b.nrpe_var is not None:
        nm = prob.dset.nrpe
        cons.append(cp.sum_squares((nm.R * scale[None, :]) @ x + nm.r) / nm.base <= b.nrpe_var / nm.base)
    if b.rro_pp is not None:
        d = prob.dset
        e = (d.rro_E * scale[None, :]) @ x + d.rro_e0
        cons.append((cp.max(e) - cp.min(e)) / b.rro_pp <= 1.0)
    J = prob.objective.expr(cp, prob, cs, x, scale, ep, en)
    pr = cp.Problem(cp.Minimize(J), cons)
    t1 = time.perf_counter()
    try:
        pr.solve(solver=solver)
    except cp.error.SolverError:
        try:
            pr.solve(solver="SCS", eps_abs=1e-7, eps_rel=1e-7, max_iters=10000)
        except cp.error.SolverError as e:
            return None, f"solver error: {e}", t1 - t0, time.perf_counter() - t1, scale
    t2 = time.perf_counter()
    it = getattr(pr.solver_stats, "num_iters", None)
    if pr.status not in ("optimal", "optimal_inaccurate") or x.value is None:
        return None, pr.status, t1 - t0, t2 - t1, it
    return x.value * scale, pr.status, t1 - t0, t2 - t1, it


def _violations(prob: Problem, b: Bounds, theta: np.ndarray, ev: "_Eval") -> dict:
    """Excess (dB, positive: violated) of each frequency-domain bound on the grid of ``ev``."""
    w = ev.w
    S = np.abs(ev.S.value(theta))
    T = np.abs(ev.T.value(theta))
    out = {}
    delta = _delta_on(prob, b, w)
    lhs = S + b.ms * delta * T
    out["ms"] = db(lhs / b.ms)
    if b.mt is not None:
        out["mt"] = db(T / b.mt)
    if b.effort is not None:
        out["effort"] = db(np.abs(ev.U.value(theta)) / b.effort)
    Sc = ev.S.value(theta)
    for k, (D, mi) in enumerate(zip(ev.Delta, b.variant_ms)):
        Si = np.abs(Sc / (1 + (1 - Sc) * D))
        out[f"variant{k}"] = db(Si / mi)
    return out


def _refs(ev: "_Eval", theta):
    """Unit phases of 1 + T Delta_i at theta (None: theta = 0)."""
    S = ev.S.a if theta is None else ev.S.value(theta)
    out = []
    for D in ev.Delta:
        z = 1 + (1 - S) * D
        out.append(z / np.maximum(np.abs(z), 1e-300))
    return out


def solve(prob: Problem, cs, b: Bounds, solver: str = "CLARABEL") -> Solution:
    """The convex optimum for bounds ``b`` (tightened by ``cs.margin_db``), grid-refined."""
    bt = b.tightened(cs.margin_db)
    w = frequency_grid(prob.loop.P_d, cs.grid_points)
    wd = frequency_grid(prob.loop.P_d, 10 * cs.grid_points)
    evd = _Eval(prob, wd)
    wv = w[::VARIANT_STRIDE]     # the per-member conditions start on a coarser grid; the check adds points
    theta = None
    iters: list = []
    total_solve = total_setup = 0.0
    rounds = 0
    status = "not run"
    for rnd in range(REFINE_ROUNDS + 1 + (VARIANT_ROUNDS if prob.variants else 0)):
        rounds = rnd + 1
        ev = _Eval(prob, w)
        refs = _refs(ev, theta)
        vidx = np.nonzero(np.isin(w, wv))[0] if prob.variants else None
        th, status, ts, tv, it = _solve_once(prob, cs, bt, ev, refs, solver, vidx)
        total_setup += ts
        total_solve += tv
        iters.append(it)
        if th is None:
            if theta is None:
                return Solution(None, status, total_solve, total_setup, float("nan"), float("nan"), float("nan"),
                                len(w), rounds, {})
            break     # a refinement made it infeasible: keep the last feasible iterate
        prev, theta = theta, th
        viol = _violations(prob, b, theta, evd)
        bad = np.zeros(len(wd), bool)
        for v in viol.values():
            bad |= v > CHECK_TOL_DB - cs.margin_db / 2
        moved = prev is None or np.max(np.abs(theta - prev)) > 1e-6 * max(np.max(np.abs(theta)), 1e-300)
        # re-linearize the per-variant conditions only when one of them (as solved) is nearly active
        Sv = ev.S.value(theta)
        active = any(np.max(db(np.abs(Sv) / (mi * np.maximum(np.real(np.conj(u) * (1 + (1 - Sv) * D)), 1e-300))))
                     > -VARIANT_ACTIVE_DB - cs.margin_db for u, D, mi in zip(refs, ev.Delta, bt.variant_ms))
        if not bad.any() and (not active or not moved or rnd >= VARIANT_ROUNDS):
            break
        if bad.any():
            w = np.unique(np.concatenate([w, wd[bad]]))
            wv = np.union1d(wv, wd[bad])
    pes, noi = prob.pes.value(theta), prob.noise.value(theta)
    viol = _violations(prob, b, theta, evd)
    res = {k: float(np.max(v)) for k, v in viol.items()}
    res["pes_cap"] = (pes / b.pes - 1) if b.pes else None
    res["noise_cap"] = (noi / b.noise - 1) if b.noise else None
    res["effort_var_cap"] = (prob.u_var.value(theta) / b.effort_var - 1) if b.effort_var else None
    if b.dset_var:
        res["dset_var_cap"] = prob.dset.value(theta) / b.dset_var - 1
    if b.nrpe_var:
        res["nrpe_var_cap"] = prob.dset.nrpe.value(theta) / b.nrpe_var - 1
    if b.rro_pp:
        res["rro_pp_cap"] = float(np.ptp(prob.dset.rro_e0 + prob.dset.rro_E @ theta)) / b.rro_pp - 1
    res["solver_iterations"] = iters
    obj = prob.objective.normalized(prob, theta)
    return Solution(theta, status, total_solve, total_setup, obj, pes, noi, len(w), rounds, res)


# ---------------------------------------------------------------------------
# infeasibility: which bound binds, and the smallest allowance that is feasible


def _feasible(prob, cs, b, solver) -> bool:
    ev = _Eval(prob, frequency_grid(prob.loop.P_d, cs.grid_points))
    return _solve_once(prob, cs, b, ev, _refs(ev, None), solver)[0] is not None


def diagnose_infeasible(prob: Problem, cs, b: Bounds, solver: str = "CLARABEL") -> str:
    """Name the bound whose removal makes the problem feasible, and the smallest feasible
    allowance for it (bisection).  Each trial is a convex feasibility solve."""
    bt = b.tightened(cs.margin_db)
    names = {"ms": "Ms bound", "noise": "output-noise cap", "pes": "PES cap", "mt": "Mt bound",
             "effort": "effort bound", "effort_var": "control-effort variance cap",
             "dset_var": "disturbance-set PES 3-sigma cap", "rro_pp": "runout peak-to-peak cap",
             "nrpe_var": "NRPE 3-sigma cap",
             "rejection": "rejection bounds",
             "variant_ms": "per-variant Ms bounds",
             "delta": "robust-Ms uncertainty"}
    empty = {"noise": None, "pes": None, "mt": None, "effort": None, "effort_var": None, "dset_var": None,
             "rro_pp": None, "nrpe_var": None,
             "rejection": (),
             "variant_ms": (), "delta": 0.0}
    for key, label in names.items():
        if key == "ms":
            trial = replace(bt, ms=bt.ms * 10)
        elif key == "delta":
            if bt.delta == 0.0 and bt.delta_hf is None:
                continue
            trial = replace(bt, delta=0.0, delta_hf=None)
        elif getattr(bt, key) in (None, (), 0.0):
            continue
        else:
            trial = replace(bt, **{key: empty[key]})
        if not _feasible(prob, cs, trial, solver):
            continue
        if key in ("ms", "noise", "pes", "mt", "effort", "effort_var", "dset_var", "rro_pp", "nrpe_var"):
            lo, hi = 0.0, 6.0           # dB of allowance (power caps: 10 log10)
            cur = getattr(bt, key)
            power = key in ("noise", "pes", "effort_var", "dset_var", "nrpe_var")
            k = (lambda a: 10 ** (a / 10)) if power else (lambda a: 10 ** (a / 20))
            if not _feasible(prob, cs, replace(bt, **{key: cur * k(hi)}), solver):
                return f"the {label} binds: infeasible even with {hi:g} dB more"
            for _ in range(8):          # to 6 / 256 dB
                mid = (lo + hi) / 2
                if _feasible(prob, cs, replace(bt, **{key: cur * k(mid)}), solver):
                    hi = mid
                else:
                    lo = mid
            if key == "dset_var":
                return (f"the {label} binds: the smallest feasible PES 3-sigma is {3 * np.sqrt(cur * k(hi)):.4g} "
                        f"(asked for {3 * np.sqrt(cur):.4g}, solve margin included)")
            if power:
                return (f"the {label} binds: the smallest feasible cap is {100 * (k(hi) - 1):+.2f} % above the "
                        f"one asked for")
            return f"the {label} binds: the smallest feasible allowance is {hi:.3f} dB more than asked for"
        return f"the {label} bind: the problem is feasible without them"
    return "no single bound explains it: several bounds conflict"


# ---------------------------------------------------------------------------
# figures of a realized DO in the loop that runs (independent of the affine maps)


def do_figures(P_d, C_d, K, delay, shaping, b: Bounds, w: np.ndarray, variants=(), variant_names=(),
               delta: np.ndarray | None = None, exact: bool = True, variants_exact: bool = True,
               cache: dict | None = None, dset=None) -> dict:
    """Stability, Ms, PES, output noise and every bound's worst excess on grid ``w`` for the
    DO ``K`` in the loop that runs, from the loop's own transfer functions (not from Q).

    ``exact``: Ms of the nominal loop and of each variant by :func:`dobgen.loop.sampled.sampled_metrics`
    (refined peak search); otherwise the peak of |S| on ``w`` (a quick screen).  ``dset``: a
    :class:`dobgen.loop.disturbances.DisturbanceSet` whose exact PES variance is added (``dset_var``)."""
    from dobgen.loop.analysis import disturbance_loop
    from dobgen.loop.outer import loop_gain
    from dobgen.loop.sampled import running_controller, sampled_metrics
    Cu = running_controller(C_d, K, delay)
    Tyw = disturbance_loop(P_d, Cu)
    rho = float(np.max(np.abs(Tyw.poles())))
    cache = {} if cache is None else cache
    if "Pw" not in cache:   # responses that do not depend on the DO (shared across calls)
        cache["Pw"] = siso(P_d, w)
        cache["Cw"] = siso(C_d, w) * np.exp(-1j * w * P_d.dt * delay)
        cache["Dw"] = [siso(P, w) / cache["Pw"] - 1 for P in variants]
    out = {"do_spectral_radius": float(np.max(np.abs(K.poles()))) if K.n else 0.0,
           "stable": rho < 1.0, "spectral_radius": rho, "ms_db": float("inf"), "pes_var": float("inf")}
    out["do_stable"] = out["do_spectral_radius"] < 1.0
    if dset is not None:
        out["dset_var"] = float("inf")
    if not out["stable"]:
        return out
    if dset is not None:
        from dobgen.loop.disturbances import pes_variance, runout_error
        out["dset_var"] = pes_variance(P_d, Cu, dset)
        if dset.runout is not None:
            out["rro_pp"] = float(np.ptp(runout_error(P_d, Cu, dset)))
        if b.nrpe_var is not None:
            from dobgen.loop.disturbances import nrpe_variance
            out["nrpe_var"] = nrpe_variance(P_d, Cu, dset)
    out["pes_var"] = output_variance(series(shaping, Tyw) if shaping is not None else Tyw)
    noise = series(Cu, Tyw)
    noise = StateSpace(noise.A, noise.B, noise.C, noise.D + 1.0, noise.dt)   # S = 1 + T_yw Cu
    out["noise_var"] = output_variance(noise)
    Cuw = cache["Cw"] - siso(K, w) * np.exp(-1j * w * P_d.dt * delay)
    S = 1 / (1 - cache["Pw"] * Cuw)        # L = -P Cu (u = Cu y convention)
    T = 1 - S
    out["ms_db"] = sampled_metrics(P_d, C_d, K, delay).ms_db if exact else float(np.max(db(S)))
    dl = uncertainty_weight(b, w) if delta is None else delta
    viol = {"ms": float(np.max(db((np.abs(S) + b.ms * dl * np.abs(T)) / b.ms)))}
    viol["ms"] = max(viol["ms"], float(out["ms_db"] - db(b.ms)))
    if b.mt is not None:
        viol["mt"] = float(np.max(db(np.abs(T) / b.mt)))
    if b.effort is not None:
        viol["effort"] = float(np.max(db(np.abs(Cuw * S) / b.effort)))
    if b.rejection:
        wr = np.array([x for x, _ in b.rejection])
        S0r = 1 / (1 + siso(loop_gain(P_d, running_controller(C_d, None, delay)), wr))
        S1r = 1 / (1 + siso(loop_gain(P_d, Cu), wr))  # noqa: the rejection frequencies are off the grid
        viol["rejection"] = float(np.max(db(np.abs(S1r / S0r) / np.array([r for _, r in b.rejection]))))
    if b.noise is not None:
        viol["noise_cap"] = float(10 * np.log10(out["noise_var"] / b.noise))
    if b.pes is not None:
        viol["pes_cap"] = float(10 * np.log10(out["pes_var"] / b.pes))
    if dset is not None and b.dset_var is not None:
        viol["dset_var_cap"] = float(10 * np.log10(out["dset_var"] / b.dset_var))
    if dset is not None and b.nrpe_var is not None:
        viol["nrpe_var_cap"] = float(10 * np.log10(out["nrpe_var"] / b.nrpe_var))
    if dset is not None and b.rro_pp is not None:
        viol["rro_pp_cap"] = float(db(out["rro_pp"] / b.rro_pp))
    if b.effort_var is not None:   # u = Cu y under the plant-input disturbance
        uw = series(Tyw, Cu) if shaping is None else series(shaping, Tyw, Cu)
        out["u_var"] = output_variance(uw)
        viol["effort_var_cap"] = float(10 * np.log10(out["u_var"] / b.effort_var))
    vs = []
    for k, P in enumerate(variants):
        st = bool(np.max(np.abs(disturbance_loop(P, Cu).poles())) < 1.0)
        if exact and variants_exact:
            ms_i = sampled_metrics(P, C_d, K, delay).ms_db if st else float("inf")
        else:
            ms_i = float(np.max(db(S / (1 + T * cache["Dw"][k])))) if st else float("inf")
        bound = b.variant_ms[k] if k < len(b.variant_ms) else None
        vs.append({"name": variant_names[k] if k < len(variant_names) else f"variant {k}", "stable": st,
                   "ms_db": ms_i, "bound_db": float(db(bound)) if bound else None,
                   "met": bool(st and (bound is None or ms_i <= db(bound) + CHECK_TOL_DB))})
    out["variants"] = vs
    out["violations_db"] = viol
    return out


def _ok(fig: dict, tol: float = CHECK_TOL_DB) -> tuple[bool, str]:
    if not fig["do_stable"]:
        return False, f"DO unstable (|z| = {fig['do_spectral_radius']:.6f})"
    if not fig["stable"]:
        return False, f"loop unstable (spectral radius {fig['spectral_radius']:.6f})"
    bad = [f"{k} +{v:.3f} dB" for k, v in fig["violations_db"].items() if v > tol]
    bad += [f"{v['name']} Ms {v['ms_db']:.2f} dB" for v in fig["variants"] if not v["met"]]
    return (not bad), ", ".join(bad)


# ---------------------------------------------------------------------------
# results


@dataclass(frozen=True, eq=False)
class ConvexResult:
    """Everything the convex synthesis did, for the report and design.json."""
    basis: str
    n_params: int
    bounds: dict                 # the bounds asked for, in dB / variances
    baseline: dict
    solver: str
    status: str
    solve_time_s: float          # cvxpy + solver, all rounds (not in files: wall time)
    setup_time_s: float
    rounds: int
    grid_points: int
    residuals: dict
    optimum: dict                # full-order optimum: PES, noise (affine maps, exact H2)
    Q: StateSpace
    K_full: StateSpace
    reduction: tuple[dict, ...]  # one row per order tried
    order: int
    certificate: dict
    synthesis_time_s: float = 0.0   # problem build + solve (wall; not in files)
    objective: dict = field(default_factory=dict)   # which objective, its value without / at the optimum

    def as_dict(self) -> dict:
        return {"objective": self.objective, "basis": self.basis, "n_params": self.n_params, "bounds": self.bounds, "baseline": self.baseline,
                "solver": self.solver, "status": self.status, "rounds": self.rounds,
                "grid_points": self.grid_points, "residuals": self.residuals, "optimum": self.optimum,
                "full_order": self.K_full.n, "order": self.order, "reduction": list(self.reduction),
                "certificate": self.certificate, "Q": self.Q.to_dict()}


def bounds_dict(b: Bounds, base: Baseline) -> dict:
    return {"ms_db": float(db(b.ms)), "ms_without_db": float(db(base.ms)),
            "mt_db": float(db(b.mt)) if b.mt else None,
            "noise_cap_pct": 100 * (b.noise / base.noise - 1) if b.noise else None,
            "pes_cap_pct": 100 * (b.pes / base.pes - 1) if b.pes else None,
            "effort_delta_db": float(db(b.effort / base.effort)) if b.effort else None,
            "effort_var_cap_pct": 100 * (b.effort_var / base.u_var - 1) if b.effort_var else None,
            "pes_3sigma_max": 3 * float(np.sqrt(b.dset_var)) if b.dset_var else None,
            "rro_pp_max": b.rro_pp,
            "nrpe_3sigma_max": 3 * float(np.sqrt(b.nrpe_var)) if b.nrpe_var else None,
            "pes_3sigma_without": 3 * float(np.sqrt(base.dset_var)) if base.dset_var is not None else None,
            "rejection": [{"freq_hz": w / 2 / np.pi, "max_db": float(db(r))} for w, r in b.rejection],
            "uncertainty": b.delta, "uncertainty_hf": b.delta_hf,
            "uncertainty_corner_hz": b.delta_wc / 2 / np.pi if b.delta_hf is not None else None,
            "variant_ms_db": [float(db(m)) for m in b.variant_ms]}


def reduce_order(prob: Problem, b: Bounds, K_full: StateSpace, w_dense: np.ndarray, max_order=None,
                 variant_names=()) -> tuple[StateSpace, tuple[dict, ...], dict]:
    """Lowest balanced-truncation order of the DO that keeps the certified figures: stable,
    Ms at most 0.05 dB and PES at most 1 % above the full order's (lower is kept: the reduced
    DO is certified on its own figures), every bound met on ``w_dense``.
    Each order is screened on the grid first; the exact figures are computed for the
    candidates that pass.  Returns the DO, one row per order tried, and its exact figures."""
    from dobgen.balance import balanced_truncation
    lp = prob.loop
    dl = _delta_on(prob, b, w_dense)
    key = prob.objective.figure            # the objective's figure is kept within REDUCE_PES
    label = "PES" if key == "pes_var" else "disturbance-set PES variance"

    cache: dict = {}

    def figs(K, exact, variants_exact=True):
        return do_figures(lp.P_d, lp.C_d, K, lp.delay, prob.shaping, b, w_dense, prob.variants, variant_names,
                          dl, exact, variants_exact, cache, prob.dset.ds if prob.dset is not None else None)

    full_q, full_x = figs(K_full, False), None
    Kb, hsv = balanced_truncation(K_full, tol=1e-14)
    steps = []
    top = Kb.n if max_order is None else min(Kb.n, max_order)
    for r in range(1, top + 1):
        Kr = balanced_truncation(K_full, tol=1e-14, order=r)[0] if r < Kb.n else Kb
        f, ref = figs(Kr, False), full_q
        ok, why = _ok(f)
        for attempt in ("screen", "exact"):
            if not ok:
                break
            dms = f["ms_db"] - ref["ms_db"]
            dp = f[key] / ref[key] - 1
            if dms > REDUCE_MS_DB:                  # worse than the full order (better is kept)
                ok, why = False, f"Ms {dms:+.3f} dB from the full order"
            elif dp > REDUCE_PES:
                ok, why = False, f"{label} {100 * dp:+.2f} % from the full order"
            elif attempt == "screen":
                full_x = full_x or figs(K_full, True, False)
                f, ref = figs(Kr, True), full_x
                ok, why = _ok(f)
        steps.append({"order": r, "hsv_dropped": float(hsv[r]) if r < len(hsv) else 0.0,
                      "ms_db": f["ms_db"], "pes_var": f["pes_var"], "noise_var": f.get("noise_var"),
                      "ms_loss_db": f["ms_db"] - ref["ms_db"],
                      "pes_loss_pct": 100 * (f["pes_var"] / ref["pes_var"] - 1) if f["stable"] else float("inf"),
                      **({"dset_loss_pct": 100 * (f["dset_var"] / ref["dset_var"] - 1) if f["stable"]
                          else float("inf")} if "dset_var" in f else {}),
                      "accepted": ok, "reason": why or "keeps the certified figures"})
        if ok:
            return Kr, tuple(steps), f
    if max_order is not None and max_order < Kb.n:
        raise DesignError(f"no balanced truncation of the convex DO up to convex.max_order = {max_order} keeps "
                          f"the certified figures (full order {K_full.n}, minimal {Kb.n}); last: {steps[-1]['reason']}")
    return Kb, tuple(steps), figs(Kb, True)


def certify_do(prob: Problem, b: Bounds, K: StateSpace, w_solve_points: int, variant_names=(),
               time_domain: bool = True, figures: dict | None = None) -> dict:
    """Certificate of a realized convex DO: stability, every bound on a 10x denser grid,
    exact per-variant Ms, and the PES ratio recomputed in the time domain.  ``figures``: the
    exact :func:`do_figures` of K on that grid when already computed (order reduction)."""
    from dobgen.loop.sampled import time_domain_check
    lp = prob.loop
    wc = frequency_grid(lp.P_d, 10 * w_solve_points)
    f = figures or do_figures(lp.P_d, lp.C_d, K, lp.delay, prob.shaping, b, wc, prob.variants, variant_names,
                              _delta_on(prob, b, wc), dset=prob.dset.ds if prob.dset is not None else None)
    ok, why = _ok(f)
    cert = {"do_stable": f["do_stable"], "do_spectral_radius": f["do_spectral_radius"],
            "closed_loop_stable": f["stable"], "closed_loop_spectral_radius": f["spectral_radius"],
            "check_grid_points": int(len(wc)), "tolerance_db": CHECK_TOL_DB,
            "violations_db": f.get("violations_db", {}), "variants": f.get("variants", []),
            "ms_db": f["ms_db"], "pes_var": f["pes_var"], "noise_var": f.get("noise_var"),
            "pes_change_pct": 100 * (f["pes_var"] / prob.base.pes - 1),
            "noise_change_pct": 100 * (f["noise_var"] / prob.base.noise - 1) if "noise_var" in f else None,
            "all_met": bool(ok), "failed": why}
    if prob.dset is not None:
        cert["pes_3sigma"] = 3 * float(np.sqrt(f["dset_var"]))
        cert["pes_3sigma_without"] = 3 * float(np.sqrt(prob.dset.base))
        cert["dset_var_change_pct"] = 100 * (f["dset_var"] / prob.dset.base - 1)
        if "nrpe_var" in f:
            cert["nrpe_3sigma"] = 3 * float(np.sqrt(f["nrpe_var"]))
            cert["nrpe_3sigma_without"] = 3 * float(np.sqrt(prob.dset.nrpe.base))
        if "rro_pp" in f:
            cert["rro_pp"] = f["rro_pp"]
            cert["rro_pp_without"] = float(np.ptp(prob.dset.rro_e0))
    if time_domain and f["stable"]:
        td = time_domain_check(lp.P_d, lp.C_d, K, lp.delay, prob.shaping)
        fr = f["pes_var"] / prob.base.pes
        cert["time_domain"] = td
        cert["time_vs_frequency_error_pct"] = 100 * (td["ratio"] / fr - 1)
        cert["time_domain_agrees"] = bool(abs(td["ratio"] / fr - 1) < 0.01)
        cert["all_met"] = bool(cert["all_met"] and cert["time_domain_agrees"])
    cert["checks"] = ["eigenvalues of the realized DO (|z| < 1: it may be switched off while running)",
                      "eigenvalues of the loop that runs with the realized DO",
                      f"every bound on a {len(wc)}-point grid (10x the solve grid), excess <= {CHECK_TOL_DB} dB",
                      "Ms of each listed plant variant with the realized DO (exact loop figures)",
                      "output-noise and PES variances of the realized DO (impulse-response energy)"] + \
        (["PES 3-sigma of the disturbance set with the realized DO (exact: Lyapunov + runout DFT)"]
         if prob.dset is not None else []) + \
        (["PES variance ratio from a sample-by-sample simulation (random-phase multisine)"] if time_domain else [])
    return cert


def synthesize_convex(loop: RunningLoop, cs, variants=(), shaping=None, peaks_w=(), solver: str = "CLARABEL",
                      variant_names=(), time_domain: bool = True, dset=None) -> tuple[ConvexResult, StateSpace]:
    """Solve, realize, reduce and certify the convex DO for the loop that runs.

    ``variants``: discrete plants (ZOH at the loop's rate) on which Ms must hold, each within
    ``cs.variant_ms_delta_db`` of its own Ms without the DO.  ``dset``: the spec's disturbance
    set (:func:`spec_disturbance_set`) for objective "disturbance_set" and the PES 3-sigma caps.
    """
    t0 = time.perf_counter()
    prob = build_problem(loop, cs, variants, shaping, peaks_w, dset=dset)
    b = bounds_from_spec(prob, cs)
    sol = solve(prob, cs, b, solver)
    t_syn = time.perf_counter() - t0
    if sol.theta is None:
        why = diagnose_infeasible(prob, cs, b, solver)
        raise DesignError(f"the convex DO problem is {sol.status}: {why} (bounds: Ms <= {db(b.ms):.2f} dB"
                          + (f", output noise <= {100 * (b.noise / prob.base.noise - 1):+.1f} %" if b.noise else "")
                          + (f", PES <= {100 * (b.pes / prob.base.pes - 1):+.1f} %" if b.pes else "")
                          + (f", PES 3-sigma <= {3 * np.sqrt(b.dset_var):.4g}" if b.dset_var else "") + ")")
    Q = prob.basis.q(sol.theta)
    K_full = do_from_q(Q, loop.G)
    if not K_full.is_stable():
        rho = float(np.max(np.abs(K_full.poles())))
        hint = ("" if cs.do_stability == "enforce" else
                "; set convex.do_stability = \"enforce\" to restrict the search to stable DOs (Re(1 + G Q) > 0)")
        raise DesignError(f"the convex optimum needs an unstable DO (pole at |z| = {rho:.6f}): it could not be "
                          f"switched off while its states keep running{hint}")
    wd = frequency_grid(loop.P_d, 10 * cs.grid_points)
    K, steps, fig = reduce_order(prob, b, K_full, wd, cs.max_order, variant_names)
    cert = certify_do(prob, b, K, cs.grid_points, variant_names, time_domain, fig)
    obj = {"name": prob.objective.name, "description": prob.objective.describe(cs),
           "optimum_normalized": float(sol.objective)}
    if prob.dset is not None:
        obj.update({"pes_3sigma_without": 3 * float(np.sqrt(prob.dset.base)),
                    "pes_3sigma_optimum": 3 * float(np.sqrt(prob.dset.value(sol.theta))),
                    "pes_3sigma_realized": cert["pes_3sigma"]})
    return ConvexResult(
        basis=prob.basis.note, n_params=prob.basis.size, bounds=bounds_dict(b, prob.base),
        baseline={"pes_var": prob.base.pes, "noise_var": prob.base.noise, "ms_db": float(db(prob.base.ms)),
                  "effort_peak": prob.base.effort, "variant_ms_db": [float(db(m)) for m in prob.base.variant_ms]},
        solver=solver, status=sol.status, solve_time_s=sol.solve_time_s, setup_time_s=sol.setup_time_s,
        rounds=sol.rounds, grid_points=sol.grid_points, residuals=sol.residuals,
        optimum={"pes_var": sol.pes, "noise_var": sol.noise, "pes_change_pct": 100 * (sol.pes / prob.base.pes - 1),
                 "noise_change_pct": 100 * (sol.noise / prob.base.noise - 1)},
        Q=Q, K_full=K_full, reduction=steps, order=K.n, certificate=cert, synthesis_time_s=t_syn, objective=obj), K


# ---------------------------------------------------------------------------
# the design pipeline


def _cert_checks(cert: dict) -> list[tuple[str, bool, str]]:
    v = cert.get("violations_db", {})
    out = [("realized DO stable (|z| < 1)", cert["do_stable"], f"max |z| = {cert['do_spectral_radius']:.6f}"),
           ("loop that runs stable with the realized DO", cert["closed_loop_stable"],
            f"spectral radius {cert['closed_loop_spectral_radius']:.6f}")]
    for k, x in v.items():
        out.append((f"bound '{k}' on the {cert['check_grid_points']}-point grid", x <= CHECK_TOL_DB,
                    f"worst excess {x:+.4f} dB"))
    for m in cert.get("variants", []):
        bound = "no bound" if m["bound_db"] is None else f"bound {m['bound_db']:.3f} dB"
        out.append((f"Ms on {m['name']}", m["met"], f"{m['ms_db']:.3f} dB, {bound}"))
    if "time_domain_agrees" in cert:
        out.append(("PES ratio in the time domain vs frequency domain (1 %)", cert["time_domain_agrees"],
                    f"{cert['time_vs_frequency_error_pct']:+.3f} %"))
    return out


def cli_summary(d) -> str:
    """One line for ``dobgen design --out`` of a convex design (wall times: not in files)."""
    r = d.convex
    o = r.objective
    if o.get("pes_3sigma_without") and o.get("pes_3sigma_realized") is not None:
        # the objective's own figure: the headline PES above is the plant-input PES only
        w, x = o["pes_3sigma_without"], o["pes_3sigma_realized"]
        dset = (f"dobgen: disturbance set (objective {o.get('name')}): PES 3-sigma {x:.4g}, without the DO {w:.4g} "
                f"({100 * (x / w - 1):+.1f} %)\n")
    else:
        dset = ""
    return dset + (f"dobgen: convex synthesis {r.synthesis_time_s:.2f} s ({r.solver}, objective {r.objective.get('name')}, "
            f"{r.rounds} round(s), "
            f"{r.grid_points} grid points), DO order {r.order} of {r.K_full.n}; certificate: "
            + ("all checks passed" if r.certificate["all_met"] else f"FAILED ({r.certificate['failed']})"))


def _certificate(values: dict, checks):
    """A :class:`dobgen.hinf.certificate.Certificate` for a convex DO: the fields that mean something
    for it are given, the LMI-only ones are left neutral (None / NaN / empty)."""
    import dataclasses
    from dobgen.hinf import certificate as cm
    kw = {}
    for f in dataclasses.fields(cm.Certificate):
        t = str(f.type)
        if f.name in values:
            kw[f.name] = values[f.name]
        elif f.name == "verdicts" and hasattr(cm, "Check"):
            kw[f.name] = tuple(cm.Check(n, "yes" if ok else "no", d) for n, ok, d in checks)
        elif f.name == "checks":
            kw[f.name] = tuple(n for n, _, _ in checks)
        elif "None" in t:
            kw[f.name] = None
        elif t.startswith("tuple"):
            kw[f.name] = ()
        elif t.startswith("dict"):
            kw[f.name] = {}
        elif t.startswith("float"):
            kw[f.name] = float("nan")
        elif t.startswith("bool"):
            kw[f.name] = False
        elif t.startswith("int"):
            kw[f.name] = 0
        else:
            kw[f.name] = ""
    return cm.Certificate(**kw)


def _variants(spec):
    """Plant variants from the spec's population (helper F's dobgen.plant.population), nominal excluded."""
    if getattr(spec, "population", None) is None:
        return (), ()
    from dobgen.plant.population import members
    ms = [m for m in members(spec) if m.name != "nominal"]
    return tuple(m.P_d for m in ms), tuple(m.name for m in ms)


def convex_design(spec) -> "Design":
    """``design(spec)`` for synthesis.method = "convex": a :class:`dobgen.design.Design`
    whose DO (``synthesis.K``, ``sampled.K_d``) codegen consumes like any discrete design."""
    from dobgen.pipeline.design import Design, Sampled, design_pieces, disturbance_shaping, narrowband_checks
    from dobgen.hinf.genplant import close_loop, generalized_plant
    from dobgen.lti import hinf_norm
    from dobgen.loop.sampled import sampled_metrics, sensitivity_ratio_db
    from dobgen.hinf.lmi import Synthesis
    pm, ol, Wc, P_d, C_d, W_d, delay = design_pieces(spec)
    loop = running_loop(P_d, C_d, delay)
    if loop.spectral_radius() >= 1:
        raise DesignError(f"the sampled outer loop alone is unstable (spectral radius {loop.spectral_radius():.6f})")
    shaping = disturbance_shaping(spec)
    vs, names = _variants(spec)
    cs = spec.convex
    t0 = time.perf_counter()
    res, K = synthesize_convex(loop, cs, vs, shaping, tuple(p.w_rad_s for p in spec.weight.peaks),
                               spec.synthesis.solver, names, dset=spec_disturbance_set(spec))
    wall = time.perf_counter() - t0
    cert = res.certificate
    s0 = sampled_metrics(P_d, C_d, None, delay, shaping)
    s1 = sampled_metrics(P_d, C_d, K, delay, shaping)
    td = cert["time_domain"]
    sampled = Sampled(P_d, C_d, K, delay, shaping, s0, s1, sensitivity_ratio_db(P_d, C_d, K, delay), td,
                      narrowband_checks(spec, P_d, C_d, K, delay))
    # the paper's weighted cost of this DO (no LMI bound: the convex design does not minimize it)
    G = generalized_plant(P_d, C_d, W_d, bool(delay))
    Tzw = close_loop(G, K)
    hn, wpk = hinf_norm(Tzw) if Tzw.is_stable() else (float("inf"), float("nan"))
    poles = Tzw.poles()
    nan = float("nan")
    syn = Synthesis(K=K, gamma=float(hn), gamma_opt=float(hn), K_opt=None, regularized=False,
                    solver=f"{res.solver} (convex)", status=res.status, solve_time_s=wall,
                    min_eig_X=nan, min_eig_Y=nan, min_eig_XIY=nan, scaling_w0=1.0, tolerance=0.0,
                    gamma_relax=0.0, xy_margin=0.0)
    c = _certificate({
        "solver": syn.solver, "status": res.status, "lmi_tolerance": 0.0, "solve_time_s": wall,
        "gamma_opt": float(hn), "gamma": float(hn), "hinf_norm": float(hn), "hinf_norm_sweep": float(hn),
        "gamma_brl": None, "hinf_peak_hz": float(wpk / (2 * np.pi)) if np.isfinite(wpk) else float("inf"),
        "gamma_agrees": False, "brl_verdict": "not applicable (convex design)",
        "closed_loop_stable": bool(cert["closed_loop_stable"]), "spectral_abscissa": float(np.max(poles.real)),
        "spectral_radius": float(np.max(np.abs(poles))),
        "closed_loop_poles": tuple((float(p.real), float(p.imag)) for p in sorted(poles, key=lambda z: (z.real, z.imag))),
        "controller_max_pole_hz": float(np.max(np.abs(np.log(K.poles()))) * spec.sample_rate_hz / (2 * np.pi))
        if K.n else 0.0,
        "controller_max_pole_radius": float(np.max(np.abs(K.poles()))) if K.n else 0.0,
        "riccati_ran": False, "riccati_note": "not applicable: convex (Youla) design, see the convex certificate",
        "riccati_time_s": 0.0}, _cert_checks(cert))
    if not cert["all_met"]:
        raise DesignError(f"the convex DO fails its certificate: {cert['failed'] or 'time-domain check disagrees'}")
    return Design(spec, pm, ol, Wc, G, syn, c, None, None, None, sampled, None, convex=res)


# ---------------------------------------------------------------------------
# limit of performance of any design


def shipped_noise(P_d, C_d, K, delay) -> float:
    """Output-noise variance (S n, white n at the plant output) of the loop that runs with DO K."""
    from dobgen.loop.analysis import disturbance_loop
    from dobgen.loop.sampled import running_controller
    Cu = running_controller(C_d, K, delay)
    g = series(Cu, disturbance_loop(P_d, Cu))
    return output_variance(StateSpace(g.A, g.B, g.C, g.D + 1.0, g.dt))


def limit_of_performance(d, solver: str | None = None) -> dict:
    """The convex optimum of the PES for the shipped DO's own Ms and output noise, in the same
    loop, and the fraction of it the shipped DO achieves.

    The basis is the spec's (``[convex]``) plus the shipped DO's own Youla parameter, so the
    shipped DO is one of the candidates and the optimum is never worse than it.  With
    ``convex.objective = "disturbance_set"`` the figure is the disturbance set's PES variance
    (the objective the design minimized), else the plant-input PES."""
    from dobgen.convex.youla import q_from_do
    s = d.sampled
    loop = running_loop(s.P_d, s.C_d, s.delay)
    dset = spec_disturbance_set(d.spec) if d.spec.convex.objective == "disturbance_set" else None
    cs = replace(d.spec.convex, margin_db=0.0, weight_pes=1.0, weight_noise=0.0, narrowband_weight=0.0,
                 sensor_noise=0.0, mt_max_db=None, noise_cap_pct=None, pes_cap_pct=None, effort_delta_db=None,
                 effort_var_cap_pct=None, pes_3sigma_max=None, pes_3sigma_cap_pct=None,
                 rro_pp_max=None, nrpe_3sigma_max=None,
                 rejection=(), uncertainty=0.0, uncertainty_hf=None, uncertainty_corner_rad_s=0.0,
                 uncertainty_from_population=False, variant_ms_delta_db=None,
                 do_stability="verify")
    Qs = q_from_do(s.K_d, loop.G)
    if not Qs.is_stable():
        return {"error": "the shipped DO does not stabilize the loop that runs"}
    basis = make_basis(loop, cs).with_function(Qs, "the shipped DO's Q")
    prob = build_problem(loop, cs, (), s.shaping, basis=basis, dset=dset)
    ms = s.with_do.ms_db
    noise = shipped_noise(s.P_d, s.C_d, s.K_d, s.delay)
    b = Bounds(ms=10 ** (ms / 20), noise=noise * (1 + 1e-9))
    sol = solve(prob, cs, b, solver or d.spec.synthesis.solver)
    shipped = 100 * (s.with_do.pes_var / s.without.pes_var - 1)
    if dset is not None:
        from dobgen.loop.disturbances import pes_variance
        from dobgen.loop.sampled import running_controller
        shipped = 100 * (pes_variance(s.P_d, running_controller(s.C_d, s.K_d, s.delay), dset) / prob.dset.base - 1)
    out = {"figure": "PES" if dset is None else "disturbance-set PES variance", "ms_db": ms, "ms_change_db": ms - s.without.ms_db, "noise_change_pct": 100 * (noise / prob.base.noise - 1),
           "shipped_pes_change_pct": shipped, "basis": basis.note, "status": sol.status}
    if sol.theta is None:
        out["error"] = f"the convex problem at the shipped DO's Ms and noise is {sol.status}"
        return out
    opt = 100 * (sol.objective - 1)          # the objective's figure against the loop without the DO
    out["optimum_pes_change_pct"] = opt
    out["fraction_pct"] = 100 * shipped / opt if opt < 0 else float("nan")
    return out


# ---------------------------------------------------------------------------
# report


def _yn(ok: bool) -> str:
    return "yes" if ok else "NO"


def report_lines(d) -> list[str]:
    """The convex synthesis and its certificate (report.md) for a convex design."""
    r: ConvexResult = d.convex
    b, c = r.bounds, r.certificate
    cs = d.spec.convex
    bl = [f"Ms <= {b['ms_db']:.2f} dB (without the DO {b['ms_without_db']:.2f} dB)"]
    if b["mt_db"] is not None:
        bl.append(f"|T| <= {b['mt_db']:.2f} dB")
    if b["noise_cap_pct"] is not None:
        bl.append(f"output-noise variance {b['noise_cap_pct']:+.1f} % at most")
    if b["pes_cap_pct"] is not None:
        bl.append(f"PES variance {b['pes_cap_pct']:+.1f} % at most")
    if b["effort_delta_db"] is not None:
        bl.append(f"peak |K S| <= without the DO {b['effort_delta_db']:+.2f} dB")
    if b.get("effort_var_cap_pct") is not None:
        bl.append(f"variance of u under the plant-input disturbance {b['effort_var_cap_pct']:+.1f} % at most")
    if b.get("nrpe_3sigma_max") is not None:
        bl.append(f"NRPE 3-sigma (expected over the revolutions) <= {b['nrpe_3sigma_max']:.4g} (without the DO "
                  f"{c.get('nrpe_3sigma_without', float('nan')):.4g})")
    if b.get("rro_pp_max") is not None:
        bl.append(f"peak-to-peak steady-state runout error <= {b['rro_pp_max']:.4g} (without the DO "
                  f"{c.get('rro_pp_without', float('nan')):.4g})")
    if b.get("pes_3sigma_max") is not None:
        bl.append(f"PES 3-sigma under the disturbance set <= {b['pes_3sigma_max']:.4g} (without the DO "
                  f"{b['pes_3sigma_without']:.4g})")
    for x in b["rejection"]:
        bl.append(f"|S / S_0| <= {x['max_db']:.1f} dB at {x['freq_hz']:g} Hz")
    if b.get("uncertainty_hf") is not None:
        bl.append(f"robust Ms for a multiplicative uncertainty |delta| from {b['uncertainty']:g} to "
                  f"{b['uncertainty_hf']:g} (corner {b['uncertainty_corner_hz']:g} Hz) (|S| + Ms |delta| |T| <= Ms)")
    elif b["uncertainty"]:
        bl.append(f"robust Ms for a multiplicative uncertainty |delta| = {b['uncertainty']:g} "
                  "(|S| + Ms |delta| |T| <= Ms)")
    if b["variant_ms_db"]:
        bl.append(f"Ms on each of {len(b['variant_ms_db'])} population members <= its own Ms without the DO "
                  f"{cs.variant_ms_delta_db:+.2f} dB")
    ob = r.objective
    out = ["## Convex synthesis (Youla parameter of the loop that runs)", "",
           "Every add-on DO that keeps the loop that runs stable is K = Q (1 + G Q)^-1 with Q stable and G the "
           "map from the DO's output to the measurement in the closed outer loop (full ZOH plant, delay); every "
           "closed-loop map is affine in Q, so the problem below is convex and its optimum is the best DO in the "
           f"basis ({r.basis}, {r.n_params} coefficients).", "",
           f"- objective (`convex.objective = \"{ob['name']}\"`): {ob['description']} (exact discrete H2 of the "
           "affine maps)",
           "- hard bounds, in the loop that runs: " + "; ".join(bl),
           f"- solver {r.solver}: status `{r.status}`, {r.rounds} round(s) of grid refinement / re-linearization, "
           f"{r.grid_points} grid points; bounds tightened by {cs.margin_db:g} dB in the solve (room for the order "
           "reduction); solve time printed by the CLI",
           "- residuals at the full-order optimum (worst excess over the dense grid, dB; negative: inside): "
           + ", ".join(f"{k} {v:+.3f}" for k, v in r.residuals.items() if isinstance(v, float) and not k.endswith("_cap"))
           + "".join(f", {k} {100 * v:+.3f} %" for k, v in r.residuals.items()
                     if isinstance(v, float) and k.endswith("_cap"))
           + f"; solver iterations per round {r.residuals.get('solver_iterations')}",
           f"- full-order optimum: PES {r.optimum['pes_change_pct']:+.2f} %, output noise "
           f"{r.optimum['noise_change_pct']:+.2f} %"
           + (f", disturbance-set PES 3-sigma {ob['pes_3sigma_optimum']:.4g}" if "pes_3sigma_optimum" in ob else "")
           + " (affine maps)", "",
           f"### From Q to C_DO: order {r.K_full.n} -> **{r.order}**", "",
           "Balanced truncation of K, lowest order first; accepted when the DO and the loop are stable, Ms is "
           f"at most {REDUCE_MS_DB} dB and PES at most {100 * REDUCE_PES:g} % above the full order's, and every bound "
           f"holds on the dense grid (to {CHECK_TOL_DB} dB). Orders rejected by the screen show the peak of |S| on "
           "the grid; the others the exact loop figures.", "",
           "| order | dropped HSV | Ms (dB) | Ms loss (dB) | PES loss | accepted | reason |",
           "|---:|---:|---:|---:|---:|---|---|"]
    for s in r.reduction:
        out.append(f"| {s['order']} | {s['hsv_dropped']:.3g} | {s['ms_db']:.3f} | {s['ms_loss_db']:+.3f} | "
                   f"{s['pes_loss_pct']:+.2f} % | {_yn(s['accepted'])} | {s['reason']} |")
    out += ["", "### Certificate of the realized DO", ""]
    for name, ok, detail in _cert_checks(c):
        out.append(f"- {name}: **{_yn(ok)}** ({detail})")
    out += [f"- PES {c['pes_change_pct']:+.2f} %, output noise {c['noise_change_pct']:+.2f} %, Ms {c['ms_db']:.3f} dB "
            "(realized DO, loop that runs)"
            + (f"; disturbance-set PES 3-sigma {c['pes_3sigma']:.4g} (without the DO {c['pes_3sigma_without']:.4g}, "
               f"variance {c['dset_var_change_pct']:+.2f} %)" if "pes_3sigma" in c else "")
            + (f"; runout error peak-to-peak {c['rro_pp']:.4g} (without the DO {c['rro_pp_without']:.4g})"
               if "rro_pp" in c else "")
            + (f"; NRPE 3-sigma {c['nrpe_3sigma']:.4g} (without the DO {c['nrpe_3sigma_without']:.4g})"
               if "nrpe_3sigma" in c else ""),
            f"- the paper's weighted cost ||W (w - u_DO)||inf of this DO: {d.certificate.hinf_norm:.4f} (evaluated; "
            "the convex design does not minimize it)",
            f"- all checks passed: **{_yn(c['all_met'])}**", ""]
    if c.get("variants"):
        out += ["| member | stable | Ms with DO (dB) | bound (dB) | met |", "|---|---|---:|---:|---|"]
        for v in c["variants"]:
            bd = "-" if v["bound_db"] is None else f"{v['bound_db']:.3f}"
            out.append(f"| {v['name']} | {_yn(v['stable'])} | {v['ms_db']:.3f} | {bd} | {_yn(v['met'])} |")
        out.append("")
    return out


def limit_lines(d) -> list[str]:
    """'Limit of performance' (report.md) for any design."""
    out = ["## Limit of performance", ""]
    try:
        lp = limit_of_performance(d)
    except Exception as e:   # an informational section: it never stops a report
        return out + [f"Not computed: {type(e).__name__}: {e}", ""]
    if "error" in lp:
        return out + [f"Not computed: {lp['error']}.", ""]
    out += [f"At the shipped DO's own Ms ({lp['ms_db']:.2f} dB, {lp['ms_change_db']:+.2f} dB against the loop without "
            f"the DO) and output noise ({lp['noise_change_pct']:+.1f} %), the best {lp.get('figure', 'PES')} any DO "
            "in the basis "
            f"({lp['basis']}) reaches in the loop that runs is **{lp['optimum_pes_change_pct']:+.1f} %** (convex "
            f"optimum, `{lp['status']}`); the shipped DO gives {lp['shipped_pes_change_pct']:+.1f} %: "
            f"**{lp['fraction_pct']:.0f} %** of the attainable improvement.", ""]
    return out


def convex_baseline(d) -> list[tuple[str, StateSpace, str]]:
    """The convex DO as a row of ``dobgen design --compare``: the design's own for a convex
    design, else the convex DO for the spec's ``[convex]`` bounds in the same loop (certified
    in the frequency domain; no time-domain run).  Empty when that problem fails."""
    if d.convex is not None:
        r = d.convex
        return [(f"convex DO (Youla), this design", d.sampled.K_d,
                 f"order {r.order} of {r.K_full.n}, {r.basis}")]
    from dobgen.spec.parse import ConvexSpec
    s = d.sampled
    loop = running_loop(s.P_d, s.C_d, s.delay)
    vs, names = _variants(d.spec)
    cs = d.spec.convex
    if cs == ConvexSpec():   # no [convex] in the spec: the H-inf DO's own Ms and output noise as bounds
        n0, n1 = shipped_noise(s.P_d, s.C_d, None, s.delay), shipped_noise(s.P_d, s.C_d, s.K_d, s.delay)
        cs = replace(cs, ms_max_db=s.with_do.ms_db, ms_delta_db=None, noise_cap_pct=100 * (n1 / n0 - 1))
    try:
        r, K = synthesize_convex(loop, cs, vs, s.shaping, tuple(p.w_rad_s for p in d.spec.weight.peaks),
                                 d.spec.synthesis.solver, names, time_domain=False, dset=spec_disturbance_set(d.spec))
    except DesignError:
        return []
    b = r.bounds
    cap = f", noise cap {b['noise_cap_pct']:+.1f} %" if b["noise_cap_pct"] is not None else ""
    return [("convex DO (Youla)", K, f"order {r.order}, Ms <= {b['ms_db']:.2f} dB{cap}, {r.basis}")]
