#!/usr/bin/env bash
# Set-up plus the main job on the embedded defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/python -m prigo_harness run "$@"
