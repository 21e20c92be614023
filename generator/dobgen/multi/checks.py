"""Exact checks of a multi-actuator DO design, each with a verdict, and the user's targets.

Every check is computed on the exact lifted loop of every case with the DO closed (not on the
design's frequency grid):

* ``stable``: spectral radius < 1 on every case;
* ``ms_limit``: Ms of every case <= its own without the DO + ``ms_margin_db``;
* ``stroke_<a>``: the peak bound of actuator a (``max |periodic part| + PEAK_K sigma``) <= its
  stroke, for every actuator with a stroke;
* ``effort_<a>``: the variance of command a <= ``effort_factor`` x its nominal variance
  without the DO (the cap of the design), when an effort factor is set and the actuator
  has a command without the DO (one with no outer action has no effort cap).

A verdict is ``"yes"``, ``"no"`` or ``"not established"`` (a case unstable: its figures do
not exist).  Targets (``[targets]``) are compared against the same exact figures.
"""

from __future__ import annotations

import numpy as np

from dobgen.multi.figures import noise_covariance, rro_response
from dobgen.multi.multirate import Lifted
from dobgen.multi.problem import Problem

__all__ = ["command_variance", "exact_checks", "target_rows", "verdict_counts"]


def command_variance(L: Lifted, rro: np.ndarray) -> np.ndarray:
    """Variance of every held command v_a (noise by Lyapunov plus the RRO periodic part)."""
    sl = L.outputs["v"]
    cov = np.diag(noise_covariance(L))[sl]
    per = rro_response(L, rro)[sl]
    return cov + np.mean((per - per.mean(axis=1, keepdims=True)) ** 2, axis=1)


def _row(name: str, ok, detail: str) -> dict:
    verdict = "not established" if ok is None else ("yes" if ok else "no")
    return {"name": name, "verdict": verdict, "detail": detail}


def _worst(values, names) -> tuple[float, str]:
    k = int(np.argmax(values))
    return float(values[k]), names[k]


def exact_checks(
    p: Problem, base: list, figs: list, ms_margin_db: float, effort=None, effort_factor=None
) -> list[dict]:
    """The checks of the module docstring.  ``base``/``figs``: the exact figures per case
    without / with the DO; ``effort``: (nominal variance of v without the DO (n), variance of
    v with the DO per case (cases x n)), or None when no effort cap is set."""
    names = [c.name for c in p.cases]
    stable = [f.stable for f in figs]
    unstable = [n for n, s in zip(names, stable) if not s]
    rows = [
        _row(
            "stable",
            all(stable),
            f"{sum(stable)}/{len(stable)} cases stable with the DO"
            + (f"; unstable: {', '.join(unstable)}" if unstable else ""),
        )
    ]
    known = None if unstable else True
    over = [f.ms_db - b.ms_db - ms_margin_db for b, f in zip(base, figs)]
    if known:
        m, who = _worst(over, names)
        ok = m <= 1e-6
        rows.append(
            _row(
                "ms_limit",
                ok,
                f"Ms <= own without the DO + {ms_margin_db:g} dB on every case: closest "
                f"{who} ({m:+.3f} dB from its limit)",
            )
        )
    else:
        rows.append(_row("ms_limit", None, "not evaluated on the unstable cases"))
    for act in p.actuators:
        if act.stroke_m is None:
            continue
        if not known:
            rows.append(_row(f"stroke_{act.name}", None, "not evaluated on the unstable cases"))
            continue
        pk, who = _worst([f.act_peak_bound[act.name] for f in figs], names)
        rows.append(
            _row(
                f"stroke_{act.name}",
                pk <= act.stroke_m,
                f"peak bound of y_{act.name} {pk * 1e9:.2f} nm ({who}) vs stroke "
                f"{act.stroke_m * 1e9:.2f} nm",
            )
        )
    if effort is not None and effort_factor:
        v0, v1 = effort
        top = max(float(np.max(v0)), 1e-300)
        for a, nm in enumerate(p.names):
            if v0[a] <= 1e-20 * top:
                continue  # no command without the DO: no effort cap (only the stroke)
            if not known:
                rows.append(_row(f"effort_{nm}", None, "not evaluated on the unstable cases"))
                continue
            r, who = _worst(np.asarray(v1)[:, a] / max(v0[a], 1e-300), names)
            rows.append(
                _row(
                    f"effort_{nm}",
                    r <= effort_factor * (1 + 1e-6),
                    f"var(v_{nm}) with the DO / nominal without: {r:.3f} ({who}) vs cap "
                    f"{effort_factor:g}",
                )
            )
    return rows


def target_rows(targets: dict, base: list, figs: list) -> list[dict]:
    """Per target: name, value reached, target and whether it is met (None: not evaluated,
    a case unstable)."""
    rows = []
    ok = all(f.stable for f in figs)
    if "worst_ratio" in targets:
        w0 = max(f.three_sigma_pct for f in base)
        w1 = max(f.three_sigma_pct for f in figs) if ok else None
        r = None if w1 is None else w1 / w0
        rows.append(
            {
                "name": "worst_ratio",
                "value": r,
                "target": targets["worst_ratio"],
                "met": None if r is None else bool(r <= targets["worst_ratio"]),
                "detail": "worst-case 3 sigma with / without the DO",
            }
        )
    if "max_ms_increase_db" in targets:
        inc = max(f.ms_db - b.ms_db for b, f in zip(base, figs)) if ok else None
        rows.append(
            {
                "name": "max_ms_increase_db",
                "value": inc,
                "target": targets["max_ms_increase_db"],
                "met": None if inc is None else bool(inc <= targets["max_ms_increase_db"]),
                "detail": "largest Ms increase over the cases (dB)",
            }
        )
    return rows


def verdict_counts(checks: list[dict]) -> dict:
    """Number of checks per verdict (``yes``, ``no``, ``not established``)."""
    return {v: sum(c["verdict"] == v for c in checks) for v in ("yes", "no", "not established")}
