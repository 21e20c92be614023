"""Codegen options in effect and where each came from: the caller, the spec, or the default.

A value given to :func:`dobgen.codegen.generate.generate` (``cli`` from the command line,
``argument`` from the Python API) wins over design.json's ``codegen`` block (the spec's
``[codegen]`` table), which wins over dobgen's default; codegen.json and codegen.md record
each value with its source.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.errors import CodegenError, SpecError
from dobgen.spec.parse import CODEGEN_FORMATS, CODEGEN_REALIZATIONS, parse_codegen_table

__all__ = [
    "REALIZATIONS",
    "FORMATS",
    "DEFAULT_BUDGET_FACTOR",
    "DO_RAMP_SAMPLES",
    "MAX_PES_LOSS_PCT",
    "Setting",
    "Settings",
    "DEFAULTS",
    "check_given",
    "resolve_settings",
]

REALIZATIONS = CODEGEN_REALIZATIONS  # auto | dense | modal | sos
FORMATS = CODEGEN_FORMATS
DEFAULT_BUDGET_FACTOR = 4.0
DO_RAMP_SAMPLES = 16
MAX_PES_LOSS_PCT = (
    2.0  # --order: points of PES improvement the reduced DO may lose (see realization.pes_loss_pp)
)


@dataclass(frozen=True)
class Setting:
    """One codegen option as used, and where it came from: ``cli`` (or ``argument`` for the
    Python API), ``spec`` (the spec's ``[codegen]`` table, carried in design.json) or
    ``default``."""

    value: object
    source: str


@dataclass(frozen=True)
class Settings:
    """The codegen options in effect (see :func:`resolve_settings`)."""

    format: Setting
    realization: Setting
    error_budget: Setting  # absolute (LSB; float32: output units), or None: use the factor
    error_budget_factor: Setting  # auto's budget = this x the dense bound (when no absolute budget)
    do_ramp_samples: Setting
    max_ms_loss_db: Setting
    max_pes_loss_pct: Setting  # percentage points of PES improvement --order may lose

    def as_dict(self) -> dict:
        return {k: {"value": v.value, "source": v.source} for k, v in self.__dict__.items()}

    def budget_text(self) -> str:
        """How the error budget was set, for codegen.md."""
        b, f = self.error_budget, self.error_budget_factor
        if b.value is not None:
            return f"given as {b.value:.4g} ({b.source})"
        return f"{f.value:g}x the dense bound ({f.source})"


DEFAULTS = {
    "realization": "auto",
    "error_budget_factor": DEFAULT_BUDGET_FACTOR,
    "do_ramp_samples": DO_RAMP_SAMPLES,
    "max_ms_loss_db": 0.5,
    "max_pes_loss_pct": MAX_PES_LOSS_PCT,
}


def check_given(given: dict) -> None:
    """Refuse a bad explicitly given option (before any work)."""
    r, b, m = given.get("realization"), given.get("error_budget"), given.get("max_ms_loss_db")
    d, f = given.get("do_ramp_samples"), given.get("format")
    if f is not None and f not in FORMATS:
        raise CodegenError(f"unknown format {f!r}; valid: {', '.join(FORMATS)}")
    if r is not None and r not in REALIZATIONS:
        raise CodegenError(f"unknown realization {r!r}; valid: {', '.join(REALIZATIONS)}")
    if d is not None and (
        isinstance(d, bool) or not isinstance(d, int) or d < 1 or d > 4096 or d & (d - 1)
    ):
        raise CodegenError(f"--do-ramp must be a power of two in 1..4096 (got {d})")
    if b is not None and not (isinstance(b, (int, float)) and np.isfinite(b) and b > 0):
        raise CodegenError(f"--error-budget must be a positive finite number (got {b})")
    if m is not None and not (isinstance(m, (int, float)) and np.isfinite(m) and m >= 0):
        raise CodegenError(f"--max-ms-loss must be a finite number >= 0 (got {m})")
    q = given.get("max_pes_loss_pct")
    if q is not None and not (isinstance(q, (int, float)) and np.isfinite(q) and q >= 0):
        raise CodegenError(f"--max-pes-loss must be a finite number >= 0 (got {q})")


def resolve_settings(data: dict, where: str, given: dict, given_as: str = "argument") -> Settings:
    """Codegen options: a given (non-None) value wins, then design.json's ``codegen`` block (the
    spec's ``[codegen]`` table), then dobgen's default.

    Raises :class:`CodegenError` for a bad value in either place (a hand-edited design.json
    included), listing the valid choices.
    """

    check_given(given)
    block = data.get("codegen")
    block = {} if block is None else block  # design.json written before [codegen] existed
    try:
        spec = parse_codegen_table(block, "codegen").as_dict()
    except SpecError as e:
        raise CodegenError(f"{where}: {e.path}: {e.message}") from None
    b = given.get("error_budget")

    def pick(key: str) -> Setting:
        if given.get(key) is not None:
            return Setting(given[key], given_as)
        if key in spec:
            return Setting(spec[key], "spec")
        return Setting(DEFAULTS.get(key), "default")

    fmt = pick("format")
    if fmt.value is None:
        raise CodegenError(
            f"no number format: give --format ({', '.join(FORMATS)}) or set format in the "
            "spec's [codegen] table"
        )
    budget = (
        Setting(b, given_as) if b is not None else Setting(None, "not given (the factor applies)")
    )
    factor = (
        pick("error_budget_factor")
        if b is None
        else Setting(None, "unused (absolute budget given)")
    )
    return Settings(
        fmt,
        pick("realization"),
        budget,
        factor,
        pick("do_ramp_samples"),
        pick("max_ms_loss_db"),
        pick("max_pes_loss_pct"),
    )
