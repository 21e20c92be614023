"""The loop that runs: plant ZOH at fs, discrete controllers, optional one-sample delay.

Frequency-domain figures (discrete margins, Ms, |S_with / S_without|, PES variance
by a discrete Lyapunov equation) and a time-domain simulation of the same loop,
stepped sample by sample, which is also the Python reference simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dobgen.balance import well_conditioned
from dobgen.loop.analysis import disturbance_loop
from dobgen.loop.figures import loop_figures
from dobgen.loop.outer import TARGET_TOL, discrete_outer_loop, loop_gain
from dobgen.lti import StateSpace, output_variance, parallel, series, siso

__all__ = [
    "PES_AGREE",
    "SIM_SAMPLES",
    "S_RATIO_HZ",
    "SampledMetrics",
    "loop_response",
    "loop_warnings",
    "multisine",
    "outer_targets_check",
    "pes_two_ways",
    "running_controller",
    "running_outer_form",
    "sampled_metrics",
    "sensitivity_ratio_db",
    "shaped_noise",
    "simulate_loop",
    "time_domain_check",
    "unit_delay",
]

SIM_SAMPLES = 2**17
S_RATIO_HZ = (1.0, 10.0, 100.0, 1000.0)


def unit_delay(dt: float) -> StateSpace:
    return StateSpace(np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), dt)


def running_controller(C_d: StateSpace, K_d: StateSpace | None, delay: int) -> StateSpace:
    """y[k] -> u applied at the plant input: (C_d - K_d), delayed by ``delay`` samples."""
    Cu = C_d if K_d is None else parallel(C_d, K_d, -1.0)
    for _ in range(delay):
        Cu = series(Cu, unit_delay(C_d.dt))
    return Cu


@dataclass(frozen=True)
class SampledMetrics:
    stable: bool
    spectral_radius: float
    fc_hz: float
    gm_db: float
    pm_deg: float
    fs_hz: float
    ms_db: float
    mt_db: float
    pes_var: float
    pes_rms: float
    ms_hz: float = float("nan")
    ms_check: dict = field(default_factory=dict, compare=False)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _conditioned(K: StateSpace | None) -> StateSpace | None:
    """The DO in a minimal balanced (or real Schur) realization: a realization with condition
    number 1e21 moved Ms by half a dB."""
    if K is None:
        return None
    return well_conditioned(K)[0]


def loop_response(P_d: StateSpace, C_d: StateSpace, K_d: StateSpace | None, delay: int):
    """L(e^jwT) from the separate factor responses: L = -P (C - K) z^-delay (independent of the
    assembled realization)."""

    def fn(w):
        w = np.asarray(w, float)
        cu = siso(C_d, w) - (siso(K_d, w) if K_d is not None else 0.0)
        return -siso(P_d, w) * cu * np.exp(-1j * w * P_d.dt * delay)

    return fn


def sampled_metrics(
    P_d: StateSpace,
    C_d: StateSpace,
    K_d: StateSpace | None,
    delay: int,
    shaping: StateSpace | None = None,
    *,
    condition: bool = True,
) -> SampledMetrics:
    """Figures of the loop that runs.  Ms is computed two ways (Hamiltonian H-inf norm of S,
    refined sweep of the product of the factor responses) and NaN when they disagree
    (``ms_check`` says so); the DO is put in a minimal balanced realization first."""
    if condition:
        K_d = _conditioned(K_d)
    Cu = running_controller(C_d, K_d, delay)
    T = disturbance_loop(P_d, Cu)
    if shaping is not None:
        T = series(shaping, T)
    rho = float(np.max(np.abs(T.poles())))
    st = rho < 1.0
    L = loop_gain(P_d, Cu)
    f = loop_figures(L, factors=loop_response(P_d, C_d, K_d, delay))
    if not st:  # margins of an unstable loop are not meaningful
        nan = float("nan")
        return SampledMetrics(
            False,
            rho,
            f.fc_hz,
            nan,
            nan,
            f.fs_hz,
            f.ms_db,
            nan,
            float("inf"),
            float("inf"),
            f.ms_hz,
            f.ms_check,
        )
    wg = np.linspace(2 * np.pi * 0.5, np.pi / P_d.dt * (1 - 1e-9), 4000)
    mt = float(20 * np.log10(np.max(np.abs(siso(P_d, wg) / (1 + siso(L, wg))))))
    var = output_variance(T)
    return SampledMetrics(
        st,
        rho,
        f.fc_hz,
        f.gm_db,
        f.pm_deg,
        f.fs_hz,
        f.ms_db,
        mt,
        var,
        float(np.sqrt(var)),
        f.ms_hz,
        f.ms_check,
    )


def sensitivity_ratio_db(P_d, C_d, K_d, delay, freqs_hz=S_RATIO_HZ) -> dict:
    """|S_with / S_without| in dB at the given frequencies below Nyquist (those at or above
    Nyquist are dropped: the sampled loop has no response there)."""
    nyq = 0.5 / P_d.dt
    freqs_hz = [f for f in freqs_hz if f < nyq]
    w = 2 * np.pi * np.asarray(freqs_hz, float)
    K_d = _conditioned(K_d)
    S0 = 1 / (1 + loop_response(P_d, C_d, None, delay)(w))
    S1 = 1 / (1 + loop_response(P_d, C_d, K_d, delay)(w))
    return {f"{f:g}": float(20 * np.log10(abs(a / b))) for f, a, b in zip(freqs_hz, S1, S0)}


PES_AGREE = 0.02  # frequency- vs time-domain PES variance (relative)


def pes_two_ways(without: SampledMetrics, with_do: SampledMetrics, td: dict) -> dict:
    """Verdict on the PES figures: the closed loop's impulse-response energy against the
    sample-by-sample simulation (multisine, exact Riemann sum of the output spectrum)."""
    e0 = td["var_without"] / without.pes_var - 1
    e1 = td["var_with"] / with_do.pes_var - 1
    ok = abs(e0) <= PES_AGREE and abs(e1) <= PES_AGREE
    return {
        "verdict": "yes" if ok else "not established",
        "error_without_pct": 100 * e0,
        "error_with_pct": 100 * e1,
        "detail": f"impulse-response energy vs time-domain simulation: {100 * e0:+.2f} % without "
        "the DO, "
        f"{100 * e1:+.2f} % with it (limit {100 * PES_AGREE:g} %)",
    }


def simulate_loop(
    P_d: StateSpace,
    C_d: StateSpace,
    K_d: StateSpace | None,
    delay: int,
    w: np.ndarray,
    do_on: np.ndarray | None = None,
) -> dict:
    """Simulate the loop: y = P x, u_C = C y, u_DO = K y, u = u_C - en u_DO, plant input
    w + u (applied ``delay`` samples later).  Returns y, u traces.

    The recursion is written out here from the blocks (not taken from the state-space loop
    the frequency-domain figures use), so the two are independent computations.  With the DO
    always on or always off the loop is time-invariant and is stepped ``_BLOCK`` samples at a
    time (the exact lifted recursion: outputs of a block from its initial state and inputs by
    the block's Markov matrix); a DO switched during the run is stepped sample by sample.
    """
    w = np.asarray(w, float)
    if do_on is not None:
        en = np.asarray(do_on, bool)
        if en.all() or not en.any():
            K_d = K_d if en.all() else None
        else:
            return _simulate_stepwise(P_d, C_d, K_d, delay, w, en)
    A, B, Cy, Cu = _loop_recursion(P_d, C_d, K_d, delay)
    return _simulate_blocks(A, B, np.vstack([Cy, Cu]), w)


def _loop_recursion(P_d, C_d, K_d, delay):
    """State z = [x_P, x_C, x_K, pending u]: z+ = A z + B w, y = Cy z, u = Cu z."""
    n_p, n_c = P_d.n, C_d.n
    n_k = K_d.n if K_d is not None else 0
    n_d = 1 if delay else 0
    n = n_p + n_c + n_k + n_d
    ip, ic, ik = slice(0, n_p), slice(n_p, n_p + n_c), slice(n_p + n_c, n_p + n_c + n_k)
    Cp = P_d.C[0]
    Cy = np.zeros(n)
    Cy[ip] = Cp
    Cu = np.zeros(n)  # u = Cc xc + Dc y - (Ck xk + Dk y)
    Cu[ic] = C_d.C[0]
    Cu[ip] += C_d.D[0, 0] * Cp
    if K_d is not None:
        Cu[ik] -= K_d.C[0]
        Cu[ip] -= K_d.D[0, 0] * Cp
    A = np.zeros((n, n))
    A[ic, ic] = C_d.A
    A[ic, ip] = np.outer(C_d.B[:, 0], Cp)
    if K_d is not None:
        A[ik, ik] = K_d.A
        A[ik, ip] = np.outer(K_d.B[:, 0], Cp)
    A[ip, ip] = P_d.A
    Bp = P_d.B[:, 0]
    if n_d:
        A[ip, n - 1] = Bp  # the plant gets the pending command
        A[n - 1, :] = Cu  # pending+ = u
    else:
        A[ip, :] += np.outer(Bp, Cu)
    B = np.zeros(n)
    B[ip] = Bp
    return A, B, Cy, Cu


_BLOCK = 256


def _simulate_blocks(A, B, C, w):
    """Outputs C z_k of z+ = A z + B w_k, z_0 = 0, computed a block of L samples at a time:
    Y_block = O z_start + T W_block, z_end = A^L z_start + R W_block (O: C A^i, T: the
    lower-triangular Toeplitz matrix of the Markov parameters C A^(i-1-j) B, R: A^(L-1-j) B)."""
    N = len(w)
    L = min(_BLOCK, max(N, 1))
    n, m = A.shape[0], C.shape[0]
    O = np.empty((L, m, n))
    P = np.eye(n)
    for i in range(L):  # O[i] = C A^i
        O[i] = C @ P
        P = A @ P
    AL = P
    R = np.empty((n, L))
    v = B.copy()
    for j in range(L - 1, -1, -1):  # R[:, j] = A^(L-1-j) B
        R[:, j] = v
        v = A @ v
    h = np.einsum("imn,n->im", O, B)  # h[i] = C A^i B
    T = np.zeros((L, L, m))
    for i in range(1, L):
        T[i, :i] = h[i - 1 :: -1][:i]
    nb = -(-N // L)
    W = np.zeros(nb * L)
    W[:N] = w
    W = W.reshape(nb, L)
    Z = np.empty((nb, n))
    z = np.zeros(n)
    for b in range(nb):
        Z[b] = z
        z = AL @ z + R @ W[b]
    Y = Z @ O.reshape(L * m, n).T + W @ T.transpose(1, 0, 2).reshape(L, L * m)
    Y = Y.reshape(nb * L, m)[:N]
    return {"y": Y[:, 0].copy(), "u": Y[:, 1].copy()}


def _simulate_stepwise(P_d, C_d, K_d, delay, w, en):
    """The same loop stepped sample by sample (a DO switched on or off during the run)."""
    N = len(w)
    xp = np.zeros(P_d.n)
    xc = np.zeros(C_d.n)
    xk = np.zeros(K_d.n) if K_d is not None else np.zeros(0)
    Ap, Bp, Cp = P_d.A, P_d.B[:, 0], P_d.C[0]
    Ac, Bc, Cc, Dc = C_d.A, C_d.B[:, 0], C_d.C[0], C_d.D[0, 0]
    if K_d is not None:
        Ak, Bk, Ck, Dk = K_d.A, K_d.B[:, 0], K_d.C[0], K_d.D[0, 0]
    y = np.zeros(N)
    u = np.zeros(N)
    pending = 0.0
    for k in range(N):
        yk = Cp @ xp
        uc = Cc @ xc + Dc * yk
        ud = (Ck @ xk + Dk * yk) if K_d is not None else 0.0
        uk = uc - ud if en[k] else uc
        xc = Ac @ xc + Bc * yk
        if K_d is not None:
            xk = Ak @ xk + Bk * yk
        applied = pending if delay else uk
        pending = uk
        xp = Ap @ xp + Bp * (w[k] + applied)
        y[k], u[k] = yk, uk
    return {"y": y, "u": u}


def shaped_noise(shaping: StateSpace | None, N: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(N)
    if shaping is None:
        return e
    from scipy.signal import dlsim

    _, yy, _ = dlsim((shaping.A, shaping.B, shaping.C, shaping.D, shaping.dt), e)
    return yy[:, 0]


def multisine(N: int, seed: int = 1) -> np.ndarray:
    """Random-phase multisine of period N with a flat amplitude spectrum and unit variance.

    It is white in the sense that matters here (every FFT bin carries the same power), but
    its sample variance over one period has no statistical error: in steady state the
    output variance is the exact Riemann sum of the output PSD over N bins.
    """
    rng = np.random.default_rng(seed)
    k = N // 2 + 1
    X = np.exp(2j * np.pi * rng.random(k))
    X[0] = 0.0
    if N % 2 == 0:
        X[-1] = 1.0
    x = np.fft.irfft(X, N)
    return x / np.std(x)


def time_domain_check(P_d, C_d, K_d, delay, shaping=None, N: int = SIM_SAMPLES) -> dict:
    """PES variance ratio (with / without DO) from a sample-by-sample simulation of the loop.

    Input: a random-phase multisine of period N = 2^17 (through the disturbance filter when
    the spec has one), run for two periods; the variance is taken over the second period,
    after the transients.
    """
    e = multisine(N)
    w = np.concatenate([e, e, e])
    if shaping is not None:
        from scipy.signal import dlsim

        _, yy, _ = dlsim((shaping.A, shaping.B, shaping.C, shaping.D, shaping.dt), w)
        w = yy[:, 0]
    w = w[N:]  # the filter's own transient is gone after one period
    last = slice(N, 2 * N)
    v0 = np.var(simulate_loop(P_d, C_d, None, delay, w)["y"][last])
    v1 = np.var(simulate_loop(P_d, C_d, K_d, delay, w)["y"][last])
    return {
        "samples": 2 * N,
        "period": N,
        "input": "random-phase multisine",
        "var_without": float(v0),
        "var_with": float(v1),
        "ratio": float(v1 / v0),
    }


def outer_targets_check(ol_spec, s0: SampledMetrics) -> dict | None:
    """The outer-loop targets (method = "targets", met on the continuous loop by the search)
    checked on the loop that runs: the sampled outer loop alone."""
    if getattr(ol_spec, "method", None) != "targets":
        return None
    want = {
        "fc_hz": ol_spec.crossover_rad_s / (2 * np.pi),
        "gm_db": ol_spec.gain_margin_db,
        "pm_deg": ol_spec.phase_margin_deg,
        "ms_db": ol_spec.sensitivity_peak_db,
    }
    want = {k: v for k, v in want.items() if v is not None}  # GM and Ms targets are optional
    got = {"fc_hz": s0.fc_hz, "gm_db": s0.gm_db, "pm_deg": s0.pm_deg, "ms_db": s0.ms_db}
    tol = {
        "fc_hz": TARGET_TOL["fc_rel"] * want["fc_hz"],
        "gm_db": TARGET_TOL["gm_db"],
        "pm_deg": TARGET_TOL["pm_deg"],
        "ms_db": TARGET_TOL["ms_db"],
    }
    # margins may exceed their target, Ms may be below it; fc must match
    miss = []
    for k in want:
        g, w, t = got[k], want[k], tol[k]
        bad = (
            (not np.isfinite(g))
            or (k == "fc_hz" and abs(g - w) > t)
            or (k in ("gm_db", "pm_deg") and g < w - t)
            or (k == "ms_db" and g > w + t)
        )
        if bad:
            miss.append(k)
    units = {"fc_hz": "Hz", "gm_db": "dB", "pm_deg": "deg", "ms_db": "dB"}
    names = {"fc_hz": "fc", "gm_db": "GM", "pm_deg": "PM", "ms_db": "Ms"}
    detail = ", ".join(f"{names[k]} {got[k]:.2f} {units[k]} (target {want[k]:.2f})" for k in want)
    return {
        "verdict": "met" if not miss else "not met",
        "missed": miss,
        "sampled": got,
        "targets": want,
        "detail": "outer loop alone, loop that runs: " + detail,
    }


def loop_warnings(s0: SampledMetrics, s1: SampledMetrics, checks: dict) -> tuple[str, ...]:
    """What the report must say loudly about the loop that runs."""
    out = []
    if s1.pes_var > s0.pes_var:
        out.append(
            "the DO makes the loop that runs worse: PES variance "
            f"{100 * (s1.pes_var / s0.pes_var - 1):+.2f} % "
            "with the DO"
        )
    for key, label in (("ms_without", "without the DO"), ("ms_with", "with the DO")):
        c = checks.get(key, {})
        if c.get("verdict") not in (None, "yes"):
            out.append(f"Ms {label} is not established: {c.get('detail', '')}")
    if checks.get("pes", {}).get("verdict") not in (None, "yes"):
        out.append(f"PES variance not established: {checks['pes']['detail']}")
    ot = checks.get("outer_targets")
    if ot and ot["verdict"] != "met":
        out.append(
            "outer-loop targets met on the continuous loop are not met on the loop that runs: "
            + ot["detail"]
        )
    return tuple(out)


def running_outer_form(
    requested: str, ol, Pn: StateSpace, fs: float, delay: int, C_d: StateSpace
) -> dict:
    """The outer-loop form by what runs: with a one-sample delay the ``current`` estimator has no
    current measurement to use and reduces to the ``prediction`` estimator (their responses agree
    to rounding); the label then names the prediction form."""
    out = {"requested": requested, "running": requested, "detail": ""}
    if requested != "current" or not delay:
        return out
    Cp = discrete_outer_loop(ol, Pn, fs, "prediction", delay)
    w = np.geomspace(2 * np.pi * 0.1, np.pi * fs * (1 - 1e-9), 400)
    a, b = siso(C_d, w), siso(Cp, w)
    dev = float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
    if dev < 1e-6:
        out["running"] = "prediction"
        out["detail"] = (
            f"with a {delay}-sample computation delay the current estimator is the prediction "
            f"estimator (responses agree to {dev:.1g})"
        )
    return out
