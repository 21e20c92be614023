"""The grid of a sweep: ``--grid KEY=V1,V2`` axes, their points, and the spec at each point.

A point is the spec's TOML data with each dotted key set to the point's value (validated
as a whole spec before any work); ``--population N`` replaces the spec's population by the
nominal plant and N - 1 seeded random members of its ranges.
"""

from __future__ import annotations

import copy
import itertools
import tomllib
from dataclasses import dataclass

from dobgen.errors import SpecError, UsageError
from dobgen.spec.parse import parse_spec

__all__ = ["Axis", "parse_grid", "point_data", "point_spec", "points", "population_tables"]


@dataclass(frozen=True)
class Axis:
    """One ``--grid`` key and its values."""

    key: str  # dotted spec path, e.g. weight.base.bandwidth_hz or plant.sections[2].zeta
    values: tuple


def _value(text: str):
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string


def parse_grid(items) -> tuple[Axis, ...]:
    """``["key=v1,v2", ...]`` -> axes; values as TOML scalars (numbers, booleans, strings)."""

    axes = []
    for it in items:
        if "=" not in it:
            raise UsageError("--grid", f"expected key=v1,v2,..., got {it!r}")
        k, v = it.split("=", 1)
        k = k.strip()
        raw = v.split(",")
        if not k or not v.strip():
            raise UsageError(
                "--grid", f"expected key=v1,v2,... with at least one value, got {it!r}"
            )
        if any(not x.strip() for x in raw):
            raise UsageError(
                "--grid", f"an empty value in {it!r} (two commas, or a comma at an end)"
            )
        if any(not part or part.strip() != part for part in k.split(".")):
            raise UsageError(
                "--grid", f"expected a dotted spec key such as weight.base.bandwidth_hz, got {k!r}"
            )
        vals = tuple(_value(x) for x in raw)
        if len(set(map(repr, vals))) != len(vals):
            raise UsageError("--grid", f"a value is given twice in {it!r}")
        if any(a.key == k for a in axes):
            raise UsageError("--grid", f"key {k!r} given twice")
        axes.append(Axis(k, vals))
    return tuple(axes)


def points(axes) -> list[dict]:
    """Every grid point (the product of the axes) as ``{key: value}``; one empty point without
    axes."""
    if not axes:
        return [{}]
    return [
        dict(zip([a.key for a in axes], combo))
        for combo in itertools.product(*[a.values for a in axes])
    ]


def _set(data: dict, dotted: str, value) -> None:
    node = data
    parts = dotted.split(".")
    for i, p in enumerate(parts):
        idx = None
        if p.endswith("]") and "[" in p:
            p, raw = p[:-1].split("[", 1)
            try:
                idx = int(raw)
            except ValueError:
                raise SpecError(dotted, f"bad index [{raw}]") from None
        last = i == len(parts) - 1
        if idx is None:
            if last:
                node[p] = value
                return
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise SpecError(dotted, f"{p} is not a table")
        else:
            arr = node.get(p)
            if not isinstance(arr, list) or not -len(arr) <= idx < len(arr):
                raise SpecError(dotted, f"{p} has no entry [{idx}]")
            if last:
                arr[idx] = value
                return
            node = arr[idx]


def population_tables(data: dict, n: int | None) -> dict:
    """``--population N``: the nominal plant and N - 1 seeded random members of the ranges."""
    if not n:
        return data
    pop = dict(data.get("population") or {})
    if "population" not in data:
        raise SpecError("--population", "the spec has no [population] table with ranges to sample")
    if n > 1 and not pop.get("loop_gain") and not pop.get("sections"):
        raise SpecError(
            "--population",
            f"{n} members need ranges to sample (population.loop_gain or "
            "[[population.sections]]); the spec's [population] has none (its variants are used "
            "without --population)",
        )
    pop["corners"] = False
    pop["samples"] = n - 1
    pop.pop("variants", None)
    out = dict(data)
    out["population"] = pop
    return out


def point_data(base: dict, point: dict, population_n: int | None) -> dict:
    data = copy.deepcopy(base)
    for k, v in point.items():
        _set(data, k, v)
    return population_tables(data, population_n)


def point_spec(base: dict, point: dict, population_n: int | None):

    return parse_spec(point_data(base, point, population_n))
