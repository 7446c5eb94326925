#!/usr/bin/env bash
# The main job: builds the release binaries and prints the robot model report.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -p trocar-tools
./target/release/trocarctl model info --urdf models/panda_instrument.urdf
