"""PNG plots of a design (paper Figs. 3, 5-9).  Deterministic: no timestamps in the files."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import controller_with_do, disturbance_loop  # noqa: E402
from .design import Design  # noqa: E402
from .lti import scale_io, series, siso  # noqa: E402
from .outer_loop import loop_gain  # noqa: E402
from .sampled import running_controller, unit_delay  # noqa: E402

_META = {"Software": None}  # keep PNGs byte-identical across runs


def _save(fig, path: Path):
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata=_META)
    plt.close(fig)


def _db(x):
    return 20 * np.log10(np.abs(x))


def make_plots(d: Design, out: Path) -> list[str]:
    sd = d.sampled
    if d.with_do is not None:   # continuous design: the paper's continuous loops
        f = np.geomspace(1, 5e4, 3000)
        P, C, K = d.plant.P, d.outer.C, d.synthesis.K
        where = "continuous loop"
    else:                       # discrete design: the loop that runs, up to Nyquist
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
    files = []

    fig, ax = plt.subplots(figsize=(7, 4))
    Ww = siso(d.W, w)
    ax.semilogx(f, _db(1 / Ww), "r", label="1/W")
    ax.semilogx(f, _db(Ww), "b--", label="W")
    ax.set(xlabel="frequency (Hz)", ylabel="dB", title="Weight (Fig. 3)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    _save(fig, out / "weights.png")
    files.append("weights.png")

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for L, st, lab in ((Ldo, "b-.", "inner (DO)"), (L0, "m--", "outer (C)"), (L1, "r", "combined")):
        a1.semilogx(f, _db(L), st, label=lab)
        a2.semilogx(f, np.degrees(np.angle(L)), st)
    a1.axhline(0, color="k", lw=0.5)
    a1.set(ylabel="magnitude (dB)", title=f"Open loops (Fig. 5), {where}")
    a2.set(xlabel="frequency (Hz)", ylabel="phase (deg)")
    a1.legend()
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    _save(fig, out / "open_loops.png")
    files.append("open_loops.png")

    fig, ax = plt.subplots(figsize=(6, 6))
    ms = ((d.without.figures.ms_db, d.with_do.figures.ms_db) if d.with_do is not None
          else (sd.without.ms_db, sd.with_do.ms_db))
    for L, st, lab, m in ((L0, "m--", "outer", ms[0]), (L1, "r", "combined", ms[1])):
        ax.plot(L.real, L.imag, st, label=lab)
        r = 10 ** (-m / 20)
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(-1 + r * np.cos(t), r * np.sin(t), st, lw=0.7)
    ax.plot([-1], [0], "k+")
    ax.set(xlim=(-3, 1), ylim=(-2, 2), aspect="equal", title="Nyquist with Ms circles (Fig. 6)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    _save(fig, out / "nyquist.png")
    files.append("nyquist.png")

    for name, y0, y1, title in (("sensitivity.png", 1 / (1 + L0), 1 / (1 + L1), "Sensitivity (Fig. 7)"),
                                ("torque.png", Pw / (1 + L0), Pw / (1 + L1), "Torque function P/(1+L) (Fig. 8)")):
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.semilogx(f, _db(y0), "m--", label="without DO")
        ax.semilogx(f, _db(y1), "r", label="with DO")
        ax.set(xlabel="frequency (Hz)", ylabel="dB", title=title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        _save(fig, out / name)
        files.append(name)

    fs = d.spec.sample_rate_hz
    fd = np.linspace(fs / 2 / 2000, fs / 2, 2000)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for K_, st, lab in ((None, "m--", "without DO"), (sd.K_d, "r", "with DO")):
        Td = disturbance_loop(sd.P_d, running_controller(sd.C_d, K_, sd.delay))
        if sd.shaping is not None:
            Td = series(sd.shaping, Td)
        H = siso(Td, 2 * np.pi * fd)
        psd = np.abs(H) ** 2 * 2 / fs  # one-sided PSD of y for unit-variance white input
        a1.semilogy(fd, psd, st, label=lab)
        a2.plot(fd, np.cumsum(psd) * (fd[1] - fd[0]), st, label=lab)
    a1.set(ylabel="PSD (unit^2/Hz)", title="PES of the loop that runs, disturbance at the plant input (Fig. 9)")
    a2.set(xlabel="frequency (Hz)", ylabel="accumulated PES variance")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend()
    _save(fig, out / "pes.png")
    files.append("pes.png")
    return files
