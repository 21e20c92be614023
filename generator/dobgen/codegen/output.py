"""The output folder of a generated controller: its files, rendering, writing, code size.

The folder is self-contained: the controller ``<name>_<fmt>.{h,c}``, the runtime header and
CAN link it uses (firmware/), Unity test vectors and runner, a Makefile, the SIL files
(sil/), ``model.json``, the CAN database, and ``codegen.json`` / ``codegen.md`` with the
figures of every candidate.  Everything is rendered first and written through one staging
folder, so a failure leaves no half-written output.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import jinja2

from dobgen.app import progress
from dobgen.app.outdir import as_output
from dobgen.app.resources import firmware_dir, sil_dir, templates_dir
from dobgen.codegen.emit import c_float
from dobgen.codegen.report_md import render_codegen_report
from dobgen.errors import CodegenError
from dobgen.pipeline.design_json import _clean

__all__ = [
    "RUNTIME_FILES",
    "SIL_FILES",
    "Generated",
    "output_files",
    "write_outputs",
    "arm_sizes",
]

RUNTIME_FILES = ("dob_fixed.h", "dob_link.h", "dob_link.c")
SIL_FILES = ("dob_socketcan.h", "dob_socketcan.c", "sil_node.c")


@dataclass(frozen=True, eq=False)
class Generated:
    """What :func:`write_outputs` wrote: the controller prefix, its format, the rendered file
    names and the figures (codegen.json)."""

    prefix: str
    fmt: str
    files: tuple[str, ...]
    figures: dict


def output_files(prefix: str) -> list[str]:
    """Every file codegen writes; a design name may not make one collide with another."""
    gen = [f"{prefix}.h", f"{prefix}.c", f"{prefix}_vectors.h", f"test_{prefix}.c", f"{prefix}.dbc"]
    fixed = [
        "Makefile",
        "sil_adapter.h",
        "sil_adapter.c",
        "model.json",
        "pil_main.c",
        "prove_main.c",
        "codegen.json",
        "codegen.md",
        "cxx_link_test.cpp",
        *RUNTIME_FILES,
        *SIL_FILES,
    ]
    clash = sorted(set(gen) & set(fixed))
    if clash or len(set(gen)) != len(gen):
        raise CodegenError(
            f"the controller prefix {prefix!r} would overwrite {', '.join(clash)}: rename the "
            "design"
        )
    return gen + fixed


def write_outputs(out, prefix: str, fmt: str, ctx: dict, fig: dict) -> Generated:
    """Render every file of the controller from ``ctx``, measure its code size into ``fig``
    and write the folder ``out`` (through a staging folder)."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["cf"] = c_float
    progress.stage("rendering C, test vectors, model.json and the CAN database")
    output_files(prefix)
    files = {
        f"{prefix}.h": env.get_template("controller.h.j2").render(ctx),
        f"{prefix}.c": env.get_template("controller.c.j2").render(ctx),
        f"{prefix}_vectors.h": env.get_template("vectors.h.j2").render(ctx),
        f"test_{prefix}.c": env.get_template("test_controller.c.j2").render(ctx),
        "Makefile": env.get_template("Makefile.j2").render(ctx),
        "sil_adapter.h": env.get_template("sil_adapter.h.j2").render(ctx),
        "sil_adapter.c": env.get_template("sil_adapter.c.j2").render(ctx),
        "model.json": ctx["model_json"],
        f"{prefix}.dbc": ctx["dbc"],
        "pil_main.c": env.get_template("pil_main.c.j2").render(ctx),
        "prove_main.c": env.get_template("prove_main.c.j2").render(ctx),
        "cxx_link_test.cpp": env.get_template("cxx_link_test.cpp.j2").render(ctx),
    }
    with as_output(out, "codegen").staging() as tmp:
        for n, text in files.items():
            (tmp / n).write_text(text)
        for n in RUNTIME_FILES:
            shutil.copyfile(firmware_dir() / n, tmp / n)
        for n in SIL_FILES:
            shutil.copyfile(sil_dir() / n, tmp / n)
        progress.stage("measuring code size (arm-none-eabi-gcc -Os, Cortex-M4F and M0)")
        fig["code_size"] = arm_sizes(tmp, prefix)
        (tmp / "codegen.json").write_text(json.dumps(_clean(fig), indent=1, sort_keys=True) + "\n")
        (tmp / "codegen.md").write_text(render_codegen_report(prefix, fig))
    return Generated(prefix, fmt, tuple(sorted(files) + ["codegen.json", "codegen.md"]), fig)


def arm_sizes(d: Path, prefix: str) -> dict:
    """text/data/bss of the controller for Cortex-M4F and Cortex-M0 (-Os), when the toolchain
    exists."""
    if shutil.which("arm-none-eabi-gcc") is None:
        return {
            "measured": False,
            "why": "arm-none-eabi-gcc not installed (scripts/setup.sh installs it)",
        }
    r = subprocess.run(["make", "-s", "-C", str(d), "arm"], capture_output=True, text=True)
    if r.returncode != 0:
        raise CodegenError(f"cross-compilation failed (-Werror):\n{r.stderr[-2000:]}")
    out = {"measured": True}
    for tgt in ("m4f", "m0"):
        objs = [str(d / "build" / f"{prefix}_{tgt}.o")]
        s = subprocess.run(
            ["arm-none-eabi-size", "-t"] + objs, capture_output=True, text=True, check=True
        )
        tot = s.stdout.strip().splitlines()[-1].split()
        out[tgt] = {"text": int(tot[0]), "data": int(tot[1]), "bss": int(tot[2])}
    shutil.rmtree(d / "build")
    return out
