#!/usr/bin/env bash
# Set up nvsbench in ./.venv: system libraries for headless EGL rendering (Debian/Ubuntu, when
# missing and run as root), a CPU build of PyTorch if none is installed, then the package with
# its test extras. Safe to run again.
#
#   TORCH_SPEC   the torch requirement to install when torch is missing (default torch==2.13.0;
#                on a CPU-only machine point pip at a CPU build, or a plain resolver may pick a
#                multi-GB CUDA build)
#   VENV         the virtual environment folder (default .venv)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}

# pyrender renders offscreen through EGL with Mesa (llvmpipe on a CPU-only machine). Chromium
# (optional) runs the HTML report's browser tests; without it they skip, saying so.
EGL_PACKAGES="libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libgbm1"
if command -v dpkg >/dev/null 2>&1; then
  missing=""
  for p in $EGL_PACKAGES; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
  if [ -n "$missing" ]; then
    if [ "$(id -u)" = 0 ]; then
      apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing
    else
      echo "setup: missing system packages:$missing (install them with apt-get as root)" >&2
    fi
  fi
  # Optional (NVSBENCH_NO_CHROMIUM=1 skips it); a failed install only skips the browser tests.
  if ! dpkg -s chromium >/dev/null 2>&1 && [ -z "${NVSBENCH_NO_CHROMIUM:-}" ]; then
    if [ "$(id -u)" = 0 ]; then
      { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; } \
        || echo "setup: chromium not installed (the browser tests will skip)" >&2
    else
      echo "setup: chromium missing (apt-get install chromium as root; browser tests skip)" >&2
    fi
  fi
fi

[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
PY="$VENV/bin/python"
"$PY" -m pip install -q --upgrade pip
if ! "$PY" -c "import torch" >/dev/null 2>&1; then
  "$PY" -m pip install -q "$TORCH_SPEC"
fi
"$PY" -m pip install -q -e ".[test]"
# LPIPS's linear-head weights ship in the lpips wheel; its declared torchvision dependency is
# not needed (bench/stats/lpips.py builds the backbone itself) and would replace torch.
"$PY" -m pip install -q --no-deps "lpips==0.1.4" || echo "setup: lpips not installed (LPIPS stays null)" >&2
"$PY" -c "import torch, pyrender; print('setup: torch', torch.__version__, '| ok')"
