#!/usr/bin/env bash
# Builds the trivial reference FMU into OUT_DIR/TrivialReference.fmu.
# Usage: build.sh OUT_DIR [extra gcc flags...]
# Needs the venv of tests/setup_python.sh (for fmpy's standard FMI 2.0 headers).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
out="${1:?usage: build.sh OUT_DIR}"; shift
py="$root/.venv/bin/python"
inc="$("$py" "$root/tests/c/fmi_headers.py")"
stage="$out/TrivialReference"
rm -rf "$stage"; mkdir -p "$stage/binaries/linux64"
cp "$here/modelDescription.xml" "$stage/"
gcc -std=c11 -D_POSIX_C_SOURCE=200809L -O2 -fPIC -shared -fvisibility=hidden -Wall -Wextra -Werror \
    -I"$inc" "$@" -o "$stage/binaries/linux64/TrivialReference.so" "$here/reference.c" -lm
"$py" "$root/tests/c/zipdir.py" "$stage" "$out/TrivialReference.fmu"
echo "$out/TrivialReference.fmu"
