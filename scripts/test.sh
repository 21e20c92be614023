#!/usr/bin/env bash
# Sets everything up, then runs every test: pytest (which also builds and runs
# the Unity host tests of the runtime and of generated controllers).
# Ends with one line "N passed, N failed".
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
bash scripts/setup.sh || { echo "setup failed"; echo "0 passed, 1 failed"; exit 1; }
log=$(mktemp)
# one pytest worker per core (pytest-xdist, in the dev extra); a test module stays on one worker,
# so its module-scoped designs are computed once.  DOBGEN_TEST_WORKERS=0 runs in one process.
workers=${DOBGEN_TEST_WORKERS:-auto}
par=()
if [ "$workers" != "0" ] && .venv/bin/python -c "import xdist" 2>/dev/null; then
  par=(-n "$workers" --dist loadfile)
fi
.venv/bin/python -m pytest -q -p no:cacheprovider "${par[@]}" "$@" 2>&1 | tee "$log"
rc=${PIPESTATUS[0]}
summary=$(grep -E '^[0-9]+ (passed|failed)|^=+ .*(passed|failed)' "$log" | tail -1)
passed=$(echo "$summary" | grep -oE '[0-9]+ passed' | grep -oE '[0-9]+' || true)
failed=$(echo "$summary" | grep -oE '[0-9]+ failed' | grep -oE '[0-9]+' || true)
errors=$(echo "$summary" | grep -oE '[0-9]+ error' | grep -oE '[0-9]+' || true)
passed=${passed:-0}; failed=$(( ${failed:-0} + ${errors:-0} ))
rm -f "$log"
if [ "$rc" -ne 0 ] && [ "$failed" -eq 0 ]; then failed=1; fi
echo "${passed} passed, ${failed} failed"
[ "$rc" -eq 0 ] && [ "$passed" -gt 0 ]
