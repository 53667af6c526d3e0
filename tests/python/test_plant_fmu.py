"""The floater plant FMU (UvmsFloaterPlant.fmu) through fmpy:

- fmpy's validator finds no problem, and the interface has the variables and
  value references of its variable table (fmu/plant/src/variables.rs);
- a non-finite q_cmd is refused at fmi2SetReal with the variable's name;
- it starts at rest in its equilibrium for q_init;
- closed loop with the controller FMU at 1 ms for the paper's Section IV
  scenario (6 s, RR, the plant's Section IV trim: level at x_zmp = 0):
  q_cmd -> plant, q_i, pitch, pitch_rate -> the controller's q_meas_i,
  pitch_meas, pitch_rate_meas. The run completes, every value is finite and
  the EE tracking error (the controller's ee_error) stays below 5 mm.
"""
import math
from ctypes import c_double, c_uint

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

import importer_support as sup

REAL_INPUTS = {"q_cmd_1": 0, "q_cmd_2": 1, "q_cmd_3": 2}
REAL_OUTPUTS = {"q_1": 100, "q_2": 101, "q_3": 102, "qd_1": 103, "qd_2": 104, "qd_3": 105,
                "pitch": 106, "pitch_rate": 107, "surge_x": 108, "heave_z": 109,
                "ee_x_earth": 110, "ee_z_earth": 111, "manipulator_pitch_moment": 112,
                "thruster_pitch_moment": 113, "x_zmp": 114}
INTEGER_PARAMETERS = {"quantise": (0, 1), "ticks_per_turn": (1, 4096),
                      "thruster_enabled": (2, 0), "imu_seed": (3, 1)}  # vr, start
SECTION_IV_T_END = 6.0


def test_plant_fmu_validates(plant_fmu):
    problems = validate_fmu(plant_fmu)
    assert problems == [], "\n".join(problems)


def test_plant_interface(plant_fmu):
    md = read_model_description(plant_fmu)
    assert md.coSimulation.modelIdentifier == "UvmsFloaterPlant"
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    by_name = {v.name: v for v in md.modelVariables}
    for name, vr in REAL_INPUTS.items():
        v = by_name[name]
        assert (v.causality, v.type, v.valueReference, v.unit) == ("input", "Real", vr, "rad"), name
    for name, vr in REAL_OUTPUTS.items():
        v = by_name[name]
        assert (v.causality, v.type, v.valueReference) == ("output", "Real", vr), name
    for name, (vr, start) in INTEGER_PARAMETERS.items():
        v = by_name[name]
        assert (v.causality, v.type, v.valueReference, int(v.start)) == \
            ("parameter", "Integer", vr, start), name
    # the plant crate's defaults: the Section V.2 trim, Table 1
    expected = {"buoyancy_x": ("m", -0.077647), "floater_mass": ("kg", 5.0),
                "link_mass_2": ("kg", 2.0), "internal_step": ("s", 1e-3),
                "servo_natural_frequency_1": ("rad/s", 20.0)}
    for name, (unit, start) in expected.items():
        assert (by_name[name].unit, float(by_name[name].start)) == (unit, start), name
    for v in md.modelVariables:
        assert v.description, f"{v.name} has no description"


def test_a_non_finite_command_is_refused_with_its_name(plant_fmu):
    p = sup.LoggedSlave(plant_fmu, "plant_nan", logging_on=False)
    try:
        p.init()
        vr = p.vr["q_cmd_2"]
        before = p.fmu.getReal([vr])
        with pytest.raises(FMICallException) as refused:
            p.fmu.fmi2SetReal(p.fmu.component, (c_uint * 1)(vr), 1, (c_double * 1)(math.nan))
        assert refused.value.status == 3  # fmi2Error
        assert any("q_cmd_2" in m for _, _, m in p.log), p.log
        assert p.fmu.getReal([vr]) == before
    finally:
        p.free()


def test_the_plant_starts_at_rest_in_its_equilibrium(plant_fmu):
    p = sup.LoggedSlave(plant_fmu, "plant_rest", logging_on=False)
    try:
        p.init(reals={"q_init_1": 0.3, "q_init_2": 1.0, "q_init_3": -0.8, "buoyancy_x": 0.0})
        first = p.reals(list(REAL_OUTPUTS))
        for k in range(200):
            p.fmu.doStep(currentCommunicationPoint=k * sup.H, communicationStepSize=sup.H)
        last = p.reals(list(REAL_OUTPUTS))
        for name, a, b in zip(REAL_OUTPUTS, first, last):
            assert abs(a - b) < 1e-9, f"{name}: {a} -> {b}"
        assert abs(last[3]) < 1e-9 and abs(last[6]) > 1e-3  # qd_1 = 0; pitched for this pose
    finally:
        p.free()


def _slave(path, name):
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}, md


def test_closed_loop_with_the_controller_section_iv(controller_fmu, plant_fmu):
    ctl, cvr, _ = _slave(controller_fmu, "loop_controller")
    plant, pvr, pmd = _slave(plant_fmu, "loop_plant")
    try:
        # The controller's Section IV start configuration is its q_meas start and the
        # plant's q_init start: the loop starts at rest.
        cmd = read_model_description(controller_fmu)
        q0 = [float(next(v.start for v in cmd.modelVariables if v.name == f"q_meas_{i}"))
              for i in (1, 2, 3)]
        for f in (ctl, plant):
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
        ctl.setInteger([cvr["mode"]], [sup.MODES["RR"]])
        plant.setReal([pvr["buoyancy_x"]], [0.0])  # the Section IV trim, level at x_zmp = 0
        plant.setReal([pvr[f"q_init_{i}"] for i in (1, 2, 3)], q0)
        plant.setReal([pvr[f"q_cmd_{i}"] for i in (1, 2, 3)], q0)
        plant.exitInitializationMode()
        meas_from = [pvr[n] for n in ("q_1", "q_2", "q_3", "pitch", "pitch_rate")]
        meas_to = [cvr[n] for n in ("q_meas_1", "q_meas_2", "q_meas_3", "pitch_meas",
                                    "pitch_rate_meas")]
        ctl.setReal(meas_to, plant.getReal(meas_from))
        ctl.exitInitializationMode()
        cmd_from = [cvr[f"q_cmd_{i}"] for i in (1, 2, 3)]
        cmd_to = [pvr[f"q_cmd_{i}"] for i in (1, 2, 3)]
        plant_out = [v.valueReference for v in pmd.modelVariables if v.causality == "output"]
        n = round(SECTION_IV_T_END / sup.H)
        worst, pitches = 0.0, []
        for k in range(n):
            t = k * sup.H
            ctl.doStep(currentCommunicationPoint=t, communicationStepSize=sup.H)
            plant.setReal(cmd_to, ctl.getReal(cmd_from))
            plant.doStep(currentCommunicationPoint=t, communicationStepSize=sup.H)
            ctl.setReal(meas_to, plant.getReal(meas_from))
            err = ctl.getReal([cvr["ee_error"]])[0]
            assert math.isfinite(err), f"ee_error not finite at t = {t + sup.H}"
            worst = max(worst, err)
            pitches.append(plant.getReal([pvr["pitch"]])[0])
        outs = plant.getReal(plant_out) + ctl.getReal(
            [v.valueReference for v in cmd.modelVariables if v.causality == "output"
             and v.type == "Real"])
        assert all(math.isfinite(x) for x in outs), outs
        assert all(math.isfinite(x) for x in pitches)
        print(f"closed loop: EE error up to {worst * 1e3:.3f} mm, final pitch "
              f"{math.degrees(pitches[-1]):.4f} deg, largest |pitch| "
              f"{math.degrees(max(map(abs, pitches))):.3f} deg")
        assert worst < 5e-3, f"EE tracking error up to {worst * 1e3:.3f} mm"
        # RR drives x_zmp to 0, where the Section IV trim floats level
        assert abs(pitches[-1]) < math.radians(2.0), math.degrees(pitches[-1])
    finally:
        ctl.freeInstance()
        plant.freeInstance()
