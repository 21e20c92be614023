"""``dobgen prove DIR``: machine-checked absence of run-time errors in a generated controller.

Runs Frama-C's abstract interpreter EVA (Debian's ``frama-c-base``) on the controller and
the analysis entry ``prove_main.c`` that codegen writes beside it.  That entry builds every
state the contract ``<prefix>_ok`` admits (fixed point: any integer value of every state;
float32: any float inside each state's box), any DO switch and ramp position and any input,
and runs one step; a second set of cases runs the whole API from ``init``.  EVA checks
every operation (signed overflow, signed downcast, shifts, memory access, non-finite
floats) and the ACSL contracts: the next state satisfies ``<prefix>_ok`` again, so one
step proven is all time, by induction from ``init``.

The result lists the alarms (must be 0), each ACSL property with its status, and the
assumptions the proof rests on.
"""

from __future__ import annotations

import csv
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from dobgen.app.folders import checked_folder
from dobgen.errors import VerificationError
from dobgen.pipeline.schema import load_model_json
from dobgen.verify.bounds import BoundsResult, certify_saturation

__all__ = ["FRAMA_C_ARGS", "Property", "ProveResult", "prove", "render"]

TIMEOUT_S = 300
FRAMA_C_ARGS = (
    "-machdep",
    "x86_32",
    "-warn-signed-downcast",
    "-warn-right-shift-negative",
    "-eva",
    "-main",
    "dob_prove_main",
    "-eva-verbose",
    "0",
    "-eva-auto-loop-unroll",
    "64",
    "-eva-slevel",
    "200",
)
ALARM = re.compile(r"^\[eva:alarm\] (.+?): Warning: *\n?\s*(.*)$", re.M)
PROVEN = ("Valid",)
NOT_COUNTED = ("Considered valid",)  # Frama-C's own library specifications (assumed)


@dataclass(frozen=True)
class Property:
    function: str
    kind: str
    status: str
    where: str
    text: str


@dataclass
class ProveResult:
    directory: str
    prefix: str
    fmt: str
    alarms: list[str]
    properties: list[Property]
    seconds: float
    tool: str
    assumptions: list[str] = field(default_factory=list)
    saturation: BoundsResult | None = None  # fixed point: the exact all-time node bounds
    eva_seconds: float = 0.0  # of ``seconds``: Frama-C alone (the rest is the certificate)

    @property
    def counted(self) -> list[Property]:
        return [
            p
            for p in self.properties
            if p.status not in NOT_COUNTED and not p.kind.startswith("precondition of Frama_C")
        ]

    @property
    def proven(self) -> int:
        return sum(p.status in PROVEN for p in self.counted)

    @property
    def unreachable(self) -> list[Property]:
        return [p for p in self.counted if p.status in ("Dead", "Unreachable")]

    @property
    def total(self) -> int:
        return len(self.counted) - len(self.unreachable)

    @property
    def passed(self) -> bool:
        sat_ok = self.saturation is None or self.saturation.certified
        return not self.alarms and self.total > 0 and self.proven == self.total and sat_ok


def _controller(cdir: Path) -> tuple[str, str]:
    """The controller's prefix and format from its checked model.json (never from file names
    found in the folder: the prefix is a C identifier, so every path built from it stays in
    the folder)."""
    if not (cdir / "model.json").is_file() or not (cdir / "prove_main.c").is_file():
        raise VerificationError(
            f"{cdir} is not a `dobgen codegen` output directory with prove_main.c "
            "(regenerate it with this dobgen)"
        )
    model = load_model_json(cdir / "model.json")
    prefix, fmt = model["prefix"], model["format"]
    missing = [n for n in (f"{prefix}.c", f"{prefix}_vectors.h") if not (cdir / n).is_file()]
    if missing:
        raise VerificationError(
            f"{cdir}: {', '.join(missing)} missing (model.json names the controller {prefix!r}): "
            "regenerate the folder with `dobgen codegen`"
        )
    return prefix, fmt


def _version() -> str:
    r = subprocess.run(["frama-c", "-version"], capture_output=True, text=True)
    return "Frama-C " + r.stdout.strip()


def _assumptions(fmt: str) -> list[str]:
    a = [
        "the compiler implements C99 with the <stdint.h> exact-width types (two's complement) and "
        "converts an out-of-range unsigned value to a signed type modulo 2^N (GCC, Clang: yes); "
        "the "
        "analysis uses the ILP32 data model of Cortex-M (-machdep x86_32)",
        "the state is changed only through the API, starting with init, from one calling context "
        "(the rule in the header); the contract predicate is then an invariant",
        "output limits: each branch of the final clamp is analysed with the limits the analysis "
        "entry lists (the limits enter only comparisons, no arithmetic); lo <= u <= hi is checked "
        "for those pairs and for the full range",
    ]
    if fmt == "float32":
        a += [
            "IEEE-754 binary32 arithmetic, round to nearest, no FMA contraction (the .c refuses "
            "-ffast-math and turns contraction off itself)",
            "on Cortex-M with a single-precision FPU each row multiply-accumulate is one "
            "VMLA.F32 (dob_mac_f32), which the architecture defines as a rounded product then "
            "a rounded sum: the C expression this analysis checks (PIL checks the bits)",
            "the input is a finite float (NaN and +-Inf inputs take the rejection branch; that "
            "branch is checked by the Unity tests, not by this analysis)",
            "the state boxes are the proven l1 bounds times 4: that the reset never acts for "
            "|y| <= full scale rests on codegen's l1 analysis, not on this proof",
        ]
    else:
        a += [
            "the box of every state is its whole integer range (saturating rounding maps it into "
            "itself); that the saturation never acts is the separate exact certificate above "
            "(from the reset state, every input with |y| <= full scale)"
        ]
    return a


def prove(cdir: str | Path, timeout: float = TIMEOUT_S) -> ProveResult:
    """Run Frama-C EVA on the generated directory ``cdir``; the directory is not written."""
    if shutil.which("frama-c") is None:
        raise VerificationError(
            "frama-c is required for `dobgen prove` (scripts/setup.sh installs "
            "Debian's frama-c-base)"
        )
    cdir = checked_folder(cdir, "the prove folder")  # no link, FIFO or device: nothing blocks
    prefix, fmt = _controller(cdir)
    with tempfile.TemporaryDirectory() as td:
        report = Path(td) / "report.csv"
        cmd = [
            "frama-c",
            *FRAMA_C_ARGS,
            str(cdir / "prove_main.c"),
            str(cdir / f"{prefix}.c"),
            "-cpp-extra-args=-I" + str(cdir),
            "-then",
            "-report-csv",
            str(report),
        ]
        t0 = time.perf_counter()
        try:
            r = subprocess.run(cmd, cwd=td, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise VerificationError(f"frama-c timed out after {timeout:g} s on {cdir}") from None
        dt = time.perf_counter() - t0
        out = r.stdout + r.stderr
        if r.returncode != 0 or not report.exists():
            raise VerificationError(
                f"frama-c failed (exit {r.returncode}) on {cdir}:\n{out[-3000:]}"
            )
        with open(report, newline="") as f:
            rows = list(csv.DictReader(f, delimiter="\t"))
    props = [
        Property(
            x["function"],
            x["property kind"],
            x["status"],
            f"{Path(x['file']).name}:{x['line']}",
            x["property"],
        )
        for x in rows
    ]
    alarms = [f"{m.group(1)}: {m.group(2).strip()}" for m in ALARM.finditer(out)]
    sat, eva = None, dt
    if fmt in ("q31", "q15"):
        t1 = time.perf_counter()
        sat = certify_saturation(cdir, prefix, fmt)
        dt += time.perf_counter() - t1
    return ProveResult(
        str(cdir), prefix, fmt, alarms, props, dt, _version(), _assumptions(fmt), sat, eva
    )


def render(res: ProveResult) -> str:
    """The terminal text of one proof."""
    lines = [
        f"# prove: {res.prefix} ({res.fmt})",
        "",
        f"{res.tool}, EVA on {res.prefix}.c with prove_main.c ({' '.join(FRAMA_C_ARGS)}), "
        f"{res.eva_seconds:.1f} s"
        + (f" (with the certificate {res.seconds:.1f} s)." if res.saturation else "."),
        "",
        f"Run-time-error alarms: {len(res.alarms)}",
        f"ACSL properties proven: {res.proven} / {res.total}"
        + (
            f" ({len(res.unreachable)} more in helpers this controller never calls)"
            if res.unreachable
            else ""
        ),
        "",
    ]
    lines += [f"- alarm: {a}" for a in res.alarms]
    bad = [p for p in res.counted if p.status not in PROVEN and p not in res.unreachable]
    lines += [
        f"- not proven ({p.status}): {p.function} {p.kind} at {p.where}: {p.text}" for p in bad
    ]
    if res.saturation is not None:
        b = res.saturation
        lines += [
            f"Saturation never acts (the C's own coefficients and shifts, {b.nodes} nodes: "
            f"exact partial sums of {b.horizon} steps plus a tail from a quadratic contraction "
            "certificate checked in integer arithmetic): "
            + ("certified" if b.certified else "**NOT certified**")
            + f"; {b.detail}.",
            "",
        ]
    lines += [
        "What is proven: for every state admitted by the contract and every input, one step has "
        "no run-time error (signed overflow, signed downcast, invalid shift, invalid memory "
        "access" + (", non-finite float" if res.fmt == "float32" else "") + ") and leaves a "
        "state admitted by the contract, with u inside the output limits: by induction from "
        "init, for all time.",
        "",
        "Assumptions:",
    ]
    lines += [f"- {a}" for a in res.assumptions]
    lines += ["", "PROVEN" if res.passed else "NOT PROVEN"]
    return "\n".join(lines) + "\n"
