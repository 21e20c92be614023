"""Plant populations: the nominal plant, the corners and seeded samples of the
spec's uncertainty ranges, and explicit plant variants.

Every member is a full plant P (continuous, input current -> output position, built like
:func:`dobgen.plant.build.build_plant`) and its ZOH model P_d at the spec's sample rate: the plant
the discrete controllers see in the loop that runs.  The controllers are never redesigned
per member: a population checks the nominal design on plants it was not made for.

Perturbations of one section H(s) = num(s) / den(s) (relative factors, applied in this order):

* ``frequency`` factor a: H(s / a), every pole and zero frequency times a, DC gain kept;
* ``damping`` factor d: every complex pole and zero pair's damping ratio times d
  (real roots are left alone);
* ``gain`` factor g: g H(s);
* ``sign_flip``: the section's mode flipped about its DC gain, H -> 2 H(0) - H.  In the
  series form P = P_rest H this flips the sign of the mode's contribution P_rest (H - H(0)),
  which is what "the mode's gain changes sign" means in the modal form sum_i k_i / (s^2 + ...).

A ``[plant.modes]`` plant (a sum of modes) is varied mode by mode (``[[population.modes]]``):
each mode's frequency, damping ratio and residue times its own factor, and the member is
realized in the checked modal form of :mod:`dobgen.plant.modal` (never through polynomials).

``loop_gain`` multiplies the whole plant.  The member list is: the nominal plant first,
then the corners (every combination of the lower and upper ends of each non-zero range and,
for a ``sign_flip`` section, of flipped / not flipped), then ``samples`` members drawn
uniformly in the ranges (flips with probability 1/2) from ``seed``, then the explicit
variants.  The order is deterministic.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from dobgen.balance import balanced
from dobgen.errors import DesignError, SpecError
from dobgen.lti import StateSpace, c2d, series, tf2ss
from dobgen.plant.build import build_plant, check_sections, modal_plant
from dobgen.plant.frd import fit_order, load_frd
from dobgen.plant.modal import ModeSet
from dobgen.spec.checks import check_variations
from dobgen.spec.schema import PopulationSpec, Section, Spec

__all__ = [
    "MODE_KEY",
    "Member",
    "scale_frequency",
    "scale_damping",
    "flip_mode",
    "perturb_section",
    "build_member",
    "corner_count",
    "member_values",
    "members",
    "member_count",
    "member_at",
    "check_variations",  # its home is dobgen.spec.checks; kept here for existing imports
]


@dataclass(frozen=True, eq=False)
class Member:
    """One plant of the population."""

    name: str
    P: StateSpace  # continuous full plant
    P_d: StateSpace  # ZOH at spec.sample_rate_hz
    params: tuple[tuple[str, float], ...] = ()  # the factors applied (key, value); flips as 0/1

    def describe(self) -> str:
        return ", ".join(f"{k} {v:g}" for k, v in self.params) or "as specified"


# ---------------------------------------------------------------------------
# section perturbations (polynomials in s, highest power first)


def scale_frequency(num, den, a: float):
    """H(s / a): the coefficient of s^p times a^-p in both polynomials."""

    def sc(p):
        p = np.asarray(p, float)
        powers = np.arange(len(p) - 1, -1, -1)
        return p * a ** (-powers.astype(float))

    return sc(num), sc(den)


def _scale_damping_poly(p, d: float) -> np.ndarray:
    p = np.asarray(p, float)
    if len(p) < 3:
        return p
    r = np.roots(p)
    out = np.array([p[0]])
    used = np.zeros(len(r), bool)
    for i, x in enumerate(r):
        if used[i]:
            continue
        used[i] = True
        if abs(x.imag) <= 1e-12 * max(abs(x), 1e-300):
            out = np.polymul(out, [1.0, -x.real])
            continue
        j = next(
            k for k in range(len(r)) if not used[k] and abs(r[k] - np.conj(x)) <= 1e-6 * abs(x)
        )
        used[j] = True
        w = abs(x)
        z = -x.real / w
        out = np.polymul(out, [1.0, 2 * z * d * w, w * w])
    return np.real(out)


def scale_damping(num, den, d: float):
    """Every complex pole and zero pair's damping ratio times d."""
    return _scale_damping_poly(num, d), _scale_damping_poly(den, d)


def flip_mode(num, den):
    """H -> 2 H(0) - H (the mode's contribution about the DC gain changes sign)."""
    num, den = np.asarray(num, float), np.asarray(den, float)
    if den[-1] == 0 or num[-1] == 0:
        raise DesignError(
            "sign_flip needs a section with a finite, non-zero DC gain (no pole or zero at s = 0)"
        )
    h0 = num[-1] / den[-1]
    return np.polysub(2 * h0 * den, num), den


def perturb_section(sec: Section, factors: dict) -> tuple[np.ndarray, np.ndarray]:
    num, den = np.array(sec.num, float), np.array(sec.den, float)
    if factors.get("frequency", 1.0) != 1.0:
        num, den = scale_frequency(num, den, factors["frequency"])
    if factors.get("damping", 1.0) != 1.0:
        num, den = scale_damping(num, den, factors["damping"])
    num = num * factors.get("gain", 1.0)
    if factors.get("sign_flip"):
        num, den = flip_mode(num, den)
    return num, den


def _realize(g: StateSpace, label: str) -> StateSpace:
    if not np.all(np.isfinite(g.A)):
        raise DesignError(f"population member {label}: the realization is not finite")
    if np.any(np.abs(g.D) > 0):
        raise DesignError(f"population member {label}: the plant must be strictly proper (D = 0)")
    return balanced(g) if g.is_stable() else g


def _scaled(g: StateSpace, k: float) -> StateSpace:
    return StateSpace(g.A, g.B, k * g.C, k * g.D, g.dt)


# ---------------------------------------------------------------------------
# the dimensions of the uncertainty

MODE_KEY = "mode:"  # parameter keys of a [plant.modes] plant's mode: "mode:<name>.frequency"


@dataclass(frozen=True)
class _Dim:
    key: str  # "loop_gain" | "<section>.frequency" | ... | "<section>.sign_flip"
    lo: float
    hi: float
    binary: bool = False


def _dims(pop: PopulationSpec) -> list[_Dim]:
    out = []
    if pop.loop_gain != (0.0, 0.0):
        out.append(_Dim("loop_gain", 1 + pop.loop_gain[0], 1 + pop.loop_gain[1]))
    for s in pop.sections:
        for k in ("frequency", "damping", "gain"):
            lo, hi = getattr(s, k)
            if (lo, hi) != (0.0, 0.0):
                out.append(_Dim(f"{s.name}.{k}", 1 + lo, 1 + hi))
        if s.sign_flip:
            out.append(_Dim(f"{s.name}.sign_flip", 0.0, 1.0, True))
    for m in pop.modes:
        for k in ("frequency", "damping", "gain"):
            lo, hi = getattr(m, k)
            if (lo, hi) != (0.0, 0.0):
                out.append(_Dim(f"{MODE_KEY}{m.name}.{k}", 1 + lo, 1 + hi))
    return out


def _modal_member(spec: Spec, name: str, by_mode: dict) -> StateSpace:
    """The ``[plant.modes]`` plant with each mode's factors, realized and checked."""
    if spec.plant_modes is None:
        raise SpecError("population.modes", "the plant has no [plant.modes] table to vary")
    ms = ModeSet.of(spec.plant_modes).varied(by_mode)
    return modal_plant(spec, ms, f"population member {name}")


def build_member(spec: Spec, name: str, values: dict) -> Member:
    """The plant with the given factors (keys as in :class:`Member.params`)."""
    fs = spec.sample_rate_hz
    by_section: dict[str, dict] = {}
    by_mode: dict[str, dict] = {}
    for k, v in values.items():
        if k == "loop_gain":
            continue
        into = by_mode if k.startswith(MODE_KEY) else by_section
        sec, what = k.removeprefix(MODE_KEY).rsplit(".", 1)
        into.setdefault(sec, {})[what] = v
    if by_mode:
        P = _modal_member(spec, name, by_mode)
    elif by_section:
        if not spec.sections:
            raise SpecError(
                "population.sections",
                "the plant is given as a state space: it has no sections to vary",
            )
        secs = []
        for s in spec.sections:
            f = by_section.get(s.name)
            num, den = perturb_section(s, f) if f else (s.num, s.den)
            secs.append(Section(s.name, s.kind, tuple(num), tuple(den)))
        g = series(*[tf2ss(x.num, x.den) for x in secs])
        check_sections(g, secs, f"population member {name}")
        P = _realize(g, name)
    else:
        P = build_plant(spec).P
    k = values.get("loop_gain", 1.0)
    if k != 1.0:
        P = _scaled(P, k)
    return Member(
        name, P, c2d(P, fs, "zoh"), tuple(sorted((k, float(v)) for k, v in values.items()))
    )


def _variant(spec: Spec, v) -> Member:
    if (
        v.frd
    ):  # a measured drive: the rational model fitted to its frequency response (dobgen.plant.frd)
        try:
            data = load_frd(v.frd)
        except SpecError as e:  # name the variant, not plant.frd
            raise SpecError(f"population.variants[{v.name}].frd", e.message) from None
        P = fit_order(
            data, v.frd_order, 16, v.frd_max_error, f"population variant {v.name!r}"
        ).model
        P = _realize(P, f"variant:{v.name}")
        return Member(f"variant:{v.name}", P, c2d(P, spec.sample_rate_hz, "zoh"))
    if v.state_space is not None:
        d = v.state_space
        P = StateSpace(d.A, d.B, d.C, d.D)
    else:
        P = series(*[tf2ss(s.num, s.den) for s in v.sections])
    P = _realize(P, f"variant:{v.name}")
    return Member(f"variant:{v.name}", P, c2d(P, spec.sample_rate_hz, "zoh"))


def corner_count(pop: PopulationSpec) -> int:
    return 2 ** len(_dims(pop)) if pop.corners and _dims(pop) else 0


def member_values(pop: PopulationSpec) -> list[tuple[str, dict]]:
    """(name, factors) of every generated member after the nominal one, in order."""
    dims = _dims(pop)
    out: list[tuple[str, dict]] = []
    if pop.corners and dims:
        n = 2 ** len(dims)
        if n > pop.max_corners:
            raise SpecError(
                "population.corners",
                f"{len(dims)} varied parameters give {n} corners, more than "
                f"population.max_corners = {pop.max_corners}: set corners = false and use samples, "
                f"or raise max_corners",
            )
        width = len(str(n))
        for i, combo in enumerate(itertools.product(*[(d.lo, d.hi) for d in dims])):
            out.append((f"corner_{i + 1:0{width}d}", {d.key: v for d, v in zip(dims, combo)}))
    if pop.samples and dims:
        rng = np.random.default_rng(pop.seed)
        width = len(str(pop.samples))
        for i in range(pop.samples):
            vals = {}
            for d in dims:
                u = rng.random()
                vals[d.key] = float(u < 0.5) if d.binary else d.lo + (d.hi - d.lo) * u
            out.append((f"sample_{i + 1:0{width}d}", vals))
    if not pop.corners and not pop.samples:  # flips alone: one member per flipped section
        for d in dims:
            if d.binary:
                out.append((f"flip_{d.key.split('.')[0]}", {d.key: 1.0}))
    return out


def members(spec: Spec, limit: int | None = None) -> tuple[Member, ...]:
    """The population of ``spec``: nominal first, then corners, samples, variants.

    A spec without ``[population]`` has the nominal member only.  ``limit`` keeps the
    first ``limit`` members (for quick sweeps).
    """
    P = build_plant(spec).P
    out = [Member("nominal", P, c2d(P, spec.sample_rate_hz, "zoh"))]
    pop = spec.population
    if pop is not None:
        for name, vals in member_values(pop):
            if limit is not None and len(out) >= limit:
                break
            out.append(build_member(spec, name, vals))
        for v in pop.variants:
            if limit is not None and len(out) >= limit:
                break
            out.append(_variant(spec, v))
    return tuple(out[:limit] if limit else out)


def member_count(spec: Spec) -> int:
    """How many members :func:`members` returns (without building them)."""
    pop = spec.population
    return 1 if pop is None else 1 + len(member_values(pop)) + len(pop.variants)


def member_at(spec: Spec, index: int) -> Member:
    """The ``index``-th member of :func:`members` (0 = nominal), built alone."""
    if index == 0:
        P = build_plant(spec).P
        return Member("nominal", P, c2d(P, spec.sample_rate_hz, "zoh"))
    vals = member_values(spec.population) if spec.population is not None else []
    if index <= len(vals):
        return build_member(spec, *vals[index - 1])
    k = index - 1 - len(vals)
    if spec.population is None or k >= len(spec.population.variants):
        raise IndexError(f"the population has {member_count(spec)} members, no member {index}")
    return _variant(spec, spec.population.variants[k])
