#!/usr/bin/env bash
# Installs everything dobgen needs on a Debian 12 machine: apt packages, the
# Python venv, Unity (from Debian's cjson source package) and the SIL guest
# kernel. Idempotent: each step is skipped when its result is already there.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cache="$root/.cache"
mkdir -p "$cache"
SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"

APT_PKGS="gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm qemu-system-x86
          busybox-static kmod cpio valgrind can-utils iproute2 dpkg-dev"
missing=""
for p in $APT_PKGS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  echo "setup: apt installing:$missing"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi

# --- Unity 2.4.3, vendored by Debian's cjson source package -----------------
if [ ! -f "$cache/unity/src/unity.c" ]; then
  echo "setup: fetching Unity from Debian's cjson source package"
  # A deb-src twin of the configured Debian source, in a file of its own.
  list=/etc/apt/sources.list.d/dobgen-deb-src.sources
  sed -n 's/^Types: deb$/Types: deb-src/; p' /etc/apt/sources.list.d/debian.sources | $SUDO tee "$list" >/dev/null
  trap '$SUDO rm -f "$list"' EXIT
  $SUDO apt-get update -qq
  tmp=$(mktemp -d)
  (cd "$tmp" && apt-get source --download-only -qq cjson >/dev/null)
  $SUDO rm -f "$list"; trap - EXIT
  tarball=$(ls "$tmp"/cjson_*.orig.tar.* | head -1)
  mkdir -p "$tmp/x" && tar -xf "$tarball" -C "$tmp/x"
  u=$(find "$tmp/x" -type d -path '*tests/unity' | head -1)
  rm -rf "$cache/unity" && mkdir -p "$cache/unity"
  cp -r "$u/src" "$u/examples" "$cache/unity/"
  rm -rf "$tmp"
fi

# --- Guest kernel for the SIL VM (Debian's own, not -cloud: that lacks CAN) ---
if [ ! -f "$cache/guest/vmlinuz" ]; then
  echo "setup: fetching the SIL guest kernel"
  kpkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-6/{print $2; exit}')
  tmp=$(mktemp -d)
  (cd "$tmp" && apt-get download -qq "$kpkg" >/dev/null)
  dpkg -x "$tmp"/*.deb "$tmp/x"
  rm -rf "$cache/guest" && mkdir -p "$cache/guest"
  kver=$(ls "$tmp/x/lib/modules" | head -1)
  cp "$tmp/x/boot/vmlinuz-$kver" "$cache/guest/vmlinuz"
  mkdir -p "$cache/guest/modroot/lib/modules"
  cp -r "$tmp/x/lib/modules/$kver" "$cache/guest/modroot/lib/modules/"
  depmod -b "$cache/guest/modroot" "$kver"
  echo "$kver" > "$cache/guest/kver"
  rm -rf "$tmp"
fi

# --- Python venv ---------------------------------------------------------------
if [ ! -x "$root/.venv/bin/dobgen" ] || [ "$root/pyproject.toml" -nt "$root/.venv/.stamp" ]; then
  echo "setup: creating the Python venv"
  python3 -m venv "$root/.venv"
  "$root/.venv/bin/pip" install -q --upgrade pip
  "$root/.venv/bin/pip" install -q -e "$root[dev]"
  touch "$root/.venv/.stamp"
fi
echo "setup: done"
