#!/usr/bin/env bash
# The main job, on the built-in simulated plant (no hardware): the paper's Section IV
# reproduction, PI vs RR. Prints the figures, writes target/reproduction.{csv,json}.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo run --release --quiet --bin uvms-zmp -- simulate "$@"
