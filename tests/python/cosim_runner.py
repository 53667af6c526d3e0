"""cosim_runner.py FMU [MODE]: loads FMU into OSP libcosim (libcosimpy, FMI
Library inside) at TRACE log level, initializes it and steps it 1 s at 1 ms
with ideal servos (q_meas <- q_cmd, through an override manipulator) when the
FMU has q_meas/q_cmd. Prints one line "RESULT {json}" on stdout; libcosim's log
goes to this process's stdout/stderr, which test_libcosimpy.py captures."""
import json
import math
import sys

from fmpy import read_model_description
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

fmu_path = sys.argv[1]
mode = int(sys.argv[2]) if len(sys.argv) > 2 else 1
md = read_model_description(fmu_path)
vr = {v.name: v.valueReference for v in md.modelVariables}
real_out = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
int_out = [v for v in md.modelVariables if v.causality == "output" and v.type == "Integer"]

log_output_level(CosimLogLevel.TRACE)
execution = CosimExecution.from_step_size(step_size=1_000_000)  # 1 ms in ns
slave = CosimLocalSlave(fmu_path=fmu_path, instance_name="under_test")
index = execution.add_local_slave(local_slave=slave)
result = {"index": index, "steps_ok": 0}
assert index >= 0, "add_local_slave failed"
observer = CosimObserver.create_last_value()
execution.add_observer(observer=observer)
manipulator = CosimManipulator.create_override()
execution.add_manipulator(manipulator=manipulator)
if "mode" in vr:
    assert execution.integer_initial_value(index, vr["mode"], mode), "initial value of mode"

feedback = all(f"q_meas_{i}" in vr and f"q_cmd_{i}" in vr for i in (1, 2, 3))
q_meas = [vr[f"q_meas_{i}"] for i in (1, 2, 3)] if feedback else []
q_cmd = [vr[f"q_cmd_{i}"] for i in (1, 2, 3)] if feedback else []
for k in range(1000):
    if not execution.step():
        break
    result["steps_ok"] += 1
    if feedback:
        q = observer.last_real_values(index, q_cmd)
        manipulator.slave_real_values(index, q_meas, q)

status = execution.status()
result["time_ns"] = status.current_time
result["error_code"] = str(status.error_code)
values = observer.last_real_values(index, [v.valueReference for v in real_out])
result["outputs"] = {v.name: x for v, x in zip(real_out, values)}
if int_out:
    ivals = observer.last_integer_values(index, [v.valueReference for v in int_out])
    result["int_outputs"] = {v.name: x for v, x in zip(int_out, ivals)}
result["all_finite"] = all(math.isfinite(x) for x in values)
print("RESULT " + json.dumps(result), flush=True)
