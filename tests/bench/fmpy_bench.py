"""fmpy_bench.py FMU [RUNS]: the benchmark cycle under fmpy's FMU2Slave:
setReal(all real inputs), doStep(h = 1 ms), getReal(all real outputs),
getInteger(all integer outputs), ideal servos (q_meas_i <- q_cmd_i; a lone
input is fed its first output), mode 1 (RR) when the FMU has `mode`.
Batches of 1000 cycles are timed as a whole; runs of 6000 cycles are restarted
with reset(). Prints median/min/p90 microseconds per cycle.

fmpy_bench.py FMU RUNS N_IN N_OUT N_INT_OUT pads the value-reference lists (by
repeating references) to that shape, so the trivial FMU is driven with exactly
the calls of the controller: fmpy's own per-value cost is then the same on both
sides and the ratio shows what the FMU itself costs."""
import statistics
import sys
import time

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

BATCH = 1000
CYCLES_PER_RUN = 6000
H = 1e-3

path = sys.argv[1]
runs = int(sys.argv[2]) if len(sys.argv) > 2 else 10
md = read_model_description(path)
mvars = md.modelVariables
inputs = [v for v in mvars if v.causality == "input" and v.type == "Real"]
real_out = [v for v in mvars if v.causality == "output" and v.type == "Real"]
int_out = [v for v in mvars if v.causality == "output" and v.type == "Integer"]
mode = [v for v in mvars if v.name == "mode"]
in_vr = [v.valueReference for v in inputs]
out_vr = [v.valueReference for v in real_out]
iout_vr = [v.valueReference for v in int_out]
out_index = {v.name: i for i, v in enumerate(real_out)}
feedback = [out_index.get("q_cmd_" + v.name[len("q_meas_"):], -1) if v.name.startswith("q_meas_") else -1
            for v in inputs]
if len(inputs) == 1 and feedback[0] < 0:
    feedback[0] = 0
starts = [float(v.start or 0.0) for v in inputs]
shaped = len(sys.argv) > 5
if shaped:
    n_in, n_out, n_iout = (int(a) for a in sys.argv[3:6])
    in_vr = [in_vr[i % len(in_vr)] for i in range(n_in)]
    feedback = [feedback[i % len(feedback)] for i in range(n_in)]
    starts = [starts[i % len(starts)] for i in range(n_in)]
    out_vr = [out_vr[i % len(out_vr)] for i in range(n_out)]
    iout_vr = [iout_vr[i % len(iout_vr)] for i in range(n_iout)]

fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
fmu.instantiate()


def init():
    if mode:
        fmu.setInteger([mode[0].valueReference], [1])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    y = fmu.getReal(out_vr)
    return [y[f] if f >= 0 else s for f, s in zip(feedback, starts)]


u = init()
per_cycle = []
set_real, do_step, get_real, get_integer = fmu.setReal, fmu.doStep, fmu.getReal, fmu.getInteger
for r in range(runs + 1):  # run 0 warms up
    k = 0
    for _ in range(CYCLES_PER_RUN // BATCH):
        t0 = time.perf_counter_ns()
        for _ in range(BATCH):
            set_real(in_vr, u)
            do_step(k * H, H)
            y = get_real(out_vr)
            if iout_vr:
                get_integer(iout_vr)
            u = [y[f] if f >= 0 else s for f, s in zip(feedback, u)]
            k += 1
        t1 = time.perf_counter_ns()
        if r > 0:
            per_cycle.append((t1 - t0) / BATCH / 1000.0)
    fmu.reset()
    u = init()
fmu.freeInstance()
per_cycle.sort()
print(f"{md.coSimulation.modelIdentifier}{'(shaped)' if shaped else ''} fmpy median_us={statistics.median(per_cycle):.3f} "
      f"min_us={per_cycle[0]:.3f} p90_us={per_cycle[int(len(per_cycle) * 0.9)]:.3f} "
      f"batches={len(per_cycle)} cycles_per_batch={BATCH}")
