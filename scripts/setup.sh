#!/usr/bin/env bash
# One-time (idempotent) setup of s2r on a fresh Debian 12 machine without a GPU.
#   1. Debian packages: Mesa >= 24 lavapipe from bookworm-backports (SAPIEN's Vulkan
#      renderer refuses Debian 12's Mesa 22.3), libusb for open3d, ffmpeg-free libs.
#   2. .venv with torch==2.13.0 first (the CPU wheel; an unpinned torch pulls CUDA).
#   3. s2r in editable mode with the test extras.
# Re-running skips what is already in place.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV=${S2R_VENV:-$ROOT/.venv}
EXTRAS=${S2R_EXTRAS:-test}

say()  { printf '\033[1m[s2r setup]\033[0m %s\n' "$*"; }
fail() { printf '\033[31m[s2r setup] FAILED:\033[0m %s\n' "$*" >&2; exit 1; }

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi

mesa_version() { dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true; }

need_apt=0
v=$(mesa_version)
if [ -z "$v" ] || dpkg --compare-versions "$v" lt 24.3; then need_apt=1; fi
for p in libusb-1.0-0 libvulkan1 libgomp1 libegl1; do
  dpkg -s "$p" >/dev/null 2>&1 || need_apt=1
done

if [ "$need_apt" = 1 ]; then
  say "installing Debian packages (Mesa lavapipe from bookworm-backports, libusb, Vulkan loader)"
  if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
    uri=$(grep -hsE '^(URIs:|deb )' /etc/apt/sources.list.d/debian.sources /etc/apt/sources.list 2>/dev/null \
          | grep -v security | head -n1 | awk '{print $2}' || true)
    [ -n "$uri" ] || uri="http://deb.debian.org/debian"
    echo "deb $uri bookworm-backports main" | $SUDO tee /etc/apt/sources.list.d/s2r-backports.list >/dev/null
  fi
  $SUDO apt-get update -qq || fail "apt-get update failed (are the Debian mirrors reachable?)"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers \
    || fail "could not install mesa-vulkan-drivers from bookworm-backports; SAPIEN needs Mesa >= 24.3 lavapipe"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libusb-1.0-0 libvulkan1 libgomp1 libegl1 \
    || fail "apt-get install of libusb-1.0-0 libvulkan1 libgomp1 libegl1 failed"
else
  say "Debian packages already present (mesa-vulkan-drivers $v)"
fi

if [ ! -x "$VENV/bin/python" ]; then
  say "creating $VENV"
  python3 -m venv "$VENV" || fail "python3 -m venv failed (install python3-venv)"
fi
PY="$VENV/bin/python"
# pip's output goes to a log; on failure its tail is shown.
pip_quiet() {
  local log; log=$(mktemp)
  if "$PY" -m pip install -q "${@:2}" >"$log" 2>&1; then rm -f "$log"; return 0; fi
  grep -v "is ignored: it is neither" "$log" | tail -n 25 >&2; rm -f "$log"; return 1
}
"$PY" -m pip install -q --upgrade pip >/dev/null 2>&1 || true

if ! "$PY" -c "import torch, sys; sys.exit(0 if torch.__version__.startswith('2.13.0') else 1)" 2>/dev/null; then
  say "installing torch==2.13.0 (CPU)"
  pip_quiet install torch==2.13.0 || fail "pip install torch==2.13.0 failed (see above)"
fi

stamp="$VENV/.s2r-installed"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  say "installing s2r[$EXTRAS] in editable mode"
  pip_quiet install -e ".[$EXTRAS]" || fail "pip install -e .[$EXTRAS] failed (see above)"
  touch "$stamp"
else
  say "s2r already installed in $VENV"
fi
say "done. Activate with: source $VENV/bin/activate"
