"""Instructions per controller step on emulated Cortex-M4F and Cortex-M0 (QEMU trace, exact).

For one design.json, in every number format:
  * the generated controller in each realization (dense, modal, sos; ``dobgen pil`` counts),
  * a hand-written direct-form-I biquad cascade of the same transfer functions (the way one
    writes it by hand or with CMSIS-DSP's arm_biquad_cas_df1_32x64: a loop over sections, 64-bit
    accumulators for q31, post-shift 2),
all compiled with the same flags as ``dobgen pil`` (-O2, same -mcpu/-mfloat-abi) and counted between
the same marker calls, 64 steps.  Two ratios per realization, both measured in this run: against
the generated dense realization of the same format (what the structure ``auto`` may choose saves
over the plain balanced state-space form: below 1 is fewer instructions a step) and against the
hand DF1 cascade (the generated straight-line code against a loop a person would write: below 1
is faster than by hand).  Prints the fit of the instruction model (codegen.INSTR_MODEL) with
``--calibrate``.

    python bench/bench_cstep.py out/hdd_discrete/design.json [--calibrate]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import scipy.signal as sig

from dobgen.app.resources import firmware_dir
from dobgen.codegen.emit import c_float
from dobgen.codegen.generate import generate
from dobgen.pipeline.design_json import load_design_json, system
from dobgen.verify import pil

FORMATS = ("q31", "q15", "float32")
STEPS = pil.BENCH_STEPS

MAIN = r"""
#include <stdint.h>
void pil_puts(const char *s);
__attribute__((noinline)) void pil_begin(void) { __asm volatile(""); }
__attribute__((noinline)) void pil_end(void) { __asm volatile(""); }
%(decls)s
static const %(t)s ys[16] = { %(ys)s };
int main(void)
{
    volatile %(t)s sink;
    int k;
    for (k = 0; k < 16; k++) { sink = bench_step(ys[k]); }
    pil_begin();
    for (k = 0; k < %(steps)d; k++) { sink = bench_step(ys[k & 15]); }
    pil_end();
    (void)sink;
    return 0;
}
"""

DF1 = r"""
#include "dob_fixed.h"
#define NC %(nc)d
#define ND %(nd)d
typedef struct { %(t)s x1, x2, y1, y2; } sec_t;
static const %(t)s KC[NC][5] = { %(kc)s };
static const %(t)s KD[ND][5] = { %(kd)s };
static sec_t sc[NC];
static sec_t sd[ND];
static %(t)s cascade(const %(t)s k[][5], sec_t *s, int n, %(t)s x)
{
    int i;
    for (i = 0; i < n; i++) {
        %(acc)s acc = (%(acc)s)k[i][0] * x + (%(acc)s)k[i][1] * s[i].x1 + (%(acc)s)k[i][2] * s[i].x2
                    + (%(acc)s)k[i][3] * s[i].y1 + (%(acc)s)k[i][4] * s[i].y2;
        %(t)s y = %(out)s;
        s[i].x2 = s[i].x1;
        s[i].x1 = x;
        s[i].y2 = s[i].y1;
        s[i].y1 = y;
        x = y;
    }
    return x;
}
__attribute__((noinline)) %(t)s bench_step(%(t)s y)
{
    return %(sub)s;
}
"""

TYPES = {
    "q31": ("int32_t", "int64_t"),
    "q15": ("int16_t", "int32_t"),
    "float32": ("float", "float"),
}


def _lit(fmt, v):
    if fmt == "float32":
        return c_float(v)
    v = int(v)
    return f"({v + 1} - 1)" if fmt == "q31" and v == -(2**31) else str(v)


def _count(srcs: list[Path], tgt: str, work: Path, inc: list[Path]) -> float:
    """Build an image from srcs with the PIL flags and count instructions per step."""
    t = pil.TARGETS[tgt]
    fw = firmware_dir()
    cflags = [
        "-std=c99",
        "-Wall",
        "-Wextra",
        "-O2",
        "-ffunction-sections",
        "-fdata-sections",
        *t["flags"],
        *[f"-I{d}" for d in inc],
    ]
    objs = []
    for s in [*srcs, fw / "pil" / "startup_cm.c", fw / "pil" / "semihost.c"]:
        o = work / f"{s.stem}_{tgt}.o"
        r = pil._run(["arm-none-eabi-gcc", *cflags, "-c", str(s), "-o", str(o)])
        if r.returncode != 0:
            raise RuntimeError(r.stderr)
        objs.append(o)
    elf = work / f"bench_{tgt}.elf"
    r = pil._run(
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
            str(fw / "pil" / "cortex_m.ld"),
            *map(str, objs),
            "-lm",
            "-o",
            str(elf),
        ]
    )
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    trace = work / f"trace_{tgt}.txt"
    rc, out = pil._qemu(tgt, elf, trace)
    sy = pil._symbols(elf)
    n = pil.count_instructions(trace, sy["pil_begin"][0] & ~1, sy["pil_end"][0] & ~1)
    trace.unlink()
    return n / STEPS


def _main_c(fmt: str, decls: str) -> str:
    t = TYPES[fmt][0]
    rng = np.random.default_rng(1)
    ys = rng.uniform(-0.5, 0.5, 16) * (
        1.0 if fmt == "float32" else 2.0 ** (31 if fmt == "q31" else 15)
    )
    return MAIN % {
        "decls": decls,
        "t": t,
        "ys": ", ".join(_lit(fmt, v) for v in ys),
        "steps": STEPS,
    }


def df1_source(design: dict, fmt: str) -> str:
    """A hand-written DF1 cascade of C_d and C_DO_d (coefficients in Q29, post-shift 2)."""
    t, acc = TYPES[fmt]
    secs = []
    for key in ("C_d", "C_DO_d"):
        g = system(design, key)
        z, p, k = sig.ss2zpk(g.A, g.B, g.C, g.D)
        sos = sig.zpk2sos(z[np.isfinite(z)], p, k, pairing="nearest")
        rows = []
        for s in sos:
            b0, b1, b2, _, a1, a2 = s / s[3]
            c = np.array([b0, b1, b2, -a1, -a2]) / max(1.0, np.max(np.abs([b0, b1, b2])))
            if fmt != "float32":
                c = np.round(c * 2.0 ** ((31 if fmt == "q31" else 15) - 2))
            rows.append("{ " + ", ".join(_lit(fmt, v) for v in c) + " }")
        secs.append(rows)
    if fmt == "q31":
        out, sub = (
            "dob_sat_q31(acc >> 29)",
            "dob_sub_sat_q31(cascade(KC, sc, NC, y), cascade(KD, sd, ND, y))",
        )
    elif fmt == "q15":
        out, sub = (
            "dob_sat_q15(acc >> 13)",
            "dob_sub_sat_q15(cascade(KC, sc, NC, y), cascade(KD, sd, ND, y))",
        )
    else:
        out, sub = "acc", "cascade(KC, sc, NC, y) - cascade(KD, sd, ND, y)"
    return DF1 % {
        "nc": len(secs[0]),
        "nd": len(secs[1]),
        "t": t,
        "acc": acc,
        "kc": ", ".join(secs[0]),
        "kd": ", ".join(secs[1]),
        "out": out,
        "sub": sub,
    }


def run(design_json: str, calibrate: bool = False) -> list[dict]:
    design = load_design_json(design_json)
    rows = []
    with tempfile.TemporaryDirectory() as td:
        td = Path(td)
        for fmt in FORMATS:
            res = {}
            for real in ("dense", "modal", "sos"):
                d = td / f"{fmt}_{real}"
                g = generate(design_json, fmt, d, realization=real)
                r = {x.target: x.instructions_per_step for x in pil.run_pil(d, ("m4f", "m0"))}
                c = next(c for c in g.figures["candidates"] if c["structure"] == real)
                err = g.figures.get("err_vs_float64_max_lsb_by_scenario")
                res[real] = {
                    "pil": r,
                    "pred": c["predicted_instructions"],
                    "macs": c["macs"],
                    "rows": c["rows"],
                    "states": c["states"],
                    "bound": c["bound"],
                    "err": err,
                }
            w = td / f"{fmt}_hand_DF1"
            w.mkdir()
            (w / "bench_step.c").write_text(df1_source(design, fmt))
            (w / "bench_main.c").write_text(
                _main_c(fmt, f"{TYPES[fmt][0]} bench_step({TYPES[fmt][0]} y);")
            )
            srcs = [w / "bench_step.c", w / "bench_main.c"]
            base = {"hand DF1": {t: _count(srcs, t, w, [firmware_dir()]) for t in ("m4f", "m0")}}
            rows.append({"format": fmt, "realizations": res, "baselines": base})
    return rows


def report(rows: list[dict]) -> str:
    out = [
        "| format | realization | MACs | M4F instr/step | M0 instr/step | vs generated dense "
        "(M4F / M0) | vs hand DF1 (M4F / M0) | predicted M4F / M0 | max error LSB random / worst |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        b = r["baselines"]["hand DF1"]
        out.append(
            f"| {r['format']} | hand DF1 (baseline) | | {b['m4f']:.1f} | {b['m0']:.1f} | | | | |"
        )
        dense = r["realizations"]["dense"]["pil"]
        for real, x in r["realizations"].items():
            p = x["pil"]
            e = x["err"]
            es = f"{e['random']:.2f} / {e['worst']:.2f}" if e else "-"
            out.append(
                f"| {r['format']} | {real} | {x['macs']} | {p['m4f']:.1f} | {p['m0']:.1f} | "
                f"{p['m4f'] / dense['m4f']:.3f} / {p['m0'] / dense['m0']:.3f} | "
                f"{p['m4f'] / b['m4f']:.3f} / {p['m0'] / b['m0']:.3f} | "
                f"{x['pred']['m4f']:.0f} / {x['pred']['m0']:.0f} | {es} |"
            )
    return "\n".join(out)


def calibration(rows: list[dict]) -> str:
    from scipy.optimize import nnls

    lines = []
    for r in rows:
        for tgt in ("m4f", "m0"):
            X = np.array(
                [[x["macs"], x["rows"], x["states"], 0.0] for x in r["realizations"].values()]
            )
            y = np.array([x["pil"][tgt] for x in r["realizations"].values()])
            sol, _ = nnls(X[:, :3], y)
            lines.append(
                f'("{r["format"]}", "{tgt}"): ({sol[0]:.2f}, {sol[1]:.2f}, {sol[2]:.2f}, 0.0),'
            )
    return "\n".join(lines)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    res = run(args[0])
    print(report(res))
    if "--calibrate" in sys.argv:
        print(calibration(res))
