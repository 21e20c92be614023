"""A JSON Schema (draft 2020-12) of the TOML spec, for editors' completion and checks.

The schema states every table and key the parser accepts, with its type, range and choices;
unknown keys are refused (``additionalProperties: false``) as the parser refuses them.  It
is a guide for editors (taplo, VS Code "Even Better TOML"): the parser stays the authority
(checks across keys and tables, sizes and sampling are not expressible here).
``dobgen schema`` prints it.
"""

from __future__ import annotations

from dobgen.spec.schema import (
    CODEGEN_FORMATS,
    CODEGEN_REALIZATIONS,
    DOMAINS,
    FS_MAX_HZ,
    FS_MIN_HZ,
    SECTION_KINDS,
    SOLVERS,
)

__all__ = ["SCHEMA_ID", "spec_schema"]

SCHEMA_ID = "https://dobgen.invalid/schemas/spec.schema.json"


def _num(desc: str, **limits) -> dict:
    return {"type": "number", "description": desc, **limits}


def _int(desc: str, lo: int, hi: int) -> dict:
    return {"type": "integer", "description": desc, "minimum": lo, "maximum": hi}


def _str(desc: str, choices: tuple | None = None) -> dict:
    out = {"type": "string", "description": desc}
    if choices:
        out["enum"] = list(choices)
    return out


def _bool(desc: str) -> dict:
    return {"type": "boolean", "description": desc}


def _freq(stem: str, desc: str) -> dict:
    """``<stem>_hz`` or ``<stem>_rad_s`` (one of them)."""
    return {
        f"{stem}_hz": _num(f"{desc} (Hz)", exclusiveMinimum=0),
        f"{stem}_rad_s": _num(f"{desc} (rad/s)", exclusiveMinimum=0),
    }


def _table(props: dict, required: tuple = (), desc: str = "") -> dict:
    out = {"type": "object", "properties": props, "additionalProperties": False}
    if required:
        out["required"] = list(required)
    if desc:
        out["description"] = desc
    return out


def _array(items: dict, desc: str = "") -> dict:
    out = {"type": "array", "items": items}
    if desc:
        out["description"] = desc
    return out


_MATRIX = _array(_array({"type": "number"}))
_STATE_SPACE = _table(
    {
        "A": _MATRIX,
        "B": _MATRIX,
        "C": _MATRIX,
        "D": _MATRIX,
        "dt": _num(
            "sample time (s) of a discrete model: 1 / sample_rate_hz (absent: continuous)",
            minimum=0,
        ),
    },
    ("A", "B", "C"),
)
_RANGE = {
    "description": "relative variation: r (1 -/+ r) or [lo, hi] offsets",
    "oneOf": [
        {"type": "number", "minimum": 0},
        {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
    ],
}


def _section() -> dict:
    props = {
        "name": _str("section name (plant.nominal refers to it)"),
        "kind": _str("factor of eq. 18", SECTION_KINDS),
        "value": _num("gain: the value"),
        "gain": _num("mass_spring_damper: gain / (mass s^2 + damping s + stiffness)"),
        "mass": _num("mass_spring_damper: mass", exclusiveMinimum=0),
        "damping": _num("mass_spring_damper: damping", minimum=0),
        "stiffness": _num("mass_spring_damper: stiffness", minimum=0),
        "zeta": _num("poles2 / zeros2: damping ratio", minimum=0),
        "zero_zeta": _num("zeros_poles2: damping ratio of the zeros", minimum=0),
        "pole_zeta": _num("zeros_poles2: damping ratio of the poles", minimum=0),
        "num": _array({"type": "number"}, "tf: numerator, highest power of s first"),
        "den": _array({"type": "number"}, "tf: denominator, highest power of s first"),
    }
    props |= _freq("freq", "poles2 / zeros2: natural frequency")
    props |= _freq("zero_freq", "zeros_poles2: zero frequency")
    props |= _freq("pole_freq", "zeros_poles2: pole frequency")
    return _table(props, ("name", "kind"))


def _modes() -> dict:
    nums = {"type": "array", "items": {"type": "number"}, "minItems": 1}
    return _table(
        {
            "gain": _num("gain multiplying every residue"),
            "freq_hz": nums | {"description": "mode frequencies (Hz); 0: the rigid body"},
            "zeta": nums | {"description": "damping ratios (0 for the rigid body)"},
            "residue": nums | {"description": "residues: P = gain sum r / (s^2 + 2 z w s + w^2)"},
            "names": {"type": "array", "items": {"type": "string"}, "description": "mode names"},
        },
        ("freq_hz", "zeta", "residue"),
        desc="the plant as a sum of modes (modal form)",
    )


def _plant() -> dict:
    fit = {
        "order": _int("fitted plant order (0: the smallest that fits)", 0, 40),
        "max_order": _int("largest order tried", 1, 40),
        "nominal_order": _int("fit the nominal model at this order (0: given)", 0, 8),
        "max_error": _num(
            "refuse a fit whose worst relative error exceeds this or the data's noise allowance "
            "(estimated noise x sqrt(ln(100 N))), whichever is larger",
            exclusiveMinimum=0,
            maximum=1,
        ),
    } | _freq("nominal_max", "fit the nominal model below this frequency")
    unit = {"type": "string", "maxLength": 32}
    return _table(
        {
            "sections": _array(_section(), "factors of eq. 18, in series"),
            "nominal": _array({"type": "string"}, "names of the sections of the nominal model"),
            "state_space": _STATE_SPACE,
            "nominal_state_space": _STATE_SPACE,
            "frd": _str("measured frequency response: a .csv, .npz or .mat file"),
            "fit": _table(fit, desc="the fit of plant.frd"),
            "modes": _modes(),
            "input_full_scale": _num("full scale of the plant input u", exclusiveMinimum=0),
            "u_unit": unit | {"description": "unit of u (DBC, C comments)"},
            "y_unit": unit | {"description": "unit of y (DBC, C comments)"},
        },
        desc="the plant: sections with nominal, a state space with its nominal, frd, or modes",
    )


def _outer_loop() -> dict:
    pole = _table(
        {
            "zeta": _num("damping ratio of a pair", exclusiveMinimum=0),
            "real_rad_s": _num("a real pole at s = real_rad_s (negative)", exclusiveMaximum=0),
        }
        | _freq("freq", "pole frequency")
    )
    props = {
        "method": _str("poles given, or searched to meet targets", ("poles", "targets")),
        "controller_poles": _array(pole),
        "estimator_poles": _array(pole),
        "gain_margin_db": _num("target gain margin (dB)", exclusiveMinimum=0),
        "phase_margin_deg": _num("target phase margin (deg)", exclusiveMinimum=0, maximum=90),
        "sensitivity_peak_db": _num("target Ms (dB)", exclusiveMinimum=0),
    } | _freq("crossover", "target crossover")
    return _table(props, ("method",), "the outer-loop controller C (eqs. 19-20)")


def _weight() -> dict:
    base = _table(
        {
            "upper_db": _num("high-frequency level of W_base (dB)", minimum=-300, maximum=300),
            "lower_db": _num("low-frequency level of W_base (dB)", minimum=-300, maximum=300),
            "order": _int("order of W_base", 1, 4),
        }
        | _freq("bandwidth", "corner of W_base"),
        ("upper_db", "lower_db"),
        "W_base (eq. 4)",
    )
    peak = _table(
        {
            "zeta": _num("damping of the notch", exclusiveMinimum=0),
            "depth_db": _num("depth of 1/W_peak (dB, negative)", exclusiveMaximum=0),
        }
        | _freq("freq", "narrowband disturbance frequency")
    )
    return _table(
        {"base": base, "peaks": _array(peak, "W_peak (eq. 5)"), "factor": _STATE_SPACE},
        ("base",),
        "the performance weight W = W_base prod W_peak (eq. 6)",
    )


def _synthesis() -> dict:
    return _table(
        {
            "solver": _str("SDP solver", SOLVERS),
            "domain": _str("design domain", DOMAINS),
            "method": _str("DO method", ("hinf", "convex")),
            "pole_radius": _num("discrete: closed-loop poles in |z| < r", exclusiveMinimum=0),
            "sensitivity_limit_db": _num("bound on the loop's Ms (dB)", exclusiveMinimum=0),
            "sensitivity_limit_over_baseline_db": _num(
                "Ms bound over the loop without the DO (dB)", exclusiveMinimum=0
            ),
            "sensitivity_limit_method": _str("", ("bandwidth_search", "lmi")),
            "regularize": _bool("stage 2: re-solve near gamma_opt with bounded X, Y"),
            "gamma_relax": _num("stage 2 relaxation of gamma", exclusiveMinimum=0, maximum=10),
            "xy_margin": _num("stage 2 margin of [[X, I], [I, Y]]", exclusiveMinimum=0, maximum=1),
            "noise_for_riccati": _num("noise gain of the Riccati cross-check", exclusiveMinimum=0),
        }
    )


def _small_tables() -> dict:
    ident = {"type": "integer", "minimum": 0, "maximum": 0x7FF}
    return {
        "implementation": _table(
            {
                "delay_samples": {"enum": [0, 1], "description": "computation delay (samples)"},
                "outer_loop": _str("discrete outer loop", ("current", "prediction", "tustin")),
                "discretization": _str("continuous DO -> discrete", ("zoh", "tustin")),
            }
        ),
        "disturbance": _table(
            {"kind": _str("", ("white", "lowpass")), "order": _int("lowpass order", 1, 4)}
            | _freq("corner", "lowpass corner")
        ),
        "baselines": _table(_freq("conventional_q", "Q filter of the conventional DO")),
        "can": _table({k: ident for k in ("sensor_id", "command_id", "control_id")}),
        "codegen": _table(
            {
                "realization": _str("controller structure", CODEGEN_REALIZATIONS),
                "format": _str("number format", CODEGEN_FORMATS),
                "error_budget_factor": _num("auto: budget / dense bound", exclusiveMinimum=0),
                "do_ramp_samples": _int("u_DO ramp (a power of two)", 1, 4096),
                "max_ms_loss_db": _num("--order: Ms rise refused above (dB)", minimum=0),
                "max_pes_loss_pct": _num("--order: PES points lost refused above", minimum=0),
            }
        ),
    }


def _population() -> dict:
    variation = _table(
        {
            "name": _str("a plant section"),
            "frequency": _RANGE,
            "damping": _RANGE,
            "gain": _RANGE,
            "sign_flip": _bool("the section's mode flipped about its DC gain"),
        },
        ("name",),
    )
    variant = _table(
        {
            "name": _str("variant name"),
            "sections": _array(_section()),
            "state_space": _STATE_SPACE,
            "frd": _str("measured response (.csv, .npz, .mat)"),
            "order": _int("fit order (0: smallest)", 0, 40),
            "max_error": _num("fit error limit", exclusiveMinimum=0, maximum=1),
        },
        ("name",),
    )
    return _table(
        {
            "loop_gain": _RANGE,
            "corners": _bool("the corners of the ranges are members"),
            "samples": _int("seeded random members", 0, 100000),
            "seed": _int("random seed", 0, 2**31 - 1),
            "max_corners": _int("most corners", 1, 1 << 20),
            "sections": _array(variation),
            "modes": _array(
                _table(
                    {
                        "name": _str("a mode of plant.modes, or * for every flexible mode"),
                        "frequency": _RANGE,
                        "damping": _RANGE,
                        "gain": _RANGE,
                    },
                    ("name",),
                )
            ),
            "variants": _array(variant),
            "design": _str("nominal, or robust over the members", ("nominal", "robust")),
            "ms_allowance_db": _num(
                "robust: worst Ms over the loop alone's", minimum=0, maximum=20
            ),
            "objective": _str("robust: objective", ("bandwidth", "pes_3sigma")),
            "pes_3sigma_max": _num("robust: worst PES 3-sigma bound", exclusiveMinimum=0),
        }
    )


def _disturbance_set() -> dict:
    flutter = _table(
        {
            "zeta": _num("damping", exclusiveMinimum=0, maximum=1),
            "amplitude": _num("std of the flutter displacement", minimum=0),
        }
        | _freq("freq", "flutter mode")
    )
    runout = _table(
        {
            "harmonics": _array(
                _array({"type": "number"}), "[harmonic, amplitude, phase_deg] of the rotation"
            ),
            "sequence": _array({"type": "number"}, "one value per sector"),
        }
    )
    return _table(
        {
            "force_noise": _num("std of white noise at the plant input", minimum=0),
            "sensor_noise": _num("std of white measurement noise", minimum=0),
            "flutter": _array(flutter),
            "runout": runout,
            "revolutions": _int("revolutions simulated", 2, 100000),
            "sectors_per_rev": _int("sectors per revolution (0: no rotation)", 0, 100000),
            "seed": _int("random seed", 0, 2**31 - 1),
        }
    )


def _convex() -> dict:
    pct = {"type": "number", "minimum": -100}
    db = {"type": "number"}
    rejection = _table({"max_db": _num("|S/S_0| bound (dB)", maximum=0)} | _freq("freq", "at"))
    props = {
        "basis": _str("basis of Q", ("fir", "laguerre", "kautz")),
        "n_params": _int("coefficients of Q", 2, 200),
        "n_fir": _int("kautz: FIR taps", 1, 200),
        "pole_repeat": _int("kautz: each loop pole this many times", 1, 8),
        "laguerre_pole": _num("laguerre pole (0: from the crossover)", minimum=0, maximum=0.999),
        "ms_max_db": db,
        "ms_delta_db": _num("Ms over the loop without the DO (dB)", minimum=-20, maximum=20),
        "mt_max_db": db,
        "noise_cap_pct": pct,
        "pes_cap_pct": pct,
        "effort_delta_db": db,
        "effort_var_cap_pct": pct,
        "rejection": _array(rejection),
        "sensor_noise": _num("std of white sensor noise", minimum=0),
        "weight_pes": _num("objective weight of PES", minimum=0),
        "weight_noise": _num("objective weight of output noise", minimum=0),
        "narrowband_weight": _num("objective weight of the narrowband peaks", minimum=0),
        "uncertainty": _num("|delta| of a multiplicative uncertainty", minimum=0, maximum=0.99),
        "uncertainty_hf": _num("|delta| at high frequency", minimum=0, maximum=10),
        "uncertainty_from_population": _bool("the uncertainty from the population"),
        "variant_ms_delta_db": _num("Ms on each member over its own (dB)", minimum=0),
        "do_stability": _str("", ("verify", "enforce")),
        "grid_points": _int("frequency grid", 100, 20000),
        "margin_db": _num("bounds tightened by (dB)", minimum=0, maximum=1),
        "max_order": _int("realized DO order limit", 1, 200),
        "objective": _str("", ("pes", "disturbance_set")),
        "pes_3sigma_max": _num("PES 3-sigma cap", exclusiveMinimum=0),
        "pes_3sigma_cap_pct": pct,
        "rro_pp_max": _num("repeatable runout peak-to-peak cap", exclusiveMinimum=0),
        "nrpe_3sigma_max": _num("NRPE 3-sigma cap", exclusiveMinimum=0),
    } | _freq("uncertainty_corner", "corner of the uncertainty weight")
    return _table(props, desc="the convex (Youla) DO problem")


def spec_schema() -> dict:
    """The JSON Schema of a dobgen spec (a TOML document read as JSON data)."""
    props = {
        "name": {
            "type": "string",
            "description": "a lower-case C identifier (prefix of every generated file)",
            "pattern": "^[a-z][a-z0-9_]*$",
            "maxLength": 40,
        },
        "description": _str("one line about the design"),
        "notes": _str("free text"),
        "sample_rate_hz": _num("sample rate (Hz)", minimum=FS_MIN_HZ, maximum=FS_MAX_HZ),
        "plant": _plant(),
        "outer_loop": _outer_loop(),
        "weight": _weight(),
        "synthesis": _synthesis(),
        "population": _population(),
        "disturbance_set": _disturbance_set(),
        "convex": _convex(),
    } | _small_tables()
    out = _table(props, ("name", "sample_rate_hz", "plant", "outer_loop", "weight"))
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": "dobgen design spec",
    } | out
