#!/usr/bin/env bash
# Installs everything dobgen needs on a Debian 12 machine: the apt packages, the
# Python venv (.venv, editable install with every extra), then `dobgen setup`, which
# fetches Unity and the SIL guest kernel into the per-user cache
# ($DOBGEN_CACHE_DIR, else ~/.cache/dobgen; an older checkout's .cache/ is copied).
# Idempotent: each step is skipped when its result is already there.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"

APT_PKGS="gcc make gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm qemu-system-x86
          busybox-static kmod cpio valgrind can-utils iproute2 dpkg-dev python3-venv
          frama-c-base cppcheck clang-tidy stress-ng"
missing=""
for p in $APT_PKGS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  echo "setup: apt installing:$missing"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi

# --- Python venv ---------------------------------------------------------------
if [ ! -x "$root/.venv/bin/dobgen" ] || [ "$root/pyproject.toml" -nt "$root/.venv/.stamp" ]; then
  echo "setup: creating the Python venv"
  python3 -m venv "$root/.venv"
  "$root/.venv/bin/pip" install -q --upgrade pip
  "$root/.venv/bin/pip" install -q -e "$root[dev]"
  touch "$root/.venv/.stamp"
fi

# --- Unity and the SIL guest kernel, into the per-user cache ------------------------
"$root/.venv/bin/dobgen" setup
echo "setup: done"
