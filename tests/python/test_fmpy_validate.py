"""fmpy's validator (schema, names, ModelStructure, start values, units) finds
no problem, and the FMU's interface has the names fixed by issue 3, section 2."""
from fmpy import read_model_description
from fmpy.validation import validate_fmu

INPUTS = ["q_meas_1", "q_meas_2", "q_meas_3", "pitch_meas", "pitch_rate_meas",
          "ee_x_ref", "ee_z_ref", "pitch_ref"]
REAL_OUTPUTS = ["q_cmd_1", "q_cmd_2", "q_cmd_3", "qd_cmd_1", "qd_cmd_2", "qd_cmd_3", "x_zmp", "xi",
                "ee_x", "ee_z", "ee_x_des", "ee_z_des", "ee_error", "sigma_min"]


def test_reference_fmu_validates(reference_fmu):
    assert validate_fmu(reference_fmu) == []


def test_controller_fmu_validates(controller_fmu):
    problems = validate_fmu(controller_fmu)
    assert problems == [], "\n".join(problems)


def test_controller_interface_names(controller_fmu):
    md = read_model_description(controller_fmu)
    assert md.fmiVersion == "2.0"
    assert md.coSimulation is not None and md.coSimulation.modelIdentifier == "UvmsZmpController"
    cs = md.coSimulation
    assert cs.canHandleVariableCommunicationStepSize
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert not cs.canBeInstantiatedOnlyOncePerProcess
    by_name = {v.name: v for v in md.modelVariables}
    for name in INPUTS:
        assert name in by_name, f"input {name} missing"
        assert (by_name[name].causality, by_name[name].type) == ("input", "Real"), name
    for name in REAL_OUTPUTS:
        assert name in by_name, f"output {name} missing"
        assert (by_name[name].causality, by_name[name].type) == ("output", "Real"), name
    status = by_name.get("controller_status")
    assert status is not None and (status.causality, status.type) == ("output", "Integer")
    mode = by_name.get("mode")
    assert mode is not None and (mode.causality, mode.type) == ("parameter", "Integer")
    assert "delta_x" in by_name and by_name["delta_x"].causality == "parameter"
    for v in md.modelVariables:
        assert v.description, f"{v.name} has no description"
