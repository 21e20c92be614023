"""The validated design specification: immutable dataclasses, rad/s units throughout.

:func:`dobgen.spec.parse.load_spec` builds a :class:`Spec` from TOML; every field here is
already checked (types, ranges, cross-references).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "Section",
    "ModalPlantSpec",
    "ModeVariation",
    "StateSpaceData",
    "PolePair",
    "RealPole",
    "OuterLoopSpec",
    "PeakSpec",
    "WeightSpec",
    "SynthesisSpec",
    "ImplementationSpec",
    "DisturbanceSpec",
    "CanSpec",
    "BaselineSpec",
    "Spec",
    "SectionVariation",
    "PlantVariant",
    "PopulationSpec",
    "FlutterSpec",
    "DisturbanceSetSpec",
    "RejectionSpec",
    "ConvexSpec",
    "FrdSpec",
    "UnitsSpec",
    "CodegenSpec",
    "FS_MIN_HZ",
    "FS_MAX_HZ",
    "SOLVERS",
    "DOMAINS",
    "SECTION_KINDS",
    "CODEGEN_REALIZATIONS",
    "CODEGEN_FORMATS",
]


@dataclass(frozen=True)
class Section:
    """One factor of the plant transfer function, in rad/s units."""

    name: str
    kind: str
    num: tuple[float, ...]  # polynomial in s, highest power first
    den: tuple[float, ...]


@dataclass(frozen=True)
class ModalPlantSpec:
    """``[plant.modes]``: the plant as a sum of modes,
    ``gain * sum_i residue_i / (s^2 + 2 zeta_i w_i s + w_i^2)`` (``w_i = 0``: the rigid body
    ``residue / s^2``), as HDD benchmarks write it; ``names`` label the modes (``rigid`` for
    f = 0, else ``mode<i>``, the table's 1-based index)."""

    names: tuple[str, ...]
    f_hz: tuple[float, ...]
    zeta: tuple[float, ...]
    residue: tuple[float, ...]
    gain: float = 1.0


@dataclass(frozen=True)
class StateSpaceData:
    A: tuple[tuple[float, ...], ...]
    B: tuple[tuple[float, ...], ...]
    C: tuple[tuple[float, ...], ...]
    D: tuple[tuple[float, ...], ...]
    dt: float = 0.0  # sample time (s) of a discrete (identified) model; 0: continuous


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
    """The ``[outer_loop]`` section: the outer loop by its poles (``method = "poles"``) or by
    its targets (crossover, margins, Ms; ``method = "targets"``)."""

    method: str  # "poles" | "targets"
    controller_poles: tuple[PolePair | RealPole, ...] = ()
    estimator_poles: tuple[PolePair | RealPole, ...] = ()
    crossover_rad_s: float = 0.0
    gain_margin_db: float | None = 0.0  # targets: None = not a target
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
    """The ``[weight]`` section: the base weight W_base (eq. 4) and its narrowband peaks."""

    upper_db: float
    lower_db: float
    bandwidth_rad_s: float
    order: int
    peaks: tuple[PeakSpec, ...] = ()
    factor: StateSpaceData | None = (
        None  # extra factor W_f (weight.factor, or the API's weight_factor)
    )


@dataclass(frozen=True)
class SynthesisSpec:
    """The ``[synthesis]`` section: the DO method, its domain and the solver settings."""

    solver: str = "CLARABEL"
    domain: str = "discrete"  # discrete | continuous
    regularize: bool = True
    gamma_relax: float = 0.02
    xy_margin: float = 0.03
    noise_for_riccati: float = 1e-4
    pole_radius: float | None = None  # discrete: closed-loop poles in |z| < r
    sensitivity_limit_db: float | None = None  # bound on the combined loop's Ms
    sensitivity_limit_method: str = "bandwidth_search"  # bandwidth_search | lmi
    method: str = "hinf"  # hinf (the paper's LMI) | convex (Youla, dobgen.convex.convex)
    # Ms limit relative to the exact Ms of the loop that runs without the DO (instead of an absolute
    # dB value)
    sensitivity_limit_over_baseline_db: float | None = None


@dataclass(frozen=True)
class ImplementationSpec:
    """The ``[implementation]`` section: how the controllers run (computation delay,
    outer-loop form, discretization of a continuous DO)."""

    delay_samples: int = 0  # computation delay between y[k] and u
    outer_loop: str = "current"  # discrete outer loop: current | prediction | tustin
    discretization: str = "tustin"  # continuous DO -> discrete: zoh | tustin


@dataclass(frozen=True)
class DisturbanceSpec:
    kind: str = "white"  # white | lowpass (at the plant input)
    corner_rad_s: float = 0.0
    order: int = 0


@dataclass(frozen=True)
class CanSpec:
    sensor_id: int = 0x100  # plant -> controller (y)
    command_id: int = 0x101  # controller -> plant (u)
    control_id: int = 0x102  # DO on/off, reset, stop


@dataclass(frozen=True)
class BaselineSpec:
    conventional_q_rad_s: float = 0.0  # 0: 1.5 x the outer-loop crossover


@dataclass(frozen=True)
class Spec:
    """A validated, immutable design spec (``load_spec`` / ``spec_from``).

    Attributes
    ----------
    name : str
        The design's name (a C identifier prefix).
    sample_rate_hz : float
        The rate the controllers run at.
    outer_loop : object
        The outer-loop design (``OuterLoopSpec``: pole locations or targets).
    weight : object
        The performance weight W (``WeightSpec``: base and narrowband peaks).
    synthesis : object
        The DO method, its domain and solver settings (``SynthesisSpec``).
    implementation : object
        How the controllers run (``ImplementationSpec``: delay, outer-loop form,
        discretization).
    population : object or None
        The plant population the design is verified (or designed) on (``PopulationSpec``).
    """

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
    population: PopulationSpec | None = None
    disturbance_set: DisturbanceSetSpec | None = None
    convex: ConvexSpec = field(default_factory=lambda: ConvexSpec())
    plant_frd: FrdSpec | None = None
    units: UnitsSpec = field(default_factory=lambda: UnitsSpec())
    codegen: CodegenSpec = field(default_factory=lambda: CodegenSpec())
    plant_modes: ModalPlantSpec | None = None  # [plant.modes]: a sum of modes (modal form)


FS_MIN_HZ = 0.1  # below: not a sampled motion-control loop
FS_MAX_HZ = 1e8  # above: no controller the generated C can run
SOLVERS = ("CLARABEL", "SCS")
DOMAINS = ("discrete", "continuous")
SECTION_KINDS = ("gain", "mass_spring_damper", "poles2", "zeros2", "zeros_poles2", "tf")

# ---------------------------------------------------------------------------
# plant population: uncertainty ranges, explicit variants, disturbance set


@dataclass(frozen=True)
class SectionVariation:
    """Relative variations of one plant section: (lo, hi) offsets, factor 1 + lo .. 1 + hi."""

    name: str
    frequency: tuple[float, float] = (0.0, 0.0)
    damping: tuple[float, float] = (0.0, 0.0)
    gain: tuple[float, float] = (0.0, 0.0)
    sign_flip: bool = False


@dataclass(frozen=True)
class ModeVariation:
    """Relative variations of the modes of a ``[plant.modes]`` plant: one mode by name, or
    ``"*"`` for every flexible mode (each with its own, independent factor)."""

    name: str
    frequency: tuple[float, float] = (0.0, 0.0)
    damping: tuple[float, float] = (0.0, 0.0)
    gain: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class PlantVariant:
    """An explicit full plant: sections in series, a state space, or a measured response."""

    name: str
    sections: tuple[Section, ...] = ()
    state_space: StateSpaceData | None = None
    frd: str = ""  # .csv / .npz / .mat (dobgen.plant.frd), resolved against the spec's directory
    frd_order: int = 0  # fitted model order (0: the smallest that fits)
    frd_max_error: float = 0.05  # refuse the fit above this relative error


@dataclass(frozen=True)
class PopulationSpec:
    """The ``[population]`` section: the plant variations the design is verified (or designed)
    on."""

    loop_gain: tuple[float, float] = (0.0, 0.0)
    corners: bool = True
    samples: int = 0
    seed: int = 1
    max_corners: int = 4096
    sections: tuple[SectionVariation, ...] = ()
    variants: tuple[PlantVariant, ...] = ()
    design: str = "nominal"  # nominal | robust (H-inf: weight-bandwidth search over the members)
    ms_allowance_db: float = 0.5  # robust: worst Ms with the DO <= worst Ms without + this
    objective: str = (
        "bandwidth"  # robust: widest bandwidth | "pes_3sigma": least worst-case PES 3-sigma
    )
    pes_3sigma_max: float | None = None  # robust: worst-case PES 3-sigma (disturbance set) <= this
    modes: tuple[ModeVariation, ...] = ()  # [[population.modes]] of a [plant.modes] plant


@dataclass(frozen=True)
class FlutterSpec:
    """Second-order filtered white noise at the plant output (disk flutter, narrowband)."""

    w_rad_s: float
    zeta: float
    amplitude: float  # standard deviation of the flutter displacement


@dataclass(frozen=True)
class DisturbanceSetSpec:
    """The disturbances of the loop that runs, with the rotating-media bookkeeping."""

    force_noise: float = 1.0  # std of white noise at the plant input, per sample
    sensor_noise: float = 0.0  # std of white measurement noise at the output
    flutter: tuple[FlutterSpec, ...] = ()
    runout_harmonics: tuple[tuple[int, float, float], ...] = ()  # (harmonic, amplitude, phase_deg)
    runout_sequence: tuple[float, ...] = ()  # one value per sector
    revolutions: int = 50
    sectors_per_rev: int = 0  # 0: no rotation (no RPE/NRPE split)
    seed: int = 1


# ---------------------------------------------------------------------------
# convex DO synthesis: [convex], used when synthesis.method = "convex"


@dataclass(frozen=True)
class RejectionSpec:
    """|S_with / S_without| <= max_db at one frequency (low-frequency rejection)."""

    w_rad_s: float
    max_db: float


@dataclass(frozen=True)
class ConvexSpec:
    """The convex (Youla) DO problem; see :mod:`dobgen.convex.convex`.

    Caps on variances are changes in % against the loop that runs without the DO;
    ``*_delta_db`` bounds are relative to it.
    """

    basis: str = "fir"  # fir | laguerre | kautz
    n_params: int = 20  # coefficients of Q
    n_fir: int = 12  # kautz: FIR taps after the loop-pole functions
    pole_repeat: int = 2  # kautz: each loop pole this many times
    laguerre_pole: float = 0.0  # laguerre: 0 = exp(-2 pi f_c / fs) of the outer loop
    ms_max_db: float | None = None  # absolute |S| bound (dB) ...
    ms_delta_db: float | None = 0.0  # ... or relative to the Ms without the DO
    mt_max_db: float | None = None  # |T| bound (dB)
    noise_cap_pct: float | None = None  # output-noise variance change cap (%)
    pes_cap_pct: float | None = None  # PES variance change cap (%), e.g. -20.9
    effort_delta_db: float | None = None  # peak |u / n| (K S) <= its value without the DO + this
    effort_var_cap_pct: float | None = (
        None  # variance of u under the plant-input disturbance: change cap (%)
    )
    rejection: tuple[RejectionSpec, ...] = ()
    sensor_noise: float = 0.0  # std of white sensor noise (y units), in the objective
    weight_pes: float = 1.0  # objective: weight_pes * PES / PES_0
    weight_noise: float = 0.0  #          + weight_noise * noise / noise_0
    narrowband_weight: float = (
        0.0  #          + this * sum over weight.peaks of |y / d|^2 / |y_0 / d|^2
    )
    uncertainty: float = 0.0  # |delta| of a multiplicative plant uncertainty (low frequency) ...
    uncertainty_hf: float | None = (
        None  # ... rising to this at high frequency (weight (r0 + r_hf s/wc) / (1 + s/wc))
    )
    uncertainty_corner_rad_s: float = 0.0  # wc of that weight
    uncertainty_from_population: bool = False  # ... or max_i |P_i / P - 1| over the population
    variant_ms_delta_db: float | None = (
        0.5  # Ms on each population member <= its own Ms without DO + this
    )
    do_stability: str = "verify"  # verify | enforce (Re(1 + G Q) > 0 on the grid)
    grid_points: int = 1200
    margin_db: float = 0.02  # the solve tightens every bound by this (room for order reduction)
    max_order: int | None = None  # realized DO order limit (default: lowest that keeps the figures)
    objective: str = "pes"  # pes (weight_* above) | disturbance_set (the [disturbance_set]'s PES)
    pes_3sigma_max: float | None = None  # [disturbance_set] PES 3-sigma cap, absolute (y units) ...
    pes_3sigma_cap_pct: float | None = None  # ... or its change against the loop without the DO (%)
    rro_pp_max: float | None = (
        None  # peak-to-peak steady-state error of the set's repeatable runout
    )
    nrpe_3sigma_max: float | None = None  # NRPE 3-sigma cap (expected over the set's revolutions)


# ---------------------------------------------------------------------------
# plant from measured data (plant.frd) and physical units


@dataclass(frozen=True)
class FrdSpec:
    """A measured frequency response as the plant (``plant.frd``); see :mod:`dobgen.plant.frd`."""

    path: str  # resolved against the spec file's directory by load_spec
    order: int = 0  # rational model order of P (0: smallest order that fits)
    max_order: int = 16
    nominal_order: int = 0  # 0: nominal given as plant.nominal_state_space
    nominal_max_rad_s: float = 0.0  # fit the nominal model below this frequency (0: all)
    max_error: float = 0.05  # worst relative error allowed (or the noise allowance, if larger)
    sha256: str = ""  # of the data file (load_spec)


@dataclass(frozen=True)
class UnitsSpec:
    """Physical units of the plant signals (DBC signal units, reports)."""

    input: str = ""  # u, e.g. "A"
    output: str = ""  # y, e.g. "rad"


# ---------------------------------------------------------------------------
# code generation defaults: [codegen], carried in design.json to `dobgen codegen`

CODEGEN_REALIZATIONS = ("auto", "dense", "modal", "sos")
CODEGEN_FORMATS = ("float32", "q31", "q15")


@dataclass(frozen=True)
class CodegenSpec:
    """Defaults for ``dobgen codegen`` (its command-line options override them).

    Every field is ``None`` when the spec does not give it (codegen then uses its own default),
    so that codegen can say where each value came from.
    """

    realization: str | None = None  # auto | dense | modal | sos
    error_budget_factor: float | None = (
        None  # auto: error budget = this x the dense realization's bound (4)
    )
    do_ramp_samples: int | None = (
        None  # u_DO ramp when the DO is switched (power of two 1..4096; 16)
    )
    max_ms_loss_db: float | None = (
        None  # codegen --order: refuse a reduced DO raising Ms by more (0.5)
    )
    format: str | None = None  # float32 | q31 | q15 (default for --format)
    max_pes_loss_pct: float | None = (
        None  # codegen --order: refuse losing more points of PES improvement (2)
    )

    def as_dict(self) -> dict:
        """The keys the spec gives (design.json's ``codegen`` block)."""
        return {k: v for k, v in self.__dict__.items() if v is not None}
