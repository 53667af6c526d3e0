#!/usr/bin/env bash
# The main job, on the built-in simulated plant (no hardware):
#   1. the paper's Section IV simulation, PI vs RR (uvms-zmp simulate);
#   2. the paper's Section V.2 pitch experiment on the hydrostatic pitch model, with this
#      project's pitch-feedback mode next to it (uvms-zmp pitch-experiment).
# Prints the figures and writes reproduction.{csv,json} and pitch_experiment.{csv,json} (every
# signal, the figures) into cargo's target directory: target/, or $CARGO_TARGET_DIR.
# Extra arguments go to `uvms-zmp simulate` (e.g. --config my.toml; a --csv or --json given
# here replaces the default path).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
target="$(bash "$here/target_dir.sh")"
export CARGO_TARGET_DIR="$target"
cd "$here/.."
cargo build --release --quiet --bin uvms-zmp
bin="$target/release/uvms-zmp"
echo "== Section IV: PI vs RR, floater level (uvms-zmp simulate)"
"$bin" simulate --csv "$target/reproduction.csv" --json "$target/reproduction.json" "$@"
echo
echo "== Section V.2: the pitch experiment, hydrostatic pitch model (uvms-zmp pitch-experiment)"
"$bin" pitch-experiment --csv "$target/pitch_experiment.csv" --json "$target/pitch_experiment.json"
