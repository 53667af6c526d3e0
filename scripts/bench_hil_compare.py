"""The runner's own time, an old build beside this one, in one session: each against the same
twin (lock-step, as tests/python/test_hil_twin.py starts it), 60 s at 200 Hz and at 1 kHz,
alternating old, new, old, new. Prints one row a run: (which, rate, exit status, (cycles,
overruns), deadlines skipped, own time (p50, mean) [us], the runner's code alone (p50, mean)
[us], device system calls a cycle).

    git worktree add /tmp/oldtree ba3528f
    (cd /tmp/oldtree && CARGO_TARGET_DIR=/tmp/target-old cargo build --release -p uvms_hil)
    .venv/bin/python scripts/bench_hil_compare.py /tmp/target-old/release/uvms-hil /tmp/oldtree [60]

Each binary reads its own tree's hil/config/twin.toml with the test's changes
(uvms_cosim.hil_run.twin_config)."""
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "cosim"))
from uvms_cosim import hil_run

tgt = subprocess.run(["bash", str(ROOT / "scripts/target_dir.sh")], capture_output=True,
                     text=True, check=True).stdout.strip()
ctl = f"{tgt}/fmu/UvmsZmpController.fmu"
plant = f"{tgt}/fmu/UvmsFloaterPlant.fmu"
params = hil_run.section_iv_plant_params(ctl, plant)
bins = {"old": sys.argv[1], "new": f"{tgt}/release/uvms-hil"}
old_tree = Path(sys.argv[2])
dur = float(sys.argv[3]) if len(sys.argv) > 3 else 60.0

def config(which, rate, path):
    src = (old_tree if which == "old" else ROOT) / "hil/config/twin.toml"
    return hil_run.twin_config(path, rate, tgt, dur, source=src)

out = {}
for rate in (200, 1000):
    for which in ("old", "new", "old", "new"):
        d = Path(tgt) / "bench_hil_compare" / f"{which}_{rate}_{time.monotonic_ns()}"
        d.mkdir(parents=True)
        twin = hil_run.Twin(plant, d, rate, params)
        try:
            cfg = config(which, rate, d / "run.toml")
            p = subprocess.run([bins[which], "run", "--config", str(cfg), "--fmu", ctl,
                                "--ports-file", str(twin.ports), "--log", str(d / "log.csv")],
                               capture_output=True, text=True, timeout=dur + 60)
        finally:
            twin.close()
        s = p.stdout
        own = re.search(r"runner own time per cycle .*?: p50 ([\d.]+) us  mean ([\d.]+) us", s)
        alone = re.search(r"without the controller FMU's step \(the runner's code alone\): p50 ([\d.]+) us  mean ([\d.]+) us", s)
        cyc = re.search(r"cycles (\d+)  overruns (\d+)", s)
        calls = re.search(r"device system calls per cycle: ([\d.]+) calls", s)
        skipped = re.search(r"deadlines skipped (\d+)", s)
        row = (which, rate, p.returncode, cyc and cyc.groups(), skipped and skipped[1],
               own and own.groups(), alone and alone.groups(), calls and calls[1])
        print(row, flush=True)
        if p.returncode != 0:
            print(s[-2000:], p.stderr[-2000:])
