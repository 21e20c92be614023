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

from dobgen.app.folders import checked_folder, scratch_dir
from dobgen.app.resources import firmware_dir
from dobgen.errors import VerificationError
from dobgen.pipeline.schema import load_model_json, read_json

__all__ = [
    "BENCH_STEPS",
    "TIMEOUT_S",
    "BENCH_SETS",
    "ENTRY_POINTS",
    "TARGETS",
    "PilResult",
    "TRACE_PC",
    "count_instructions",
    "run_pil",
    "render",
]

BENCH_STEPS = 64
# one gcc, nm, size or qemu call: under 1.1 s each measured at load 16 on 2 cores (the longest,
# the M0 instruction trace); 600 s leaves room for any slow host while a hung qemu still ends
TIMEOUT_S = 600
# PIL_BENCH_SET of pil_main.c: 0 random (the mean), 1 full-scale square wave, 2 l1-worst sign
# sequence, 3 square wave with the DO switching and output limits acting (the long path)
BENCH_SETS = {0: "random", 1: "fullscale", 2: "worst", 3: "switching + limits"}
ENTRY_POINTS = (
    "init",
    "reset",
    "set_do",
    "set_limits",
    "step",
    "step_block",
    "u_do",
    "faults",
    "clear_faults",
)

TARGETS = {
    "m4f": {
        "machine": "mps2-an386",
        "flags": ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"],
        "flash": "0x400000",
        "ram": "0x400000",
        "core": "Cortex-M4F (hard float)",
    },
    "m0": {
        "machine": "microbit",
        "flags": ["-mcpu=cortex-m0", "-mthumb", "-mfloat-abi=soft"],
        "flash": "0x40000",
        "ram": "0x4000",
        "core": "Cortex-M0 (soft float)",
    },
}


@dataclass(frozen=True)
class PilResult:
    target: str
    core: str
    passed: bool
    samples: int
    mismatches: int
    instructions_per_step: float  # mean over the random input set
    text: int
    data: int
    bss: int
    stack_bytes: int
    console: str
    worst_instructions: int = 0  # max over every step of every input set
    worst_set: str = ""
    mean_by_set: dict = None
    stack_by_entry: dict = None  # bytes per API function (own frame + callees)
    opt: str = "-O2"


def _run(cmd, cwd=None, timeout=TIMEOUT_S):
    try:
        return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise VerificationError(f"timed out after {timeout} s: {' '.join(map(str, cmd))}") from None


def _build(
    cdir: Path,
    prefix: str,
    kern: str,
    tgt: str,
    bdir: Path,
    bench: bool,
    opt: str = "-O2",
    bench_set: int = 0,
) -> Path:
    t = TARGETS[tgt]
    FW = firmware_dir()
    bdir.mkdir(parents=True, exist_ok=True)
    elf = bdir / (f"bench{bench_set}.elf" if bench else "pil.elf")
    cflags = [
        "-std=c99",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-pedantic",
        opt,
        "-ffunction-sections",
        "-fdata-sections",
        "-fstack-usage",
        *t["flags"],
        f"-I{cdir}",
    ]
    if bench:
        cflags += [f"-DPIL_BENCH={BENCH_STEPS}", f"-DPIL_BENCH_SET={bench_set}"]
    srcs = [
        cdir / f"{prefix}.c",
        cdir / "pil_main.c",
        FW / "pil" / "startup_cm.c",
        FW / "pil" / "semihost.c",
    ]
    objs = []
    for s in srcs:
        o = bdir / (s.stem + (f".b{bench_set}.o" if bench else ".o"))
        # the startup file's vector table stores the stack address as a handler: not ISO C
        fl = [f for f in cflags if f != "-pedantic"] if s.name == "startup_cm.c" else cflags
        r = _run(["arm-none-eabi-gcc", *fl, "-c", str(s), "-o", str(o)], cwd=bdir)
        if r.returncode != 0:
            raise VerificationError(
                f"arm-none-eabi-gcc failed on {s.name} ({tgt}):\n{r.stderr[-2000:]}"
            )
        objs.append(o)
    r = _run(
        [
            "arm-none-eabi-gcc",
            *t["flags"],
            "-nostartfiles",
            "-specs=nano.specs",
            "-specs=nosys.specs",
            "-Wl,--gc-sections",
            f"-Wl,--defsym=FLASH_LEN={t['flash']}",
            f"-Wl,--defsym=RAM_LEN={t['ram']}",
            "-T",
            str(FW / "pil" / "cortex_m.ld"),
            *map(str, objs),
            "-lm",
            "-o",
            str(elf),
        ],
        cwd=bdir,
    )
    if r.returncode != 0:
        raise VerificationError(f"linking the PIL image ({tgt}) failed:\n{r.stderr[-2000:]}")
    return elf


def _qemu(tgt: str, elf: Path, trace: Path | None = None) -> tuple[int, str]:
    cmd = [
        "qemu-system-arm",
        "-M",
        TARGETS[tgt]["machine"],
        "-nographic",
        "-monitor",
        "none",
        "-serial",
        "none",
        "-semihosting-config",
        "enable=on,target=native",
        "-kernel",
        str(elf),
    ]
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


def count_instructions(trace: Path, begin: int, end: int, split: int | None = None):
    """Instructions executed from the first entry into pil_begin to the first entry into pil_end;
    with ``split`` (the step function's address) also the count between successive entries into
    it (one per step: the step, the loop and the call overhead), as ``(total, [per step])``."""
    n = 0
    counting = False
    marks = []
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
                if split is None:
                    return n
                per = [b - a for a, b in zip(marks, marks[1:] + [n])]
                return n, per
            if pc == split:
                marks.append(n)
            n += 1
    raise VerificationError("the instruction trace never reached pil_end")


def _stack_by_entry(bdir: Path, prefix: str, tgt: str) -> dict:
    """Stack bytes of every API function: its own frame (-fstack-usage) plus the largest frame
    it calls among the controller's functions (the call relocations of the object show the
    calls; a C library call such as memset in init/reset adds its own, small frame)."""
    frames = {}
    f = bdir / f"{prefix}.su"
    for line in f.read_text().splitlines() if f.exists() else []:
        parts = line.split("\t")
        frames[parts[0].rsplit(":", 1)[-1]] = int(parts[1])
    dis = _run(["arm-none-eabi-objdump", "-dr", str(bdir / f"{prefix}.o")]).stdout
    calls: dict[str, set] = {}
    cur = None
    for line in dis.splitlines():
        m = re.match(r"^[0-9a-f]+ <(\w+)>:", line)
        if m:
            cur = m.group(1)
            calls[cur] = set()
        elif cur and (c := re.search(r"R_ARM_THM_CALL\s+(\w+)", line)):
            calls[cur].add(c.group(1))

    def total(fn, seen=()):
        own = frames.get(fn, 0)
        sub = [total(g, seen + (fn,)) for g in calls.get(fn, ()) if g in frames and g not in seen]
        return own + max(sub, default=0)

    return {e: total(f"{prefix}_{e}") for e in ENTRY_POINTS if f"{prefix}_{e}" in frames}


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


def _bench(cdir: Path, prefix: str, kern: str, tgt: str, bdir: Path, opt: str, bench_set: int):
    """(mean, max, per-step counts) of one input set."""
    belf = _build(cdir, prefix, kern, tgt, bdir, bench=True, opt=opt, bench_set=bench_set)
    with tempfile.TemporaryDirectory() as td:
        trace = Path(td) / "trace.txt"
        rc2, con2 = _qemu(tgt, belf, trace)
        if rc2 != 0:
            raise VerificationError(
                f"the PIL bench image on {tgt} failed (exit {rc2}): {con2[-1000:]}"
            )
        sy = _symbols(belf)
        n, per = count_instructions(
            trace, sy["pil_begin"][0] & ~1, sy["pil_end"][0] & ~1, sy[f"{prefix}_step"][0] & ~1
        )
    return n / BENCH_STEPS, max(per, default=0)


_PREFIX = re.compile(r"[a-z][a-z0-9_]{0,63}")  # model.schema.json's prefix: a C identifier


def _multi_controller(cdir: Path) -> dict:
    """prefix and format of a ``dobgen codegen-multi`` folder (its multi.json), checked."""
    data = read_json(cdir / "multi.json", VerificationError)
    where = cdir / "multi.json"
    if not isinstance(data, dict):
        raise VerificationError(f"{where} is not a JSON object")
    prefix, fmt = data.get("prefix"), data.get("format")
    if fmt not in ("float32", "q31"):
        raise VerificationError(f"{where}: format {str(fmt)[:40]!r} is not float32 or q31")
    if not (isinstance(prefix, str) and _PREFIX.fullmatch(prefix) and prefix.endswith("_" + fmt)):
        raise VerificationError(
            f"{where}: prefix {str(prefix)[:80]!r} is not a lower-case C identifier ending in "
            f"_{fmt}: the file was altered, regenerate the folder"
        )
    return {"prefix": prefix, "format": fmt}


def _controller(cdir: str | Path) -> tuple[str, str]:
    """The controller's prefix and kernel name from its checked model.json (``dobgen
    codegen``) or multi.json (``dobgen codegen-multi``), never from file names found in the
    folder: the prefix is a C identifier, so every path built from it stays in the folder."""
    cdir = Path(cdir)
    if not (cdir / "pil_main.c").exists():
        raise VerificationError(f"{cdir} is not a `dobgen codegen` output directory")
    if (cdir / "model.json").exists():
        model = load_model_json(cdir / "model.json")
    elif (cdir / "multi.json").exists():
        model = _multi_controller(cdir)
    else:
        raise VerificationError(
            f"{cdir} is not a `dobgen codegen` output directory (no model.json or multi.json)"
        )
    prefix, fmt = model["prefix"], model["format"]
    names = (f"{prefix}.c", f"{prefix}.h", f"{prefix}_vectors.h")
    missing = [n for n in names if not (cdir / n).is_file()]
    if missing:
        raise VerificationError(
            f"{cdir}: {', '.join(missing)} missing (the folder names the controller {prefix!r}): "
            f"regenerate the folder with `dobgen codegen`"
        )
    return prefix, {"float32": "f32"}.get(fmt, fmt)


def run_pil(cdir: str | Path, targets=("m4f", "m0"), opt: str = "-O2") -> list[PilResult]:
    """Build and run the controller in ``cdir`` on each target; links in the folder refused."""
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm"):
        if shutil.which(tool) is None:
            raise VerificationError(
                f"{tool} is required for `dobgen pil` (scripts/setup.sh installs it)"
            )
    cdir = checked_folder(cdir, "the PIL folder")  # no link or special file anywhere inside
    prefix, kern = _controller(cdir)
    out = []
    for tgt in targets:
        if tgt not in TARGETS:
            raise VerificationError(f"unknown PIL target {tgt!r}; valid: {', '.join(TARGETS)}")
        bdir = scratch_dir(cdir, f"pil/{tgt}")  # emptied and created without following a link
        elf = _build(cdir, prefix, kern, tgt, bdir, bench=False, opt=opt)
        rc, console = _qemu(tgt, elf)
        m = re.search(r"PIL total_mismatches=(\d+)", console)
        ns = re.search(r"PIL samples=(\d+)", console)
        if m is None:
            raise VerificationError(
                f"the PIL image on {tgt} printed no result (qemu exit {rc}):\n{console[-2000:]}"
            )
        sets = {k: _bench(cdir, prefix, kern, tgt, bdir, opt, k) for k in BENCH_SETS}
        worst = max(sets, key=lambda k: sets[k][1])
        text, data, bss = _size([bdir / f"{prefix}.o"])
        out.append(
            PilResult(
                tgt,
                TARGETS[tgt]["core"],
                rc == 0 and int(m.group(1)) == 0,
                int(ns.group(1)) if ns else 0,
                int(m.group(1)),
                sets[0][0],
                text,
                data,
                bss,
                _stack(bdir, prefix, kern),
                console,
                worst_instructions=sets[worst][1],
                worst_set=BENCH_SETS[worst],
                mean_by_set={BENCH_SETS[k]: v[0] for k, v in sets.items()},
                stack_by_entry=_stack_by_entry(bdir, prefix, tgt),
                opt=opt,
            )
        )
    return out


def render(prefix: str, results: list[PilResult], fs_hz: float, core_hz: float = 100e6) -> str:
    """The PIL report: checks, mean and worst instructions per step (load from the worst), stack."""
    opt = results[0].opt if results else "-O2"
    lines = [
        f"# PIL: {prefix}",
        "",
        f"Built with arm-none-eabi-gcc {opt}. Instructions per step from QEMU's instruction trace "
        f"(`-singlestep -d exec,nochain`), {BENCH_STEPS} steps per input set between two marker "
        "calls, "
        "loop and call overhead included: the mean over random inputs, and the worst single step "
        "over "
        f"every input set ({', '.join(BENCH_SETS.values())}). Core load (from the worst step) "
        "assumes "
        "one cycle per instruction (an approximation: flash wait states, multi-cycle MAC and "
        "divide "
        f"are not modelled) at {core_hz / 1e6:g} MHz and {fs_hz:g} Hz.",
        "",
        "| target | samples checked | mismatches | instructions/step (mean) | worst step | load "
        "at fs | "
        "fits | text | data | bss | stack (B) |",
        "|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|",
    ]
    over = []
    for r in results:
        worst = max(r.worst_instructions, r.instructions_per_step)
        load = 100 * worst * fs_hz / core_hz
        fits = "yes" if load < 100 else "**no**"
        if load >= 100:
            over.append(r.core)
        lines.append(
            f"| {r.core} | {r.samples} | {r.mismatches} | {r.instructions_per_step:.1f} | "
            f"{r.worst_instructions} ({r.worst_set}) | {load:.2f} % | {fits} | {r.text} | "
            f"{r.data} | "
            f"{r.bss} | {r.stack_bytes} |"
        )
    if over:
        lines += [
            "",
            "**Does not fit:** one step takes longer than the sample period on "
            f"{', '.join(over)} at "
            f"{core_hz / 1e6:g} MHz (load at or above 100 %); use a faster core, a cheaper "
            "realization or "
            "format, or a lower sample rate.",
        ]
    if results and results[0].stack_by_entry:
        names = list(results[0].stack_by_entry)
        lines += [
            "",
            "Stack per entry point (bytes; -fstack-usage frame plus the deepest controller "
            "function it calls):",
            "",
            "| target | " + " | ".join(names) + " |",
            "|---|" + "---:|" * len(names),
        ]
        lines += [
            f"| {r.core} | " + " | ".join(str(r.stack_by_entry.get(n, "-")) for n in names) + " |"
            for r in results
        ]
        lines += [
            "",
            "Mean instructions per step by input set:",
            "",
            "| target | " + " | ".join(BENCH_SETS.values()) + " |",
            "|---|" + "---:|" * len(BENCH_SETS),
        ]
        lines += [
            f"| {r.core} | "
            + " | ".join(f"{r.mean_by_set[v]:.1f}" for v in BENCH_SETS.values())
            + " |"
            for r in results
        ]
    return "\n".join(lines) + "\n"
