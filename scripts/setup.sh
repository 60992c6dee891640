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
# The policy environment .venv-policy (`serve`: torch + LeRobot; the LeRobot tests spawn
# it). Its own venv: lerobot needs numpy >= 2, robosuite's mink numpy < 2. This package
# goes in as the harness's does, editable over harness/ (the abi3 extension built above
# loads in both), without the simulator extra. ~8 GB, ~5 min the first time (torch's
# CUDA wheels: the only torch on the registry; it runs on CPU). PRIGO_POLICY_ENV=0
# skips it; the tests that need it then skip and say so.
if [ "${PRIGO_POLICY_ENV:-1}" != 0 ]; then
    if [ ! -x .venv-policy/bin/python ]; then
        python3 -m venv .venv-policy
    fi
    .venv-policy/bin/python -m pip install --quiet --disable-pip-version-check -r requirements-policy.txt
    site=$(.venv-policy/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
    echo "$PWD/harness" > "$site/prigo_harness.pth"
    .venv-policy/bin/python -c "import prigo_harness._core, lerobot, msgpack, websockets"
fi
# Debian's Chromium for the HTML report's browser test (tests/test_report.py). CI runs as
# root with apt; elsewhere the test is skipped, and says why.
if ! command -v chromium >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        # A failed install costs the browser test only, not the whole set-up.
        { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } \
            || echo "setup: installing Debian's chromium failed: the report's browser test will be skipped" >&2
    else
        echo "setup: no chromium and no apt-get as root: the report's browser test will be skipped" >&2
    fi
fi
