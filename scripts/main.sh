#!/usr/bin/env bash
# The main job, on the built-in simulated plant (no hardware): the paper's Section IV
# reproduction, PI vs RR. Prints the figures and writes reproduction.csv (every signal) and
# reproduction.json (the figures) into cargo's target directory: target/, or $CARGO_TARGET_DIR.
# Extra arguments go to `uvms-zmp simulate` (e.g. --config my.toml; a --csv or --json given
# here replaces the default path).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
target="$(bash "$here/target_dir.sh")"
export CARGO_TARGET_DIR="$target"
cd "$here/.."
# The program's last line names the two files it wrote.
cargo run --release --quiet --bin uvms-zmp -- simulate \
    --csv "$target/reproduction.csv" --json "$target/reproduction.json" "$@"
