"""The IEEJ 2022 dual-stage HDD track-following benchmark (Atsumi) as a :class:`Problem`.

The numbers are the benchmark's (its README and data files): VCM and PZT mode tables, the
nine temperature x PZT-gain cases, the rotational vibration d_f at the VCM input, the 13
fan-induced vibration terms at the head, the RRO per sector (x 0.5e-10 m), and the example
controllers Cd_vcm, Cd_pzt (at Ts) and multirate filters Fm_vcm, Fm_pzt (at Ts/2).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dobgen.app.resources import ResourceError, examples_dir
from dobgen.errors import SpecError
from dobgen.lti import StateSpace, tf2ss
from dobgen.multi.modal import ModalActuator, ModeTable
from dobgen.multi.problem import Case, NoiseSource, Problem

__all__ = [
    "TS",
    "TRACK_PITCH",
    "VCM_MODES",
    "PZT_MODES",
    "KP_VCM",
    "FAN_TERMS",
    "RRO_SCALE",
    "benchmark_cases",
    "df_filter",
    "fan_filter",
    "load_controllers",
    "load_rro",
    "benchmark_noises",
    "hdd_dual_stage",
    "DATA_DIR",
]


def _data_dir() -> Path:
    """The benchmark's data (example controllers, RRO profile, their licence notice), shipped
    with the examples as ``ieej2022_*`` files."""
    try:
        return examples_dir()
    except ResourceError:
        return Path(__file__).resolve().parent


DATA_DIR = _data_dir()
TS = 1.0 / (7200.0 / 60.0 * 420.0)
TRACK_PITCH = 52.697e-9
KP_VCM = 3.7976e7
RRO_SCALE = 0.5e-10
VCM_MODES = ModeTable(
    (
        0,
        5300,
        6100,
        6500,
        8050,
        9600,
        14800,
        17400,
        21000,
        26000,
        26600,
        29000,
        32200,
        38300,
        43300,
        44800,
    ),
    (0, 0.02, 0.04, 0.02, 0.01, 0.03, 0.01, 0.02, 0.02, 0.012, 0.007, 0.01, 0.03, 0.01, 0.01, 0.01),
    (1, -1.0, 0.1, -0.1, 0.04, -0.7, -0.2, -1.0, 3.0, -3.2, 2.1, -1.5, 2.0, -0.2, 0.3, -0.5),
)
PZT_MODES = ModeTable(
    (14800, 21500, 28000, 40200, 42050, 44400, 46500, 100000),
    (0.025, 0.03, 0.05, 0.008, 0.008, 0.01, 0.02, 0.3),
    (-0.005, -0.01, -0.1, 0.8, 0.3, -0.25, 0.3, 10.0),
)
#: (g, zeta, f Hz) of the 13 fan-induced vibration terms g / (s^2 + 2 zeta w s + w^2)
FAN_TERMS = (
    (0.6, 0.008, 2200),
    (0.3, 0.005, 2937),
    (1, 0.005, 3300),
    (0.5, 0.005, 3545),
    (0.3, 0.002, 3980),
    (1, 0.01, 4220),
    (1, 0.008, 4380),
    (0.5, 0.002, 5072),
    (2, 0.003, 5370),
    (15, 0.04, 5850),
    (10, 0.008, 6660),
    (1.5, 0.003, 7670),
    (2.5, 0.07, 9200),
)
#: temperature: (VCM freq factor, PZT freq factor, zeta factor)
TEMPERATURES = (("LT", 1.04, 1.06, 0.8), ("RT", 1.0, 1.0, 1.0), ("HT", 0.96, 0.94, 1.2))
PZT_GAINS = (1.0, 1.05, 0.95)


def benchmark_cases() -> tuple:
    """Cases 1-9: LT, RT, HT at PZT gain 1; the same at 1.05; the same at 0.95."""
    out = []
    for g in PZT_GAINS:
        for name, fv, fp, z in TEMPERATURES:
            out.append(Case(f"case{len(out) + 1}_{name}_g{g:g}", ((fv, z, 1.0), (fp, z, g))))
    return tuple(out)


def df_filter() -> StateSpace:
    """3e-10 (s + 2 pi 50)/(s + 2 pi 3) (s^2 + 2*20*w1 s + w1^2)/(s^2 + 2*0.1*w2 s + w2^2)."""
    w1, w2 = 2 * np.pi * 2000.0, 2 * np.pi * 250.0
    first = tf2ss([1.0, 2 * np.pi * 50.0], [1.0, 2 * np.pi * 3.0])
    second = tf2ss([1.0, 2 * 20 * w1, w1**2], [1.0, 2 * 0.1 * w2, w2**2])
    A = np.block([[first.A, np.zeros((1, 2))], [second.B @ first.C, second.A]])
    B = np.vstack([first.B, second.B @ first.D])
    C = np.hstack([second.D @ first.C, second.C]) * 3e-10
    return StateSpace(A, B, C, second.D @ first.D * 3e-10)


def fan_filter(g: float, zeta: float, f_hz: float) -> StateSpace:
    """One fan term g / (s^2 + 2 zeta w s + w^2) in the scaled modal form."""
    w = 2 * np.pi * f_hz
    mag = np.sqrt(g / w)
    return StateSpace(
        [[0.0, w], [-w, -2 * zeta * w]], [[0.0], [mag]], [[g / (w * mag), 0.0]], [[0.0]]
    )


def benchmark_noises(vcm: str = "vcm") -> tuple:
    """d_f at the VCM input and the 13 fan terms at the head (sources 1..14, uniform width 1)."""
    out = [NoiseSource("d_f", df_filter(), vcm)]
    out += [
        NoiseSource(f"fan{i + 1}_{int(f)}Hz", fan_filter(g, z, f), "output")
        for i, (g, z, f) in enumerate(FAN_TERMS)
    ]
    return tuple(out)


def _ss_from_json(d: dict, path: str) -> StateSpace:
    try:
        return StateSpace.from_dict(d)
    except (KeyError, ValueError, TypeError) as exc:
        raise SpecError(path, f"not a state space (A, B, C, D, dt): {exc}") from None


def load_controllers(path: Path) -> dict:
    """The four example systems of ``example_controllers.json`` as StateSpace objects."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SpecError(str(path), f"cannot read the controllers: {exc}") from None
    need = ("Cd_vcm", "Cd_pzt", "Fm_vcm", "Fm_pzt")
    missing = [k for k in need if k not in data]
    if missing:
        raise SpecError(str(path), f"missing {', '.join(missing)}")
    return {k: _ss_from_json(data[k], f"{path}:{k}") for k in need}


def load_rro(path: Path, scale: float = RRO_SCALE) -> np.ndarray:
    """RRO per sector (m): the csv's values times ``scale``."""
    try:
        vals = np.loadtxt(path, comments="#", delimiter=",", ndmin=1)
    except (OSError, ValueError) as exc:
        raise SpecError(str(path), f"cannot read the RRO profile: {exc}") from None
    return np.asarray(vals, float).ravel() * scale


def actuators() -> tuple:
    """VCM (gain Kp, rigid body + 15 modes) and PZT (|G(0)| = 1 per temperature), strokes."""
    return (
        ModalActuator("vcm", VCM_MODES, KP_VCM),
        ModalActuator("pzt", PZT_MODES, 1.0, normalize_dc=True, stroke_m=50e-9),
    )


def hdd_dual_stage(data_dir: Path = DATA_DIR) -> Problem:
    """The benchmark problem, with the example controllers as the outer loop.

    Parameters
    ----------
    data_dir : pathlib.Path
        The folder of ``ieej2022_example_controllers.json`` and ``ieej2022_rro_420.csv``.

    Returns
    -------
    Problem
    """
    c = load_controllers(Path(data_dir) / "ieej2022_example_controllers.json")
    return Problem(
        actuators=actuators(),
        controllers=(c["Cd_vcm"], c["Cd_pzt"]),
        filters=(c["Fm_vcm"], c["Fm_pzt"]),
        ts=TS,
        m=2,
        n_fine=20,
        cases=benchmark_cases(),
        noises=benchmark_noises(),
        rro=load_rro(Path(data_dir) / "ieej2022_rro_420.csv"),
        track_pitch=TRACK_PITCH,
        nominal=1,
        meta={"name": "IEEJ 2022 dual-stage HDD benchmark"},
    )
