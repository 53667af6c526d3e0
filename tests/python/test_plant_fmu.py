"""The floater plant FMU (UvmsFloaterPlant.fmu) through fmpy:

- fmpy's validator finds no problem, and the interface has the variables and
  value references of its variable table (fmu/plant/src/variables.rs);
- a non-finite q_cmd is refused at fmi2SetReal with the variable's name;
- it starts at rest in its equilibrium for q_init.

The closed loop with the controller FMU is tested in test_paper.py (through the
fmpy master cosim/uvms_cosim) and test_ssp.py (libcosim from the SSP).
"""
import math
from ctypes import c_double, c_uint

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

import importer_support as sup

REAL_INPUTS = {"q_cmd_1": (0, "rad"), "q_cmd_2": (1, "rad"), "q_cmd_3": (2, "rad"),
               "qd_cmd_1": (3, "rad/s"), "qd_cmd_2": (4, "rad/s"), "qd_cmd_3": (5, "rad/s")}
REAL_OUTPUTS = {"q_1": 100, "q_2": 101, "q_3": 102, "qd_1": 103, "qd_2": 104, "qd_3": 105,
                "pitch": 106, "pitch_rate": 107, "surge_x": 108, "heave_z": 109,
                "ee_x_earth": 110, "ee_z_earth": 111, "manipulator_pitch_moment": 112,
                "thruster_pitch_moment": 113, "x_zmp": 114, "pitch_true": 115,
                "x_zmp_true": 116, "tau_1": 117, "tau_2": 118, "tau_3": 119}
INTEGER_PARAMETERS = {"quantise": (0, 1), "ticks_per_turn": (1, 4096),
                      "thruster_enabled": (2, 0), "imu_seed": (3, 1)}  # vr, start


def test_plant_fmu_validates(plant_fmu):
    problems = validate_fmu(plant_fmu)
    assert problems == [], "\n".join(problems)


def test_plant_interface(plant_fmu):
    md = read_model_description(plant_fmu)
    assert md.coSimulation.modelIdentifier == "UvmsFloaterPlant"
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    by_name = {v.name: v for v in md.modelVariables}
    for name, (vr, unit) in REAL_INPUTS.items():
        v = by_name[name]
        assert (v.causality, v.type, v.valueReference, v.unit) == ("input", "Real", vr, unit), name
    causal = {v.name for v in md.modelVariables if v.causality in ("input", "output")}
    assert causal == set(REAL_INPUTS) | set(REAL_OUTPUTS)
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
