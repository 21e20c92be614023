"""Checks over a whole spec, made before any work: names, problem sizes, sampling, variations.

Each refusal is a :class:`dobgen.errors.SpecError` naming the key and the cause.
"""

from __future__ import annotations

import numpy as np

from dobgen.errors import SpecError
from dobgen.spec.schema import Spec

__all__ = [
    "MAX_NAME",
    "RESERVED_PREFIXES",
    "RESERVED_NAMES",
    "MAX_PLANT_ORDER",
    "MAX_NOMINAL_ORDER",
    "MAX_GENERALIZED_ORDER",
    "check_name",
    "check_proper",
    "check_sizes",
    "check_sampling",
    "check_tables",
    "check_variations",
    "sampling_notes",
]

# the name prefixes every generated file and C symbol (<name>_q31_vectors.h, test_<name>_q31)
MAX_NAME = 40
# generated-file and runtime-file stems a design name must not collide with (codegen output
# directory)
RESERVED_PREFIXES = ("dob_", "sil_", "pil_", "test_", "unity", "build")
RESERVED_NAMES = ("dob", "sil", "pil", "test", "model", "codegen", "makefile", "main")
# Size limits: the two LMI stages have ~n^2 decision variables for a generalized plant of order n,
# and the interior-point cost grows like n^6.  Measured (HDD with added modes, 2 shared cores):
# plant order 6 (n = 10) 9 s, order 18 (n = 22) 31 s, order 24 (n = 28) 619 s; order 124 ran 25 min
# / 5 GB.
MAX_PLANT_ORDER = 20
MAX_NOMINAL_ORDER = 12
MAX_GENERALIZED_ORDER = 26
MAX_CONVEX_PLANT_ORDER = 120  # the convex method: no LMI, the loop's maps carry the plant


def check_name(name: str, path: str = "name") -> str:
    """A design name usable as a C symbol prefix and file-name stem, or :class:`SpecError`."""
    if not isinstance(name, str) or not name:
        raise SpecError(path, f"expected a non-empty lower-case C identifier, got {name!r}")
    shown = name if len(name) <= 60 else name[:57] + "..."
    if len(name) > MAX_NAME:
        raise SpecError(
            path,
            f"the name is {len(name)} characters long; at most {MAX_NAME} (it prefixes every "
            f"generated file and C symbol), got {shown!r}",
        )
    if (
        not name.isidentifier()
        or not name.isascii()
        or name.lower() != name
        or name.startswith("_")
    ):
        raise SpecError(
            path,
            f"expected a lower-case C identifier (used as symbol prefix) that does not start "
            f"with '_', got {shown!r}",
        )
    if name in RESERVED_NAMES or name.startswith(RESERVED_PREFIXES):
        raise SpecError(
            path,
            f"{name!r} collides with dobgen's runtime and generated files (reserved: "
            f"{', '.join(RESERVED_NAMES)} and names starting with {', '.join(RESERVED_PREFIXES)}); "
            f"choose another name",
        )
    return name


def _orders(sp: Spec) -> tuple[int, int]:
    """Orders of the plant and the nominal model.

    A measured plant: the largest fit order allowed.
    """
    frd = getattr(sp, "plant_frd", None)
    if frd is not None:
        n_n = frd.nominal_order or (len(sp.nominal_ss.A) if sp.nominal_ss is not None else 0)
        return frd.order or frd.max_order, n_n
    if sp.plant_ss is not None:
        return len(sp.plant_ss.A), len(sp.nominal_ss.A)
    pm = getattr(sp, "plant_modes", None)
    if pm is not None:
        return 2 * len(pm.f_hz), 2 * len(set(sp.nominal))
    return (
        sum(len(x.den) - 1 for x in sp.sections),
        sum(len(x.den) - 1 for x in sp.sections if x.name in sp.nominal),
    )


def _modes(sections, names, ss, table=None) -> list[tuple[str, complex]]:
    """(where, pole) for every pole of the given sections (or the state space, or the modes of
    a ``[plant.modes]`` table among ``names``)."""
    if table is not None:
        return [
            (f"mode {m!r}", complex(-z * 2 * np.pi * f, 2 * np.pi * f * np.sqrt(1 - z * z)))
            for m, f, z in zip(table.names, table.f_hz, table.zeta)
            if m in names
        ]
    if ss is not None:
        return [("state space", complex(r)) for r in np.linalg.eigvals(np.array(ss.A))]
    return [
        (f"section {x.name!r}", complex(r))
        for x in sections
        if x.name in names
        for r in (np.roots(x.den) if len(x.den) > 1 else ())
    ]


def check_sizes(sp: Spec) -> None:
    """Refuse problems too large for the LMI synthesis before any work.

    The limits and their reasons are stated in the message.
    """
    n_p, n_n = _orders(sp)
    where = "plant.state_space" if sp.plant_ss is not None else "plant.sections"
    if sp.plant_modes is not None:
        where = "plant.modes"
    frd = getattr(sp, "plant_frd", None)
    if (
        frd is not None
    ):  # a measured plant: the fit order (or its upper limit) is what sets the size
        where = "plant.fit.order" if frd.order else "plant.fit.max_order"
    if sp.synthesis.method == "convex":  # no LMI: the convex problem has its own size guard
        if n_p > MAX_CONVEX_PLANT_ORDER:
            raise SpecError(
                where,
                f"the plant has order {n_p}; the convex method handles at most "
                f"{MAX_CONVEX_PLANT_ORDER} (every closed-loop map of the Youla problem carries "
                "the plant's states): reduce the model first",
            )
        n_p = 0  # the LMI limits below are not this method's
    if n_p > MAX_PLANT_ORDER:
        raise SpecError(
            where,
            f"the plant has order {n_p}; dobgen handles at most {MAX_PLANT_ORDER}: the LMI "
            f"synthesis has ~n^2 variables and costs ~n^6 in the generalized plant's order n "
            f"(order 124 took 25 min and 5 GB): reduce the model first (e.g. balanced truncation, "
            f"keeping the modes near and below the crossover)",
        )
    if n_n > MAX_NOMINAL_ORDER:
        raise SpecError(
            "plant.nominal" if sp.plant_ss is None else "plant.nominal_state_space",
            f"the nominal model has order {n_n}; at most {MAX_NOMINAL_ORDER} (pole placement by "
            "Ackermann's formula loses accuracy with the order, and the controller's order adds "
            "to "
            f"the synthesis problem): use a low-order nominal model of the dominant dynamics",
        )
    w = sp.weight
    if sp.synthesis.method == "convex":
        return
    n_g = n_p + n_n + sp.implementation.delay_samples + w.order + 2 * len(w.peaks)
    if n_g > MAX_GENERALIZED_ORDER:
        raise SpecError(
            where,
            f"the generalized plant would have order {n_g} (plant {n_p} + controller {n_n} + "
            f"delay {sp.implementation.delay_samples} + weight {w.order + 2 * len(w.peaks)}); "
            f"dobgen handles at most {MAX_GENERALIZED_ORDER}: the LMI synthesis costs ~n^6; reduce "
            f"the plant or the weight order",
        )


def check_sampling(sp: Spec) -> None:
    """Frequencies the sampled loop cannot represent: refused with the cause, before any solve."""
    fs = sp.sample_rate_hz
    nyq = np.pi * fs  # rad/s
    ny = f"Nyquist {fs / 2:g} Hz at sample_rate_hz = {fs:g}"
    for where, r in _modes(sp.sections, sp.nominal, sp.nominal_ss, sp.plant_modes):
        if abs(r.imag) > nyq:
            raise SpecError(
                "plant.nominal" if sp.plant_ss is None else "plant.nominal_state_space",
                f"the nominal model's {where} has a mode at {abs(r) / 2 / np.pi:.6g} Hz, above "
                f"the {ny}: the sampled estimator cannot track it (it aliases); leave that mode "
                "out "
                f"of the nominal model or raise sample_rate_hz",
            )
    if sp.weight.bandwidth_rad_s >= nyq:
        raise SpecError(
            "weight.base.bandwidth",
            f"the weight bandwidth {sp.weight.bandwidth_rad_s / 2 / np.pi:.4g} "
            f"Hz is at or above the {ny}: the discrete weight cannot represent it; give a "
            "bandwidth "
            f"well below {fs / 2:g} Hz",
        )
    for i, pk in enumerate(sp.weight.peaks):
        if pk.w_rad_s >= nyq:
            raise SpecError(
                f"weight.peaks[{i}].freq",
                f"the peak at {pk.w_rad_s / 2 / np.pi:.4g} Hz is at or above "
                f"the {ny}: a disturbance there cannot be seen by a loop sampled at {fs:g} Hz",
            )
    ol = sp.outer_loop
    if ol.method == "targets" and ol.crossover_rad_s >= nyq:
        raise SpecError(
            "outer_loop.crossover",
            f"the crossover {ol.crossover_rad_s / 2 / np.pi:.4g} Hz needs "
            f"sample_rate_hz above twice it ({ol.crossover_rad_s / np.pi:.4g} Hz; in practice 6-20 "
            f"times it); got {fs:g} Hz",
        )
    for key, poles in (
        ("controller_poles", ol.controller_poles),
        ("estimator_poles", ol.estimator_poles),
    ):
        for i, p in enumerate(poles):
            if max(abs(r.imag) for r in p.roots()) > nyq:
                raise SpecError(
                    f"outer_loop.{key}[{i}]",
                    f"the pole pair ({p.describe()}) oscillates above the "
                    f"{ny}: mapped to the sampled loop it aliases; give poles below {fs / 2:g} Hz",
                )


def sampling_notes(sp: Spec) -> list[str]:
    """Facts about the sampling a user should know but that are not errors (printed by the CLI)."""
    fs = sp.sample_rate_hz
    names = tuple(x.name for x in sp.sections)
    if sp.plant_modes is not None:
        names = sp.plant_modes.names
    above = sorted(
        {
            float(f"{abs(r) / 2 / np.pi:.4g}")
            for _, r in _modes(sp.sections, names, sp.plant_ss, sp.plant_modes)
            if abs(r.imag) > np.pi * fs
        }
    )
    if not above:
        return []
    return [
        f"plant modes at {', '.join(f'{f:g}' for f in above)} Hz lie above the Nyquist frequency "
        f"{fs / 2:g} Hz: the sampled loop sees them aliased (the ZOH model is exact at the samples)"
    ]


def check_tables(sp: Spec) -> None:
    """Keys of one table that need another table (or a value of one)."""
    synth, cvx, dset = sp.synthesis, sp.convex, sp.disturbance_set
    if synth.pole_radius is not None and synth.domain != "discrete":
        raise SpecError(
            "synthesis.pole_radius", 'a pole disk applies to discrete designs (domain = "discrete")'
        )
    if dset is None and (
        cvx.objective == "disturbance_set"
        or cvx.pes_3sigma_max is not None
        or cvx.pes_3sigma_cap_pct is not None
    ):
        key = (
            "objective"
            if cvx.objective == "disturbance_set"
            else ("pes_3sigma_max" if cvx.pes_3sigma_max is not None else "pes_3sigma_cap_pct")
        )
        raise SpecError(
            f"convex.{key}", "needs a [disturbance_set] table (the disturbances it refers to)"
        )
    if cvx.rro_pp_max is not None and (
        dset is None or not (dset.runout_harmonics or dset.runout_sequence)
    ):
        raise SpecError(
            "convex.rro_pp_max", "needs repeatable runout in the spec ([disturbance_set.runout])"
        )
    if cvx.nrpe_3sigma_max is not None and (dset is None or not dset.sectors_per_rev):
        raise SpecError(
            "convex.nrpe_3sigma_max",
            "needs a rotating disk: [disturbance_set] with sectors_per_rev",
        )
    if synth.method == "convex" and synth.domain != "discrete":
        raise SpecError(
            "synthesis.method",
            "the convex DO is designed for the loop that runs: it needs "
            'synthesis.domain = "discrete"',
        )


def check_variations(spec: Spec) -> None:
    """Refuse section variations that would do nothing or break the plant, before any work.

    A frequency range or ``sign_flip`` on a pure gain (no effect), a damping range on a
    section without a complex pole or zero pair (no effect), and a ``sign_flip`` of a section
    without a finite, non-zero DC gain are :class:`~dobgen.errors.SpecError` naming the key.
    """
    pop = spec.population
    if pop is None:
        return
    secs = {x.name: x for x in spec.sections}
    for i, v in enumerate(pop.sections):
        sec = secs.get(v.name)
        if sec is None:
            continue
        key = f"population.sections[{i}]"
        num, den = np.array(sec.num, float), np.array(sec.den, float)
        if v.frequency != (0.0, 0.0) and len(num) == 1 and len(den) == 1:
            raise SpecError(
                f"{key}.frequency",
                f"section {v.name!r} is a pure gain: it has no frequency to vary",
            )
        pairs = any(
            abs(r.imag) > 1e-12 * max(abs(r), 1e-300)
            for p in (num, den)
            if len(p) >= 3
            for r in np.roots(p)
        )
        if v.damping != (0.0, 0.0) and not pairs:
            raise SpecError(
                f"{key}.damping",
                f"section {v.name!r} has no complex pole or zero pair: no damping ratio to vary",
            )
        if v.sign_flip:
            if len(num) == 1 and len(den) == 1:
                raise SpecError(
                    f"{key}.sign_flip",
                    f"section {v.name!r} is a pure gain: it has no mode to flip "
                    "(2 H(0) - H = H); vary its gain instead",
                )
            if den[-1] == 0 or num[-1] == 0:
                raise SpecError(
                    f"{key}.sign_flip",
                    f"section {v.name!r} has a pole or zero at s = 0: no finite, "
                    "non-zero DC gain to flip its mode about",
                )


DT_RTOL = 1e-9  # a discrete model's sample time against 1 / sample_rate_hz


def check_proper(sp: Spec) -> None:
    """The plant and the nominal model are strictly proper (eq. 16 needs D = 0), or refused; a
    discrete model's sample time is the spec's (1 / sample_rate_hz)."""
    for key, ss in (
        ("plant.state_space", sp.plant_ss),
        ("plant.nominal_state_space", sp.nominal_ss),
    ):
        if ss is not None and ss.dt and abs(ss.dt * sp.sample_rate_hz - 1.0) > DT_RTOL:
            raise SpecError(
                f"{key}.dt",
                f"a discrete model is accepted at the spec's rate only: its sample time "
                f"{ss.dt:.9g} s is {1 / ss.dt:.9g} Hz, sample_rate_hz is {sp.sample_rate_hz:g} "
                f"(dt = {1 / sp.sample_rate_hz:.9g} s); resample the identified model or give it "
                "in continuous time",
            )
    if sp.plant_ss is not None:
        for key, ss in (
            ("plant.state_space", sp.plant_ss),
            ("plant.nominal_state_space", sp.nominal_ss),
        ):
            if ss is not None and any(x != 0.0 for row in ss.D for x in row):
                raise SpecError(f"{key}.D", "expected D = 0: eq. 16 needs a strictly proper model "
                                f"(got D = {[list(r) for r in ss.D]})")  # fmt: skip
        return
    if not sp.sections:
        return
    for key, names in (("plant.sections", None), ("plant.nominal", sp.nominal)):
        secs = [x for x in sp.sections if names is None or x.name in names]
        rel = sum(len(x.den) - len(x.num) for x in secs)
        if rel < 1:
            which = "the plant" if names is None else "the nominal model"
            raise SpecError(key, f"{which} is not strictly proper: its sections have relative "
                            f"degree {rel} (numerator degree >= denominator degree); eq. 16 needs "
                            "D = 0: add the roll-off the real plant has")  # fmt: skip
