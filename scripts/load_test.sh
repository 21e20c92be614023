#!/usr/bin/env bash
# Load test: runs a command on a fresh clone of this checkout's HEAD while a CPU hog keeps
# every core busy (stress-ng --cpu N), then stops the hog, whatever way the script ends.
#
# usage: scripts/load_test.sh [--cpu N] [--keep] [--dir DIR] [--venv-from VENV] [--]
#                             [COMMAND [ARGS...]]
#   COMMAND    run in the clone's root (default: bash scripts/test.sh, the whole suite,
#              which sets the clone up first: its own .venv, the per-user cache)
#   --cpu N    stress-ng workers (default: every core, nproc)
#   --keep     keep the clone (default: removed at the end)
#   --dir DIR  clone into DIR (must not exist; default: a new folder under ${TMPDIR:-/tmp})
#   --venv-from VENV  give the clone a .venv of its own without a download: the clone is
#              installed in it (editable, no dependencies) and the dependencies are links to
#              VENV's site-packages (for machines without network; scripts/setup.sh then
#              finds the venv in place)
#
# Prints the hog, the load average every LOAD_EVERY_S seconds (default 300) while the command
# runs, and a last line "load_test: exit R after S s under stress-ng --cpu N (load ...)".
# Exits with the command's exit code (2: bad usage or no stress-ng).  The hog runs in a
# process group of its own, is ended by that group on exit, INT, TERM or HUP, and carries a
# --timeout of its own (LOAD_MAX, default 6h) should this script be killed outright.
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)

cores=$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc)   # nproc honours OMP_NUM_THREADS
cpu=$cores
keep=0
dir=""
venv_from=""
while [ $# -gt 0 ]; do
  case "$1" in
    --cpu) [ $# -ge 2 ] && [[ "$2" =~ ^[1-9][0-9]{0,2}$ ]] \
             || { echo "load_test: --cpu needs a whole number 1..999" >&2; exit 2; }
           cpu=$2; shift 2 ;;
    --keep) keep=1; shift ;;
    --dir) [ $# -ge 2 ] || { echo "load_test: --dir needs a path" >&2; exit 2; }
           dir=$2; shift 2 ;;
    --venv-from) [ $# -ge 2 ] && [ -x "$2/bin/python" ] \
             || { echo "load_test: --venv-from needs a venv (VENV/bin/python)" >&2; exit 2; }
           venv_from=$(cd "$2" && pwd); shift 2 ;;
    --) shift; break ;;
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"
               exit 0 ;;
    -*) echo "load_test: unknown option $1 (see --help)" >&2; exit 2 ;;
    *) break ;;
  esac
done
if [ $# -eq 0 ]; then set -- bash scripts/test.sh; fi
command -v stress-ng >/dev/null 2>&1 \
  || { echo "load_test: stress-ng is not installed (Debian: apt install stress-ng)" >&2; exit 2; }
if [ -n "$dir" ] && [ -e "$dir" ]; then
  echo "load_test: --dir $dir exists; give a new path" >&2; exit 2
fi

hog=""
sampler=""
job=""
made=""
stop_group() {   # TERM, then KILL after 5 s, the process group led by $1 (started here with setsid)
  kill -TERM -- "-$1" 2>/dev/null
  for _ in 1 2 3 4 5 6 7 8 9 10; do kill -0 -- "-$1" 2>/dev/null || break; sleep 0.5; done
  kill -KILL -- "-$1" 2>/dev/null
  wait "$1" 2>/dev/null
}
cleanup() {
  if [ -n "$job" ]; then echo "load_test: stopping the command" >&2; stop_group "$job"; job=""; fi
  if [ -n "$sampler" ]; then stop_group "$sampler"; sampler=""; fi
  if [ -n "$hog" ]; then stop_group "$hog"; hog=""; fi
  if [ -n "$made" ] && [ "$keep" -eq 0 ]; then rm -rf "$made"; fi
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
trap 'exit 129' HUP

if [ -z "$dir" ]; then
  made=$(mktemp -d "${TMPDIR:-/tmp}/dobgen-load-XXXXXX") || exit 2
  dir="$made/dobgen"
else
  made="$dir"
fi
head=$(git -C "$root" rev-parse --short HEAD) || { echo "load_test: $root is not a git checkout" >&2; exit 2; }
git clone -q --no-hardlinks "$root" "$dir" || { echo "load_test: git clone failed" >&2; exit 2; }
echo "load_test: fresh clone of $head in $dir"
if [ -n "$venv_from" ]; then
  py="$venv_from/bin/python"
  "$py" -m venv --without-pip "$dir/.venv" || { echo "load_test: venv failed" >&2; exit 2; }
  own=$("$dir/.venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  src=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  for e in "$src"/*; do   # links, not a .pth line: a venv made from this one sees them too
    n=$(basename "$e")
    case "$n" in __editable__*dobgen*|dobgen-*.dist-info|__pycache__) continue ;; esac
    ln -s "$e" "$own/$n"
  done
  pip_log=$(mktemp)
  "$py" -m pip --python "$dir/.venv/bin/python" install -q --no-deps --no-build-isolation \
    -e "$dir" >"$pip_log" 2>&1 \
    || { cat "$pip_log" >&2; rm -f "$pip_log"; echo "load_test: installing the clone failed" >&2; exit 2; }
  rm -f "$pip_log"
  touch "$dir/.venv/.stamp"
  echo "load_test: clone installed in $dir/.venv (dependencies from $venv_from)"
fi

setsid stress-ng --cpu "$cpu" --timeout "${LOAD_MAX:-6h}" --quiet 2>/dev/null &
hog=$!
sleep 2
# the hog must lead its own process group (setsid did not fork): stop_group ends it by that group
kill -0 -- "-$hog" 2>/dev/null || { echo "load_test: stress-ng did not start" >&2; exit 2; }
echo "load_test: hog: stress-ng --cpu $cpu (process group $hog) on $cores core(s)"

setsid bash -c 'while sleep "$1"; do
    echo "load_test: [$(date -u +%H:%M:%S)] load average $(cut -d" " -f1-3 /proc/loadavg)"
  done' _ "${LOAD_EVERY_S:-300}" &
sampler=$!

echo "load_test: running: $* (in the clone)"
t0=$(date +%s)
# in a process group of its own, waited for with `wait` (which a signal interrupts), so that
# INT or TERM stop the whole command tree at once
setsid bash -c 'cd "$1" && shift && exec "$@"' _ "$dir" "$@" &
job=$!
wait "$job"
rc=$?
job=""
t1=$(date +%s)
echo "load_test: exit $rc after $((t1 - t0)) s under stress-ng --cpu $cpu" \
     "(load average $(cut -d' ' -f1-3 /proc/loadavg)); clone: $([ "$keep" -eq 1 ] && echo "kept in $dir" || echo removed)"
exit "$rc"
