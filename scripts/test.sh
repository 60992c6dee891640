#!/usr/bin/env bash
# Set-up plus every test: the core's Rust tests and the pytest suite (bindings, envs).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test -p prigo-core --locked
.venv/bin/python -m pytest -q "$@"
