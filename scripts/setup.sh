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
# loads in both), without the simulator extra. ~8.3 GB, ~5 min the first time (torch's
# CUDA wheels: the only torch on the registry; it runs on CPU). PRIGO_POLICY_ENV=0
# skips it; the tests that need it then skip and say so.
#   - A marker holding requirements-policy.txt's hash says the env is complete, so a
#     second set-up does not re-resolve 118 pins.
#   - pip's cache is off: it would keep the ~3.5 GB of downloaded wheels beside the env.
#   - Before a first install, free disk is checked: a disk that fills mid-install (seen
#     on a CI machine) leaves a broken env and fails every later step. Below the need the
#     env is skipped, loudly, and the reason goes to .venv-policy.skipped for the tests.
POLICY_NEED_GB=${PRIGO_POLICY_NEED_GB:-13}  # overridable to test the refusal
rm -f .venv-policy.skipped
if [ "${PRIGO_POLICY_ENV:-1}" != 0 ]; then
    want=$(sha256sum requirements-policy.txt | cut -d' ' -f1)
    if [ "$(cat .venv-policy/.prigo-complete 2>/dev/null)" != "$want" ]; then
        free_gb=$(( $(df -Pk . | awk 'NR==2 {print $4}') / 1048576 ))
        if [ ! -x .venv-policy/bin/python ] && [ "$free_gb" -lt "$POLICY_NEED_GB" ]; then
            reason="not created by set-up: $free_gb GB free on this disk, the env needs $POLICY_NEED_GB GB (torch's CUDA wheels)"
            echo "setup: WARNING: the policy environment .venv-policy was $reason; the LeRobot torch tests will be skipped" >&2
            echo "$reason" > .venv-policy.skipped
        else
            if [ ! -x .venv-policy/bin/python ]; then
                python3 -m venv .venv-policy
            fi
            .venv-policy/bin/python -m pip install --quiet --disable-pip-version-check --no-cache-dir -r requirements-policy.txt
            site=$(.venv-policy/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
            echo "$PWD/harness" > "$site/prigo_harness.pth"
            .venv-policy/bin/python -c "import prigo_harness._core, lerobot, msgpack, websockets"
            echo "$want" > .venv-policy/.prigo-complete
        fi
    fi
fi
# Debian's Chromium for the HTML report's browser test (tests/report/test_report.py). CI runs as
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
