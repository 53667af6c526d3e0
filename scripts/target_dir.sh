#!/usr/bin/env bash
# Prints the workspace's cargo target directory as an absolute path, the way cargo itself sees it
# from the current directory: CARGO_TARGET_DIR (a relative one is relative to the current
# directory, as for cargo), CARGO_BUILD_TARGET_DIR, build.target-dir of a .cargo/config.toml, or
# <repository>/target. The scripts call it before they cd to the repository root and export the
# result as CARGO_TARGET_DIR, so that every cargo call, xtask and the tests agree on one place.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if dir="$(cargo metadata --format-version 1 --no-deps --manifest-path "$root/Cargo.toml" 2>/dev/null |
          python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])' 2>/dev/null)" &&
   [[ -n "$dir" ]]; then
    echo "$dir"
else
    # no python3 (or cargo metadata failed): the environment variable or the default
    realpath -m "${CARGO_TARGET_DIR:-$root/target}"
fi
