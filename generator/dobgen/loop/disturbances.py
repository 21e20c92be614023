"""Disturbances of the loop that runs and the HDD figures of merit.

Signals (discrete, at the spec's sample rate; ``Cu`` is the running controller y_m -> u
of :func:`dobgen.loop.sampled.running_controller`, which carries the delay and the DO):

    plant input     = w + u                      (w: force noise, through its shaping filter)
    position error  e = P_d (plant input) + d    (d: output disturbance: flutter, runout)
    measurement     y_m = e + n                  (n: sensor noise), u = Cu y_m

The figure of merit is the true position error e.  Each stochastic disturbance is a
:class:`Channel`: unit-variance white noise through a discrete shaping filter, entering at
an :class:`Entry` (plant input, output, sensor).  The exact stationary variance of e is the
sum over the channels of the H2 norms of (entry map x shaping filter).  The repeatable
runout (RRO) is a deterministic sequence, periodic with one revolution
(``sectors_per_rev`` samples): its steady-state error is computed exactly from the DFT of
one revolution and the sensitivity at the harmonics.  By simulation of the same loop over
``revolutions`` revolutions: PES 3-sigma, RPE (per-sector mean over the revolutions, peak to
peak) and NRPE (3-sigma of what is left); the expected NRPE over those revolutions is also
exact (:func:`nrpe_variance`: the per-sector mean removes part of the stochastic variance,
computed from the autocorrelation at whole revolutions).

Contract for synthesis (convex and H-infinity weight search): :func:`channels` gives the
stochastic disturbances; ``entry.youla`` names the map of the Youla running loop
(:mod:`dobgen.convex.youla`, inputs [w, n, v], outputs [y, y_m, u]) that takes the channel to the
position error: force -> (y, w), output disturbance -> (y_m, n), sensor noise -> (y, n).
The PES variance objective is sum_i || T_{entry_i} F_i ||_2^2 with F_i = ``channel.shaping``;
:func:`runout_sequence` gives the periodic runout, whose error is S at its harmonics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.loop.running import disturbance_shaping
from dobgen.lti import StateSpace, c2d, output_variance, series, siso, tf2ss
from dobgen.spec.schema import DisturbanceSetSpec, Spec

__all__ = [
    "Channel",
    "DisturbanceSet",
    "Entry",
    "Figures",
    "INPUT",
    "OUTPUT",
    "SENSOR",
    "SIM_SAMPLES",
    "disturbance_set",
    "error_loop",
    "figures",
    "flutter_filter",
    "impulse_response",
    "nrpe_variance",
    "pes_variance",
    "runout_error",
    "runout_sequence",
    "shaping_filters",
    "simulate",
]

SIM_SAMPLES = 2**13  # without rotation: samples of the PES 3-sigma simulation

# ---------------------------------------------------------------------------
# where a disturbance enters


@dataclass(frozen=True)
class Entry:
    """A disturbance entry point and the closed-loop map from it to the position error e."""

    name: str  # "input" | "output" | "sensor"
    column: int  # column of :func:`error_loop`'s input [w, d, n]
    youla: tuple[str, str]  # (output, input) of the Youla running loop

    def closed_loop(self, P_d: StateSpace, Cu: StateSpace) -> StateSpace:
        g = error_loop(P_d, Cu)
        return StateSpace(g.A, g.B[:, [self.column]], g.C, g.D[:, [self.column]], g.dt)


INPUT = Entry("input", 0, ("y", "w"))
OUTPUT = Entry("output", 1, ("y_m", "n"))
SENSOR = Entry("sensor", 2, ("y", "n"))


def error_loop(P_d: StateSpace, Cu: StateSpace) -> StateSpace:
    """The loop that runs, inputs [w, d, n] (plant input, output, sensor), output e."""
    Ap, Bp, Cp = P_d.A, P_d.B, P_d.C
    A = np.block([[Ap + Bp @ Cu.D @ Cp, Bp @ Cu.C], [Cu.B @ Cp, Cu.A]])
    Bm = np.vstack([Bp @ Cu.D, Cu.B])  # how the measurement y_m enters
    B = np.hstack([np.vstack([Bp, np.zeros((Cu.n, 1))]), Bm, Bm])
    C = np.hstack([Cp, np.zeros((1, Cu.n))])
    return StateSpace(A, B, C, np.array([[0.0, 1.0, 0.0]]), P_d.dt)


@dataclass(frozen=True, eq=False)
class Channel:
    """Unit white noise through ``shaping`` (discrete, 1x1), entering at ``entry``."""

    name: str
    entry: Entry
    shaping: StateSpace


@dataclass(frozen=True, eq=False)
class DisturbanceSet:
    channels: tuple[Channel, ...]
    runout: np.ndarray | None  # one revolution of repeatable runout at the output (or None)
    sectors_per_rev: int  # 0: no rotation
    revolutions: int
    seed: int


def _gain(k: float, dt: float) -> StateSpace:
    return StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[k]]), dt)


def flutter_filter(w: float, zeta: float, amplitude: float, fs: float) -> StateSpace:
    """Second-order band-pass 2 zeta w s / (s^2 + 2 zeta w s + w^2), ZOH at fs, scaled so that
    its output has standard deviation ``amplitude`` under unit white noise (exactly)."""
    g = c2d(tf2ss([2 * zeta * w, 0.0], [1.0, 2 * zeta * w, w * w]), fs, "zoh")
    k = amplitude / np.sqrt(output_variance(g))
    return StateSpace(g.A, g.B, k * g.C, k * g.D, g.dt)


def runout_sequence(ds: DisturbanceSetSpec) -> np.ndarray | None:
    """One revolution (``sectors_per_rev`` samples) of repeatable runout, or None."""
    if not ds.runout_harmonics and not ds.runout_sequence:
        return None
    n = ds.sectors_per_rev
    k = np.arange(n)
    r = np.array(ds.runout_sequence, float) if ds.runout_sequence else np.zeros(n)
    for h, a, ph in ds.runout_harmonics:
        r = r + a * np.cos(2 * np.pi * h * k / n + np.radians(ph))
    return r


def disturbance_set(spec: Spec) -> DisturbanceSet:
    """The spec's ``[disturbance_set]``; without one, the spec's plant-input disturbance alone
    (unit white noise, or through the ``[disturbance]`` low-pass), as in ``Design.sampled``."""
    fs = spec.sample_rate_hz
    dt = 1.0 / fs
    ds = spec.disturbance_set
    if ds is None:
        sh = disturbance_shaping(spec)
        return DisturbanceSet(
            (Channel("force noise", INPUT, sh if sh is not None else _gain(1.0, dt)),),
            None,
            0,
            50,
            1,
        )
    ch = []
    if ds.force_noise > 0:
        ch.append(Channel("force noise", INPUT, _gain(ds.force_noise, dt)))
    if ds.sensor_noise > 0:
        ch.append(Channel("sensor noise", SENSOR, _gain(ds.sensor_noise, dt)))
    for f in ds.flutter:
        if f.amplitude > 0:
            ch.append(
                Channel(
                    f"flutter {f.w_rad_s / 2 / np.pi:g} Hz",
                    OUTPUT,
                    flutter_filter(f.w_rad_s, f.zeta, f.amplitude, fs),
                )
            )
    return DisturbanceSet(
        tuple(ch), runout_sequence(ds), ds.sectors_per_rev, ds.revolutions, ds.seed
    )


def shaping_filters(spec: Spec) -> tuple[Channel, ...]:
    """The synthesis contract: the stochastic channels (see the module docstring)."""
    return disturbance_set(spec).channels


# ---------------------------------------------------------------------------
# figures


@dataclass(frozen=True)
class Figures:
    """PES figures of one loop under a disturbance set (NaN where not applicable)."""

    stable: bool
    pes_var_exact: float  # stationary variance of e from the stochastic channels (exact)
    channel_var: tuple[float, ...]
    rro_pp_exact: float  # steady-state peak-to-peak error of the runout (exact, DFT)
    rro_var_exact: float
    pes_3sigma_exact: float  # 3 sqrt(stochastic + runout variance)
    pes_3sigma_sim: float
    rpe_pp_sim: float
    nrpe_3sigma_sim: float
    nrpe_3sigma_exact: (
        float  # 3 sqrt(expected NRPE variance over the revolutions; stationary without rotation)
    )

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["channel_var"] = list(self.channel_var)
        return d


def _periodic_error(P_d, Cu, r: np.ndarray) -> np.ndarray:
    """Steady-state e for the periodic output disturbance r (one period), by the DFT."""
    n = len(r)
    R = np.fft.rfft(r)
    w = 2 * np.pi * np.arange(len(R)) / (n * P_d.dt)
    S = siso(OUTPUT.closed_loop(P_d, Cu), w)
    return np.fft.irfft(R * S, n)


def _noise(ds: DisturbanceSet, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(ds.seed)
    return [rng.standard_normal(n) for _ in ds.channels]


def _filter(g: StateSpace, x: np.ndarray) -> np.ndarray:
    if g.n == 0:
        return g.D[0, 0] * x
    from scipy.signal import dlsim

    return dlsim((g.A, g.B, g.C, g.D, g.dt), x)[1][:, 0]


def simulate(
    P_d: StateSpace, Cu: StateSpace, ds: DisturbanceSet, samples: int, warmup: int = 2048
) -> np.ndarray:
    """Position error e over ``samples`` samples after ``warmup`` samples (a whole number of
    revolutions when the disk rotates), stepping the loop sample by sample with every
    disturbance applied together."""
    if ds.sectors_per_rev:
        warmup = -(-warmup // ds.sectors_per_rev) * ds.sectors_per_rev
    n = samples + warmup
    inp = np.zeros((n, 3))
    for c, e in zip(ds.channels, _noise(ds, n)):
        inp[:, c.entry.column] += _filter(c.shaping, e)
    if ds.runout is not None:
        inp[:, OUTPUT.column] += np.resize(ds.runout, n)
    g = error_loop(P_d, Cu)
    from scipy.signal import dlsim

    return dlsim((g.A, g.B, g.C, g.D, g.dt), inp)[1][warmup:, 0]


def impulse_response(g: StateSpace, rel: float = 1e-12, max_steps: int = 1_000_000) -> np.ndarray:
    """h[k] of a stable SISO discrete system, until its state has decayed by ``rel``."""
    x = g.B[:, 0].copy()
    h = [float(g.D[0, 0])]
    peak = float(np.max(np.abs(x))) if g.n else 0.0
    for k in range(max_steps):
        if not g.n:
            break
        h.append(float(g.C[0] @ x))
        x = g.A @ x
        m = float(np.max(np.abs(x)))
        peak = max(peak, m)
        if k > 50 and m <= rel * peak:
            break
    return np.array(h)


def nrpe_variance(P_d: StateSpace, Cu: StateSpace, ds: DisturbanceSet) -> float:
    """Expected NRPE variance of ``revolutions`` x ``sectors_per_rev`` samples: the stationary
    variance less that of the per-sector mean over the revolutions,
    sigma^2 - (1/R) sum_{|k| < R} (1 - |k|/R) r(k N), r the autocorrelation of the stochastic
    error (exact, from the impulse responses of each channel; the runout cancels exactly)."""
    R, N = ds.revolutions, ds.sectors_per_rev
    total = 0.0
    for c in ds.channels:
        h = impulse_response(series(c.shaping, c.entry.closed_loop(P_d, Cu)))
        r = [float(h[: len(h) - k * N] @ h[k * N :]) if k * N < len(h) else 0.0 for k in range(R)]
        total += r[0] - (r[0] + 2 * sum((1 - k / R) * r[k] for k in range(1, R))) / R
    return total


def runout_error(P_d: StateSpace, Cu: StateSpace, ds: DisturbanceSet) -> np.ndarray:
    """Steady-state position error of the repeatable runout over one revolution (exact, DFT);
    its peak-to-peak is ``Figures.rro_pp_exact``."""
    return _periodic_error(P_d, Cu, ds.runout)


def pes_variance(P_d: StateSpace, Cu: StateSpace, ds: DisturbanceSet) -> float:
    """Exact stationary variance of e under the whole set: the stochastic channels (H2) plus the
    mean square of the steady-state runout error; (pes_3sigma_exact / 3)^2 of :func:`figures`
    (inf when the loop is unstable)."""
    if not error_loop(P_d, Cu).is_stable():
        return float("inf")
    var = sum(output_variance(series(c.shaping, c.entry.closed_loop(P_d, Cu))) for c in ds.channels)
    if ds.runout is not None:
        var += float(np.mean(_periodic_error(P_d, Cu, ds.runout) ** 2))
    return float(var)


def figures(
    P_d: StateSpace, Cu: StateSpace, ds: DisturbanceSet, simulate_too: bool = True
) -> Figures:
    g = error_loop(P_d, Cu)
    nan = float("nan")
    if not g.is_stable():
        inf = float("inf")
        return Figures(
            False, inf, tuple(inf for _ in ds.channels), inf, inf, inf, inf, inf, inf, inf
        )
    cv = tuple(
        output_variance(series(c.shaping, c.entry.closed_loop(P_d, Cu))) for c in ds.channels
    )
    var = float(sum(cv))
    rpp = rvar = 0.0
    if ds.runout is not None:
        er = _periodic_error(P_d, Cu, ds.runout)
        rpp, rvar = float(np.ptp(er)), float(np.mean(er**2))
    p3s = r3 = n3 = nan
    if simulate_too:
        sec = ds.sectors_per_rev
        samples = ds.revolutions * sec if sec else SIM_SAMPLES
        e = simulate(P_d, Cu, ds, samples)
        p3s = 3 * float(np.sqrt(np.mean(e**2)))
        if sec:
            rev = e.reshape(ds.revolutions, sec)
            rpe = rev.mean(axis=0)
            r3 = float(np.ptp(rpe))
            n3 = 3 * float(np.std(rev - rpe[None, :]))
    nvar = nrpe_variance(P_d, Cu, ds) if ds.sectors_per_rev else var
    return Figures(
        True,
        var,
        cv,
        rpp,
        rvar,
        3 * float(np.sqrt(var + rvar)),
        p3s,
        r3,
        n3,
        3 * float(np.sqrt(max(nvar, 0.0))),
    )
