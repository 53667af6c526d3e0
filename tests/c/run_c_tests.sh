#!/usr/bin/env bash
# Runs the C host test (host_test.c) against one FMU, twice: built with
# AddressSanitizer + UndefinedBehaviorSanitizer, and plain under valgrind.
# With --signature-header H, also compiles signature_check.c (the standard
# fmi2Functions.h plus the FMU's generated header H).
# Usage: run_c_tests.sh FMU_FILE [--signature-header H]
# Needs the venv of tests/setup_python.sh. Exit code non-zero on any failure.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
py="$root/.venv/bin/python"
fmu="$(realpath "${1:?usage: run_c_tests.sh FMU_FILE [--signature-header H]}")"; shift
sig_header=""
if [[ "${1:-}" == "--signature-header" ]]; then sig_header="$(realpath "$2")"; shift 2; fi

inc="$("$py" "$here/fmi_headers.py")"
name="$(basename "$fmu" .fmu)"
work="$(mktemp -d "${TMPDIR:-/tmp}/uvms-c-host.XXXXXX")"
trap 'rm -rf "$work"' EXIT
plain="$work/plain/$name"
# a space, a '%' and a '%41' that must not be decoded twice
odd="$work/odd dir %41 100%/$name"
mkdir -p "$plain" "$odd" "$work/build"
"$py" "$here/unzipfmu.py" "$fmu" "$plain"
"$py" "$here/unzipfmu.py" "$fmu" "$odd"
"$py" "$here/gen_profile.py" "$plain" "$work/build/profile.h"

cflags=(-std=c11 -D_GNU_SOURCE -g -Wall -Wextra -Werror -Wno-unused-function -I"$work/build" -I"$here" -I"$inc")
fail=0

if [[ -n "$sig_header" ]]; then
    echo "== signature check: $sig_header against fmpy's fmi2Functions.h"
    for variant in "" -DONLY_FMU_HEADER; do
        if gcc "${cflags[@]}" $variant -I"$(dirname "$sig_header")" -DFMU_HEADER="\"$(basename "$sig_header")\"" \
            -c "$here/signature_check.c" -o "$work/build/signature_check.o"; then :; else
            echo "not ok - signature check ${variant:-with fmi2Functions.h} failed to compile"; fail=1
        fi
    done
    [[ $fail == 0 ]] && echo "ok - the header declares all 34 exports with the standard's function types"
fi

echo "== host test under AddressSanitizer + UBSan: $name"
gcc "${cflags[@]}" -O1 -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all \
    "$here/host_test.c" -o "$work/build/host_asan" -ldl -lm
if ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:detect_stack_use_after_return=1:strict_string_checks=1" \
   UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1" \
   "$work/build/host_asan" "$plain" "$odd"; then :; else echo "host test under ASan failed (exit $?)"; fail=1; fi

echo "== host test under valgrind: $name"
gcc "${cflags[@]}" -O0 "$here/host_test.c" -o "$work/build/host_plain" -ldl -lm
if valgrind -q --error-exitcode=97 --leak-check=full --show-leak-kinds=definite,indirect \
     --errors-for-leak-kinds=definite,indirect --track-origins=yes \
     "$work/build/host_plain" "$plain" "$odd"; then :; else echo "host test under valgrind failed (exit $?)"; fail=1; fi

exit $fail
