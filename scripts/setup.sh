#!/usr/bin/env bash
# Set up nvsbench in ./.venv: system libraries for headless EGL rendering (Debian/Ubuntu, when
# missing and run as root), a CPU build of PyTorch if none is installed, then the package with
# its test extras. Safe to run again. One line per step; what apt-get and pip print goes to
# $VENV/setup.log, whose last lines are shown when a step fails.
#
#   TORCH_SPEC   the torch requirement to install when torch is missing (default torch==2.13.0;
#                on a CPU-only machine point pip at a CPU build, or a plain resolver may pick a
#                multi-GB CUDA build)
#   VENV         the virtual environment folder (default .venv)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
mkdir -p "$VENV"
LOG="$VENV/setup.log"
: >"$LOG"
# Lines of the log shown when a step fails.
LOG_TAIL=40

# step WHAT COMMAND...: one line for the step; the command's output goes to the log, and on
# failure its last lines are shown and setup stops with the command's exit status.
step() {
  local what=$1 rc=0
  shift
  printf 'setup: %s ... ' "$what"
  echo "### $what: $*" >>"$LOG"
  "$@" >>"$LOG" 2>&1 || rc=$?
  if [ "$rc" -eq 0 ]; then
    echo ok
    return 0
  fi
  echo "failed (exit $rc)"
  echo "setup: the last $LOG_TAIL lines of $LOG:" >&2
  tail -n "$LOG_TAIL" "$LOG" >&2
  exit "$rc"
}

# optional WHAT NOTE COMMAND...: a step whose failure only prints NOTE.
optional() {
  local what=$1 note=$2
  shift 2
  printf 'setup: %s ... ' "$what"
  echo "### $what: $*" >>"$LOG"
  if "$@" >>"$LOG" 2>&1; then echo ok; else echo "failed: $note (see $LOG)"; fi
}

apt_install() {
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@"
}

# pyrender renders offscreen through EGL with Mesa (llvmpipe on a CPU-only machine). Chromium
# (optional) runs the HTML report's browser tests; without it they skip, saying so.
EGL_PACKAGES="libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libgbm1"
if command -v dpkg >/dev/null 2>&1; then
  missing=""
  for p in $EGL_PACKAGES; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
  if [ -n "$missing" ]; then
    if [ "$(id -u)" = 0 ]; then
      # shellcheck disable=SC2086  # one argument per package
      step "system packages for EGL rendering:$missing" apt_install $missing
    else
      echo "setup: missing system packages:$missing (install them with apt-get as root)" >&2
    fi
  fi
  # Optional (NVSBENCH_NO_CHROMIUM=1 skips it); a failed install only skips the browser tests.
  if ! dpkg -s chromium >/dev/null 2>&1 && [ -z "${NVSBENCH_NO_CHROMIUM:-}" ]; then
    if [ "$(id -u)" = 0 ]; then
      optional "chromium (the browser tests)" "the browser tests will skip" apt_install chromium
    else
      echo "setup: chromium missing (apt-get install chromium as root; browser tests skip)" >&2
    fi
  fi
fi

[ -x "$VENV/bin/python" ] || step "virtual environment $VENV" python3 -m venv "$VENV"
PY="$VENV/bin/python"
step "pip upgrade" "$PY" -m pip install -q --upgrade pip
if ! "$PY" -c "import torch" >/dev/null 2>&1; then
  step "torch ($TORCH_SPEC)" "$PY" -m pip install -q "$TORCH_SPEC"
fi
step "nvsbench and its test extras (pip install -e .[test])" "$PY" -m pip install -q -e ".[test]"
# LPIPS's linear-head weights ship in the lpips wheel; its declared torchvision dependency is
# not needed (bench/stats/lpips.py builds the backbone itself) and would replace torch.
optional "lpips (no dependencies)" "LPIPS stays null" "$PY" -m pip install -q --no-deps "lpips==0.1.4"
"$PY" -c "import torch, pyrender; print('setup: torch', torch.__version__, '| ok')"
