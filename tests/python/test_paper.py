"""The paper's claims in closed loop: the controller FMU and the floater plant FMU on the fmpy
master (cosim/uvms_cosim), every case of `paper.main_cases()` and the robustness runs.

What is judged is the plant's truth (pitch_true, x_zmp_true, the EE from the plant's pose), not
what the controller measures. The claims and their bounds are in `paper.evaluate`; this file
asserts that each holds, that the checks can fail, and what the robustness runs show.
"""
import copy
import dataclasses
import math
import sys
import tomllib
from pathlib import Path

import pytest
from fmpy import read_model_description

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "cosim"))

from uvms_cosim import claims, master, paper, scenarios as sc  # noqa: E402


@pytest.fixture(scope="module")
def report(controller_fmu, plant_fmu):
    return paper.reproduce(controller_fmu, plant_fmu, out_dir=None, with_robustness=True,
                           log=lambda *_: None)


def _claims(report, prefix):
    found = [c for c in report["claims"] if c["id"].startswith(prefix)]
    assert found, f"no claim {prefix}*"
    return found


def _assert_hold(found):
    failed = [f"{c['id']}: {c['paper']} -- measured {c['measured']}" for c in found
              if not c["holds"]]
    assert not failed, "\n".join(failed)
    for c in found:
        print(f"{c['id']}: {c['measured']}")


@pytest.mark.parametrize("prefix", ["iv_ideal_", "iv_realistic_", "v2_ideal_", "v2_realistic_"])
def test_the_papers_claims_hold_in_closed_loop(report, prefix):
    _assert_hold(_claims(report, prefix))


def test_every_claim_is_checked(report):
    ids = {c["id"] for c in report["claims"]}
    for tag in ("ideal", "realistic"):
        for part in ("tracking", "zmp_rr", "zmp_pi", "pitch", "thruster", "limits_PI", "limits_RR"):
            assert f"iv_{tag}_{part}" in ids
        for m in ("RR", "pitch_feedback"):
            assert {f"v2_{tag}_{m}_pitch", f"v2_{tag}_{m}_depth"} <= ids
        assert f"v2_{tag}_pitch_feedback_still" in ids
    assert {"iv_realistic_lag", "v2_realistic_lag", "iv_realistic_status_rr"} <= ids


def test_the_claims_can_fail(report):
    """The checks are not vacuous: the same evaluation on figures made worse says so."""
    fig = copy.deepcopy(report["figures"])
    rr = fig[paper.Case("section_iv", "RR", sc.Plant()).name]
    rr["x_zmp_end"] = 2.5e-3
    rr["ee_error_max"] = 1.5e-3
    pi = fig[paper.Case("section_iv", "PI", sc.Plant()).name]
    pi["pitch_peak_from_1s"] = 0.5 * rr["pitch_peak_from_1s"]
    v2 = fig[paper.Case("pitch_experiment", "RR", sc.Plant()).name]
    v2["settled_at"] = 15.5
    v2["depth_error_max"] = 5.5e-3
    pf = fig[paper.Case("pitch_experiment", "pitch_feedback", sc.Plant()).name]
    pf["hold_joint_rate_max"] = 1.2e-3
    real = fig[paper.Case("section_iv", "RR", sc.Plant(realistic=True)).name]
    real["ee_error_max"] = 1.6e-3
    real["status_share_from_1s"]["speed_or_acceleration_limit"] = 0.06
    v2r = fig[paper.Case("pitch_experiment", "RR", sc.Plant(realistic=True)).name]
    v2r["ee_x_error_max"] = 2.1e-3
    failed = {c["id"] for c in paper.evaluate(fig) if not c["holds"]}
    assert failed == {"iv_ideal_tracking", "iv_ideal_zmp_rr", "iv_ideal_pitch",
                      "v2_ideal_RR_pitch", "v2_ideal_RR_depth", "v2_ideal_pitch_feedback_still",
                      "iv_realistic_lag", "v2_realistic_lag", "iv_realistic_status_rr"}


def test_pi_is_what_the_rr_claims_are_judged_against(report):
    """PI leaves x_zmp where the task takes it; RR brings it to zero and holds it there."""
    f = report["figures"]
    for realistic in (False, True):
        pi = f[paper.Case("section_iv", "PI", sc.Plant(realistic=realistic)).name]
        rr = f[paper.Case("section_iv", "RR", sc.Plant(realistic=realistic)).name]
        assert pi["x_zmp_end"] > 5 * rr["x_zmp_end"]
        assert pi["x_zmp_rise_from_1s"] > 5e-3
        # both start from the same equilibrium: the whole-run peaks are the start's
        assert pi["x_zmp_start"] == pytest.approx(rr["x_zmp_start"], abs=1e-12)


def test_robustness_what_holds_and_what_does_not(report):
    rows = {r["plant"]: r for r in report["robustness"]}
    assert len(rows) == len(paper.robustness_plants())
    for r in rows.values():
        # the task is the servo's: tracking holds off the model
        assert r["iv_tracking_max_mm"] <= 1.0, r
        # pitch feedback closes the loop on the pitch: it reaches and holds -20 deg, settled
        # by this project's 15 s in every case (8.7 s to 11.6 s)
        assert r["v2_pitch_feedback_settled_s"] is not None, r
        assert r["v2_pitch_feedback_settled_s"] <= 15.0, r
        assert abs(r["v2_pitch_feedback_pitch_at_48s_deg"] + 20.0) < 1.0, r
        # once the command runs, the depth is held within the paper's 5 mm
        assert r["v2_RR_depth_max_from_command_mm"] <= 5.0, r
        assert r["v2_pitch_feedback_depth_max_from_command_mm"] <= 5.0, r
    for label in ("ideal, mass -30 %", "ideal, mass +30 %", "ideal, buoyancy -30 %",
                  "ideal, buoyancy +30 %"):
        r = rows[label]
        # RR sets x_zmp, not the pitch: with the floater's hydrostatics off the model its
        # pitch lands elsewhere (the reason for the pitch-feedback mode)
        assert not r["v2_RR_pitch_holds"] and abs(r["v2_RR_pitch_at_48s_deg"] + 20.0) > 2.0, r
        assert r["iv_rr_zmp_holds"], r
    for label in ("ideal, damping -30 %", "ideal, damping +30 %"):
        assert rows[label]["v2_RR_pitch_holds"] and rows[label]["iv_rr_zmp_holds"]
    # an unknown payload shifts the true ZMP off the controller's; known to the model it does not
    assert not rows["ideal, payload 0.5 kg"]["iv_rr_zmp_holds"]
    assert rows["ideal, payload 0.5 kg in the model"]["iv_rr_zmp_holds"]


def test_the_v2_scenario_is_the_cores(controller_fmu, core_pitch_run):
    """The master's Section V.2 values are config/pitch_experiment.toml's, and its start joints
    are the core's start_configuration (the core run's first row)."""
    cfg = tomllib.loads((ROOT / "config" / "pitch_experiment.toml").read_text())
    t = cfg["trajectory"]
    assert cfg["controller"]["delta_x"] == sc.V2_DELTA_X
    assert t["delta_x_end"] == sc.V2_DELTA_X_END
    assert tuple(t["start"]) == sc.V2_EE_START and tuple(t["end"]) == sc.V2_EE_END
    assert (t["start_time"], t["duration"], t["return_time"]) == \
        (sc.V2_START_TIME, sc.V2_DURATION, sc.V2_RETURN_TIME)
    assert cfg["simulation"]["q1"] == sc.V2_Q1 and cfg["simulation"]["t_end"] == sc.V2_T_END
    q0 = sc.v2_start(paper.start_values(controller_fmu))
    for i, q in enumerate(q0):
        assert q == pytest.approx(core_pitch_run[f"q_cmd_{i + 1}"][0], abs=1e-9)


def test_the_section_iv_start_is_the_controllers(controller_fmu):
    cdef = paper.start_values(controller_fmu)
    q0 = [cdef[f"q_meas_{i}"] for i in (1, 2, 3)]
    assert sc.two_link_ik(0.0, 0.55, q0[0], cdef) == pytest.approx(q0, abs=1e-9)


def test_the_connections_join_an_output_to_an_input(controller_fmu, plant_fmu):
    fmus = {master.CONTROLLER: read_model_description(controller_fmu),
            master.PLANT: read_model_description(plant_fmu)}
    by_name = {k: {v.name: v for v in md.modelVariables} for k, md in fmus.items()}
    targets = set()
    for src, out, dst, inp in master.CONNECTIONS:
        assert by_name[src][out].causality == "output", (src, out)
        assert by_name[dst][inp].causality == "input", (dst, inp)
        assert by_name[src][out].unit == by_name[dst][inp].unit, (out, inp)
        assert (dst, inp) not in targets, f"{dst}.{inp} is connected twice"
        targets.add((dst, inp))


def test_a_refused_parameter_is_an_error_naming_it(controller_fmu, plant_fmu):
    s = paper.system(paper.Case("section_iv", "RR", sc.Plant()),
                     paper.start_values(controller_fmu), paper.start_values(plant_fmu))
    s.plant["floater_mass"] = -1.0
    with pytest.raises(master.CosimError, match="floater_mass"):
        master.run(controller_fmu, plant_fmu, s)
    s.plant["floater_mass"] = 5.0
    s.plant["no_such_parameter"] = 1.0
    with pytest.raises(master.CosimError, match="no_such_parameter"):
        master.run(controller_fmu, plant_fmu, s)


def test_the_true_ee_error_is_the_controllers_on_the_ideal_plant(controller_fmu, plant_fmu):
    """The body-frame EE error from the plant's pose (claims.true_ee_error) agrees with the
    controller's own ee_error on the ideal plant, up to the one-step delay of the loop; this
    checks the frame turn's sign."""
    case = paper.Case("section_iv", "RR", sc.Plant())
    r, _ = paper.run_case(case, controller_fmu, plant_fmu)
    true = claims.true_ee_error(r.columns, "body")
    assert max(true) < 0.1e-3
    assert max(abs(a - b) for a, b in zip(true, r["controller.ee_error"])) < 0.1e-3
    # the wrong sign of the turn would be off by about |EE| * 2 * pitch: millimetres
    wrong = dict(r.columns)
    wrong["plant.pitch_true"] = [-p for p in r["plant.pitch_true"]]
    assert max(claims.true_ee_error(wrong, "body")) > 1e-3


def test_largest_rise():
    assert claims.largest_rise([3.0, 2.0, -1.0, 0.5, 0.0]) == 0.0
    assert claims.largest_rise([3.0, 1.0, 2.5, 0.0]) == pytest.approx(1.5)
    assert claims.largest_rise([-1.0, 0.5, -2.0]) == pytest.approx(1.5)
    assert math.isclose(claims.rms([3.0, -4.0]), math.sqrt(12.5))


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_the_realistic_claims_hold_at_other_imu_seeds(report, controller_fmu, plant_fmu, seed):
    """The realistic plant's noise comes from a seed; the main cases use 1. The same claims
    at seeds that were not looked at: each realistic case run again with the seed, its
    figures put in the place of seed 1's, the claims evaluated."""
    cdef, pdef = paper.start_values(controller_fmu), paper.start_values(plant_fmu)
    fig = copy.deepcopy(report["figures"])
    for case in paper.main_cases():
        if not case.plant.realistic:
            continue
        other = paper.Case(case.scenario, case.method,
                           dataclasses.replace(case.plant, imu_seed=seed))
        _, fig[case.name] = paper.run_case(other, controller_fmu, plant_fmu, cdef, pdef)
    _assert_hold([c for c in paper.evaluate(fig) if "_realistic_" in c["id"]])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_realistic_plant_tracks_within_the_issues_bounds(controller_fmu, plant_fmu, seed):
    """The servo lead and the pitch estimator on the realistic plant, at IMU seeds the defaults
    were not chosen at (seed 1 is the main case's): Section IV's true EE error at most 1.5 mm,
    V.2's EE x and depth at most 2 mm, and RR's status value 4 in at most 5 % of the steps
    after the approach. Without the lead the same runs miss the EE bounds, and without the
    estimator RR meets a bound in most steps: the checks can fail."""
    cdef, pdef = paper.start_values(controller_fmu), paper.start_values(plant_fmu)
    off_lead = {f"servo_lead_{i}": 0.0 for i in (1, 2, 3)}

    def figures(scenario, method, extra=None):
        case = paper.Case(scenario, method, sc.Plant(realistic=True, imu_seed=seed))
        system = paper.system(case, cdef, pdef)
        system.controller.update(extra or {})
        cols = master.run(controller_fmu, plant_fmu, system).columns
        if scenario == "section_iv":
            limits = {k: v for k, v in cdef.items() if k.startswith(("q_min", "q_max"))}
            return claims.section_iv(cols, limits)
        return claims.pitch_experiment(cols, sc.V2_EE_START[1])

    for method in ("PI", "RR"):
        f = figures("section_iv", method)
        assert f.ee_error_max <= 1.5e-3, (method, f.ee_error_max)
        if method == "RR":
            share = f.status_share_from_1s["speed_or_acceleration_limit"]
            assert share <= 0.05, share
    v2 = figures("pitch_experiment", "RR")
    assert v2.ee_x_error_max <= 2e-3 and v2.depth_error_max <= 2e-3, v2
    assert v2.status_share["speed_or_acceleration_limit"] <= 0.05, v2.status_share
    if seed == 1:
        assert figures("section_iv", "RR", off_lead).ee_error_max > 1.5e-3
        assert figures("pitch_experiment", "RR", off_lead).ee_x_error_max > 2e-3
        raw = figures("section_iv", "RR", {"pitch_estimator": 0})
        assert raw.status_share_from_1s["speed_or_acceleration_limit"] > 0.5
