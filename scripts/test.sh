#!/usr/bin/env bash
# The project's test command: installs what is missing, then checks formatting, lints
# and runs every test of the workspace (unit, integration, end-to-end with real processes).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export OPENBLAS_NUM_THREADS=1
cargo fmt --all -- --check
cargo clippy --workspace --all-targets -- -D warnings
cargo test --workspace --no-fail-fast
