"""What a design must say loudly: the certificate's verdicts, the targets the loop that runs
misses, the loop checks that are not established, an unstable DO, what ``fast`` skipped.

:func:`verdicts` computes it once; ``dobgen design`` prints its :attr:`Verdicts.lines` and
``Design.warnings`` is its :attr:`Verdicts.warnings` (the same facts, one function).  A check
is "yes" only when it ran and passed; a check that did not run (``fast``) is
"not established" with the reason, never "yes".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobgen.loop.method import NO, UNKNOWN, YES, Check, checks_ok
from dobgen.lti import StateSpace

__all__ = ["FAST_NOTE", "LOOP_CHECKS", "Verdicts", "do_stability", "verdicts"]

FAST_NOTE = "skipped by --fast"
# the loop-that-runs checks of Design.sampled.checks, with the names the terminal uses
LOOP_CHECKS = (
    ("ms_without", "Ms without the DO, two ways"),
    ("ms_with", "Ms with the DO, two ways"),
    ("pes", "PES variance, two ways"),
)
TARGET_FORMAT = {
    "fc_hz": ("fc", "%.1f Hz"),
    "gm_db": ("GM", "%.2f dB"),
    "pm_deg": ("PM", "%.1f deg"),
    "ms_db": ("Ms", "%.2f dB"),
}


@dataclass(frozen=True)
class Verdicts:
    """The verdict summary of a design.

    Attributes
    ----------
    counts : dict of str to int
        Certificate checks by verdict (``yes``, ``no``, ``not established``).
    lines : tuple of str
        What ``dobgen design`` prints (each line starts with ``dobgen: ``).
    warnings : tuple of str
        Every doubt, one sentence each: a certificate check failed or not established, a
        loop check not established, targets missed on the loop that runs, an unstable DO, a
        DO that raises the PES variance.
        Empty when everything ran and passed.
    certificate_ok : bool
        Every certificate check is "yes" (``certificate.ok``; the same rule).
    """

    counts: dict
    lines: tuple[str, ...]
    warnings: tuple[str, ...]
    certificate_ok: bool = True

    @property
    def ok(self) -> bool:
        """No warning: every check ran and passed and every target is met."""
        return not self.warnings


def _certificate(checks: tuple[Check, ...]) -> tuple[dict, str, list[str]]:
    count = {v: sum(c.verdict == v for c in checks) for v in (YES, NO, UNKNOWN)}
    line = "dobgen: certificate: " + ", ".join(f"{n} {v}" for v, n in count.items())
    warn = []
    for v in (NO, UNKNOWN):
        bad = [c for c in checks if c.verdict == v]
        if bad:
            line += f"; {v}: " + ", ".join(c.name for c in bad)
            warn += [f"certificate check {v}: {c.name} ({c.detail})" for c in bad]
    return count, line, warn


def _targets(ot: dict | None) -> tuple[list[str], list[str]]:
    if not ot:
        return [], []
    missed = [
        f"{TARGET_FORMAT[k][0]} {TARGET_FORMAT[k][1] % ot['sampled'][k]} "
        f"(target {TARGET_FORMAT[k][1] % ot['targets'][k]})"
        for k in ot["missed"]
    ]
    if not missed:
        return ["dobgen: outer-loop targets met on the loop that runs"], []
    text = "outer-loop targets missed on the loop that runs: " + ", ".join(missed)
    return [f"dobgen: {text}"], [text]


def _loop_checks(checks: dict) -> list[str]:
    out = []
    for key, label in LOOP_CHECKS:
        c = checks.get(key)
        if c and c.get("verdict") != YES:
            out.append(f"loop check {c.get('verdict')}: {label} ({c.get('detail', '')})")
    return out


def do_stability(K_d: StateSpace | None) -> list[str]:
    """The warning of an unstable discrete DO (empty for a stable one), with its worst pole in
    z and as the equivalent s = fs ln z."""
    if K_d is None or K_d.n == 0:
        return []
    p = np.linalg.eigvals(K_d.A)
    z = complex(p[np.argmax(np.abs(p))])
    rho = abs(z)
    if rho < 1.0:
        return []
    where = f"spectral radius {rho:.6f}"
    if K_d.dt:
        s = np.log(z) / K_d.dt
        where += f", pole at z = {z.real:.6f}{z.imag:+.6f}j, s = {s.real:+.4g}{s.imag:+.4g}j rad/s"
    return [
        f"the DO itself is unstable ({where}): the loop is stable with it closed, but switching "
        "it on or off, or saturating it, is not covered (dobgen codegen generates no C for it "
        "unless its minimal realization is stable with the same response)"
    ]


def verdicts(
    checks: tuple[Check, ...],
    loop_checks: dict,
    K_d: StateSpace | None,
    skipped: tuple[str, ...] = (),
    pes_ratio: float | None = None,
) -> Verdicts:
    """The verdict summary of a design.

    Parameters
    ----------
    checks : tuple of Check
        The DO method's certificate checks (``Design.do.checks``).
    loop_checks : dict
        The checks of the loop that runs (``Design.sampled.checks``).
    K_d : StateSpace or None
        The discrete DO that runs.
    skipped : tuple of str
        What ``fast`` skipped (named in a line of its own).
    pes_ratio : float, optional
        PES variance with the DO over without it on the loop that runs (above 1: the DO
        makes the loop worse, a warning).

    Returns
    -------
    Verdicts
    """
    count, line, warn = _certificate(tuple(checks or ()))
    lines = [line]
    tl, tw = _targets((loop_checks or {}).get("outer_targets"))
    lines += tl
    warn += tw
    other = _loop_checks(loop_checks or {}) + do_stability(K_d)
    if pes_ratio is not None and pes_ratio > 1.0:
        other.append(
            f"the DO makes the loop that runs worse: PES variance {100 * (pes_ratio - 1):+.2f} % "
            "with the DO"
        )
    lines += [f"dobgen: warning: {w}" for w in other]
    warn += other
    if skipped:
        lines.append(f"dobgen: {FAST_NOTE}: {', '.join(skipped)} (not established)")
    return Verdicts(count, tuple(lines), tuple(warn), checks_ok(tuple(checks or ())))
