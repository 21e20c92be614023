"""Generated C step against a plain hand-written dense state-space loop of the same order,
both compiled with the same flags; host instructions per step by valgrind --tool=callgrind."""
import re
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPS = 2000

DENSE = r"""
#include <stdint.h>
#include "{p}.h"
#include "{p}_vectors.h"
#define N ({P}_NC + {P}_ND)
/* a plain dense state-space controller of the same order: x+ = A x + B y, u = C x + D y */
typedef struct {{ {t} x[N]; }} dense_t;
static {t} A[N][N], B[N], Cm[N], D;
__attribute__((noinline)) {t} dense_step(dense_t *s, {t} y)
{{
    {t} xn[N];
    {acc} u = 0;
    int i, j;
    for (i = 0; i < N; i++) u += ({acc})Cm[i] * s->x[i];
    u += ({acc})D * y;
    for (i = 0; i < N; i++) {{
        {acc} a = ({acc})B[i] * y;
        for (j = 0; j < N; j++) a += ({acc})A[i][j] * s->x[j];
        xn[i] = ({t})({shift_a});
    }}
    for (i = 0; i < N; i++) s->x[i] = xn[i];
    return ({t})({shift_u});
}}
int main(void)
{{
    {p}_t c;
    dense_t d;
    volatile {t} sink;
    int k, i, j;
    for (i = 0; i < N; i++) {{ for (j = 0; j < N; j++) A[i][j] = ({t})((i == j) ? 1 : 0); B[i] = 1; Cm[i] = 1; d.x[i] = 0; }}
    D = 1;
    {p}_init(&c);
    for (k = 0; k < {steps}; k++) sink = {p}_step(&c, {p}_random_y[k]);
    for (k = 0; k < {steps}; k++) sink = dense_step(&d, {p}_random_y[k]);
    (void)sink;
    return 0;
}}
"""


def measure(cdir: Path) -> dict:
    hdr = next(cdir.glob("*_vectors.h")).name
    p = hdr[: -len("_vectors.h")]
    fmt = p.rsplit("_", 1)[1]
    kern = {"float32": "f32"}.get(fmt, fmt)
    t, acc, sa, su = {"float32": ("float", "float", "a", "u"),
                      "q31": ("int32_t", "int64_t", "a >> 31", "u >> 31"),
                      "q15": ("int16_t", "int32_t", "a >> 15", "u >> 15")}[fmt]
    with tempfile.TemporaryDirectory() as td:
        src = Path(td) / "bench.c"
        src.write_text(DENSE.format(p=p, P=p.upper(), t=t, acc=acc, shift_a=sa, shift_u=su, steps=STEPS))
        exe = Path(td) / "bench"
        subprocess.run(["gcc", "-std=c99", "-O2", f"-I{cdir}", str(src), str(cdir / f"{p}.c"),
                        str(cdir / f"dob_rows_{kern}.c"), "-o", str(exe)], check=True)
        out = {}
        for fn in (f"{p}_step", "dense_step"):
            cg = Path(td) / f"cg.{fn}"
            subprocess.run(["valgrind", "--tool=callgrind", f"--toggle-collect={fn}", f"--callgrind-out-file={cg}",
                            str(exe)], check=True, capture_output=True)
            txt = subprocess.run(["callgrind_annotate", str(cg)], capture_output=True, text=True).stdout
            m = re.search(r"([\d,]+)\s+\(100\.0%\)\s+PROGRAM TOTALS", txt) or re.search(r"([\d,]+)\s+PROGRAM TOTALS", txt)
            out[fn] = int(m.group(1).replace(",", "")) / STEPS
    return {"prefix": p, "generated": out[f"{p}_step"], "dense": out["dense_step"]}


if __name__ == "__main__":
    import sys
    for d in sys.argv[1:]:
        r = measure(Path(d))
        print(f"C step {r['prefix']:28s} generated {r['generated']:8.1f} instr/step, dense loop "
              f"{r['dense']:8.1f}, ratio {r['generated'] / r['dense']:.2f}")
