"""Figures of a design (paper Figs. 3, 5-9) as matplotlib figures; saving them is the caller's job.

No backend is selected and pyplot is not used: the figures are plain
:class:`matplotlib.figure.Figure` objects, shown inline by Jupyter, saved by
:func:`make_plots` (the CLI) with deterministic metadata (byte-identical PNGs).
matplotlib is the ``dobgen[plots]`` extra.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dobgen.errors import MissingExtra
from dobgen.loop.analysis import controller_with_do, disturbance_loop
from dobgen.loop.outer import loop_gain
from dobgen.loop.sampled import running_controller, unit_delay
from dobgen.lti import scale_io, series, siso
from dobgen.pipeline.design import Design
from dobgen.plant.frd import load_frd

__all__ = [
    "figures",
    "make_plots",
]

_META = {"Software": None}  # keep PNGs byte-identical across runs


def _figure(*args, **kw):
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise MissingExtra("plots", "matplotlib", "plots") from None
    fig = Figure(figsize=kw.pop("figsize", (7, 4)))
    axes = fig.subplots(*args, **kw)
    return fig, axes


def _db(x):
    return 20 * np.log10(np.abs(x))


def figures(d: Design) -> dict:
    """The design's figures, by file name.

    Parameters
    ----------
    d : Design

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        ``weights.png`` (Fig. 3), ``open_loops.png`` (Bode of the loops, Fig. 5),
        ``nyquist.png`` (Fig. 6), ``sensitivity.png`` (Fig. 7), ``torque.png`` (Fig. 8),
        ``pes.png`` (Fig. 9); with a measured plant (``plant.frd``) also ``plant_fit.png``
        (data against the fitted model, and the fit error per frequency).
    """
    sd = d.sampled
    if d.with_do is not None:  # continuous design: the paper's continuous loops
        f = np.geomspace(1, 5e4, 3000)
        P, C, K = d.plant.P, d.outer.C, d.do.K
        where = "continuous loop"
    else:  # discrete design: the loop that runs, up to Nyquist
        f = np.geomspace(1, d.spec.sample_rate_hz / 2 * 0.999, 3000)
        P, C, K = sd.P_d, running_controller(sd.C_d, None, sd.delay), sd.K_d
        if sd.delay:
            K = series(K, unit_delay(K.dt))
        where = f"sampled loop, delay {sd.delay}"
    w = 2 * np.pi * f
    Cu0 = controller_with_do(C, None)
    Cu1 = controller_with_do(C, K)
    L0, L1 = siso(loop_gain(P, Cu0), w), siso(loop_gain(P, Cu1), w)
    Ldo = siso(loop_gain(P, scale_io(K, -1.0)), w)  # u = -u_DO alone
    Pw = siso(P, w)
    figs = {}

    fig, ax = _figure(figsize=(7, 4))
    Ww = siso(d.W, w)
    ax.semilogx(f, _db(1 / Ww), "r", label="1/W")
    ax.semilogx(f, _db(Ww), "b--", label="W")
    ax.set(xlabel="frequency (Hz)", ylabel="dB", title="Weight (Fig. 3)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    figs["weights.png"] = fig

    fig, (a1, a2) = _figure(2, 1, figsize=(7, 6), sharex=True)
    for L, st, lab in ((Ldo, "b-.", "inner (DO)"), (L0, "m--", "outer (C)"), (L1, "r", "combined")):
        a1.semilogx(f, _db(L), st, label=lab)
        a2.semilogx(f, np.degrees(np.angle(L)), st)
    a1.axhline(0, color="k", lw=0.5)
    a1.set(ylabel="magnitude (dB)", title=f"Open loops (Fig. 5), {where}")
    a2.set(xlabel="frequency (Hz)", ylabel="phase (deg)")
    a1.legend()
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    figs["open_loops.png"] = fig

    figs["nyquist.png"] = _nyquist(d, L0, L1)

    for name, y0, y1, title in (
        ("sensitivity.png", 1 / (1 + L0), 1 / (1 + L1), "Sensitivity (Fig. 7)"),
        ("torque.png", Pw / (1 + L0), Pw / (1 + L1), "Torque function P/(1+L) (Fig. 8)"),
    ):
        fig, ax = _figure(figsize=(7, 4))
        ax.semilogx(f, _db(y0), "m--", label="without DO")
        ax.semilogx(f, _db(y1), "r", label="with DO")
        ax.set(xlabel="frequency (Hz)", ylabel="dB", title=title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        figs[name] = fig

    figs["pes.png"] = _pes(d)
    if d.frd_check:
        figs["plant_fit.png"] = _plant_fit(d)
    return figs


def _nyquist(d: Design, L0, L1):
    """Nyquist of the outer and the combined loop with their Ms circles (Fig. 6)."""
    sd = d.sampled
    fig, ax = _figure(figsize=(6, 6))
    ms = (
        (d.without.figures.ms_db, d.with_do.figures.ms_db)
        if d.with_do is not None
        else (sd.without.ms_db, sd.with_do.ms_db)
    )
    for L, st, lab, m in ((L0, "m--", "outer", ms[0]), (L1, "r", "combined", ms[1])):
        ax.plot(L.real, L.imag, st, label=lab)
        r = 10 ** (-m / 20)
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(-1 + r * np.cos(t), r * np.sin(t), st, lw=0.7)
    ax.plot([-1], [0], "k+")
    ax.set(xlim=(-3, 1), ylim=(-2, 2), aspect="equal", title="Nyquist with Ms circles (Fig. 6)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return fig


def _pes(d: Design):
    """PSD and accumulated variance of the PES of the loop that runs (Fig. 9)."""
    sd = d.sampled
    fs = d.spec.sample_rate_hz
    fd = np.linspace(fs / 2 / 2000, fs / 2, 2000)
    fig, (a1, a2) = _figure(2, 1, figsize=(7, 6), sharex=True)
    for K_, st, lab in ((None, "m--", "without DO"), (sd.K_d, "r", "with DO")):
        Td = disturbance_loop(sd.P_d, running_controller(sd.C_d, K_, sd.delay))
        if sd.shaping is not None:
            Td = series(sd.shaping, Td)
        H = siso(Td, 2 * np.pi * fd)
        psd = np.abs(H) ** 2 * 2 / fs  # one-sided PSD of y for unit-variance white input
        a1.semilogy(fd, psd, st, label=lab)
        a2.plot(fd, np.cumsum(psd) * (fd[1] - fd[0]), st, label=lab)
    a1.set(
        ylabel="PSD (unit^2/Hz)",
        title="PES of the loop that runs, disturbance at the plant input (Fig. 9)",
    )
    a2.set(xlabel="frequency (Hz)", ylabel="accumulated PES variance")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend()
    return fig


def _plant_fit(d: Design):
    """Measured plant response against the fitted model, and the fit's relative error per
    frequency."""
    frd = load_frd(d.spec.plant_frd.path)
    Hm = siso(d.plant.P, frd.w)
    fig, (a1, a2, a3) = _figure(3, 1, figsize=(7, 8), sharex=True)
    a1.semilogx(frd.f_hz, _db(frd.H), "k.", ms=2, label="measured")
    a1.semilogx(frd.f_hz, _db(Hm), "r", lw=1, label=f"fitted, order {d.plant.P.n}")
    a2.semilogx(frd.f_hz, np.degrees(np.unwrap(np.angle(frd.H))), "k.", ms=2)
    a2.semilogx(frd.f_hz, np.degrees(np.unwrap(np.angle(Hm))), "r", lw=1)
    err = np.asarray(d.frd_check["fit"]["rel_error"])
    a3.semilogx(frd.f_hz, 100 * err, "b")
    a3.axhline(100 * d.spec.plant_frd.max_error, color="r", ls="--", lw=0.8, label="refusal limit")
    a1.set(ylabel="magnitude (dB)", title="Plant: measured response and fitted model")
    a2.set(ylabel="phase (deg)")
    a3.set(xlabel="frequency (Hz)", ylabel="|fit - data| / |data| (%)")
    a1.legend()
    a3.legend()
    for a in (a1, a2, a3):
        a.grid(True, which="both", alpha=0.3)
    return fig


def make_plots(d: Design, out: str | Path) -> list[str]:
    """Write every figure of :func:`figures` as PNG into ``out`` (created if missing).

    Returns
    -------
    list of str
        The file names written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = []
    for name, fig in figures(d).items():
        fig.tight_layout()
        fig.savefig(out / name, dpi=100, metadata=_META)
        names.append(name)
    return names
