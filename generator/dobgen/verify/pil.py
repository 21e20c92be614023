"""``dobgen pil DIR``: processor-in-the-loop on emulated Cortex-M (QEMU), no board needed.

Builds the generated controller with arm-none-eabi-gcc and the startup file and
linker script in firmware/pil, links the Python model's test vectors, runs the
image under qemu-system-arm with semihosting and checks the outputs on the
target (fixed formats bit-exact, float32 within the stated bound).  A second
build runs the step function PIL_BENCH times between two marker functions
under ``-singlestep -d exec,nochain``: the trace gives the exact number of
instructions executed per step (call overhead and the loop included).
"""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from dobgen.errors import VerificationError
from dobgen.app.resources import firmware_dir

BENCH_STEPS = 64
TIMEOUT_S = 600

TARGETS = {
    "m4f": {"machine": "mps2-an386", "flags": ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"],
            "flash": "0x400000", "ram": "0x400000", "core": "Cortex-M4F (hard float)"},
    "m0": {"machine": "microbit", "flags": ["-mcpu=cortex-m0", "-mthumb", "-mfloat-abi=soft"],
           "flash": "0x40000", "ram": "0x4000", "core": "Cortex-M0 (soft float)"},
}


@dataclass(frozen=True)
class PilResult:
    target: str
    core: str
    passed: bool
    samples: int
    mismatches: int
    instructions_per_step: float
    text: int
    data: int
    bss: int
    stack_bytes: int
    console: str


def _run(cmd, cwd=None, timeout=TIMEOUT_S):
    try:
        return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise VerificationError(f"timed out after {timeout} s: {' '.join(map(str, cmd))}") from None


def _build(cdir: Path, prefix: str, kern: str, tgt: str, bdir: Path, bench: bool) -> Path:
    t = TARGETS[tgt]
    FW = firmware_dir()
    bdir.mkdir(parents=True, exist_ok=True)
    elf = bdir / ("bench.elf" if bench else "pil.elf")
    cflags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-ffunction-sections",
              "-fdata-sections", "-fstack-usage", *t["flags"], f"-I{cdir}"]
    if bench:
        cflags.append(f"-DPIL_BENCH={BENCH_STEPS}")
    srcs = [cdir / f"{prefix}.c", cdir / "pil_main.c",
            FW / "pil" / "startup_cm.c", FW / "pil" / "semihost.c"]
    objs = []
    for s in srcs:
        o = bdir / (s.stem + (".b.o" if bench else ".o"))
        # the startup file's vector table stores the stack address as a handler: not ISO C
        fl = [f for f in cflags if f != "-pedantic"] if s.name == "startup_cm.c" else cflags
        r = _run(["arm-none-eabi-gcc", *fl, "-c", str(s), "-o", str(o)], cwd=bdir)
        if r.returncode != 0:
            raise VerificationError(f"arm-none-eabi-gcc failed on {s.name} ({tgt}):\n{r.stderr[-2000:]}")
        objs.append(o)
    r = _run(["arm-none-eabi-gcc", *t["flags"], "-nostartfiles", "-specs=nano.specs", "-specs=nosys.specs",
              "-Wl,--gc-sections", f"-Wl,--defsym=FLASH_LEN={t['flash']}", f"-Wl,--defsym=RAM_LEN={t['ram']}",
              "-T", str(FW / "pil" / "cortex_m.ld"), *map(str, objs), "-lm", "-o", str(elf)], cwd=bdir)
    if r.returncode != 0:
        raise VerificationError(f"linking the PIL image ({tgt}) failed:\n{r.stderr[-2000:]}")
    return elf


def _qemu(tgt: str, elf: Path, trace: Path | None = None) -> tuple[int, str]:
    cmd = ["qemu-system-arm", "-M", TARGETS[tgt]["machine"], "-nographic", "-monitor", "none", "-serial", "none",
           "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)]
    if trace is not None:
        cmd += ["-singlestep", "-d", "exec,nochain", "-D", str(trace)]
    r = _run(cmd)
    return r.returncode, r.stdout + r.stderr


def _symbols(elf: Path) -> dict[str, tuple[int, int]]:
    r = _run(["arm-none-eabi-nm", "-S", "--defined-only", str(elf)])
    out = {}
    for line in r.stdout.splitlines():
        p = line.split()
        if len(p) == 4:
            out[p[3]] = (int(p[0], 16), int(p[1], 16))
    return out


TRACE_PC = re.compile(r"Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")


def count_instructions(trace: Path, begin: int, end: int) -> int:
    """Instructions executed from the first entry into pil_begin to the first entry into pil_end."""
    n = 0
    counting = False
    with open(trace) as f:
        for line in f:
            m = TRACE_PC.search(line)
            if not m:
                continue
            pc = int(m.group(1), 16) & ~1
            if not counting:
                if pc == begin:
                    counting = True
                continue
            if pc == end:
                return n
            n += 1
    raise VerificationError("the instruction trace never reached pil_end")


def _stack(bdir: Path, prefix: str, kern: str) -> int:
    """Worst-case stack of one step: the step function's frame (-fstack-usage; it calls nothing)."""
    def su(name, func):
        f = bdir / f"{name}.su"
        if not f.exists():
            return 0
        for line in f.read_text().splitlines():
            if f":{func}\t" in line:
                return int(line.split("\t")[1])
        return 0
    return su(prefix, f"{prefix}_step")


def _size(objs: list[Path]) -> tuple[int, int, int]:
    r = _run(["arm-none-eabi-size", "-t", *map(str, objs)])
    tot = r.stdout.strip().splitlines()[-1].split()
    return int(tot[0]), int(tot[1]), int(tot[2])


def run_pil(cdir: str | Path, targets=("m4f", "m0")) -> list[PilResult]:
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm"):
        if shutil.which(tool) is None:
            raise VerificationError(f"{tool} is required for `dobgen pil` (scripts/setup.sh installs it)")
    cdir = Path(cdir).resolve()
    hdr = sorted(p for p in cdir.glob("*_vectors.h"))
    if not hdr or not (cdir / "pil_main.c").exists():
        raise VerificationError(f"{cdir} is not a `dobgen codegen` output directory")
    prefix = hdr[0].name[: -len("_vectors.h")]
    fmt = prefix.rsplit("_", 1)[1]
    kern = {"float32": "f32"}.get(fmt, fmt)
    out = []
    for tgt in targets:
        if tgt not in TARGETS:
            raise VerificationError(f"unknown PIL target {tgt!r}; valid: {', '.join(TARGETS)}")
        bdir = cdir / "pil" / tgt
        if bdir.exists():
            shutil.rmtree(bdir)
        elf = _build(cdir, prefix, kern, tgt, bdir, bench=False)
        rc, console = _qemu(tgt, elf)
        m = re.search(r"PIL total_mismatches=(\d+)", console)
        ns = re.search(r"PIL samples=(\d+)", console)
        if m is None:
            raise VerificationError(f"the PIL image on {tgt} printed no result (qemu exit {rc}):\n{console[-2000:]}")
        belf = _build(cdir, prefix, kern, tgt, bdir, bench=True)
        with tempfile.TemporaryDirectory() as td:
            trace = Path(td) / "trace.txt"
            rc2, con2 = _qemu(tgt, belf, trace)
            if rc2 != 0:
                raise VerificationError(f"the PIL bench image on {tgt} failed (exit {rc2}): {con2[-1000:]}")
            sy = _symbols(belf)
            n = count_instructions(trace, sy["pil_begin"][0] & ~1, sy["pil_end"][0] & ~1)
        text, data, bss = _size([bdir / f"{prefix}.o"])
        out.append(PilResult(tgt, TARGETS[tgt]["core"], rc == 0 and int(m.group(1)) == 0,
                             int(ns.group(1)) if ns else 0, int(m.group(1)), n / BENCH_STEPS,
                             text, data, bss, _stack(bdir, prefix, kern), console))
    return out


def render(prefix: str, results: list[PilResult], fs_hz: float, core_hz: float = 100e6) -> str:
    lines = [f"# PIL: {prefix}", "",
             f"Instructions per step from QEMU's instruction trace (`-singlestep -d exec,nochain`), {BENCH_STEPS} "
             "steps between two marker calls, loop and call overhead included. Core load assumes one cycle per "
             f"instruction (an approximation: flash wait states, multi-cycle MAC and divide are not modelled) at "
             f"{core_hz / 1e6:g} MHz and {fs_hz:g} Hz.", "",
             "| target | samples checked | mismatches | instructions/step | load at fs | fits | text | data | bss | "
             "stack (B) |", "|---|---:|---:|---:|---:|---|---:|---:|---:|---:|"]
    over = []
    for r in results:
        load = 100 * r.instructions_per_step * fs_hz / core_hz
        fits = "yes" if load < 100 else "**no**"
        if load >= 100:
            over.append(r.core)
        lines.append(f"| {r.core} | {r.samples} | {r.mismatches} | {r.instructions_per_step:.1f} | {load:.2f} % | "
                     f"{fits} | {r.text} | {r.data} | {r.bss} | {r.stack_bytes} |")
    if over:
        lines += ["", f"**Does not fit:** one step takes longer than the sample period on {', '.join(over)} at "
                  f"{core_hz / 1e6:g} MHz (load at or above 100 %); use a faster core, a cheaper realization or "
                  "format, or a lower sample rate."]
    return "\n".join(lines) + "\n"
