#!/usr/bin/env bash
# Benchmarks (not tests) of the FMU cycle
#   set the inputs, fmi2DoStep (h = 1 ms, RR mode), get the outputs
# natively through the C ABI (dlopen host, tests/bench/native_bench.c) and
# under fmpy's FMU2Slave (tests/bench/fmpy_bench.py), for the controller FMU
# and, for scale, the trivial C reference FMU. Prints a table.
# Usage: tests/run_fmu_benchmarks.sh   (SKIP_FMU_BUILD=1: no cargo xtask fmu; UVMS_FMU=path: another .fmu)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
# cargo's target directory (target/, or $CARGO_TARGET_DIR), resolved before the cd
target="$(bash "$root/scripts/target_dir.sh")"
export CARGO_TARGET_DIR="$target"
[[ -z "${UVMS_FMU:-}" ]] || UVMS_FMU="$(realpath -m "$UVMS_FMU")"
cd "$root"
bash "$here/setup_python.sh"
py="$root/.venv/bin/python"
fmu="${UVMS_FMU:-$target/fmu/UvmsZmpController.fmu}"
if [[ "${SKIP_FMU_BUILD:-0}" != 1 ]]; then cargo xtask fmu; fi
[[ -f "$fmu" ]] || { echo "no $fmu" >&2; exit 1; }

work="$(mktemp -d "${TMPDIR:-/tmp}/uvms-bench.XXXXXX")"
trap 'rm -rf "$work"' EXIT
bash "$here/reference_fmu/build.sh" "$work" >/dev/null
inc="$("$py" "$here/c/fmi_headers.py")"

declare -A native fmpy_us
shape=""
for f in "$fmu" "$work/TrivialReference.fmu"; do
    name="$(basename "$f" .fmu)"
    dir="$work/unzipped/$name"
    mkdir -p "$dir" "$work/build/$name"
    "$py" "$here/c/unzipfmu.py" "$f" "$dir"
    "$py" "$here/c/gen_profile.py" "$dir" "$work/build/$name/profile.h"
    gcc -std=c11 -D_GNU_SOURCE -O2 -Wall -Wextra -Werror -I"$work/build/$name" -I"$here/c" -I"$inc" \
        "$here/bench/native_bench.c" -o "$work/build/$name/native_bench" -ldl -lm
    nline="$("$work/build/$name/native_bench" "$dir" 20)"; echo "$nline"
    native[$name]="$(sed -n 's/.*median_ns=\([0-9.]*\).*/\1/p' <<<"$nline")"
    line="$("$py" "$here/bench/fmpy_bench.py" "$f" 10)"; echo "$line"
    fmpy_us[$name]="$(sed -n 's/.*median_us=\([0-9.]*\).*/\1/p' <<<"$line")"
    if [[ -z "$shape" ]]; then
        # the controller's call shape: real inputs, real outputs, integer outputs
        shape="$(sed -n 's/.*inputs=\([0-9]*\) outputs=\([0-9]*\)+\([0-9]*\).*/\1 \2 \3/p' <<<"$nline")"
    else
        # the trivial FMU driven with exactly the controller's calls (same array sizes)
        line="$("$work/build/$name/native_bench" "$dir" 20 $shape)"; echo "$line"
        native[shaped]="$(sed -n 's/.*median_ns=\([0-9.]*\).*/\1/p' <<<"$line")"
        line="$("$py" "$here/bench/fmpy_bench.py" "$f" 10 $shape)"; echo "$line"
        fmpy_us[shaped]="$(sed -n 's/.*median_us=\([0-9.]*\).*/\1/p' <<<"$line")"
    fi
done

c=UvmsZmpController r=TrivialReference
read -r n_in n_out n_iout <<<"$shape"
echo
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
echo "cycle: fmi2SetReal(inputs), fmi2DoStep(h = 1 ms), fmi2GetReal + fmi2GetInteger(outputs); median of batches of 1000"
printf '| %-46s | %12s | %20s |\n' "FMU (values set / got per cycle)" "native [ns]" "fmpy FMU2Slave [us]"
printf '| %-46s | %12s | %20s |\n' "----" "----" "----"
printf '| %-46s | %12s | %20s |\n' "UvmsZmpController, RR ($n_in / $n_out+$n_iout)" "${native[$c]}" "${fmpy_us[$c]}"
printf '| %-46s | %12s | %20s |\n' "TrivialReference y = u, same calls ($n_in / $n_out+$n_iout)" "${native[shaped]}" "${fmpy_us[shaped]}"
printf '| %-46s | %12s | %20s |\n' "TrivialReference y = u, minimal (1 / 1+1)" "${native[$r]}" "${fmpy_us[$r]}"
awk -v cn="${native[$c]}" -v cf="${fmpy_us[$c]}" -v sf="${fmpy_us[shaped]}" -v rf="${fmpy_us[$r]}" 'BEGIN {
    printf "goal native: median %.0f ns <= 250 ns: %s\n", cn, (cn <= 250 ? "met" : "NOT met")
    printf "goal fmpy: %.2fx the trivial FMU with the same calls (<= 1.3x: %s); %.2fx the minimal trivial cycle\n",
        cf / sf, (cf / sf <= 1.3 ? "met" : "NOT met"), cf / rf }'
