#!/usr/bin/env bash
# Instruction counts of the HIL runner's cycle (callgrind), repeatable where its wall-clock time
# is not: `uvms-hil run` against the digital twin at 200 Hz (as scripts/bench_hil.sh runs it)
# for 4 s and for 8 s under callgrind; the difference of the two runs over the 800 cycles more
# is one cycle, start-up and the FMU's unpacking cancelling out. The CSV conversion after the
# loop (which grows with the cycles too) is reported apart. Prints instructions per cycle by
# object: the runner (uvms-hil and libc), the controller FMU (UvmsZmpController.so). About
# 2 minutes. (200 Hz: under valgrind a cycle takes about 0.3 ms, which 1 kHz would not leave.)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
target="$(bash "$here/target_dir.sh")"
command -v valgrind >/dev/null || { echo "valgrind is needed" >&2; exit 1; }
command -v callgrind_annotate >/dev/null || { echo "callgrind_annotate is needed" >&2; exit 1; }
out="$target/instructions_hil"
rm -rf "$out"; mkdir -p "$out"
for d in 4 8; do
    BENCH_HIL_DURATION=$d BENCH_HIL_SIL_RUNS=0 BENCH_HIL_RATES=200 \
    BENCH_HIL_RUNNER_PREFIX="valgrind --tool=callgrind --callgrind-out-file=$out/cg.$d.out" \
        bash "$here/bench_hil.sh" >"$out/bench.$d.txt" 2>&1 || { cat "$out/bench.$d.txt"; exit 1; }
    grep -E "cycles [0-9]+" "$target/bench_hil/run_200/stdout" | head -1 >"$out/cycles.$d.txt"
    callgrind_annotate --inclusive=no --threshold=100 "$out/cg.$d.out" >"$out/annotate.$d.txt"
done
python3 - "$out" <<'PY'
import re, sys
from pathlib import Path
out = Path(sys.argv[1])
def functions(d):
    f = {}
    for line in (out / f"annotate.{d}.txt").read_text().splitlines():
        m = re.match(r"^\s*([\d,]+) \([^)]*\)\s+(.*)$", line)
        if m and "PROGRAM TOTALS" not in m[2]:
            f[m[2]] = f.get(m[2], 0) + int(m[1].replace(",", ""))
    return f
def cycles(d):
    return int(re.search(r"cycles (\d+)", (out / f"cycles.{d}.txt").read_text())[1])
a, b = functions(4), functions(8)
n = cycles(8) - cycles(4)
csv = ("flt2dec", "core::fmt", "Formatter", "write_str", "cycle_log::convert", "cycle_log::parse",
       "digits_to_dec", "pad_formatted", "BufWriter", "Display>::fmt")
groups = {}
for k in set(a) | set(b):
    v = (b.get(k, 0) - a.get(k, 0)) / n
    if any(s in k for s in csv):
        g = "the CSV conversion after the loop"
    elif "memcpy" in k or "memmove" in k:
        g = "memcpy (the decoders' buffers; some of it the conversion's)"
    elif "UvmsZmpController" in k:
        g = "the controller FMU (UvmsZmpController.so)"
    elif "libm" in k or "s_sin" in k or "e_asin" in k or "sincos" in k:
        g = "libm"
    elif "libc" in k or "clock_gettime" in k:
        g = "libc (system call wrappers, clock_gettime)"
    else:
        g = "the runner (uvms-hil)"
    groups[g] = groups.get(g, 0) + v
print(f"{n} cycles more in the 8 s run; instructions per cycle:")
for g, v in sorted(groups.items(), key=lambda x: -x[1]):
    print(f"  {v:8.0f}  {g}")
PY
