"""Code generation and verification from Python: the C of a design, Unity, PIL and SIL.

:func:`codegen` takes every option of ``dobgen codegen``; :func:`run_unity`, :func:`run_pil`
and :func:`run_sil` return one result type, :class:`Verification`, with the exit code the
command line gives for the same run and the text it prints.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dobgen.app.progress import quiet_warnings
from dobgen.errors import EXIT_OK, EXIT_VERIFICATION

__all__ = [
    "GeneratedCode", "Verification", "codegen", "codegen_multi", "run_unity", "unity_report",
    "run_pil", "run_sil",
]  # fmt: skip


@dataclass(frozen=True)
class GeneratedCode:
    """Result of :func:`codegen`: where the C is and what codegen measured."""

    out: Path
    prefix: str
    fmt: str
    files: tuple[str, ...]
    figures: dict

    def __repr__(self) -> str:
        return f"<GeneratedCode {self.prefix} ({self.fmt}) in {self.out}: {len(self.files)} files>"


@dataclass(frozen=True)
class Verification:
    """What :func:`run_unity`, :func:`run_pil` and :func:`run_sil` return.

    Attributes
    ----------
    kind : {"unity", "pil", "sil"}
    passed, failed : int
        Unity: test cases (plain and sanitized runs); PIL: targets; SIL: harness runs (one
        per call, over every controller given).
    exit_code : int
        The exit code ``dobgen test|pil|sil`` gives for the same run (0 ok, 5 failed; SIL
        fault injection: 6 detected, 7 undetected).
    report : str
        The text the command prints.
    runs : tuple
        The detail: ``dobgen.verify.unity`` runs, one ``dobgen.verify.pil.PilResult`` per
        target; empty for SIL (its report is the text).
    """

    kind: str
    passed: int
    failed: int
    exit_code: int
    report: str
    runs: tuple = ()

    @property
    def ok(self) -> bool:
        """True when the run passed (SIL with injected faults: never; see ``exit_code``)."""
        return self.exit_code == EXIT_OK and self.passed > 0

    def __repr__(self) -> str:
        return (
            f"<Verification {self.kind}: {self.passed} passed, {self.failed} failed, "
            f"exit {self.exit_code}>"
        )


def codegen(
    design_or_json,
    fmt: str | None,
    out: str | Path,
    order: int | None = None,
    discretization: str | None = None,
    realization: str | None = None,
    error_budget: float | None = None,
    do_ramp: int | None = None,
    max_ms_loss_db: float | None = None,
    max_pes_loss_pct: float | None = None,
) -> GeneratedCode:
    """Generate the C of a design in a number format (every option of ``dobgen codegen``).

    Options left ``None`` come from the spec's ``[codegen]`` table, else dobgen's defaults;
    codegen.md and codegen.json record each value and where it came from (``argument``).

    Parameters
    ----------
    design_or_json : dobgen.pipeline.design.Design, SavedDesign, str or pathlib.Path
        A design, a :func:`dobgen.api.load_design` result, or the path of a ``design.json``.
    fmt : {"float32", "q31", "q15"} or None
        None: the spec's ``[codegen] format``.
    out : str or pathlib.Path
        Output directory (new, empty, or one dobgen wrote before).
    order : int, optional
        Balanced truncation of the DO to this order.
    discretization : {"zoh", "tustin"}, optional
        Re-discretize a continuous DO (default: the discrete DO the design evaluated).
    realization : {"auto", "dense", "modal", "sos"}, optional
        Controller structure; auto: the cheapest within the error budget.
    error_budget : float, optional
        Worst-case output error allowed for auto (LSB; float32: output units).
    do_ramp : int, optional
        Samples (a power of two) over which u_DO is ramped when the DO is switched.
    max_ms_loss_db, max_pes_loss_pct : float, optional
        With ``order``: refuse a reduced loop whose Ms rises by more (dB) or that loses more
        percentage points of PES-variance improvement.

    Returns
    -------
    GeneratedCode
        The C, Unity tests, Makefile, ``model.json`` and the DBC of the CAN node.
    """
    from dobgen.codegen.generate import generate
    from dobgen.errors import CodegenError
    from dobgen.pipeline.design import Design
    from dobgen.pipeline.design_json import write_json

    if order is not None and (isinstance(order, bool) or not isinstance(order, (int, np.integer))):
        raise CodegenError(f"order must be a whole number of states, got {order!r}")
    opts = (order, discretization, realization, error_budget, do_ramp, max_ms_loss_db)
    with quiet_warnings():
        if isinstance(design_or_json, Design):
            with tempfile.TemporaryDirectory(prefix="dobgen-api-") as td:
                j = Path(td) / "design.json"
                write_json(design_or_json, j)
                g = generate(j, fmt, out, *opts, max_pes_loss_pct=max_pes_loss_pct)
        else:
            path = getattr(design_or_json, "path", design_or_json)  # a SavedDesign: its file
            g = generate(path, fmt, out, *opts, max_pes_loss_pct=max_pes_loss_pct)
    return GeneratedCode(Path(out), g.prefix, g.fmt, tuple(g.files), g.figures)


def _cdir(x) -> Path:
    return Path(x.out) if isinstance(x, GeneratedCode) else Path(x)


def run_unity(generated) -> Verification:
    """Build and run the generated controller's Unity tests (host gcc, then ASan/UBSan).

    Parameters
    ----------
    generated : GeneratedCode, str or pathlib.Path
        :func:`codegen`'s result or its output directory.

    Returns
    -------
    Verification
        ``passed``/``failed``: test cases over every run.
    """
    from dobgen.verify.unity import run_tests

    runs = tuple(run_tests(_cdir(generated)))
    passed, failed = sum(r.passed for r in runs), sum(r.failed for r in runs)
    code = EXIT_OK if failed == 0 else EXIT_VERIFICATION  # as ``dobgen test``
    return Verification("unity", passed, failed, code, unity_report(runs), runs)


def unity_report(runs) -> str:
    """What ``dobgen test`` prints for these runs (plain, then ASan/UBSan)."""
    out = []
    for label, r in zip(("host", "asan+ubsan"), runs):
        summary = [ln for ln in r.output.splitlines() if "Tests" in ln and "Failures" in ln]
        out.append(f"[{label}] {summary[-1] if summary else ''}")
        if r.failed:
            out.append(r.output[-3000:])
    p, f = sum(r.passed for r in runs), sum(r.failed for r in runs)
    return "\n".join(out + [f"{p} passed, {f} failed"])


def run_pil(generated, targets=("m4f", "m0"), core_mhz: float = 100.0) -> Verification:
    """Processor-in-the-loop on emulated Cortex-M cores (QEMU): bit-exact check and cycle counts.

    Parameters
    ----------
    generated : GeneratedCode, str or pathlib.Path
    targets : str or tuple of {"m4f", "m0"}
    core_mhz : float
        Core clock for the CPU-load figure of the report.

    Returns
    -------
    Verification
        ``passed``/``failed``: targets; ``runs``: one ``PilResult`` per target.
    """
    from dobgen.errors import VerificationError
    from dobgen.pipeline.schema import read_json
    from dobgen.verify.pil import render, run_pil

    cdir = _cdir(generated)
    res = tuple(run_pil(cdir, (targets,) if isinstance(targets, str) else tuple(targets)))
    passed = sum(1 for r in res if r.passed)
    text = ""
    if res:
        # read as a bounded regular file; its schema check (load_model_json) once codegen
        # writes model.json's format_version everywhere
        name = "model.json" if (cdir / "model.json").exists() else "multi.json"
        model = read_json(cdir / name, VerificationError)  # run_pil checked it already
        if not isinstance(model, dict):
            raise VerificationError(f"{cdir / name} is not a JSON object")
        fs = model["fs"] if name == "model.json" else 1.0 / float(model["ts"])  # PES rate
        text = render(model["prefix"], list(res), fs, core_mhz * 1e6)
    code = EXIT_OK if res and passed == len(res) else EXIT_VERIFICATION
    return Verification("pil", passed, len(res) - passed, code, text, res)


def run_sil(
    generated,
    steps: int = 2000,
    inject: str | None = None,
    transport: str = "auto",
    out: str | Path | None = None,
    interface: str = "socketcan",
    channel: str = "vcan0",
    bitrate: int | None = None,
    node: str = "local",
) -> Verification:
    """Software-in-the-loop: the generated node against the Python plant over CAN (``dobgen[sil]``).

    Parameters
    ----------
    generated : GeneratedCode, str, pathlib.Path or a list of them
    steps : int
        Steps per phase (DO on, then off).
    inject : str, optional
        Faults, e.g. ``"drop=0.02"``.
    transport : {"auto", "native", "vm"}
        For the virtual bus: natively where the kernel has CAN, else the SIL VM.
    out : str or pathlib.Path, optional
        Report directory.
    interface : str
        python-can interface (default "socketcan").
    channel : str
        The bus channel (default "vcan0", a virtual bus).
    bitrate : int, optional
        Passed to python-can (SocketCAN takes it from ``ip link``).
    node : {"local", "remote"}
        Start the node here, or talk to one already running on the bus.

    Returns
    -------
    Verification
        ``exit_code`` 0 ok, 5 mismatch, 6/7 injected faults detected/undetected; ``report``.
    """
    from dobgen.verify.sil.bus import BusConfig
    from dobgen.verify.sil.run import sil as _sil

    items = generated if isinstance(generated, (list, tuple)) else [generated]
    bus = BusConfig(interface, channel, bitrate, node).validate()
    code, text = _sil(
        [str(_cdir(g)) for g in items],
        steps,
        inject,
        transport,
        str(out) if out else None,
        False,
        bus,
    )
    ok = code == EXIT_OK
    return Verification("sil", int(ok), int(not ok), code, text)


def codegen_multi(problem_or_dict, fmt: str, out: str | Path, **options):
    """C for an n-actuator multirate controller (``dobgen codegen-multi``).

    Parameters
    ----------
    problem_or_dict : dobgen.multi.Problem, dict or dobgen.codegen.multi_blocks.MultiSpec
        The outer controllers, the multirate filters and the channel names.
    fmt : {"float32", "q31"}
    out : str or pathlib.Path
        The output directory.
    **options
        ``do``, ``realization``, ``name``, ``e_full_scale``, ``do_order``, ``ramp_samples``,
        ``force`` (as ``dobgen codegen-multi``; see
        ``dobgen.codegen.multi_generate.generate_multi``).

    Returns
    -------
    dobgen.codegen.multi_generate.MultiGenerated
        The folder written, its files, the compiled program of every block and the figures.
    """
    from dobgen.codegen.multi_generate import generate_multi

    with quiet_warnings():
        return generate_multi(problem_or_dict, fmt, out, **options)
