#!/usr/bin/env bash
# Set up a fresh machine for hybrid_transport: system packages, then the virtual
# environment at .venv in the checkout (created if missing) with the project installed
# in editable mode with the extras CI and the README's commands use: the test tools (dev), the skrl
# training example (skrl), Ray for sweeps (sweep), mink for the IK benchmark (bench) and the documentation
# site's tools (docs), every package at the exact version of constraints.txt. Safe to run again:
# it only adds what is missing. Every step says what it installs; the last line says it is ready.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { echo "setup: $*"; }

need_apt=()
ldconfig -p | grep -q 'libOSMesa\.so' || need_apt+=(libosmesa6)
command -v xvfb-run >/dev/null || need_apt+=(xvfb)  # a virtual display for the viewer's tests
if [ ${#need_apt[@]} -gt 0 ]; then
  say "installing system packages: ${need_apt[*]} (libosmesa6: offscreen OpenGL for the videos; xvfb: a virtual display for the viewer's tests)"
  if [ "$(id -u)" -eq 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}"
else
  say "system packages present: libosmesa6 (offscreen OpenGL for the videos), xvfb (a virtual display for the viewer's tests)"
fi

PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  say "creating the virtual environment .venv with $("$PYTHON" --version)"
  "$PYTHON" -m venv .venv
else
  say "using the virtual environment .venv ($(.venv/bin/python --version))"
fi
say "upgrading pip"
.venv/bin/python -m pip install -q --upgrade pip
# pyproject.toml holds compatible ranges, constraints.txt the tested versions (.ci/write_constraints.py writes
# it; keep its EXTRAS equal to these). torch is pinned to 2.13.0: pip takes the CPU build when one is on disk.
EXTRAS="dev,skrl,sweep,bench,docs"
say "installing hybrid_transport (editable) with the extras [$EXTRAS] at the versions of constraints.txt"
.venv/bin/python -m pip install -q -c constraints.txt -e ".[$EXTRAS]"
say "installed: $(.venv/bin/python -m pip list --format=freeze 2>/dev/null | grep -i -E '^(hybrid.transport|mujoco|pin|torch|gymnasium|pettingzoo|skrl|ray|mink|mkdocs|pytest)==' | tr '\n' ' ')"
say "ready: .venv/bin/hybrid-transport --help lists the commands; .venv/bin/python -m pytest -q runs the tests"
