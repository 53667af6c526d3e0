#!/usr/bin/env bash
# Benchmarks of the HIL runner (release build), about 2.5 minutes:
#   1. `uvms-hil run` against the digital twin (hil/twin) for 60 s at 1 kHz, then 60 s at 200 Hz,
#      each started as tests/python/test_hil_twin.py starts them (the twin in lock-step, one
#      plant step per Sync Write, --command-delay 1, an IMU sample per step; the runner's config
#      derived from hil/config/twin.toml with the tests' changes, duration 60 s): the
#      runner's summary (cycles, overruns = missed deadlines, wake-up jitter p50/p99/max, the
#      runner's own time per cycle with the device system calls excluded, the system calls a
#      cycle and their time) and the whole process's CPU time per cycle;
#   2. `uvms-hil sil --config hil/config/sil.toml` (the Section IV RR run, 6 s at 1 kHz as fast
#      as possible) 10 times: the real-time factor's median and range, the cycle's mean.
# Prints the machine (nproc, load, CPU model) first. Writes only into cargo's target directory
# (target/, or $CARGO_TARGET_DIR): <target>/bench_hil/ gets the configs, the logs, the outputs
# and results.txt (the table printed at the end).
# Environment: BENCH_HIL_DURATION (default 60) and BENCH_HIL_SIL_RUNS (default 10) shorten it;
# BENCH_HIL_RATES (default "1000 200") picks the twin runs; BENCH_HIL_RUNNER_PREFIX runs the
# runner under a command (scripts/instructions_hil.sh: valgrind --tool=callgrind ...).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
target="$(bash "$here/target_dir.sh")"
export CARGO_TARGET_DIR="$target"
cd "$here/.."
root="$(pwd)"
duration="${BENCH_HIL_DURATION:-60}"
sil_runs="${BENCH_HIL_SIL_RUNS:-10}"
out="$target/bench_hil"
rm -rf "$out"
mkdir -p "$out/tmp"
# fmpy's and the runner's FMU unpack folders and the twin's control socket go here too, unless
# the path is too long for a UNIX socket (108 bytes)
if (( ${#out} < 60 )); then
    export TMPDIR="$out/tmp"
fi
export PYTHONDONTWRITEBYTECODE=1      # no __pycache__ in hil/twin or cosim

echo "== build: cargo build --release -p uvms_hil, cargo xtask fmu, the venv"
cargo build --release --quiet -p uvms_hil --bin uvms-hil
cargo xtask fmu >/dev/null
bash tests/setup_python.sh
bin="$target/release/uvms-hil"
py="$root/.venv/bin/python"
controller="$target/fmu/UvmsZmpController.fmu"
plant="$target/fmu/UvmsFloaterPlant.fmu"

machine() {
    echo "nproc: $(nproc)"
    echo "load: $(uptime | sed 's/.*load average: //') (1, 5, 15 min; uptime at $(date -u +%H:%M:%SZ))"
    echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | sed 's/.*: //')"
    echo "kernel: $(uname -r); $("$bin" --version 2>/dev/null || echo uvms-hil)"
}
echo "== machine"
machine | tee "$out/machine.txt"

# The Section IV RR plant parameters as the co-simulation (and the twin test) set them.
mapfile -t plant_params < <(PYTHONPATH="$root/cosim" "$py" - "$controller" "$plant" <<'EOF'
import sys
from uvms_cosim import paper, scenarios as sc
try:
    from uvms_cosim.hil_run import section_iv_plant_params
except ImportError:  # the same, spelled out
    def section_iv_plant_params(c, p):
        return sc.section_iv("RR", sc.Plant(), paper.start_values(c), paper.start_values(p)).plant
for k, v in section_iv_plant_params(sys.argv[1], sys.argv[2]).items():
    print(f"{k}={v}")
EOF
)
(( ${#plant_params[@]} > 0 )) || { echo "bench_hil.sh: no plant parameters" >&2; exit 1; }

# hil/config/twin.toml at a rate, as the tests derive it (uvms_cosim.hil_run.twin_config),
# for the bench's duration.
make_config() {  # rate_hz path
    (cd cosim && "$py" -c 'import sys; from uvms_cosim.hil_run import twin_config
twin_config(sys.argv[2], float(sys.argv[1]), sys.argv[3], float(sys.argv[4]))' \
        "$1" "$2" "$target" "$duration")
}

twin_pid=""
stop_twin() {
    [[ -n "$twin_pid" ]] || return 0
    kill -TERM "$twin_pid" 2>/dev/null || true
    for _ in $(seq 100); do
        kill -0 "$twin_pid" 2>/dev/null || break
        sleep 0.1
    done
    kill -KILL "$twin_pid" 2>/dev/null || true
    wait "$twin_pid" 2>/dev/null || true
    twin_pid=""
}
trap stop_twin EXIT

failed=0
run_twin() {  # rate_hz
    local rate="$1" wd="$out/run_$1"
    local step baud
    step="$("$py" -c "print(repr(1.0 / $rate))")"
    baud=$(( rate > 250 ? 4000000 : 1000000 ))
    mkdir -p "$wd"
    rm -f "$wd/ports.toml"   # an earlier run's would pass the wait for this twin's
    make_config "$rate" "$wd/twin.toml"
    local args=()
    for p in "${plant_params[@]}"; do args+=(--plant-param "$p"); done
    echo
    echo "== uvms-hil run against the twin: ${duration} s at $rate Hz (twin --lockstep --step $step --command-delay 1 --imu-rate step, $baud baud)"
    (cd hil/twin && exec "$py" -m uvms_twin --quiet --plant "$plant" --baud "$baud" \
        --ports-file "$wd/ports.toml" --sysfs-root "$wd/sys" --lockstep --step "$step" \
        --command-delay 1 --imu-rate step "${args[@]}" >/dev/null 2>"$wd/twin.stderr") &
    twin_pid=$!
    # the twin's ports file names its pid (exec keeps the subshell's)
    for _ in $(seq 300); do
        grep -qx "pid = $twin_pid" "$wd/ports.toml" 2>/dev/null && break
        kill -0 "$twin_pid" 2>/dev/null || { tail -n 40 "$wd/twin.stderr" >&2; echo "bench_hil.sh: the twin exited" >&2; exit 1; }
        sleep 0.1
    done
    grep -qx "pid = $twin_pid" "$wd/ports.toml" 2>/dev/null \
        || { tail -n 40 "$wd/twin.stderr" >&2; echo "bench_hil.sh: no ports file naming pid $twin_pid from the twin in 30 s" >&2; exit 1; }
    local rc=0 TIMEFORMAT="%R %U %S"
    local prefix=()
    read -r -a prefix <<<"${BENCH_HIL_RUNNER_PREFIX:-}"
    { time timeout $(( ${duration%.*} + 120 )) "${prefix[@]}" "$bin" run --config "$wd/twin.toml" \
        --fmu "$controller" --ports-file "$wd/ports.toml" --log "$wd/log.csv" \
        --duration "$duration" >"$wd/stdout" 2>"$wd/stderr" ; } 2>"$wd/time" || rc=$?
    stop_twin
    cat "$wd/stdout"
    grep -v '^$' "$wd/stderr" | sed 's/^/stderr: /' || true
    read -r wall user sys <"$wd/time"
    echo "process (start-up included): wall $wall s, CPU user $user s + sys $sys s"
    echo "$rc" >"$wd/rc"
    if (( rc != 0 )); then
        echo "bench_hil.sh: uvms-hil run exited $rc" >&2
        failed=1
    fi
}

for rate in ${BENCH_HIL_RATES:-1000 200}; do
    run_twin "$rate"
done

echo
echo "== uvms-hil sil --config hil/config/sil.toml, $sil_runs times (6 s at 1 kHz, as fast as possible)"
for i in $(seq "$sil_runs"); do
    "$bin" sil --config hil/config/sil.toml --fmu "$controller" --plant "$plant" \
        --log "$out/sil.csv" >"$out/sil_$i.stdout" 2>&1 || { cat "$out/sil_$i.stdout"; failed=1; }
    head -n1 "$out/sil_$i.stdout"
done

echo
echo "== results"
"$py" - "$out" "$sil_runs" "$(uptime | sed 's/.*load average: //')" <<'EOF' | tee "$out/results.txt"
import re, statistics, sys
from pathlib import Path
out, runs = Path(sys.argv[1]), int(sys.argv[2])
print((out / "machine.txt").read_text().rstrip())
print(f"load at the end: {sys.argv[3]}")
def num(pat, text, default=None):
    m = re.search(pat, text)
    return float(m.group(1)) if m else default
for rate in (1000, 200):
    wd = out / f"run_{rate}"
    if not (wd / "stdout").exists():
        continue
    text = (wd / "stdout").read_text()
    cycles = num(r"cycles (\d+)", text, 0)
    wall, user, sys_ = (float(x) for x in (wd / "time").read_text().split())
    simulated, overruns = num(r"simulated ([\d.]+) s", text), num(r"overruns (\d+)", text)
    jit = re.search(r"jitter p50 ([\d.]+) us  p99 ([\d.]+) us  max ([\d.]+) us", text)
    rc = (wd / "rc").read_text().strip()
    print(f"run {rate} Hz, {simulated} s simulated: exit {rc}, cycles {cycles:.0f}, "
          f"overruns (missed deadlines) {overruns:.0f}, "
          + (f"jitter p50 {jit[1]} us, p99 {jit[2]} us, max {jit[3]} us" if jit else "no jitter line"))
    own = re.search(r"runner own time per cycle.*?p50 ([\d.]+) us  mean ([\d.]+) us  p99 ([\d.]+) us  max ([\d.]+) us", text)
    if own:
        print(f"  runner own time per cycle (device system calls excluded): p50 {own[1]} us, mean {own[2]} us, "
              f"p99 {own[3]} us, max {own[4]} us")
    alone = re.search(r"without the controller FMU's step.*?p50 ([\d.]+) us  mean ([\d.]+) us  p99 ([\d.]+) us", text)
    if alone:
        print(f"  of it without the controller FMU's step (the runner's code): p50 {alone[1]} us, mean {alone[2]} us, "
              f"p99 {alone[3]} us")
    io = re.search(r"device system calls per cycle: ([\d.]+) calls, time p50 ([\d.]+) us  mean ([\d.]+) us.*?"
                   r"user ([\d.]+) us and system ([\d.]+) us", text)
    if io:
        print(f"  device system calls per cycle: {io[1]}, their time p50 {io[2]} us, mean {io[3]} us (waits included); "
              f"loop thread getrusage: user {io[4]} us, system {io[5]} us a cycle")
    if cycles:
        print(f"  process CPU per cycle (user+sys over the whole run, start-up included): "
              f"{(user + sys_) / cycles * 1e6:.1f} us (user {user / cycles * 1e6:.1f}, sys {sys_ / cycles * 1e6:.1f})")
    bus = re.search(r"servo bus: .*", text)
    if bus:
        print(f"  {bus[0]}")
rtf, wall, own = [], [], []
for i in range(1, runs + 1):
    t = (out / f"sil_{i}.stdout").read_text()
    r, w = num(r"\(([\d.]+)x real time\)", t), num(r"s in ([\d.]+) s wall", t)
    if r is not None:
        rtf.append(r)
        wall.append(w)
        o = num(r"runner own time per cycle.*?mean ([\d.]+) us", t)
        if o is not None:
            own.append(o)
if rtf:
    print(f"sil 6 s at 1 kHz, {len(rtf)} runs: real-time factor median {statistics.median(rtf):.1f}x, "
          f"range {min(rtf):.1f}-{max(rtf):.1f}x; wall median {statistics.median(wall) * 1e3:.0f} ms, "
          f"range {min(wall) * 1e3:.0f}-{max(wall) * 1e3:.0f} ms"
          + (f"; cycle mean {min(own):.2f}-{max(own):.2f} us" if own else ""))
EOF
exit "$failed"
