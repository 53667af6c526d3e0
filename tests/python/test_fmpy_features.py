"""The FMU's behaviour beyond the Section IV run, through fmpy:

- a communication step the controller cannot take (h = 1e4 s: more internal
  steps than one call may take) is refused at once with fmi2Error and a log
  line naming h, and leaves the instance as it was;
- an EE reference out of the arm's reach sets controller_status value 32
  (bit 5) exactly while it lasts, with one warning naming the reference and
  the reach, and one event line when it is back in reach;
- the paper's Section V.2 experiment (mode 1, earth frame, a return and a ZMP
  target schedule) closed by a hydrostatic pitch model in Python holds the EE
  depth, keeps x_zmp on its target and pitches the floater to -20 deg, as the
  core's own simulation of config/pitch_experiment.toml does;
- the examples of the FMU's documentation page run as printed.
"""
import contextlib
import html
import io
import math
import re
import time
import tomllib
import zipfile
from ctypes import c_double, c_uint
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime

import importer_support as sup

ROOT = Path(__file__).resolve().parents[2]
FMI2_OK, FMI2_WARNING, FMI2_ERROR = 0, 1, 3


def test_a_step_too_long_is_refused_at_once_and_changes_nothing(controller_fmu):
    a = sup.LoggedSlave(controller_fmu, "refused", logging_on=False)  # errors are still logged
    b = sup.LoggedSlave(controller_fmu, "fresh", logging_on=False)
    try:
        a.init()
        b.init()
        for _ in range(10):
            assert a.step() == FMI2_OK and b.step() == FMI2_OK
        before = a.outputs()
        f = a.fmu
        start = time.perf_counter()
        with pytest.raises(FMICallException) as refused:
            f.fmi2DoStep(f.component, a.t, 1e4, 1)
        elapsed = time.perf_counter() - start
        assert refused.value.status == FMI2_ERROR
        assert elapsed < 0.5, f"the refusal took {elapsed:.3f} s"
        errors = [m for s, _, m in a.log if s == FMI2_ERROR]
        assert len(errors) == 1, a.log
        assert errors[0].startswith("fmi2DoStep: step from t = 0.01"), errors[0]
        assert ("with h = 10000 failed: step size `h` = 10000 s needs 10000000 internal steps "
                "of 0.001 s, more than the 100000 one call may take: use shorter communication "
                "steps") in errors[0], errors[0]
        # unchanged: outputs, status bits, the FMU's time
        assert a.outputs() == before
        assert f.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(a.t, abs=1e-12)
        # a following normal step works, and equals a fresh instance's that never saw the refusal
        for _ in range(10):
            assert a.step() == FMI2_OK and b.step() == FMI2_OK
        assert a.outputs() == b.outputs()
    finally:
        a.free()
        b.free()


def test_out_of_reach_is_one_warning_and_one_event_and_bit_32_while_it_lasts(controller_fmu):
    s = sup.LoggedSlave(controller_fmu, "reach", logging_on=True)
    try:
        s.init(integers={"trajectory_source": 1})
        assert s.reals(["ee_x_ref", "ee_z_ref"]) == [0.0, 0.55]
        far = range(100, 150)
        statuses, bits = [], []
        for k in range(300):
            s.fmu.setReal([s.vr["ee_x_ref"]], [1.0 if k in far else 0.0])
            statuses.append(s.step())
            bits.append(bool(s.status_bits() & 32))
        assert [k for k, b in enumerate(bits) if b] == list(far)
        assert [k for k, st in enumerate(statuses) if st != FMI2_OK] == [far[0]]
        assert statuses[far[0]] == FMI2_WARNING, "the step that went out of reach"
        warnings = [(c, m) for st, c, m in s.log if st == FMI2_WARNING]
        assert len(warnings) == 1, s.log
        category, message = warnings[0]
        assert category == "logStatusWarning"
        assert message.startswith("t = 0.101"), message
        assert "ee_x_ref = 1, ee_z_ref = 0.55 (body frame)" in message, message
        assert "it is 1.0966 m from joint 1, and the arm reaches 0.68 m from joint 1" in message
        assert "controller_status value 32, bit 5" in message
        back = [(st, c, m) for st, c, m in s.log if "within the arm's reach again" in m]
        assert len(back) == 1, s.log
        assert back[0][:2] == (FMI2_OK, "logEvents")
        assert back[0][2].startswith("t = 0.151"), back[0][2]
        assert not [m for st, _, m in s.log if st >= FMI2_ERROR]
    finally:
        s.free()


# ---- the paper's Section V.2 experiment ------------------------------------------------------

# The paper's values (Kang et al. 2017, Section V.2, Fig. 13); the timing comes from the core's
# scenario file, which must agree with these.
DELTA_X, DELTA_X_END = -0.110, -0.010
EE_START, EE_END = (-0.21, 0.65), (-0.06, 0.65)
# The hydrostatic pitch model: I theta'' = -k_r theta - c theta' - g M (x_zmp - x_b).
G, M, INERTIA, DAMPING, X_B = 9.81, 12.0, 1.5, 25.0, -0.110
K_R = G * M * 0.29
T_END = 70.0


def v2_settings(q0):
    scenario = tomllib.loads((ROOT / "config" / "pitch_experiment.toml").read_text())
    t = scenario["trajectory"]
    assert (scenario["controller"]["delta_x"], t["delta_x_end"]) == (DELTA_X, DELTA_X_END)
    assert (tuple(t["start"]), tuple(t["end"]), t["frame"]) == (EE_START, EE_END, "earth")
    integers = {"mode": 1, "trajectory_frame": 1, "traj_return": 1, "zmp_schedule": 1}
    reals = {"traj_start_x": EE_START[0], "traj_start_z": EE_START[1],
             "traj_end_x": EE_END[0], "traj_end_z": EE_END[1],
             "traj_start_time": t["start_time"], "traj_duration": t["duration"],
             "traj_return_time": t["return_time"],
             "delta_x": DELTA_X, "delta_x_end": DELTA_X_END,
             **{f"q_meas_{i + 1}": q for i, q in enumerate(q0)}}
    return integers, reals


def run_v2(fmu_path, q0, h=sup.H):
    """The experiment closed loop: ideal servos and the pitch model in Python (semi-implicit
    Euler at h), through fmpy's raw fmi2 calls on preallocated arrays (70000 steps)."""
    s = sup.LoggedSlave(fmu_path, "v2", logging_on=False)
    integers, reals = v2_settings(q0)
    try:
        s.init(integers=integers, reals=reals)
        f, c = s.fmu, s.fmu.component
        inputs = ["q_meas_1", "q_meas_2", "q_meas_3", "pitch_meas", "pitch_rate_meas"]
        outputs = ["q_cmd_1", "q_cmd_2", "q_cmd_3", "x_zmp", "zmp_target", "ee_z", "ee_x",
                   "ee_x_des"]
        in_vr = (c_uint * len(inputs))(*[s.vr[n] for n in inputs])
        out_vr = (c_uint * len(outputs))(*[s.vr[n] for n in outputs])
        u = (c_double * len(inputs))()
        y = (c_double * len(outputs))()
        f.fmi2GetReal(c, out_vr, len(outputs), y)
        trace = {n: [] for n in ("x_zmp", "zmp_target", "ee_z", "ee_x", "ee_x_des", "pitch",
                                 "q_cmd_1", "q_cmd_2", "q_cmd_3")}
        theta = omega = 0.0
        for k in range(round(T_END / h)):
            u[0], u[1], u[2], u[3], u[4] = y[0], y[1], y[2], theta, omega
            f.fmi2SetReal(c, in_vr, len(inputs), u)
            assert f.fmi2DoStep(c, k * h, h, 1) == FMI2_OK, s.log
            f.fmi2GetReal(c, out_vr, len(outputs), y)
            x_zmp = y[3]
            omega += (-K_R * theta - DAMPING * omega - G * M * (x_zmp - X_B)) / INERTIA * h
            theta += omega * h
            for i, n in enumerate(("q_cmd_1", "q_cmd_2", "q_cmd_3", "x_zmp", "zmp_target",
                                   "ee_z", "ee_x", "ee_x_des")):
                trace[n].append(y[i])
            trace["pitch"].append(theta)
    finally:
        s.free()
    return trace


@pytest.fixture(scope="module")
def v2(controller_fmu, core_pitch_run):
    """The FMU's run from the core's start configuration (the first row of the core's run:
    `start_configuration(&Config::pitch_experiment())`)."""
    q0 = [core_pitch_run[f"q_cmd_{i}"][0] for i in (1, 2, 3)]
    return run_v2(controller_fmu, q0)


def test_the_papers_pitch_experiment_holds_the_depth_and_the_zmp_and_pitches_to_minus_20(v2):
    worst_depth = max(abs(z - 0.65) for z in v2["ee_z"])
    assert worst_depth <= 5e-3, f"EE depth off 0.65 m by up to {worst_depth * 1e3:.3f} mm"
    worst_x = max(abs(a - b) for a, b in zip(v2["ee_x"], v2["ee_x_des"]))
    assert worst_x <= 1e-3, f"EE x off its line by up to {worst_x * 1e3:.3f} mm"
    worst_zmp = max(abs(a - b) for a, b in zip(v2["x_zmp"], v2["zmp_target"]))
    assert worst_zmp <= 2e-3, f"x_zmp off zmp_target by up to {worst_zmp * 1e3:.3f} mm"
    # the commands are the paper's
    k = lambda t: round(t / sup.H) - 1  # noqa: E731 -- the sample at the end of the step to t
    assert v2["zmp_target"][k(1.0)] == pytest.approx(DELTA_X, abs=1e-12)
    assert v2["zmp_target"][k(30.0)] == pytest.approx(DELTA_X_END, abs=1e-12)
    assert v2["ee_x_des"][k(30.0)] == pytest.approx(EE_END[0], abs=1e-12)
    assert v2["zmp_target"][k(T_END)] == pytest.approx(DELTA_X, abs=1e-12)
    pitch_40 = math.degrees(v2["pitch"][k(40.0)])
    assert abs(pitch_40 + 20.0) < 0.5, f"pitch at 40 s: {pitch_40:.3f} deg"
    assert abs(math.degrees(v2["pitch"][-1])) < 0.5, "level again after the return"


def test_the_papers_pitch_experiment_through_the_fmu_is_the_cores(v2, core_pitch_run):
    core = core_pitch_run
    assert len(core["t"]) == len(v2["pitch"]) + 1  # the core's first row is t = 0
    for name, tol in {"pitch": 1e-9, "x_zmp": 1e-9, "zmp_target": 1e-9, "q_cmd_1": 1e-9,
                      "q_cmd_2": 1e-9, "q_cmd_3": 1e-9}.items():
        worst = max(abs(a - b) for a, b in zip(v2[name], core[name][1:]))
        assert worst <= tol, f"{name} differs from the core's by up to {worst:.3g}"


# ---- the documentation page's examples -------------------------------------------------------

def page_examples(fmu_path):
    with zipfile.ZipFile(fmu_path) as z:
        page = z.read("documentation/index.html").decode()
    return [html.unescape(b) for b in re.findall(r"<pre><code>(.*?)</code></pre>", page, re.S)]


def run_example(code, fmu_path):
    code = code.replace('path = "UvmsZmpController.fmu"', f"path = {str(fmu_path)!r}")
    out = io.StringIO()
    namespace = {}
    with contextlib.redirect_stdout(out):
        exec(compile(code, "documentation/index.html", "exec"), namespace)
    return out.getvalue(), namespace


def test_the_pages_closed_loop_example_runs_as_printed(controller_fmu, core_run):
    [example] = [e for e in page_examples(controller_fmu) if 'instanceName="rr"' in e]
    printed, _ = run_example(example, controller_fmu)
    m = re.fullmatch(r"x_zmp = (\S+) mm, ee_error = (\S+) um\n", printed)
    assert m, printed
    x_zmp, ee_error = float(m[1]) * 1e-3, float(m[2]) * 1e-6
    assert x_zmp == pytest.approx(core_run["RR"]["x_zmp"][-1], abs=1e-6)
    assert abs(x_zmp) < 1e-3 and ee_error < 1e-5, printed


def test_the_pages_section_v2_example_runs_as_printed(controller_fmu, core_pitch_run):
    [example] = [e for e in page_examples(controller_fmu) if 'instanceName="v2"' in e]
    printed, ns = run_example(example, controller_fmu)
    # its settings are the test's above, its start the core's
    q0 = [core_pitch_run[f"q_cmd_{i}"][0] for i in (1, 2, 3)]
    integers, reals = v2_settings(q0)
    assert ns["integers"] == integers
    assert ns["reals"] == pytest.approx(reals, abs=1e-12)
    assert (ns["I"], ns["c"], ns["g"], ns["M"], ns["x_b"], ns["k_r"]) == (
        INERTIA, DAMPING, G, M, X_B, K_R)
    m = re.fullmatch(r"pitch at 40 s: (\S+) deg\npitch at the end: (\S+) deg, "
                     r"max \|ee_z - 0.65\| = (\S+) mm, max \|x_zmp - zmp_target\| = (\S+) mm\n",
                     printed)
    assert m, printed
    assert abs(float(m[1]) + 20) < 0.5 and abs(float(m[2])) < 0.5, printed
    assert float(m[3]) <= 5 and float(m[4]) <= 2, printed
