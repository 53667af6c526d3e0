"""fmpy's validator (schema, names, ModelStructure, start values, units) finds
no problem, and the FMU's interface has the variables other tools and the HIL
configuration refer to, with value references that never change."""
from fmpy import read_model_description
from fmpy.validation import validate_fmu

INPUTS = ["q_meas_1", "q_meas_2", "q_meas_3", "pitch_meas", "pitch_rate_meas",
          "ee_x_ref", "ee_z_ref", "pitch_ref", "delta_x_ref"]
REAL_OUTPUTS = ["q_cmd_1", "q_cmd_2", "q_cmd_3", "qd_cmd_1", "qd_cmd_2", "qd_cmd_3", "x_zmp", "xi",
                "ee_x", "ee_z", "ee_x_des", "ee_z_des", "ee_error", "sigma_min", "zmp_target",
                "x_zmp_meas"]
INTEGER_PARAMETERS = {"mode": (1, 0, 2), "trajectory_source": (0, 0, 1),
                      "trajectory_frame": (0, 0, 1), "traj_return": (0, 0, 1),
                      "pitch_delta_x0_source": (0, 0, 1),
                      "zmp_schedule": (0, 0, 1)}  # start, min, max

# The value references of the first release (name -> value reference; Real and Integer are
# separate spaces): they must never change. New variables are appended.
FIRST_RELEASE = {
    "q_meas_1": 0, "q_meas_2": 1, "q_meas_3": 2, "pitch_meas": 3, "pitch_rate_meas": 4,
    "ee_x_ref": 5, "ee_z_ref": 6, "pitch_ref": 7, "q_cmd_1": 100, "q_cmd_2": 101, "q_cmd_3": 102,
    "qd_cmd_1": 103, "qd_cmd_2": 104, "qd_cmd_3": 105, "x_zmp": 106, "xi": 107, "ee_x": 108,
    "ee_z": 109, "ee_x_des": 110, "ee_z_des": 111, "ee_error": 112, "sigma_min": 113,
    "zmp_target": 114, "controller_status": 100, "mode": 0, "trajectory_source": 1, "kappa": 200,
    "w_zmp": 201, "w_limit_1": 202, "w_limit_2": 203, "w_limit_3": 204, "delta_x": 205,
    "k_task": 206, "sigma_threshold": 207, "lambda_max": 208, "internal_step": 209,
    "traj_start_x": 210, "traj_start_z": 211, "traj_end_x": 212, "traj_end_z": 213,
    "traj_duration": 214, "traj_start_time": 215, "pitch_delta_x0": 216, "pitch_k_ff": 217,
    "pitch_k_p": 218, "pitch_k_i": 219, "pitch_k_d": 220, "pitch_delta_min": 221,
    "pitch_delta_max": 222, "gravity": 223, "floater_length": 224, "floater_height": 225,
    "floater_width": 226, "floater_mass": 227, "mount_x": 228, "mount_z": 229,
    "link_length_1": 230, "link_length_2": 231, "link_length_3": 232, "link_mass_1": 233,
    "link_mass_2": 234, "link_mass_3": 235, "q_min_1": 236, "q_min_2": 237, "q_min_3": 238,
    "q_max_1": 239, "q_max_2": 240, "q_max_3": 241, "qd_max_1": 242, "qd_max_2": 243,
    "qd_max_3": 244, "payload_mass": 245, "payload_inertia": 246, "qdd_max_1": 247,
    "qdd_max_2": 248, "qdd_max_3": 249, "task_accel": 250,
}
# Added for the Section V.2 experiment and the external ZMP target.
ADDED = {"delta_x_ref": 8, "x_zmp_meas": 115, "trajectory_frame": 2, "traj_return": 3,
         "pitch_delta_x0_source": 4, "braking_share": 251, "traj_return_time": 252,
         "delta_x_end": 253, "zmp_schedule": 5, "pitch_estimator": 6, "servo_lead_1": 254,
         "servo_lead_2": 255, "servo_lead_3": 256, "pitch_est_crossover": 257,
         "pitch_est_bias_gain": 258, "pitch_est_rate_cutoff": 259, "pitch_est": 116,
         "pitch_rate_est": 117, "pitch_limit_weight_scale": 260}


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
    for name, (start, lo, hi) in INTEGER_PARAMETERS.items():
        v = by_name.get(name)
        assert v is not None and (v.causality, v.type) == ("parameter", "Integer"), name
        assert (int(v.start), int(v.min), int(v.max)) == (start, lo, hi), name
    for v in md.modelVariables:
        assert v.description, f"{v.name} has no description"


def test_value_references_are_stable_and_new_variables_appended(controller_fmu):
    md = read_model_description(controller_fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    for name, ref in {**FIRST_RELEASE, **ADDED}.items():
        assert vr.get(name) == ref, f"{name}: value reference {vr.get(name)}, expected {ref}"
    assert set(vr) == set(FIRST_RELEASE) | set(ADDED), set(vr) ^ (set(FIRST_RELEASE) | set(ADDED))


def test_new_parameters_start_at_the_cores_defaults(controller_fmu):
    md = read_model_description(controller_fmu)
    by_name = {v.name: v for v in md.modelVariables}
    expected = {"braking_share": ("1", 0.5), "traj_return_time": ("s", 48.0),
                "delta_x_end": ("m", 0.0), "delta_x": ("m", 0.0), "kappa": ("rad2/s", 20.0),
                "pitch_delta_x0": ("m", 0.0), "delta_x_ref": ("m", 0.0),
                "servo_lead_1": ("s", 0.0), "pitch_est_crossover": ("rad/s", 2.0),
                "pitch_est_bias_gain": ("1/s2", 0.5), "pitch_est_rate_cutoff": ("rad/s", 20.0)}
    for name, (unit, start) in expected.items():
        v = by_name[name]
        assert (v.unit, float(v.start)) == (unit, start), name
    assert by_name["x_zmp_meas"].unit == "m"
    assert "internal model" in by_name["x_zmp"].description
    assert "q_meas" in by_name["x_zmp_meas"].description
