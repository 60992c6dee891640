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
# Debian's Chromium for the HTML report's browser test (tests/test_report.py). CI runs as
# root with apt; elsewhere the test is skipped, and says why.
if ! command -v chromium >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
        echo "setup: no chromium and no apt-get as root: the report's browser test will be skipped" >&2
    fi
fi
