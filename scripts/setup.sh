#!/usr/bin/env bash
# Creates .venv with Python 3.12 and installs navpipe, plus the Debian packages EGL rendering needs.
# Safe to run twice: each step checks first and only installs what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

need_deb=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri ffmpeg; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need_deb+=("$pkg")
done
if [ ${#need_deb[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${need_deb[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_deb[@]}"
fi

if [ ! -x .venv/bin/python ]; then
  PYTHON="${PYTHON:-}"
  if [ -z "$PYTHON" ]; then
    if command -v pyenv >/dev/null 2>&1 && pyenv which python >/dev/null 2>&1; then
      PYTHON="$(pyenv which python)"   # .python-version selects 3.12
    else
      PYTHON="$(command -v python3.12 || command -v python3)"
    fi
  fi
  "$PYTHON" -c 'import sys; assert sys.version_info >= (3, 12), f"navpipe needs Python >= 3.12, found {sys.version}"'
  echo "setup: creating .venv with $("$PYTHON" --version)"
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[dev,warp]"  # warp: the optional MuJoCo Warp renderer
echo "setup: done ($(.venv/bin/python --version), torch $(.venv/bin/python -c 'import torch; print(torch.__version__)'))"
