#!/usr/bin/env bash
# Runs every benchmark and prints their output (ratios against a baseline run in the same process).
# Usage: bash bench/run_all.sh     (after scripts/setup.sh); bench/RESULTS.md is its output.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
py=.venv/bin/python
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
.venv/bin/dobgen -q design examples/hdd_discrete.toml --out "$out/hdd" >/dev/null
for f in float32 q31 q15; do .venv/bin/dobgen -q codegen "$out/hdd/design.json" --format $f --out "$out/hdd/c_$f" >/dev/null; done
echo "machine: $(nproc --all) cores, $(uname -m), $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs); load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "## H-inf synthesis"
$py bench/bench_synthesis.py 2>/dev/null
echo "## convex DO"
$py bench/bench_convex.py 2>/dev/null
echo "## C step, exact instructions on QEMU Cortex-M4F / M0"
$py bench/bench_cstep.py "$out/hdd/design.json" 2>/dev/null
echo "## reference simulation"
$py bench/bench_sim.py 2>/dev/null
echo "## SIL"
$py bench/bench_sil.py "$out/hdd/c_q31"
echo "## PIL (dobgen pil, q31, realization chosen by auto)"
.venv/bin/dobgen pil "$out/hdd/c_q31" | sed -n '/| target/,/^$/p'
echo "## sweep on Dask"
$py bench/bench_sweep.py 2>/dev/null
$py bench/bench_sweep.py --targets 2>/dev/null
echo "## convex central point (block KKT against the whole-KKT baseline)"
$py bench/bench_central.py 2>/dev/null
echo "## --fast against a full design"
$py bench/bench_fast.py 2>/dev/null
echo "## dual-stage C (IEEJ 2022, synthetic 3-state DO; the designed DO: docs/multi_c.md)"
$py bench/bench_multi_cstep.py --do synthetic 2>/dev/null
echo "## dual-stage SIL over the bus (synthetic DO, 3000 PES samples)"
$py bench/bench_sil_multi.py --do synthetic --steps 3000 2>/dev/null
