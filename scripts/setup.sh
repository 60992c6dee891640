#!/usr/bin/env bash
# All set-up on a fresh machine: a virtualenv in .venv with the pinned dependencies and
# a release build of the native extension (prigo_harness._core), installed editable.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
# maturin finds ./.venv by itself; --release because the harness is run, not just tested.
.venv/bin/maturin develop --release --quiet
