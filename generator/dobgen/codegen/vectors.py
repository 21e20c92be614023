"""The test vectors of a generated controller: five input scenarios and the DO switch ramp.

Each scenario is NVEC samples of the measured input in Q(frac) integers (the float32
format scales them) with the DO enable signal; the Unity tests replay them on the C and
compare with the Python model's output (checks.py).
"""

from __future__ import annotations

import numpy as np

from dobgen.codegen.emit import c_list

__all__ = ["NVEC", "scenarios", "ramp_gain", "scenario_context"]

NVEC = 2500  # samples per scenario (5 scenarios)


def scenarios(fmt: str, frac: int, h_u: np.ndarray, rng: np.random.Generator) -> list[dict]:
    """Five input scenarios of NVEC samples each, in Q(frac) integers (float formats scale them)."""
    top, bot = 2**frac - 1, -(2**frac)
    k = np.arange(NVEC)
    worst = np.where(h_u[::-1][np.arange(NVEC) % len(h_u)] >= 0, top, bot)
    sc = [
        ("step", "half full-scale step, DO on", np.full(NVEC, top // 2), np.ones(NVEC)),
        (
            "random",
            "uniform random over full scale, DO toggled every 700 samples",
            rng.integers(bot, top + 1, NVEC),
            (k // 700) % 2 == 0,
        ),
        (
            "fullscale",
            "square wave between the extremes of the input range, DO on",
            np.where((k // 37) % 2 == 0, top, bot),
            np.ones(NVEC),
        ),
        (
            "worst",
            "l1-worst-case sign sequence at full scale: drives |u| to its bound",
            worst,
            np.ones(NVEC),
        ),
        (
            "off",
            "random, DO off then on at sample 1250",
            rng.integers(bot // 4, top // 4, NVEC),
            k >= NVEC // 2,
        ),
    ]
    return [
        {"name": n, "doc": d, "y": np.asarray(y, np.int64), "en": np.asarray(e, bool)}
        for n, d, y, e in sc
    ]


def ramp_gain(en: np.ndarray, ramp: int) -> np.ndarray:
    """The DO weight g[k] in [0, 1] the C applies (starts fully on, one step per sample)."""
    g = np.empty(len(en))
    r = ramp
    for k, e in enumerate(en):
        r = min(ramp, r + 1) if e else max(0, r - 1)
        g[k] = r / ramp
    return g


def scenario_context(scen: list[dict]) -> list[dict]:
    """The scenarios as the vectors template takes them (C initializer lists; ``y_c``, ``u_c``
    and, for float32, ``u32_c`` were set by the model check)."""
    for s in scen:
        s["en_c"] = c_list([int(v) for v in s["en"]], 20)
    return [
        {
            "name": s["name"],
            "doc": s["doc"],
            "y": s["y_c"],
            "u": s["u_c"],
            "en": s["en_c"],
            "u32": s.get("u32_c"),
        }
        for s in scen
    ]
