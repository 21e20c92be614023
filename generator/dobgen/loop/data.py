"""The designed loop on measured data: loop figures on the measured points themselves.

:func:`evaluate_on_data` computes the loop figures (crossover, gain and phase margins, Ms) of
the continuous loop with the designed controllers on the measured points, not on the fitted
model, without and with the DO; and the same for the loop that runs, with the measured plant
sampled (zero-order hold, aliasing summed).  :func:`report_lines` renders them.
"""

from __future__ import annotations

import numpy as np

from dobgen.loop.analysis import controller_with_do
from dobgen.loop.sampled import running_controller
from dobgen.lti import StateSpace, siso
from dobgen.plant.frd import Frd, fitted_plant, load_frd

__all__ = ["DATA_END_GAIN", "data_figures", "zoh_response", "evaluate_on_data", "report_lines"]


# |L| at the last measured point: above it (-20 dB), the loop may still cross beyond the data
DATA_END_GAIN = 0.1


def data_figures(w: np.ndarray, L: np.ndarray) -> dict:
    """fc, GM, PM (at the worst gain crossing) and Ms of the negative-feedback loop L given at
    the points w.

    Crossings are interpolated between the points.
    """
    mag = np.abs(L)
    S = 1 / np.abs(1 + L)
    out = {
        "ms_db": float(20 * np.log10(S.max())),
        "ms_hz": float(w[np.argmax(S)] / 2 / np.pi),
        "covered": bool(mag[-1] <= DATA_END_GAIN),
    }
    i = np.nonzero((mag[:-1] > 1) & (mag[1:] <= 1))[0]
    if i.size:
        k = i[0]
        t = (1 - mag[k]) / (mag[k + 1] - mag[k])
        out["fc_hz"] = float((w[k] + t * (w[k + 1] - w[k])) / 2 / np.pi)
        ph = np.unwrap(np.angle(L))
        pms = []
        for k in np.nonzero((mag[:-1] - 1) * (mag[1:] - 1) < 0)[0]:  # every gain crossing
            t = (1 - mag[k]) / (mag[k + 1] - mag[k])
            pms.append(np.degrees(ph[k] + t * (ph[k + 1] - ph[k])) % 360.0 - 180.0)
        out["pm_deg"] = float(min(pms, key=abs))  # at the worst crossing
    else:
        out["fc_hz"] = out["pm_deg"] = float("nan")
    gm = float("inf")
    for k in np.nonzero(np.sign(L.imag[:-1]) * np.sign(L.imag[1:]) < 0)[0]:
        t = L.imag[k] / (L.imag[k] - L.imag[k + 1])
        re = L.real[k] + t * (L.real[k + 1] - L.real[k])
        if re < 0 and abs(re) < 1:
            gm = min(gm, float(-20 * np.log10(abs(re))))
    out["gm_db"] = gm
    if not out["covered"]:
        # the data end while the loop gain is still above DATA_END_GAIN: a crossover, a phase
        # crossing or the sensitivity peak may lie beyond the last point; no figure is claimed
        # that the data cannot show
        out["ms_db"] = out["ms_hz"] = float("nan")
        if gm == float("inf"):
            out["gm_db"] = float("nan")
        if i.size == 0:
            out["fc_hz"] = out["pm_deg"] = float("nan")
    return out


def _interp(frd: Frd, w: np.ndarray, fallback: StateSpace) -> tuple[np.ndarray, np.ndarray]:
    """H at w and the mask of the points inside the measured band.

    Inside the band: log-magnitude and unwrapped phase interpolated in log frequency; outside
    it: the fitted model.
    """
    inside = (w >= frd.w[0]) & (w <= frd.w[-1])
    out = siso(fallback, w).astype(complex)
    if np.any(inside):
        lw = np.log(frd.w)
        mag = np.interp(np.log(w[inside]), lw, np.log(np.abs(frd.H)))
        ph = np.interp(np.log(w[inside]), lw, np.unwrap(np.angle(frd.H)))
        out[inside] = np.exp(mag + 1j * ph)
    return out, inside


def zoh_response(
    frd: Frd, fs: float, w: np.ndarray, fallback: StateSpace, terms: int = 8
) -> tuple[np.ndarray, float]:
    """The sampled plant P_d(e^jwT) (ZOH) from the measured P(jw), aliasing included.

    P_d(e^jwT) = sum_k P(j w_k) (1 - e^-jwT) / (j w_k T), w_k = w + k ws, k = -terms..terms, with
    P(-jw) = conj P(jw); P between the measured points is interpolated, outside the band the
    fitted model stands in.  Returns the response and the share of the sum's magnitude taken
    from the model.
    """
    T, ws = 1.0 / fs, 2 * np.pi * fs
    tot = np.zeros(w.size, complex)
    from_model = np.zeros(w.size)
    total = np.zeros(w.size)
    for k in range(-terms, terms + 1):
        wk = w + k * ws
        H, inside = _interp(frd, np.abs(wk), fallback)
        H = np.where(wk < 0, np.conj(H), H)
        term = H * (1 - np.exp(-1j * w * T)) / (1j * wk * T)
        tot += term
        total += np.abs(term)
        from_model += np.where(inside, 0.0, np.abs(term))
    return tot, float(np.max(from_model / total))


def evaluate_on_data(d, frd: Frd | None = None) -> dict:
    """Loop figures of the designed continuous loop on the measured response itself.

    Parameters
    ----------
    d : dobgen.pipeline.design.Design
        A design whose plant came from ``plant.frd`` (its ``spec``, ``plant``, ``outer``,
        ``synthesis`` and ``sampled`` are used).
    frd : Frd, optional
        The data (default: read from the spec).

    Returns
    -------
    dict
        ``without`` / ``with`` (fc_hz, gm_db, pm_deg, ms_db, ms_hz on the data), the same
        figures on the fitted model at the same points, and the plant fit's error summary.
    """

    frd = frd or load_frd(d.spec.plant_frd.path)
    w = frd.w
    C = d.outer.C
    K = d.do.K if not d.do.K.dt else None
    out = {
        "points": int(w.size),
        "band_hz": [float(w[0] / 2 / np.pi), float(w[-1] / 2 / np.pi)],
        "loop": "continuous (the design's outer loop C and "
        + ("DO)" if K is not None else "no DO: discrete DO)"),
    }
    Pm = siso(d.plant.P, w)
    for label, Kx in (("without", None), ("with", K)):
        if label == "with" and Kx is None:
            continue
        Cu = siso(controller_with_do(C, Kx), w)
        out[label] = data_figures(w, -frd.H * Cu)
        out[label + "_model"] = data_figures(w, -Pm * Cu)
    # the loop that runs: the measured plant sampled (aliasing summed), the discrete controllers,
    # the delay

    sd = d.sampled
    fs = d.spec.sample_rate_hz
    wd = w[w < np.pi * fs * (1 - 1e-9)]
    Pd_data, share = zoh_response(frd, fs, wd, d.plant.P)
    Pd_model = siso(sd.P_d, wd)
    out["sampled"] = {"points": int(wd.size), "model_share_of_alias_sum": share}
    for label, Kx in (("without", None), ("with", sd.K_d)):
        Cu = siso(running_controller(sd.C_d, Kx, sd.delay), wd)
        out["sampled"][label] = data_figures(wd, -Pd_data * Cu)
        out["sampled"][label + "_model"] = data_figures(wd, -Pd_model * Cu)
    fit, nfit = fitted_plant(d.spec.plant_frd)
    out["fit"] = fit.as_dict()  # with the relative error at every measured frequency
    if nfit is not None:
        out["nominal_fit"] = {
            k: v for k, v in nfit.as_dict().items() if k not in ("rel_error", "freq_hz")
        }
    return out


def _ne(x: float, fmt: str) -> str:
    return "not established" if isinstance(x, float) and np.isnan(x) else format(x, fmt)


def report_lines(chk: dict) -> list[str]:
    """The report section "On the measured data" (markdown lines)."""
    f = chk["fit"]
    out = [
        "## On the measured data",
        "",
        f"Plant fitted to {f['points']} measured points "
        f"({chk['band_hz'][0]:g}-{chk['band_hz'][1]:g} Hz) by "
        f"relaxed vector fitting: order {f['order']}, relative error max "
        f"{100 * f['max_rel_error']:.2f} % "
        f"(at {f['worst_hz']:.1f} Hz), RMS {100 * f['rms_rel_error']:.2f} % (every frequency in "
        "design.json).",
        "",
        f"Loop: {chk['loop']}, evaluated on the measured response itself and on the fitted model "
        "at the "
        "same points (crossings interpolated between points).",
        "",
        "| | fc (Hz) | GM (dB) | PM at the worst crossing (deg) | Ms (dB) |",
        "|---|---:|---:|---:|---:|",
    ]
    rows = [(chk, "continuous loop")]
    if "sampled" in chk:
        rows.append((chk["sampled"], "loop that runs"))
    for src, where in rows:
        for key, label in (
            ("without", "without DO, data"),
            ("without_model", "without DO, fitted model"),
            ("with", "with DO, data"),
            ("with_model", "with DO, fitted model"),
        ):
            if key in src:
                r = src[key]
                out.append(
                    f"| {where}: {label} | {_ne(r['fc_hz'], '.1f')} | {_ne(r['gm_db'], '.2f')} | "
                    f"{_ne(r['pm_deg'], '.1f')} | {_ne(r['ms_db'], '.2f')} |"
                )
    if any(
        not src[k].get("covered", True) for src, _ in rows for k in ("without", "with") if k in src
    ):
        out += [
            "",
            f"The measured band ends at {chk['band_hz'][1]:g} Hz while the loop gain is still "
            "above "
            f"{20 * np.log10(DATA_END_GAIN):.0f} dB: the crossover, a phase crossing or the "
            "sensitivity peak may "
            "lie beyond the data, so the figures the data cannot show are not established. "
            "Measure up to "
            "where the loop gain has fallen well below 0 dB (ideally to Nyquist).",
        ]
    if "sampled" in chk:
        out += [
            "",
            "Loop that runs on the data: the measured response sampled with a zero-order hold, "
            "aliasing "
            "summed (P_d = sum_k P(j w_k) (1 - e^-jwT)/(j w_k T)); between measured points the "
            "response is "
            "interpolated, outside the measured band the fitted model stands in "
            f"(at most {100 * chk['sampled']['model_share_of_alias_sum']:.1f} % of the sum).",
        ]
    return out + [""]
