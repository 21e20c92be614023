"""PNG plots of a design (paper Figs. 3, 5-9).  Deterministic: no timestamps in the files."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import controller_with_do, disturbance_loop  # noqa: E402
from .design import Design  # noqa: E402
from .lti import c2d, scale_io, siso  # noqa: E402
from .outer_loop import loop_gain  # noqa: E402
from .scaling import balanced  # noqa: E402

_META = {"Software": None}  # keep PNGs byte-identical across runs


def _save(fig, path: Path):
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata=_META)
    plt.close(fig)


def _db(x):
    return 20 * np.log10(np.abs(x))


def make_plots(d: Design, out: Path) -> list[str]:
    f = np.geomspace(1, 5e4, 3000)
    w = 2 * np.pi * f
    P = d.plant.P
    Cu0 = controller_with_do(d.outer.C, None)
    Cu1 = controller_with_do(d.outer.C, d.synthesis.K)
    L0, L1 = siso(loop_gain(P, Cu0), w), siso(loop_gain(P, Cu1), w)
    Ldo = siso(loop_gain(P, scale_io(d.synthesis.K, -1.0)), w)  # u = -u_DO alone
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
    a1.set(ylabel="magnitude (dB)", title="Open loops (Fig. 5)")
    a2.set(xlabel="frequency (Hz)", ylabel="phase (deg)")
    a1.legend()
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    _save(fig, out / "open_loops.png")
    files.append("open_loops.png")

    fig, ax = plt.subplots(figsize=(6, 6))
    for L, st, lab, m in ((L0, "m--", "outer", d.without), (L1, "r", "combined", d.with_do)):
        ax.plot(L.real, L.imag, st, label=lab)
        r = 10 ** (-m.figures.ms_db / 20)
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
    for Cu, st, lab in ((Cu0, "m--", "without DO"), (Cu1, "r", "with DO")):
        Td = c2d(balanced(disturbance_loop(P, Cu)), fs)
        H = siso(Td, 2 * np.pi * fd)
        psd = np.abs(H) ** 2 * 2 / fs  # one-sided PSD of y for unit-variance white input
        a1.semilogy(fd, psd, st, label=lab)
        a2.plot(fd, np.cumsum(psd) * (fd[1] - fd[0]), st, label=lab)
    a1.set(ylabel="PSD (unit^2/Hz)", title="PES under unit white noise at the plant input (Fig. 9)")
    a2.set(xlabel="frequency (Hz)", ylabel="accumulated PES variance")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend()
    _save(fig, out / "pes.png")
    files.append("pes.png")
    return files
