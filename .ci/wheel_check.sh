#!/usr/bin/env bash
# Check that hybrid_transport works installed from its wheel, outside the checkout: build the wheel from the
# checkout's tracked files, install it into a fresh virtual environment (no system site-packages, no extras) at the
# versions of constraints.txt, then, from a folder outside the checkout, run `hybrid-transport catalog` and a
# one-trial `hybrid-transport run` of the quickstart scenario the wheel ships (its policy checkpoint included).
#
# On demand, not in .ci/run: the install downloads the runtime dependencies from PyPI (torch comes from the CPU
# build on disk through the pin), and the quickstart's episode records its video; the whole check took 893 s on the
# 2-CPU development machine beside a training run (7.5 min of it the four one-trial episodes), far more than the
# minute or two a CI check may take. Run it after a change to pyproject.toml, to the data files or to
# hybrid_transport.paths:
#   bash .ci/wheel_check.sh
# Needs the checkout's .venv (bash .ci/setup.sh) to build the wheel. Exit status 0 when both commands succeed; the
# temporary folder is removed at the end (KEEP=1 keeps it and prints its path).
set -euo pipefail
cd "$(dirname "$0")/.."
say() { echo "wheel_check: $*"; }

work=$(mktemp -d /tmp/wheel_check.XXXXXX)
if [ "${KEEP:-0}" = 1 ]; then trap 'say "kept $work"' EXIT; else trap 'rm -rf "$work"' EXIT; fi
start=$SECONDS

say "copying the tracked files (without checkpoints/, but the quickstart's policy) to $work/src"
mkdir -p "$work/src"
{ git ls-files -z -- ':!checkpoints'; git ls-files -z -- checkpoints/table1/dereco_seed0/policy.pt; } | xargs -0 cp --parents -t "$work/src"

say "building the wheel"
.venv/bin/python -m pip wheel -q --no-deps --no-build-isolation -w "$work/dist" "$work/src"
wheel=$(ls "$work"/dist/hybrid_transport-*.whl)
say "built $(basename "$wheel") ($(du -k "$wheel" | cut -f1) kB)"

say "installing it into a fresh virtual environment with -c constraints.txt"
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install -q -c constraints.txt "$wheel"

mkdir "$work/elsewhere"
cd "$work/elsewhere"
say "in $PWD: hybrid-transport catalog"
"$work/venv/bin/hybrid-transport" catalog > catalog.txt
say "catalog: $(grep -c . catalog.txt) lines"
scenario="$work/venv/share/hybrid_transport/scenarios/quickstart.toml"
say "in $PWD: hybrid-transport run $scenario --controller policy --trials 1"
"$work/venv/bin/hybrid-transport" run "$scenario" --controller policy --trials 1
test -s results/quickstart/results.json
say "ok: the wheel's catalog and a one-trial quickstart run work outside the checkout ($((SECONDS - start)) s)"
