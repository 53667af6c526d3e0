"""A fixed-step co-simulation master on fmpy for the controller and the floater plant FMUs.

The two FMUs are stepped as OSP libcosim's fixed-step algorithm steps them (Jacobi): at every
communication point both take the step from the same time, then every connection is
transferred at once (every output read, then every input set). So each FMU sees the other's
outputs of the communication point before, and this master's results equal libcosim's running
the SSP of the same system (`target/fmu/UvmsZmp.ssp`; a test compares them).

Initialization: both FMUs enter initialization mode, take their start values, and the
connections are transferred twice (plant -> controller, controller -> plant) before both exit
it, so the controller starts from the plant's initial measurement.

Only the FMI 2.0 API is used (through fmpy's ctypes wrapper), with arrays allocated once: the
per-step cost is a handful of ctypes calls per FMU.
"""
from __future__ import annotations

import csv
import itertools
import math
import shutil
import time as wallclock
from ctypes import byref, c_double, c_int, c_uint
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

FMI2_OK, FMI2_WARNING = 0, 1

CONTROLLER, PLANT = "controller", "plant"

# (source FMU, output, target FMU, input): the system's connections, shared with the SSP
# (xtask writes SystemStructure.ssd with the same list; a test compares them).
CONNECTIONS: Tuple[Tuple[str, str, str, str], ...] = (
    (CONTROLLER, "q_cmd_1", PLANT, "q_cmd_1"),
    (CONTROLLER, "q_cmd_2", PLANT, "q_cmd_2"),
    (CONTROLLER, "q_cmd_3", PLANT, "q_cmd_3"),
    (CONTROLLER, "qd_cmd_1", PLANT, "qd_cmd_1"),
    (CONTROLLER, "qd_cmd_2", PLANT, "qd_cmd_2"),
    (CONTROLLER, "qd_cmd_3", PLANT, "qd_cmd_3"),
    (PLANT, "q_1", CONTROLLER, "q_meas_1"),
    (PLANT, "q_2", CONTROLLER, "q_meas_2"),
    (PLANT, "q_3", CONTROLLER, "q_meas_3"),
    (PLANT, "pitch", CONTROLLER, "pitch_meas"),
    (PLANT, "pitch_rate", CONTROLLER, "pitch_rate_meas"),
)


class CosimError(RuntimeError):
    """An FMU refused a call; the message names the FMU, the call and the FMU's log."""


# fmpy's native logger proxy formats the variadic message and calls one Python logger, the
# last one registered in the process: so there is one set of callbacks for every FMU instance of
# the process, and `_record` dispatches each message by instance name to the sink registered for
# it (`register_log_sink`; tests/python/importer_support.py registers its own there too).
_SINKS: Dict[str, Callable[[int, str, str], None]] = {}
_CALLBACKS = None
_SERIAL = itertools.count()
_STATUS = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}


def _record(env, instance, status, category, message):
    # An FMU may pass NULL (None here) or bytes that are not UTF-8: "?" and replaced bytes.
    name, category, message = ("?" if s is None else s.decode(errors="replace")
                               for s in (instance, category, message))
    sink = _SINKS.get(name)
    if sink is None:  # an instance without a sink: print, as fmpy would
        print(f"[{_STATUS.get(status, status)}] {name}: {message}")
    else:
        sink(status, category, message)


def register_log_sink(instance: str, sink: Optional[Callable[[int, str, str], None]]) -> None:
    """Sends the log messages of the FMU instance named `instance` to `sink(status, category,
    message)`, or stops (None)."""
    if sink is None:
        _SINKS.pop(instance, None)
    else:
        _SINKS[instance] = sink


def callbacks():
    """The process's one fmi2CallbackFunctions (fmpy's logger proxy in front of `_record`)."""
    global _CALLBACKS
    if _CALLBACKS is None:
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(_record)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))  # formats the variadic message in C, then calls _record
        _CALLBACKS = cb
    return _CALLBACKS


class Slave:
    """One FMU instance driven through raw fmi2 calls, its log recorded in `log`."""

    def __init__(self, fmu_path: str, key: str):
        self.path = fmu_path
        self.md = read_model_description(fmu_path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.instance = key
        self.name = f"{key}#{next(_SERIAL)}"  # the FMU's instance name, unique in the process
        self.log: List[str] = []
        register_log_sink(self.name, lambda st, cat, msg: self.log.append(
            f"[{_STATUS.get(st, st)}] {cat}: {msg}"))
        self.unzipdir = extract(fmu_path)  # a fresh temporary folder, removed by free()
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=self.name)
        self.fmu.instantiate(callbacks=callbacks(), loggingOn=False)
        self._freed = False

    def vr(self, name: str) -> int:
        try:
            return self.vars[name].valueReference
        except KeyError:
            raise CosimError(f"{self.instance}: {self.path} has no variable '{name}'") from None

    def real_names(self, causality: str) -> List[str]:
        return [v.name for v in self.md.modelVariables
                if v.causality == causality and v.type == "Real"]

    def integer_names(self, causality: str) -> List[str]:
        return [v.name for v in self.md.modelVariables
                if v.causality == causality and v.type in ("Integer", "Enumeration", "Boolean")]

    def set(self, values: Dict[str, float]) -> None:
        """Sets start values, parameters or inputs by name, Real or Integer by the model's type."""
        for name, value in values.items():
            v = self.vars.get(name)
            if v is None:
                raise CosimError(f"{self.instance}: {self.path} has no variable '{name}'")
            try:
                if v.type == "Real":
                    self.fmu.setReal([v.valueReference], [float(value)])
                else:
                    self.fmu.setInteger([v.valueReference], [int(value)])
            except FMICallException as e:  # fmpy raises on a status above warning
                said = "; ".join(self.log[-3:])
                raise CosimError(f"{self.instance}: setting {name} = {value} refused"
                                 + (f": {said}" if said else "")) from e

    def get(self, name: str) -> float:
        v = self.vars[name]
        if v.type == "Real":
            return self.fmu.getReal([v.valueReference])[0]
        return self.fmu.getInteger([v.valueReference])[0]

    def free(self) -> None:
        if not self._freed:
            self._freed = True
            self.fmu.freeInstance()
            register_log_sink(self.name, None)
            # fmpy keeps the shared library loaded; on Linux its file can go with the folder
            shutil.rmtree(self.unzipdir, ignore_errors=True)


@dataclass
class System:
    """What to run: parameters (and start values) of each FMU by name, external inputs as
    functions of time, the end time and the communication step."""
    controller: Dict[str, float] = field(default_factory=dict)
    plant: Dict[str, float] = field(default_factory=dict)
    inputs: Dict[str, Callable[[float], float]] = field(default_factory=dict)  # controller inputs
    t_end: float = 6.0
    h: float = 1e-3
    connections: Sequence[Tuple[str, str, str, str]] = CONNECTIONS


@dataclass
class Result:
    """Every output of both FMUs (and the controller's external inputs) at t = 0 and after
    every step, as columns named `controller.<name>` and `plant.<name>`, plus `t`."""
    columns: Dict[str, List[float]]
    wall_time: float       # [s] spent in the stepping loop
    steps: int

    def __getitem__(self, name: str) -> List[float]:
        return self.columns[name]

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.wall_time if self.wall_time > 0 else math.inf

    @property
    def real_time_factor(self) -> float:
        """Simulated time over wall-clock time: above 1 is faster than real time."""
        t = self.columns["t"]
        return (t[-1] - t[0]) / self.wall_time if self.wall_time > 0 else math.inf

    def write_csv(self, path, every: int = 1) -> None:
        """Every column, every `every`-th sample (the first and the last always), units as in
        the FMUs' modelDescription.xml (SI: m, rad, s, N m)."""
        names = list(self.columns)
        n = len(self.columns["t"])
        rows = sorted(set(range(0, n, every)) | {n - 1})
        cols = [self.columns[c] for c in names]
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(names)
            for i in rows:
                w.writerow([repr(c[i]) for c in cols])


def read_csv(path) -> Dict[str, List[float]]:
    """A Result's CSV back as columns."""
    with open(path, newline="") as f:
        r = csv.reader(f)
        names = next(r)
        cols: Dict[str, List[float]] = {n: [] for n in names}
        for row in r:
            for n, x in zip(names, row):
                cols[n].append(float(x))
    return cols


class _Transfer:
    """The connections of one direction as preallocated ctypes arrays."""

    def __init__(self, src: Slave, dst: Slave, pairs: List[Tuple[str, str]]):
        self.src, self.dst, self.n = src, dst, len(pairs)
        self.src_vr = (c_uint * self.n)(*[src.vr(a) for a, _ in pairs])
        self.dst_vr = (c_uint * self.n)(*[dst.vr(b) for _, b in pairs])
        self.buf = (c_double * self.n)()

    def read(self) -> None:
        s = self.src.fmu
        _check(self.src, "fmi2GetReal", s.fmi2GetReal(s.component, self.src_vr, self.n, self.buf))

    def write(self) -> None:
        d = self.dst.fmu
        _check(self.dst, "fmi2SetReal", d.fmi2SetReal(d.component, self.dst_vr, self.n, self.buf))


def _check(slave: Slave, call: str, status: int) -> None:
    if status > FMI2_WARNING:
        raise CosimError(f"{slave.instance}: {call} returned status {status}")


class _Recorder:
    def __init__(self, slaves: Dict[str, Slave], input_names: Sequence[str]):
        self.groups = []
        self.columns: Dict[str, List[float]] = {"t": []}
        for key, s in slaves.items():
            reals = s.real_names("output")
            ints = s.integer_names("output")
            rv = (c_uint * len(reals))(*[s.vr(n) for n in reals])
            iv = (c_uint * len(ints))(*[s.vr(n) for n in ints])
            self.groups.append((s, reals, rv, (c_double * len(reals))(),
                                ints, iv, (c_int * len(ints))()))
            for n in reals + ints:
                self.columns[f"{key}.{n}"] = []
        self.input_cols = [self.columns.setdefault(f"{CONTROLLER}.{n}", []) for n in input_names]

    def sample(self, t: float, inputs: Sequence[float]) -> None:
        cols = self.columns
        cols["t"].append(t)
        for s, reals, rv, rbuf, ints, iv, ibuf in self.groups:
            f = s.fmu
            if reals:
                _check(s, "fmi2GetReal", f.fmi2GetReal(f.component, rv, len(reals), rbuf))
            if ints:
                _check(s, "fmi2GetInteger", f.fmi2GetInteger(f.component, iv, len(ints), ibuf))
            key = s.instance
            for n, x in zip(reals, rbuf):
                cols[f"{key}.{n}"].append(x)
            for n, x in zip(ints, ibuf):
                cols[f"{key}.{n}"].append(float(x))
        for col, x in zip(self.input_cols, inputs):
            col.append(x)


def step_count(t_end: float, h: float) -> int:
    """The number of steps h from 0 to t_end; CosimError unless t_end is a whole number of
    steps and h a whole number of nanoseconds."""
    n_steps = round(t_end / h) if h > 0 else 0
    if (n_steps < 1 or abs(n_steps * h - t_end) > 1e-9 * t_end
            or abs(round(h * 1e9) - h * 1e9) > 1e-6):
        raise CosimError(f"t_end = {t_end} s must be a whole number of steps h = "
                         f"{h} s, and h a whole number of nanoseconds")
    return n_steps


def run(controller_fmu: str, plant_fmu: str, system: System,
        record: bool = True) -> Result:
    """Runs the closed loop from 0 to `system.t_end` at the step `system.h`.

    Raises CosimError naming the FMU and the call when an FMU refuses one.
    """
    n_steps = step_count(system.t_end, system.h)
    slaves = {CONTROLLER: Slave(controller_fmu, CONTROLLER), PLANT: Slave(plant_fmu, PLANT)}
    try:
        return _run(slaves, system, n_steps, record)
    except FMICallException as e:
        # fmpy raises on a status above fmi2Warning; name the call and give the FMUs' logs
        logs = [f"  {s.instance}: {line}" for s in slaves.values() for line in s.log[-5:]]
        raise CosimError(f"{e.function} returned status {e.status}"
                         + ("; the FMUs logged:\n" + "\n".join(logs) if logs else "")) from e
    finally:
        for s in slaves.values():
            s.free()


def _run(slaves: Dict[str, Slave], system: System, n_steps: int, record: bool) -> Result:
    ctl, plant = slaves[CONTROLLER], slaves[PLANT]
    for s in slaves.values():
        _check(s, "fmi2SetupExperiment",
               s.fmu.fmi2SetupExperiment(s.fmu.component, 0, 0.0, 0.0, 1, system.t_end))
        _check(s, "fmi2EnterInitializationMode",
               s.fmu.fmi2EnterInitializationMode(s.fmu.component))
    ctl.set(system.controller)
    plant.set(system.plant)
    input_names = list(system.inputs)
    input_fns = [system.inputs[n] for n in input_names]
    in_vr = (c_uint * len(input_names))(*[ctl.vr(n) for n in input_names])
    in_buf = (c_double * len(input_names))()

    def set_inputs(t: float) -> None:
        if input_names:
            for i, fn in enumerate(input_fns):
                in_buf[i] = fn(t)
            _check(ctl, "fmi2SetReal",
                   ctl.fmu.fmi2SetReal(ctl.fmu.component, in_vr, len(input_names), in_buf))

    to_ctl = [(a, b) for s, a, d, b in system.connections if (s, d) == (PLANT, CONTROLLER)]
    to_plant = [(a, b) for s, a, d, b in system.connections if (s, d) == (CONTROLLER, PLANT)]
    transfers = [_Transfer(plant, ctl, to_ctl), _Transfer(ctl, plant, to_plant)]
    set_inputs(0.0)
    for _ in range(2):
        for tr in transfers:
            tr.read()
            tr.write()
    for s in slaves.values():
        _check(s, "fmi2ExitInitializationMode",
               s.fmu.fmi2ExitInitializationMode(s.fmu.component))
    for tr in transfers:  # the outputs after initialization, as libcosim transfers them
        tr.read()
    for tr in transfers:
        tr.write()
    rec = _Recorder(slaves, input_names)
    if record:
        rec.sample(0.0, list(in_buf))
    c_do, c_comp = ctl.fmu.fmi2DoStep, ctl.fmu.component
    p_do, p_comp = plant.fmu.fmi2DoStep, plant.fmu.component
    # The time grid in integer nanoseconds, as libcosim counts time: the communication points
    # are k h_ns / 1e9 s and each step is the difference of two of them (it can differ from h
    # in the last bit), so that this master's steps are libcosim's to the bit.
    h_ns = round(system.h * 1e9)
    start = wallclock.perf_counter()
    for k in range(n_steps):
        t = (k * h_ns) / 1e9
        dt = ((k + 1) * h_ns) / 1e9 - t
        set_inputs(t)
        _check(ctl, f"fmi2DoStep at t = {t:.6g} s", c_do(c_comp, t, dt, 1))
        _check(plant, f"fmi2DoStep at t = {t:.6g} s", p_do(p_comp, t, dt, 1))
        for tr in transfers:
            tr.read()
        for tr in transfers:
            tr.write()
        if record:
            rec.sample(((k + 1) * h_ns) / 1e9, list(in_buf))
    wall = wallclock.perf_counter() - start
    if not record:
        rec.sample((n_steps * h_ns) / 1e9, list(in_buf))
    return Result(rec.columns, wall, n_steps)
