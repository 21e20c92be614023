"""Design specification: TOML in, validated immutable :class:`Spec` out.

Every error names the key path (``plant.sections[2].zeta``) and what was
expected.  Unknown keys are rejected.  Frequencies carry their unit in the
key name: ``*_hz`` or ``*_rad_s``; giving both, or neither, is an error.
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dobgen.errors import SpecError

# ---------------------------------------------------------------------------
# result objects


@dataclass(frozen=True)
class Section:
    """One factor of the plant transfer function, in rad/s units."""

    name: str
    kind: str
    num: tuple[float, ...]  # polynomial in s, highest power first
    den: tuple[float, ...]


@dataclass(frozen=True)
class StateSpaceData:
    A: tuple[tuple[float, ...], ...]
    B: tuple[tuple[float, ...], ...]
    C: tuple[tuple[float, ...], ...]
    D: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class PolePair:
    """A pole pair s^2 + 2 zeta w s + w^2 (two real poles when zeta >= 1)."""

    w_rad_s: float
    zeta: float
    order = 2

    def roots(self) -> tuple[complex, ...]:
        w, z = self.w_rad_s, self.zeta
        if z < 1.0:
            wd = w * math.sqrt(1.0 - z * z)
            return (complex(-z * w, wd), complex(-z * w, -wd))
        d = w * math.sqrt(z * z - 1.0)
        return (complex(-z * w + d, 0.0), complex(-z * w - d, 0.0))

    def as_dict(self) -> dict:
        return {"w_rad_s": self.w_rad_s, "zeta": self.zeta}

    def describe(self) -> str:
        return f"{self.w_rad_s / (2 * math.pi):.4g} Hz, zeta {self.zeta:.3g}"


@dataclass(frozen=True)
class RealPole:
    """One real pole at s = -w."""

    w_rad_s: float
    order = 1

    def roots(self) -> tuple[complex, ...]:
        return (complex(-self.w_rad_s, 0.0),)

    def as_dict(self) -> dict:
        return {"real_rad_s": -self.w_rad_s}

    def describe(self) -> str:
        return f"real {self.w_rad_s / (2 * math.pi):.4g} Hz"


@dataclass(frozen=True)
class OuterLoopSpec:
    method: str  # "poles" | "targets"
    controller_poles: tuple[PolePair | RealPole, ...] = ()
    estimator_poles: tuple[PolePair | RealPole, ...] = ()
    crossover_rad_s: float = 0.0
    gain_margin_db: float | None = 0.0      # targets: None = not a target
    phase_margin_deg: float = 0.0
    sensitivity_peak_db: float | None = 0.0  # targets: None = not a target
    nominal_order: int = 2


@dataclass(frozen=True)
class PeakSpec:
    w_rad_s: float
    zeta: float
    depth_db: float  # |1/W_peak| at w (negative: attenuation)


@dataclass(frozen=True)
class WeightSpec:
    upper_db: float
    lower_db: float
    bandwidth_rad_s: float
    order: int
    peaks: tuple[PeakSpec, ...] = ()
    factor: "StateSpaceData | None" = None   # extra factor W_f (weight.factor, or the API's weight_factor)


@dataclass(frozen=True)
class SynthesisSpec:
    solver: str = "CLARABEL"
    domain: str = "discrete"                    # discrete | continuous
    regularize: bool = True
    gamma_relax: float = 0.02
    xy_margin: float = 0.03
    noise_for_riccati: float = 1e-4
    pole_radius: float | None = None            # discrete: closed-loop poles in |z| < r
    sensitivity_limit_db: float | None = None   # bound on the combined loop's Ms
    sensitivity_limit_method: str = "bandwidth_search"  # bandwidth_search | lmi
    method: str = "hinf"                        # hinf (the paper's LMI) | convex (Youla, dobgen.convex.convex)
    # Ms limit relative to the exact Ms of the loop that runs without the DO (instead of an absolute dB value)
    sensitivity_limit_over_baseline_db: float | None = None


@dataclass(frozen=True)
class ImplementationSpec:
    delay_samples: int = 0          # computation delay between y[k] and u
    outer_loop: str = "current"     # discrete outer loop: current | prediction | tustin
    discretization: str = "tustin"  # continuous DO -> discrete: zoh | tustin


@dataclass(frozen=True)
class DisturbanceSpec:
    kind: str = "white"             # white | lowpass (at the plant input)
    corner_rad_s: float = 0.0
    order: int = 0


@dataclass(frozen=True)
class CanSpec:
    sensor_id: int = 0x100    # plant -> controller (y)
    command_id: int = 0x101   # controller -> plant (u)
    control_id: int = 0x102   # DO on/off, reset, stop


@dataclass(frozen=True)
class BaselineSpec:
    conventional_q_rad_s: float = 0.0   # 0: 1.5 x the outer-loop crossover


@dataclass(frozen=True)
class Spec:
    name: str
    description: str
    sample_rate_hz: float
    sections: tuple[Section, ...]
    nominal: tuple[str, ...]
    plant_ss: StateSpaceData | None
    nominal_ss: StateSpaceData | None
    outer_loop: OuterLoopSpec
    weight: WeightSpec
    synthesis: SynthesisSpec
    input_full_scale: float
    implementation: ImplementationSpec = field(default_factory=ImplementationSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    baselines: BaselineSpec = field(default_factory=BaselineSpec)
    can: CanSpec = field(default_factory=CanSpec)
    notes: str = ""
    sha256: str = field(default="", compare=False)
    population: "PopulationSpec | None" = None
    disturbance_set: "DisturbanceSetSpec | None" = None
    convex: "ConvexSpec" = field(default_factory=lambda: ConvexSpec())
    plant_frd: "FrdSpec | None" = None
    units: "UnitsSpec" = field(default_factory=lambda: UnitsSpec())
    codegen: "CodegenSpec" = field(default_factory=lambda: CodegenSpec())


SOLVERS = ("CLARABEL", "SCS")
DOMAINS = ("discrete", "continuous")
SECTION_KINDS = ("gain", "mass_spring_damper", "poles2", "zeros2", "zeros_poles2", "tf")

# ---------------------------------------------------------------------------
# small validation helpers


class _Table:
    """A TOML table being consumed; remembers its key path and leftover keys."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, dict):
            raise SpecError(path or "<root>", f"expected a table, got {type(data).__name__}")
        self.data = data
        self.path = path
        self.used: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def has(self, k: str) -> bool:
        return k in self.data

    def get(self, k: str, default: Any = ..., ) -> Any:
        self.used.add(k)
        if k not in self.data:
            if default is ...:
                raise SpecError(self.key(k), "required key is missing")
            return default
        return self.data[k]

    def number(self, k: str, default: Any = ..., *, positive=False, nonneg=False,
               lo=None, hi=None) -> float:
        v = self.get(k, default)
        if v is default and default is not ...:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SpecError(self.key(k), f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise SpecError(self.key(k), f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise SpecError(self.key(k), f"expected a positive number, got {v!r}")
        if nonneg and v < 0:
            raise SpecError(self.key(k), f"expected a number >= 0, got {v!r}")
        if lo is not None and v < lo:
            raise SpecError(self.key(k), f"expected a number >= {lo}, got {v!r}")
        if hi is not None and v > hi:
            raise SpecError(self.key(k), f"expected a number <= {hi}, got {v!r}")
        return v

    def string(self, k: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.get(k, default)
        if not isinstance(v, str):
            raise SpecError(self.key(k), f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            raise SpecError(self.key(k), f"got {v!r}; valid choices: {', '.join(choices)}")
        return v

    def freq(self, stem: str, default: Any = ...) -> float:
        """A frequency given as ``<stem>_hz`` or ``<stem>_rad_s``; returns rad/s."""
        hz, rad = f"{stem}_hz", f"{stem}_rad_s"
        if self.has(hz) and self.has(rad):
            raise SpecError(self.key(stem), f"give either {hz} or {rad}, not both")
        if self.has(hz):
            return 2 * math.pi * self.number(hz, positive=True)
        if self.has(rad):
            return self.number(rad, positive=True)
        if default is not ...:
            return default
        raise SpecError(self.key(stem), f"required: {hz} (Hz) or {rad} (rad/s)")

    def finish(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            valid = ", ".join(sorted(self.used))
            raise SpecError(self.key(extra[0]), f"unknown key; valid keys here: {valid}")


def _matrix(v: Any, path: str) -> tuple[tuple[float, ...], ...]:
    if not isinstance(v, list) or not v or not all(isinstance(r, list) for r in v):
        raise SpecError(path, "expected a non-empty array of arrays of numbers")
    n = len(v[0])
    rows = []
    for i, r in enumerate(v):
        if len(r) != n:
            raise SpecError(f"{path}[{i}]", f"expected {n} entries, got {len(r)}")
        for j, x in enumerate(r):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise SpecError(f"{path}[{i}][{j}]", f"expected a finite number, got {x!r}")
        rows.append(tuple(float(x) for x in r))
    return tuple(rows)


def _poly(v: Any, path: str) -> tuple[float, ...]:
    if not isinstance(v, list) or not v:
        raise SpecError(path, "expected a non-empty array of numbers (highest power of s first)")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise SpecError(f"{path}[{i}]", f"expected a finite number, got {x!r}")
        out.append(float(x))
    if out[0] == 0:
        raise SpecError(path, "leading coefficient must be non-zero")
    return tuple(out)


# ---------------------------------------------------------------------------
# sections


def _section(t: _Table) -> Section:
    name = t.string("name")
    kind = t.string("kind", choices=SECTION_KINDS)
    if kind == "gain":
        num, den = (t.number("value"),), (1.0,)
        if num[0] == 0:
            raise SpecError(t.key("value"), "gain must be non-zero")
    elif kind == "mass_spring_damper":
        # gain / (mass s^2 + damping s + stiffness): eq. 18's first term.
        g = t.number("gain")
        m = t.number("mass", positive=True)
        b = t.number("damping", nonneg=True)
        k = t.number("stiffness", nonneg=True)
        num, den = (g / m,), (1.0, b / m, k / m)
    elif kind in ("poles2", "zeros2"):
        w = t.freq("freq")
        z = t.number("zeta", lo=0.0)
        q = (1.0, 2 * z * w, w * w)
        num, den = ((w * w,), q) if kind == "poles2" else (q, (w * w,))
    elif kind == "zeros_poles2":
        wz, zz = t.freq("zero_freq"), t.number("zero_zeta", lo=0.0)
        wp, zp = t.freq("pole_freq"), t.number("pole_zeta", lo=0.0)
        if wz * wz == 0.0:
            raise SpecError(t.key("zero_freq"), f"the zero frequency {wz:g} rad/s underflows; give a physical value")
        s = wp * wp / (wz * wz)
        num = (s, s * 2 * zz * wz, s * wz * wz)
        den = (1.0, 2 * zp * wp, wp * wp)
    else:  # tf
        num = _poly(t.get("num"), t.key("num"))
        den = _poly(t.get("den"), t.key("den"))
        if len(num) > len(den):
            raise SpecError(t.path, f"improper section: num degree {len(num)-1} > den degree {len(den)-1}")
    t.finish()
    _check_coefficients(t.path, num, den)
    return Section(name=name, kind=kind, num=tuple(num), den=tuple(den))


MAX_COEF = 1e100  # polynomial coefficients beyond this overflow the realizations (a 10th-order 1 MHz mode: 6e67)


def _check_coefficients(path: str, num, den) -> None:
    """The section's polynomials are finite, in range and not degenerate (over- or underflow)."""
    for label, c in (("numerator", num), ("denominator", den)):
        ok = den[0] != 0 and all(math.isfinite(x) and math.isfinite(x / den[0]) and abs(x / den[0]) <= MAX_COEF
                                 for x in c)
        if not ok:
            raise SpecError(path, f"the section's {label} coefficients overflow ({', '.join(f'{x:.3g}' for x in c)}):"
                            f" give gains and frequencies in a physical range (|coefficient / leading "
                            f"denominator coefficient| <= {MAX_COEF:g})")
    if not any(num):
        raise SpecError(path, f"the section degenerates (numerator {', '.join(f'{x:.3g}' for x in num)}, "
                        f"denominator {', '.join(f'{x:.3g}' for x in den)}): a gain or frequency underflows to 0")


def _state_space(v: Any, path: str) -> StateSpaceData:
    t = _Table(v, path)
    A = _matrix(t.get("A"), t.key("A"))
    B = _matrix(t.get("B"), t.key("B"))
    C = _matrix(t.get("C"), t.key("C"))
    D = _matrix(t.get("D", [[0.0]]), t.key("D"))
    t.finish()
    n = len(A)
    if any(len(r) != n for r in A):
        raise SpecError(t.key("A"), f"expected a square matrix, got {n}x{len(A[0])}")
    if len(B) != n or len(B[0]) != 1:
        raise SpecError(t.key("B"), f"expected {n}x1 (single input), got {len(B)}x{len(B[0])}")
    if len(C) != 1 or len(C[0]) != n:
        raise SpecError(t.key("C"), f"expected 1x{n} (single output), got {len(C)}x{len(C[0])}")
    if len(D) != 1 or len(D[0]) != 1:
        raise SpecError(t.key("D"), "expected 1x1")
    return StateSpaceData(A, B, C, D)


POLE_FORMS = ("{freq_hz|freq_rad_s, zeta} for a pair, {freq_hz|freq_rad_s} for a real pole at s = -2 pi f, "
              "{real_rad_s = -a} for a real pole at s = -a")


def _poles(v: Any, path: str, count: int) -> tuple[PolePair | RealPole, ...]:
    """Pole pairs and real poles whose orders add up to the nominal order ``count``."""
    if not isinstance(v, list) or len(v) == 0:
        raise SpecError(path, f"expected an array of tables: {POLE_FORMS}")
    out: list[PolePair | RealPole] = []
    for i, item in enumerate(v):
        t = _Table(item, f"{path}[{i}]")
        if t.has("real_rad_s"):
            a = t.number("real_rad_s")
            if a >= 0:
                raise SpecError(t.key("real_rad_s"), f"a real pole must be stable (negative), got {a:g}")
            out.append(RealPole(-a))
        elif t.has("zeta"):
            w = t.freq("freq")
            out.append(PolePair(w, t.number("zeta", lo=0.0)))
            if out[-1].zeta == 0.0:
                raise SpecError(t.key("zeta"), "zeta = 0 puts the poles on the imaginary axis; give zeta > 0")
        else:
            out.append(RealPole(t.freq("freq")))
        t.finish()
    got = sum(p.order for p in out)
    if got != count:
        raise SpecError(path, f"the nominal model has order {count}, these poles add up to order {got}: give "
                        f"poles whose orders sum to {count} ({POLE_FORMS})")
    return tuple(out)


def _outer_loop(v: Any, nominal_order: int) -> OuterLoopSpec:
    t = _Table(v, "outer_loop")
    method = t.string("method", choices=("poles", "targets"))
    if method == "poles":
        cp = _poles(t.get("controller_poles"), t.key("controller_poles"), nominal_order)
        ep = _poles(t.get("estimator_poles"), t.key("estimator_poles"), nominal_order)
        t.finish()
        return OuterLoopSpec("poles", controller_poles=cp, estimator_poles=ep, nominal_order=nominal_order)
    # targets: crossover and phase margin always; gain margin and Ms are optional targets
    # (a first-order loop may have no phase crossover at all, hence no finite gain margin)
    out = OuterLoopSpec(
        "targets",
        crossover_rad_s=t.freq("crossover"),
        gain_margin_db=t.number("gain_margin_db", positive=True) if t.has("gain_margin_db") else None,
        phase_margin_deg=t.number("phase_margin_deg", positive=True, hi=90.0),
        sensitivity_peak_db=t.number("sensitivity_peak_db", positive=True) if t.has("sensitivity_peak_db") else None,
        nominal_order=nominal_order,
    )
    t.used.update(("gain_margin_db", "sensitivity_peak_db"))
    t.finish()
    return out


def _weight(v: Any) -> WeightSpec:
    t = _Table(v, "weight")
    b = _Table(t.get("base"), "weight.base")
    upper = b.number("upper_db", lo=-300.0, hi=300.0)
    lower = b.number("lower_db", lo=-300.0, hi=300.0)
    bw = b.freq("bandwidth")
    order = b.get("order", 1)
    if isinstance(order, bool) or not isinstance(order, int) or order < 1 or order > 4:
        raise SpecError("weight.base.order", f"expected an integer 1..4, got {order!r}")
    b.finish()
    if lower >= upper:
        raise SpecError("weight.base.lower_db", f"lower bound {lower} dB must be below upper_db {upper} dB")
    peaks = []
    raw = t.get("peaks", [])
    if not isinstance(raw, list):
        raise SpecError("weight.peaks", "expected an array of tables")
    for i, item in enumerate(raw):
        p = _Table(item, f"weight.peaks[{i}]")
        w = p.freq("freq")
        z = p.number("zeta", positive=True)
        d = p.number("depth_db", lo=-300.0)
        if d >= 0:
            raise SpecError(p.key("depth_db"), f"expected a negative depth of 1/W_peak in dB, got {d}")
        p.finish()
        peaks.append(PeakSpec(w, z, d))
    factor = _state_space(t.get("factor"), "weight.factor") if t.has("factor") else None
    t.finish()
    return WeightSpec(upper, lower, bw, int(order), tuple(peaks), factor)


def _synthesis(v: Any) -> SynthesisSpec:
    t = _Table(v, "synthesis")
    pr = t.number("pole_radius", None, positive=True, hi=1.0) if t.has("pole_radius") else None
    if pr is not None and pr >= 1.0:
        raise SpecError("synthesis.pole_radius", f"expected a radius below 1, got {pr}")
    ms = t.number("sensitivity_limit_db", positive=True) if t.has("sensitivity_limit_db") else None
    over = (t.number("sensitivity_limit_over_baseline_db", positive=True)
            if t.has("sensitivity_limit_over_baseline_db") else None)
    if over is not None and ms is not None:
        raise SpecError("synthesis.sensitivity_limit_over_baseline_db",
                        "give either sensitivity_limit_db (absolute) or sensitivity_limit_over_baseline_db, not both")
    out = SynthesisSpec(
        solver=t.string("solver", "CLARABEL", choices=SOLVERS),
        domain=t.string("domain", "discrete", choices=DOMAINS),
        pole_radius=pr,
        sensitivity_limit_db=ms,
        sensitivity_limit_method=t.string("sensitivity_limit_method", "bandwidth_search",
                                          choices=("bandwidth_search", "lmi")),
        regularize=bool(t.get("regularize", True)),
        gamma_relax=t.number("gamma_relax", 0.02, positive=True, hi=10.0),
        xy_margin=t.number("xy_margin", 0.03, positive=True, hi=1.0),
        noise_for_riccati=t.number("noise_for_riccati", 1e-4, positive=True),
        method=t.string("method", "hinf", choices=("hinf", "convex")),
        sensitivity_limit_over_baseline_db=over,
    )
    if not isinstance(t.data.get("regularize", True), bool):
        raise SpecError("synthesis.regularize", "expected true or false")
    t.finish()
    return out


def _implementation(v: Any) -> ImplementationSpec:
    t = _Table(v, "implementation")
    d = t.get("delay_samples", 0)
    if isinstance(d, bool) or d not in (0, 1):
        raise SpecError("implementation.delay_samples", f"expected 0 or 1, got {d!r}")
    out = ImplementationSpec(
        delay_samples=int(d),
        outer_loop=t.string("outer_loop", "current", choices=("current", "prediction", "tustin")),
        discretization=t.string("discretization", "tustin", choices=("zoh", "tustin")),
    )
    t.finish()
    return out


def _disturbance(v: Any) -> DisturbanceSpec:
    t = _Table(v, "disturbance")
    kind = t.string("kind", "white", choices=("white", "lowpass"))
    if kind == "white":
        t.finish()
        return DisturbanceSpec()
    w = t.freq("corner")
    order = t.get("order", 2)
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 4:
        raise SpecError("disturbance.order", f"expected an integer 1..4, got {order!r}")
    t.finish()
    return DisturbanceSpec("lowpass", w, order)


def _can(v: Any) -> CanSpec:
    t = _Table(v, "can")
    ids = []
    for k, dflt in (("sensor_id", 0x100), ("command_id", 0x101), ("control_id", 0x102)):
        x = t.get(k, dflt)
        if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x <= 0x7FF:
            raise SpecError(t.key(k), f"expected an 11-bit CAN identifier 0..0x7FF, got {x!r}")
        ids.append(x)
    t.finish()
    if len(set(ids)) != 3:
        raise SpecError("can", f"the three CAN identifiers must differ, got {[hex(i) for i in ids]}")
    return CanSpec(*ids)


def _baselines(v: Any) -> BaselineSpec:
    t = _Table(v, "baselines")
    w = t.freq("conventional_q", 0.0)
    t.finish()
    return BaselineSpec(w)


# ---------------------------------------------------------------------------
# plant population (issue 13): uncertainty ranges, explicit variants, disturbance set


@dataclass(frozen=True)
class SectionVariation:
    """Relative variations of one plant section: (lo, hi) offsets, factor 1 + lo .. 1 + hi."""

    name: str
    frequency: tuple[float, float] = (0.0, 0.0)
    damping: tuple[float, float] = (0.0, 0.0)
    gain: tuple[float, float] = (0.0, 0.0)
    sign_flip: bool = False


@dataclass(frozen=True)
class PlantVariant:
    """An explicit full plant: sections in series, a state space, or a measured frequency response."""

    name: str
    sections: tuple[Section, ...] = ()
    state_space: StateSpaceData | None = None
    frd: str = ""                 # .csv / .npz / .mat (dobgen.plant.frd), resolved against the spec's directory
    frd_order: int = 0            # fitted model order (0: the smallest that fits)
    frd_max_error: float = 0.05   # refuse the fit above this relative error


@dataclass(frozen=True)
class PopulationSpec:
    loop_gain: tuple[float, float] = (0.0, 0.0)
    corners: bool = True
    samples: int = 0
    seed: int = 1
    max_corners: int = 4096
    sections: tuple[SectionVariation, ...] = ()
    variants: tuple[PlantVariant, ...] = ()
    design: str = "nominal"          # nominal | robust (H-inf: weight-bandwidth search over the members)
    ms_allowance_db: float = 0.5     # robust: worst Ms with the DO <= worst Ms without + this
    objective: str = "bandwidth"     # robust: widest bandwidth | "pes_3sigma": least worst-case PES 3-sigma
    pes_3sigma_max: float | None = None   # robust: worst-case PES 3-sigma (disturbance set) <= this


@dataclass(frozen=True)
class FlutterSpec:
    """Second-order filtered white noise at the plant output (disk flutter, narrowband)."""

    w_rad_s: float
    zeta: float
    amplitude: float          # standard deviation of the flutter displacement


@dataclass(frozen=True)
class DisturbanceSetSpec:
    """The disturbances of the loop that runs, with the rotating-media bookkeeping."""

    force_noise: float = 1.0          # std of white noise at the plant input, per sample
    sensor_noise: float = 0.0         # std of white measurement noise at the output
    flutter: tuple[FlutterSpec, ...] = ()
    runout_harmonics: tuple[tuple[int, float, float], ...] = ()   # (harmonic, amplitude, phase_deg)
    runout_sequence: tuple[float, ...] = ()                        # one value per sector
    revolutions: int = 50
    sectors_per_rev: int = 0          # 0: no rotation (no RPE/NRPE split)
    seed: int = 1


def _rel_range(t: _Table, k: str, lo_limit: float) -> tuple[float, float]:
    """A relative variation: r (symmetric, 1 -/+ r) or [lo, hi] offsets."""
    if not t.has(k):
        t.get(k, None)
        return (0.0, 0.0)
    v = t.get(k)
    if isinstance(v, list):
        if len(v) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
            raise SpecError(t.key(k), f"expected a number r (for 1 -/+ r) or [lo, hi] offsets, got {v!r}")
        lo, hi = float(v[0]), float(v[1])
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise SpecError(t.key(k), f"expected finite [lo, hi] with lo <= hi, got {v!r}")
    else:
        r = t.number(k, nonneg=True)
        lo, hi = -r, r
    if lo <= lo_limit:
        raise SpecError(t.key(k), f"the factor 1 {'-' if lo < 0 else '+'} {abs(lo):g} = {1 + lo:g} must stay "
                        f"above {1 + lo_limit:g} (a relative variation r must be below 1)")
    return (lo, hi)


def _int(t: _Table, k: str, default: int, lo: int, hi: int) -> int:
    v = t.get(k, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise SpecError(t.key(k), f"expected an integer {lo}..{hi}, got {v!r}")
    return int(v)


def _bool(t: _Table, k: str, default: bool) -> bool:
    v = t.get(k, default)
    if not isinstance(v, bool):
        raise SpecError(t.key(k), f"expected true or false, got {v!r}")
    return v


def _tables(t: _Table, k: str) -> list[_Table]:
    """An optional array of tables under key ``k``."""
    raw = t.get(k, [])
    if not isinstance(raw, list):
        raise SpecError(t.key(k), "expected an array of tables")
    return [_Table(item, f"{t.key(k)}[{i}]") for i, item in enumerate(raw)]


def _population(v: Any, section_names: tuple[str, ...]) -> PopulationSpec:
    t = _Table(v, "population")
    secs = []
    for s in _tables(t, "sections"):
        name = s.string("name")
        if name not in section_names:
            have = ", ".join(section_names) if section_names else "none (the plant is a state space)"
            raise SpecError(s.key("name"), f"no plant section named {name!r}; sections: {have}")
        secs.append(SectionVariation(name, _rel_range(s, "frequency", -1.0), _rel_range(s, "damping", -1.0),
                                     _rel_range(s, "gain", -1.0), _bool(s, "sign_flip", False)))
        s.finish()
    names = [s.name for s in secs]
    if len(set(names)) != len(names):
        raise SpecError("population.sections", "a section is listed twice")
    variants = []
    for vt in _tables(t, "variants"):
        name = vt.string("name")
        if sum(vt.has(k) for k in ("sections", "state_space", "frd")) != 1:
            raise SpecError(vt.path, "give one of sections (in series, like plant.sections), state_space or frd")
        if vt.has("frd"):
            f = vt.get("frd")
            if not isinstance(f, str) or not f.lower().endswith((".csv", ".npz", ".mat")):
                raise SpecError(vt.key("frd"), f"expected a .csv, .npz or .mat file name, got {f!r}")
            variants.append(PlantVariant(name, frd=f, frd_order=_int(vt, "order", 0, 0, 40),
                                         frd_max_error=vt.number("max_error", 0.05, positive=True, hi=1.0)))
        elif vt.has("sections"):
            rs = vt.get("sections")
            if not isinstance(rs, list) or not rs:
                raise SpecError(vt.key("sections"), "expected a non-empty array of tables")
            ss_ = tuple(_section(_Table(x, f"{vt.key('sections')}[{j}]")) for j, x in enumerate(rs))
            variants.append(PlantVariant(name, sections=ss_))
        else:
            variants.append(PlantVariant(name, state_space=_state_space(vt.get("state_space"),
                                                                        vt.key("state_space"))))
        vt.finish()
    vn = [x.name for x in variants]
    if len(set(vn)) != len(vn):
        raise SpecError("population.variants", "duplicate variant name")
    out = PopulationSpec(loop_gain=_rel_range(t, "loop_gain", -1.0), corners=_bool(t, "corners", True),
                         samples=_int(t, "samples", 0, 0, 100000), seed=_int(t, "seed", 1, 0, 2 ** 31 - 1),
                         max_corners=_int(t, "max_corners", 4096, 1, 1 << 20),
                         sections=tuple(secs), variants=tuple(variants),
                         design=t.string("design", "nominal", choices=("nominal", "robust")),
                         ms_allowance_db=t.number("ms_allowance_db", 0.5, nonneg=True, hi=20.0),
                         objective=t.string("objective", "bandwidth", choices=("bandwidth", "pes_3sigma")),
                         pes_3sigma_max=t.number("pes_3sigma_max", positive=True) if t.has("pes_3sigma_max") else None)
    t.finish()
    return out


def _disturbance_set(v: Any) -> DisturbanceSetSpec:
    t = _Table(v, "disturbance_set")
    fl = []
    for f in _tables(t, "flutter"):
        fl.append(FlutterSpec(f.freq("freq"), f.number("zeta", positive=True, hi=1.0),
                              f.number("amplitude", nonneg=True)))
        f.finish()
    sectors = _int(t, "sectors_per_rev", 0, 0, 100000)
    harm, seq = [], ()
    if t.has("runout"):
        r = _Table(t.get("runout"), "disturbance_set.runout")
        if sectors == 0:
            raise SpecError("disturbance_set.sectors_per_rev", "repeatable runout needs sectors_per_rev >= 2")
        hr = r.get("harmonics", [])
        if not isinstance(hr, list):
            raise SpecError(r.key("harmonics"), "expected an array of [harmonic, amplitude, phase_deg]")
        for i, h in enumerate(hr):
            ok = isinstance(h, list) and len(h) in (2, 3) and isinstance(h[0], int) and not isinstance(h[0], bool) \
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in h)
            if not ok or not 1 <= h[0] <= sectors // 2 or h[1] < 0:
                raise SpecError(f"{r.key('harmonics')}[{i}]", f"expected [harmonic 1..{sectors // 2}, amplitude "
                                f">= 0, phase_deg], got {h!r}")
            harm.append((int(h[0]), float(h[1]), float(h[2]) if len(h) == 3 else 0.0))
        sq = r.get("sequence", [])
        if sq:
            ok = isinstance(sq, list) and len(sq) == sectors and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in sq)
            if not ok:
                raise SpecError(r.key("sequence"), f"expected {sectors} finite numbers (one per sector)")
            seq = tuple(float(x) for x in sq)
        r.finish()
    out = DisturbanceSetSpec(
        force_noise=t.number("force_noise", 1.0, nonneg=True), sensor_noise=t.number("sensor_noise", 0.0, nonneg=True),
        flutter=tuple(fl), runout_harmonics=tuple(harm), runout_sequence=tuple(seq),
        revolutions=_int(t, "revolutions", 50, 2, 100000), sectors_per_rev=sectors, seed=_int(t, "seed", 1, 0, 2 ** 31 - 1))
    t.finish()
    if sectors == 1:
        raise SpecError("disturbance_set.sectors_per_rev", "expected 0 (no rotation) or >= 2")
    return out


# ---------------------------------------------------------------------------
# convex DO synthesis (issue 9): [convex], used when synthesis.method = "convex"


@dataclass(frozen=True)
class RejectionSpec:
    """|S_with / S_without| <= max_db at one frequency (low-frequency rejection)."""

    w_rad_s: float
    max_db: float


@dataclass(frozen=True)
class ConvexSpec:
    """The convex (Youla) DO problem; see :mod:`dobgen.convex.convex`.  Caps on variances are changes
    in % against the loop that runs without the DO; ``*_delta_db`` bounds are relative to it."""

    basis: str = "fir"                     # fir | laguerre | kautz
    n_params: int = 20                     # coefficients of Q
    n_fir: int = 12                        # kautz: FIR taps after the loop-pole functions
    pole_repeat: int = 2                   # kautz: each loop pole this many times
    laguerre_pole: float = 0.0             # laguerre: 0 = exp(-2 pi f_c / fs) of the outer loop
    ms_max_db: float | None = None         # absolute |S| bound (dB) ...
    ms_delta_db: float | None = 0.0        # ... or relative to the Ms without the DO
    mt_max_db: float | None = None         # |T| bound (dB)
    noise_cap_pct: float | None = None     # output-noise variance change cap (%)
    pes_cap_pct: float | None = None       # PES variance change cap (%), e.g. -20.9
    effort_delta_db: float | None = None   # peak |u / n| (K S) <= its value without the DO + this
    effort_var_cap_pct: float | None = None  # variance of u under the plant-input disturbance: change cap (%)
    rejection: tuple[RejectionSpec, ...] = ()
    sensor_noise: float = 0.0              # std of white sensor noise (y units), in the objective
    weight_pes: float = 1.0                # objective: weight_pes * PES / PES_0
    weight_noise: float = 0.0              #          + weight_noise * noise / noise_0
    narrowband_weight: float = 0.0         #          + this * sum over weight.peaks of |y / d|^2 / |y_0 / d|^2
    uncertainty: float = 0.0               # |delta| of a multiplicative plant uncertainty (low frequency) ...
    uncertainty_hf: float | None = None    # ... rising to this at high frequency (weight (r0 + r_hf s/wc) / (1 + s/wc))
    uncertainty_corner_rad_s: float = 0.0  # wc of that weight
    uncertainty_from_population: bool = False  # ... or max_i |P_i / P - 1| over the population
    variant_ms_delta_db: float | None = 0.5    # Ms on each population member <= its own Ms without DO + this
    do_stability: str = "verify"           # verify | enforce (Re(1 + G Q) > 0 on the grid)
    grid_points: int = 1200
    margin_db: float = 0.02                # the solve tightens every bound by this (room for order reduction)
    max_order: int | None = None           # realized DO order limit (default: lowest that keeps the figures)
    objective: str = "pes"                 # pes (weight_* above) | disturbance_set (the [disturbance_set]'s PES)
    pes_3sigma_max: float | None = None    # [disturbance_set] PES 3-sigma cap, absolute (y units) ...
    pes_3sigma_cap_pct: float | None = None  # ... or its change against the loop without the DO (%)
    rro_pp_max: float | None = None        # peak-to-peak steady-state error of the set's repeatable runout
    nrpe_3sigma_max: float | None = None   # NRPE 3-sigma cap (expected over the set's revolutions)


def _convex(v: Any) -> ConvexSpec:
    t = _Table(v, "convex")
    basis = t.string("basis", "fir", choices=("fir", "laguerre", "kautz"))
    n = _int(t, "n_params", 20, 2, 200)
    nf = _int(t, "n_fir", 12, 1, 200)
    if basis == "kautz" and nf > n:
        raise SpecError("convex.n_fir", f"expected at most n_params = {n}, got {nf}")
    if t.has("ms_max_db") and t.has("ms_delta_db"):
        raise SpecError("convex.ms_max_db", "give either ms_max_db (absolute) or ms_delta_db (relative), not both")
    opt = lambda k, **kw: t.number(k, **kw) if t.has(k) else (t.get(k, None))  # noqa: E731
    ms_abs = opt("ms_max_db")
    ms_rel = opt("ms_delta_db", lo=-20.0, hi=20.0) if not t.has("ms_max_db") and t.has("ms_delta_db") else None
    if ms_abs is None and ms_rel is None:
        ms_rel = 0.0
    rej = []
    for r in _tables(t, "rejection"):
        rej.append(RejectionSpec(r.freq("freq"), r.number("max_db", hi=0.0)))
        r.finish()
    lp = t.number("laguerre_pole", 0.0, nonneg=True, hi=0.999)
    out = ConvexSpec(
        basis=basis, n_params=n, n_fir=nf, pole_repeat=_int(t, "pole_repeat", 2, 1, 8), laguerre_pole=lp,
        ms_max_db=ms_abs, ms_delta_db=ms_rel, mt_max_db=opt("mt_max_db"),
        noise_cap_pct=opt("noise_cap_pct", lo=-100.0), pes_cap_pct=opt("pes_cap_pct", lo=-100.0),
        effort_delta_db=opt("effort_delta_db"), effort_var_cap_pct=opt("effort_var_cap_pct", lo=-100.0),
        rejection=tuple(rej),
        sensor_noise=t.number("sensor_noise", 0.0, nonneg=True),
        weight_pes=t.number("weight_pes", 1.0, nonneg=True), weight_noise=t.number("weight_noise", 0.0, nonneg=True),
        narrowband_weight=t.number("narrowband_weight", 0.0, nonneg=True),
        uncertainty=t.number("uncertainty", 0.0, nonneg=True, hi=0.99),
        uncertainty_hf=t.number("uncertainty_hf", nonneg=True, hi=10.0) if t.has("uncertainty_hf") else None,
        uncertainty_corner_rad_s=t.freq("uncertainty_corner") if t.has("uncertainty_hf") else
        t.freq("uncertainty_corner", 0.0),
        uncertainty_from_population=_bool(t, "uncertainty_from_population", False),
        variant_ms_delta_db=opt("variant_ms_delta_db", lo=0.0) if t.has("variant_ms_delta_db") else 0.5,
        do_stability=t.string("do_stability", "verify", choices=("verify", "enforce")),
        grid_points=_int(t, "grid_points", 1200, 100, 20000),
        margin_db=t.number("margin_db", 0.02, nonneg=True, hi=1.0),
        max_order=_int(t, "max_order", 0, 1, 200) if t.has("max_order") else None,
        objective=t.string("objective", "pes", choices=("pes", "disturbance_set")),
        pes_3sigma_max=t.number("pes_3sigma_max", positive=True) if t.has("pes_3sigma_max") else None,
        pes_3sigma_cap_pct=opt("pes_3sigma_cap_pct", lo=-100.0),
        rro_pp_max=t.number("rro_pp_max", positive=True) if t.has("rro_pp_max") else None,
        nrpe_3sigma_max=t.number("nrpe_3sigma_max", positive=True) if t.has("nrpe_3sigma_max") else None,
    )
    t.finish()
    if out.pes_3sigma_max is not None and out.pes_3sigma_cap_pct is not None:
        raise SpecError("convex.pes_3sigma_max", "give either pes_3sigma_max (absolute) or pes_3sigma_cap_pct "
                        "(relative), not both")
    if out.objective == "disturbance_set":
        for k in ("sensor_noise", "weight_pes", "weight_noise", "narrowband_weight"):
            if t.has(k):
                raise SpecError(f"convex.{k}", "applies to objective = \"pes\" only: with objective = "
                                "\"disturbance_set\" the objective is the [disturbance_set]'s PES variance "
                                "(its sensor_noise, force_noise, flutter and runout)")
    if out.uncertainty_corner_rad_s and out.uncertainty_hf is None:
        raise SpecError("convex.uncertainty_corner", "a corner frequency needs convex.uncertainty_hf")
    if out.objective == "pes" and out.weight_pes == 0 and out.weight_noise == 0 and out.narrowband_weight == 0:
        raise SpecError("convex.weight_pes", "the objective is empty: give weight_pes, weight_noise or "
                        "narrowband_weight > 0")
    return out


# ---------------------------------------------------------------------------
# plant from measured data (plant.frd) and physical units (helper E)


@dataclass(frozen=True)
class FrdSpec:
    """A measured frequency response as the plant (``plant.frd``); fitted by :mod:`dobgen.plant.frd`."""

    path: str                          # resolved against the spec file's directory by load_spec
    order: int = 0                     # rational model order of P (0: smallest order that fits)
    max_order: int = 16
    nominal_order: int = 0             # 0: nominal given as plant.nominal_state_space
    nominal_max_rad_s: float = 0.0     # fit the nominal model below this frequency (0: all)
    max_error: float = 0.05            # refuse the fit above this relative error at any frequency
    sha256: str = ""                   # of the data file (load_spec)


@dataclass(frozen=True)
class UnitsSpec:
    """Physical units of the plant signals (DBC signal units, reports)."""

    input: str = ""     # u, e.g. "A"
    output: str = ""    # y, e.g. "rad"


def _units(p: "_Table") -> UnitsSpec:
    out = UnitsSpec(p.string("u_unit", ""), p.string("y_unit", ""))
    for k, v in (("u_unit", out.input), ("y_unit", out.output)):   # written into the DBC and C comments
        if len(v) > 32 or not all(" " <= c <= "~" and c not in '"\\' for c in v) or "*/" in v:
            raise SpecError(p.key(k), f"expected a unit of at most 32 printable ASCII characters without quotes, "
                            f"backslashes or '*/' (it is written into the DBC and the C; e.g. 'um' for micrometres), got {v!r}")
    return out


def _frd(p: "_Table") -> FrdSpec:
    path = p.get("frd")
    if not isinstance(path, str) or not path.lower().endswith((".csv", ".npz", ".mat")):
        raise SpecError("plant.frd", f"expected a .csv, .npz or .mat file name, got {path!r}")
    f = _Table(p.get("fit", {}), "plant.fit")

    def count(k, dflt, lo, hi):
        x = f.get(k, dflt)
        if isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi:
            raise SpecError(f.key(k), f"expected an integer {lo}..{hi}, got {x!r}")
        return x
    out = FrdSpec(path, order=count("order", 0, 0, 40), max_order=count("max_order", 16, 1, 40),
                  nominal_order=count("nominal_order", 0, 0, 8),
                  nominal_max_rad_s=f.freq("nominal_max", 0.0),
                  max_error=f.number("max_error", 0.05, positive=True, hi=1.0))
    f.finish()
    return out


def _resolve_frd(spec: "Spec", base: Path) -> "Spec":
    """Resolve plant.frd against the spec's directory and fold the data file into the hashes."""
    import dataclasses
    if spec.plant_frd is None:
        return spec
    f = (base / spec.plant_frd.path).resolve()
    try:
        raw = f.read_bytes()
    except OSError as e:
        raise SpecError("plant.frd", f"cannot read {f}: {e.strerror}") from None
    h = hashlib.sha256(raw).hexdigest()
    frd = dataclasses.replace(spec.plant_frd, path=str(f), sha256=h)
    return dataclasses.replace(spec, plant_frd=frd, sha256=hashlib.sha256((spec.sha256 + h).encode()).hexdigest())


# ---------------------------------------------------------------------------
# names, sizes and sampling: checked up front, with the cause (issue 10 item 7)

MAX_NAME = 40  # the name prefixes every generated file and C symbol (<name>_q31_vectors.h, test_<name>_q31)
# generated-file and runtime-file stems a design name must not collide with (codegen output directory)
RESERVED_PREFIXES = ("dob_", "sil_", "pil_", "test_", "unity", "build")
RESERVED_NAMES = ("dob", "sil", "pil", "test", "model", "codegen", "makefile", "main")
# Size limits: the two LMI stages have ~n^2 decision variables for a generalized plant of order n,
# and the interior-point cost grows like n^6.  Measured (HDD with added modes, 2 shared cores):
# plant order 6 (n = 10) 9 s, order 18 (n = 22) 31 s, order 24 (n = 28) 619 s; order 124 ran 25 min / 5 GB.
MAX_PLANT_ORDER = 20
MAX_NOMINAL_ORDER = 12
MAX_GENERALIZED_ORDER = 26


def check_name(name: str, path: str = "name") -> str:
    """A design name usable as a C symbol prefix and file-name stem, or :class:`SpecError`."""
    if not isinstance(name, str) or not name:
        raise SpecError(path, f"expected a non-empty lower-case C identifier, got {name!r}")
    shown = name if len(name) <= 60 else name[:57] + "..."
    if len(name) > MAX_NAME:
        raise SpecError(path, f"the name is {len(name)} characters long; at most {MAX_NAME} (it prefixes every "
                        f"generated file and C symbol), got {shown!r}")
    if not name.isidentifier() or not name.isascii() or name.lower() != name or name.startswith("_"):
        raise SpecError(path, f"expected a lower-case C identifier (used as symbol prefix) that does not start "
                        f"with '_', got {shown!r}")
    if name in RESERVED_NAMES or name.startswith(RESERVED_PREFIXES):
        raise SpecError(path, f"{name!r} collides with dobgen's runtime and generated files (reserved: "
                        f"{', '.join(RESERVED_NAMES)} and names starting with {', '.join(RESERVED_PREFIXES)}); "
                        f"choose another name")
    return name


def _orders(sp: "Spec") -> tuple[int, int]:
    """Orders of the plant and the nominal model (a measured plant: the largest fit order allowed)."""
    frd = getattr(sp, "plant_frd", None)
    if frd is not None:
        n_n = frd.nominal_order or (len(sp.nominal_ss.A) if sp.nominal_ss is not None else 0)
        return frd.order or frd.max_order, n_n
    if sp.plant_ss is not None:
        return len(sp.plant_ss.A), len(sp.nominal_ss.A)
    return (sum(len(x.den) - 1 for x in sp.sections),
            sum(len(x.den) - 1 for x in sp.sections if x.name in sp.nominal))


def _modes(sections, names, ss) -> list[tuple[str, complex]]:
    """(where, pole) for every pole of the given sections (or the state space)."""
    import numpy as np
    if ss is not None:
        return [("state space", complex(r)) for r in np.linalg.eigvals(np.array(ss.A))]
    return [(f"section {x.name!r}", complex(r)) for x in sections if x.name in names
            for r in (np.roots(x.den) if len(x.den) > 1 else ())]


def check_sizes(sp: "Spec") -> None:
    """Refuse problems too large for the LMI synthesis before any work (limits and reasons stated)."""
    n_p, n_n = _orders(sp)
    where = "plant.state_space" if sp.plant_ss is not None else "plant.sections"
    frd = getattr(sp, "plant_frd", None)
    if frd is not None:  # a measured plant: the fit order (or its upper limit) is what sets the size
        where = "plant.fit.order" if frd.order else "plant.fit.max_order"
    if n_p > MAX_PLANT_ORDER:
        raise SpecError(where, f"the plant has order {n_p}; dobgen handles at most {MAX_PLANT_ORDER}: the LMI "
                        f"synthesis has ~n^2 variables and costs ~n^6 in the generalized plant's order n "
                        f"(order 124 took 25 min and 5 GB): reduce the model first (e.g. balanced truncation, "
                        f"keeping the modes near and below the crossover)")
    if n_n > MAX_NOMINAL_ORDER:
        raise SpecError("plant.nominal" if sp.plant_ss is None else "plant.nominal_state_space",
                        f"the nominal model has order {n_n}; at most {MAX_NOMINAL_ORDER} (pole placement by "
                        f"Ackermann's formula loses accuracy with the order, and the controller's order adds to "
                        f"the synthesis problem): use a low-order nominal model of the dominant dynamics")
    w = sp.weight
    n_g = n_p + n_n + sp.implementation.delay_samples + w.order + 2 * len(w.peaks)
    if n_g > MAX_GENERALIZED_ORDER:
        raise SpecError(where, f"the generalized plant would have order {n_g} (plant {n_p} + controller {n_n} + "
                        f"delay {sp.implementation.delay_samples} + weight {w.order + 2 * len(w.peaks)}); "
                        f"dobgen handles at most {MAX_GENERALIZED_ORDER}: the LMI synthesis costs ~n^6; reduce "
                        f"the plant or the weight order")


def check_sampling(sp: "Spec") -> None:
    """Frequencies the sampled loop cannot represent: refused with the cause, before any solve."""
    import numpy as np
    fs = sp.sample_rate_hz
    nyq = np.pi * fs  # rad/s
    ny = f"Nyquist {fs / 2:g} Hz at sample_rate_hz = {fs:g}"
    for where, r in _modes(sp.sections, sp.nominal, sp.nominal_ss):
        if abs(r.imag) > nyq:
            raise SpecError("plant.nominal" if sp.plant_ss is None else "plant.nominal_state_space",
                            f"the nominal model's {where} has a mode at {abs(r) / 2 / np.pi:.6g} Hz, above "
                            f"the {ny}: the sampled estimator cannot track it (it aliases); leave that mode out "
                            f"of the nominal model or raise sample_rate_hz")
    if sp.weight.bandwidth_rad_s >= nyq:
        raise SpecError("weight.base.bandwidth", f"the weight bandwidth {sp.weight.bandwidth_rad_s / 2 / np.pi:.4g} "
                        f"Hz is at or above the {ny}: the discrete weight cannot represent it; give a bandwidth "
                        f"well below {fs / 2:g} Hz")
    for i, pk in enumerate(sp.weight.peaks):
        if pk.w_rad_s >= nyq:
            raise SpecError(f"weight.peaks[{i}].freq", f"the peak at {pk.w_rad_s / 2 / np.pi:.4g} Hz is at or above "
                            f"the {ny}: a disturbance there cannot be seen by a loop sampled at {fs:g} Hz")
    ol = sp.outer_loop
    if ol.method == "targets" and ol.crossover_rad_s >= nyq:
        raise SpecError("outer_loop.crossover", f"the crossover {ol.crossover_rad_s / 2 / np.pi:.4g} Hz needs "
                        f"sample_rate_hz above twice it ({ol.crossover_rad_s / np.pi:.4g} Hz; in practice 6-20 "
                        f"times it); got {fs:g} Hz")
    for key, poles in (("controller_poles", ol.controller_poles), ("estimator_poles", ol.estimator_poles)):
        for i, p in enumerate(poles):
            if max(abs(r.imag) for r in p.roots()) > nyq:
                raise SpecError(f"outer_loop.{key}[{i}]", f"the pole pair ({p.describe()}) oscillates above the "
                                f"{ny}: mapped to the sampled loop it aliases; give poles below {fs / 2:g} Hz")


def sampling_notes(sp: "Spec") -> list[str]:
    """Facts about the sampling a user should know but that are not errors (printed by the CLI)."""
    import numpy as np
    fs = sp.sample_rate_hz
    names = tuple(x.name for x in sp.sections)
    above = sorted({float(f"{abs(r) / 2 / np.pi:.4g}") for _, r in _modes(sp.sections, names, sp.plant_ss)
                    if abs(r.imag) > np.pi * fs})
    if not above:
        return []
    return [f"plant modes at {', '.join(f'{f:g}' for f in above)} Hz lie above the Nyquist frequency "
            f"{fs / 2:g} Hz: the sampled loop sees them aliased (the ZOH model is exact at the samples)"]


def _resolve_population_frd(spec: "Spec", base: Path) -> "Spec":
    """Measured population variants: paths against the spec's directory, data folded into the hash."""
    from dataclasses import replace
    pop = spec.population
    if pop is None or not any(v.frd for v in pop.variants):
        return spec
    out, h = [], spec.sha256
    for i, v in enumerate(pop.variants):
        if v.frd:
            f = (base / v.frd).resolve()
            try:
                h = hashlib.sha256((h + hashlib.sha256(f.read_bytes()).hexdigest()).encode()).hexdigest()
            except OSError as e:
                raise SpecError(f"population.variants[{i}].frd", f"cannot read {f}: {e.strerror}") from None
            v = replace(v, frd=str(f))
        out.append(v)
    return replace(spec, population=replace(pop, variants=tuple(out)), sha256=h)


def parse_population_tables(data: dict, spec: "Spec") -> "Spec":
    """``spec`` with the ``[population]`` and ``[disturbance_set]`` tables of ``data``: a file
    holding only those tables, or a whole spec (whose other tables are then not used)."""
    from dataclasses import replace
    if "plant" in data:
        data = {k: data[k] for k in ("population", "disturbance_set") if k in data}
    t = _Table(data, "")
    names = tuple(x.name for x in spec.sections)
    pop = _population(t.get("population"), names) if t.has("population") else spec.population
    dset = _disturbance_set(t.get("disturbance_set")) if t.has("disturbance_set") else spec.disturbance_set
    t.finish()
    if pop is None:
        raise SpecError("population", "the population file has no [population] table")
    return replace(spec, population=pop, disturbance_set=dset)


# ---------------------------------------------------------------------------
# code generation defaults (issue 11): [codegen], carried in design.json to `dobgen codegen`

CODEGEN_REALIZATIONS = ("auto", "dense", "modal", "sos")
CODEGEN_FORMATS = ("float32", "q31", "q15")


@dataclass(frozen=True)
class CodegenSpec:
    """Defaults for ``dobgen codegen`` (its command-line options override them).

    Every field is ``None`` when the spec does not give it (codegen then uses its own default),
    so that codegen can say where each value came from.
    """

    realization: str | None = None          # auto | dense | modal | sos
    error_budget_factor: float | None = None  # auto: error budget = this x the dense realization's bound (4)
    do_ramp_samples: int | None = None      # u_DO ramp when the DO is switched (power of two 1..4096; 16)
    max_ms_loss_db: float | None = None     # codegen --order: refuse a reduced DO raising Ms by more (0.5)
    format: str | None = None               # float32 | q31 | q15 (default for --format)
    max_pes_loss_pct: float | None = None   # codegen --order: refuse losing more points of PES improvement (2)

    def as_dict(self) -> dict:
        """The keys the spec gives (design.json's ``codegen`` block)."""
        return {k: v for k, v in self.__dict__.items() if v is not None}


def parse_codegen_table(v: Any, path: str = "codegen") -> CodegenSpec:
    """Validate a ``[codegen]`` table (a spec's, or design.json's ``codegen`` block)."""
    t = _Table(v, path)
    out = CodegenSpec(
        realization=t.string("realization", choices=CODEGEN_REALIZATIONS) if t.has("realization") else None,
        error_budget_factor=t.number("error_budget_factor", positive=True) if t.has("error_budget_factor") else None,
        do_ramp_samples=_int(t, "do_ramp_samples", 0, 1, 4096) if t.has("do_ramp_samples") else None,
        max_ms_loss_db=t.number("max_ms_loss_db", nonneg=True) if t.has("max_ms_loss_db") else None,
        format=t.string("format", choices=CODEGEN_FORMATS) if t.has("format") else None,
        max_pes_loss_pct=t.number("max_pes_loss_pct", nonneg=True) if t.has("max_pes_loss_pct") else None,
    )
    t.used.update(CodegenSpec.__dataclass_fields__)   # every key is valid (listed when one is not)
    t.finish()
    r = out.do_ramp_samples
    if r is not None and r & (r - 1):
        raise SpecError(t.key("do_ramp_samples"), f"expected a power of two in 1..4096, got {r}")
    return out


# ---------------------------------------------------------------------------
# entry points


def parse_spec(data: dict, sha256: str = "") -> Spec:
    """Validate a parsed TOML document and return a :class:`Spec`."""
    t = _Table(data, "")
    name = check_name(t.string("name"))
    desc = t.string("description", "")
    fs = t.number("sample_rate_hz", positive=True)

    p = _Table(t.get("plant"), "plant")
    sections: list[Section] = []
    plant_ss = nominal_ss = None
    plant_frd = None
    nominal: tuple[str, ...] = ()
    if sum(p.has(k) for k in ("sections", "state_space", "frd")) > 1:
        raise SpecError("plant", "give one of plant.sections, plant.state_space or plant.frd")
    if p.has("sections"):
        raw = p.get("sections")
        if not isinstance(raw, list) or not raw:
            raise SpecError("plant.sections", "expected a non-empty array of tables")
        for i, item in enumerate(raw):
            sections.append(_section(_Table(item, f"plant.sections[{i}]")))
        names = [s.name for s in sections]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise SpecError("plant.sections", f"duplicate section name(s): {', '.join(sorted(dup))}")
        nom = p.get("nominal")
        if not isinstance(nom, list) or not nom or not all(isinstance(x, str) for x in nom):
            raise SpecError("plant.nominal", "expected a non-empty array of section names")
        for i, x in enumerate(nom):
            if x not in names:
                raise SpecError(f"plant.nominal[{i}]", f"no section named {x!r}; sections: {', '.join(names)}")
        nominal = tuple(nom)
        nominal_order = sum(len(s.den) - 1 for s in sections if s.name in nominal)
    elif p.has("state_space"):
        plant_ss = _state_space(p.get("state_space"), "plant.state_space")
        nominal_ss = _state_space(p.get("nominal_state_space"), "plant.nominal_state_space")
        nominal_order = len(nominal_ss.A)
    elif p.has("frd"):
        plant_frd = _frd(p)
        if plant_frd.nominal_order:
            if p.has("nominal_state_space"):
                raise SpecError("plant.fit.nominal_order", "give plant.fit.nominal_order or "
                                "plant.nominal_state_space, not both")
            nominal_order = plant_frd.nominal_order
        else:
            nominal_ss = _state_space(p.get("nominal_state_space"), "plant.nominal_state_space")
            nominal_order = len(nominal_ss.A)
    else:
        raise SpecError("plant", "required: plant.sections (with plant.nominal), plant.state_space (with "
                        "plant.nominal_state_space) or plant.frd (a measured frequency response)")
    full_scale = p.number("input_full_scale", 1.0, positive=True)
    units = _units(p)
    try:
        p.finish()
    except SpecError as e:  # name every plant form, not only the keys of the one in use
        raise SpecError(e.path, e.message + "; a plant is given as plant.sections (with plant.nominal), "
                        "plant.state_space (with plant.nominal_state_space) or plant.frd (with plant.fit)") from None

    outer = _outer_loop(t.get("outer_loop"), nominal_order)
    weight = _weight(t.get("weight"))
    synth = _synthesis(t.get("synthesis", {}))
    impl = _implementation(t.get("implementation", {}))
    dist = _disturbance(t.get("disturbance", {}))
    base = _baselines(t.get("baselines", {}))
    can = _can(t.get("can", {}))
    notes = t.string("notes", "")
    pop = _population(t.get("population"), tuple(x.name for x in sections)) if t.has("population") else None
    dset = _disturbance_set(t.get("disturbance_set")) if t.has("disturbance_set") else None
    cvx = _convex(t.get("convex", {}))
    cgen = parse_codegen_table(t.get("codegen", {}))
    t.finish()
    if synth.pole_radius is not None and synth.domain != "discrete":
        raise SpecError("synthesis.pole_radius", "a pole disk applies to discrete designs (domain = \"discrete\")")
    if dset is None and (cvx.objective == "disturbance_set" or cvx.pes_3sigma_max is not None
                         or cvx.pes_3sigma_cap_pct is not None):
        key = "objective" if cvx.objective == "disturbance_set" else (
            "pes_3sigma_max" if cvx.pes_3sigma_max is not None else "pes_3sigma_cap_pct")
        raise SpecError(f"convex.{key}", "needs a [disturbance_set] table (the disturbances it refers to)")
    if cvx.rro_pp_max is not None and (dset is None or not (dset.runout_harmonics or dset.runout_sequence)):
        raise SpecError("convex.rro_pp_max", "needs repeatable runout in the spec ([disturbance_set.runout])")
    if cvx.nrpe_3sigma_max is not None and (dset is None or not dset.sectors_per_rev):
        raise SpecError("convex.nrpe_3sigma_max", "needs a rotating disk: [disturbance_set] with sectors_per_rev")
    if synth.method == "convex" and synth.domain != "discrete":
        raise SpecError("synthesis.method", "the convex DO is designed for the loop that runs: it needs "
                        "synthesis.domain = \"discrete\"")
    sp = Spec(name, desc, fs, tuple(sections), nominal, plant_ss, nominal_ss,
                outer, weight, synth, full_scale, impl, dist, base, can, notes, sha256,
                population=pop, disturbance_set=dset, convex=cvx, plant_frd=plant_frd, units=units,
                codegen=cgen)
    check_sizes(sp)
    check_sampling(sp)
    if sp.population is not None:   # section variations that would do nothing (dobgen.plant.population)
        from dobgen.plant.population import check_variations
        check_variations(sp)
    return sp


def load_spec(path: str | Path) -> Spec:
    """Read and validate a TOML design spec."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise SpecError("<file>", f"cannot read {path}: {e.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SpecError("<file>", f"{path} is not valid TOML: {e}") from None
    return _resolve_population_frd(_resolve_frd(parse_spec(data, hashlib.sha256(raw).hexdigest()), path.parent),
                                   path.parent)
