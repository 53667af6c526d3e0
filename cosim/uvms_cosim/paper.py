"""The paper's experiments in closed loop (controller FMU + plant FMU on the fmpy master), the
figures of each run and the paper's claims checked on them.

`reproduce(controller_fmu, plant_fmu, out_dir)` runs every case, writes one CSV per run (every
signal of both FMUs; the 70 s Section V.2 runs every `V2_CSV_EVERY`-th sample) and
`claims.json` (every run's figures and every claim with what the paper says, what was measured
and whether it holds), and returns the same as a dict. The tests (tests/python/test_paper.py)
and the main command (scripts/main.sh) call it.

Whether a claim holds is decided by `CASE_CLAIMS`: one predicate per claim on the figures of
the runs of one case (one scenario on one plant, a run per method). `evaluate` and the sweeps
(`uvms_cosim.sweep`) both judge with them.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Tuple

from fmpy import read_model_description

from . import claims, master, scenarios as sc

V2_CSV_EVERY = 10          # the V.2 CSVs at 100 Hz (70 s x ~60 signals)
PAYLOAD = 0.5              # [kg] the robustness payload (the paper's "object"; Table 1 has none)
SCALES = (0.7, 1.3)        # the robustness runs: the plant's mass, buoyancy, damping x 0.7, 1.3


def start_values(fmu_path: str) -> Dict[str, float]:
    """Every variable's start value by name (Real and Integer)."""
    return {v.name: float(v.start) for v in read_model_description(fmu_path).modelVariables
            if v.start is not None and v.type in ("Real", "Integer")}


@dataclass(frozen=True)
class Case:
    scenario: str          # "section_iv" or "pitch_experiment"
    method: str            # "PI", "RR" or "pitch_feedback"
    plant: sc.Plant

    @property
    def name(self) -> str:
        label = (self.plant.label().replace(", ", "_").replace(" in the model", "_known")
                 .replace(" ", "").replace("%", "pct"))
        return f"{self.scenario}_{self.method}_{label}"


def main_cases() -> List[Case]:
    iv = [Case("section_iv", m, sc.Plant(realistic=r, thruster=th))
          for r in (False, True) for th in (False, True) for m in ("PI", "RR")]
    v2 = [Case("pitch_experiment", m, sc.Plant(realistic=r))
          for r in (False, True) for m in ("RR", "pitch_feedback")]
    return iv + v2


def robustness_plants() -> List[sc.Plant]:
    out = [sc.Plant(payload=PAYLOAD), sc.Plant(payload=PAYLOAD, payload_in_model=True),
           sc.Plant(pitch_bias=sc.IMU_PITCH_BIAS)]
    for s in SCALES:
        out += [sc.Plant(mass_scale=s), sc.Plant(buoyancy_scale=s), sc.Plant(damping_scale=s)]
    return out


def robustness_cases() -> List[Case]:
    return [Case(scn, m, p) for p in robustness_plants()
            for scn, methods in (("section_iv", ("PI", "RR")),
                                 ("pitch_experiment", ("RR", "pitch_feedback")))
            for m in methods]


def system(case: Case, cdef: Dict[str, float], pdef: Dict[str, float],
           h: float = 1e-3) -> master.System:
    """The case's system at the communication step `h` (the realistic plant's servo lead
    includes one step of delay, so the step is given here, not changed afterwards)."""
    build = sc.section_iv if case.scenario == "section_iv" else sc.pitch_experiment
    return build(case.method, case.plant, cdef, pdef, h=h)


def figures_of(case: Case, result: master.Result, cdef: Dict[str, float]) -> dict:
    if case.scenario == "section_iv":
        return claims.section_iv(result.columns, cdef).as_dict()
    return claims.pitch_experiment(result.columns, sc.V2_EE_START[1]).as_dict()


def run_case(case: Case, controller_fmu: str, plant_fmu: str, cdef=None, pdef=None):
    cdef = cdef or start_values(controller_fmu)
    pdef = pdef or start_values(plant_fmu)
    result = master.run(controller_fmu, plant_fmu, system(case, cdef, pdef))
    return result, figures_of(case, result, cdef)


# The figures of one case's runs by method ("PI", "RR", "pitch_feedback"), as `figures_of`
# gives them, and whether the plant is the realistic one.
Figures = Dict[str, dict]
STATUS_LIMITED = "speed_or_acceleration_limit"  # status value 4


@dataclass(frozen=True)
class CaseClaim:
    """A claim judged on the runs of one case: one scenario on one plant."""
    id: str                   # evaluate's id without the plant's tag (iv_pitch: iv_ideal_pitch)
    scenario: str             # "section_iv" or "pitch_experiment"
    methods: Tuple[str, ...]  # the runs it needs; () for any (judged over every run)
    thruster: Optional[bool]  # the thruster loop on (True) or off (False) for it; None: either
    holds: Callable[[Figures, bool], bool]  # (figures by method, realistic plant)


def _above_one(a: float, b: float) -> bool:
    """a / b > 1 (a > 0 when b is 0)."""
    return a > 0.0 if b == 0.0 else a / b > 1.0


def tracking_bound(realistic: bool) -> float:
    """[m] the EE tracking error allowed on the ideal and on the realistic plant."""
    return 5e-3 if realistic else 1e-3


def _tracking(f: Figures, realistic: bool) -> bool:
    return max(x["ee_error_max"] for x in f.values()) <= tracking_bound(realistic)


def _zmp_rr(f: Figures, realistic: bool) -> bool:
    rr = f["RR"]
    return rr["x_zmp_rise_from_1s"] <= claims.ZMP_RESOLUTION and rr["x_zmp_end"] <= 2e-3


def _zmp_pi(f: Figures, realistic: bool) -> bool:
    pi = f["PI"]
    return pi["x_zmp_rise_from_1s"] > claims.ZMP_RESOLUTION and pi["x_zmp_end"] > 2e-3


def _pitch(f: Figures, realistic: bool) -> bool:
    return _above_one(f["PI"]["pitch_peak_from_1s"], f["RR"]["pitch_peak_from_1s"])


def _thruster(f: Figures, realistic: bool) -> bool:
    pi, rr = f["PI"], f["RR"]
    return (_above_one(pi["thruster_rms_from_1s"], rr["thruster_rms_from_1s"])
            and pi["thruster_rms"] > rr["thruster_rms"])


def _limits(method: str) -> Callable[[Figures, bool], bool]:
    return lambda f, realistic: f[method]["joint_limit_margin"] >= 0.0


def _iv_lag(f: Figures, realistic: bool) -> bool:
    return max(x["ee_error_max"] for x in f.values()) <= 1.5e-3


def _iv_status(f: Figures, realistic: bool) -> bool:
    return f["RR"]["status_share_from_1s"][STATUS_LIMITED] <= 0.05


def _v2_pitch(method: str) -> Callable[[Figures, bool], bool]:
    def holds(f: Figures, realistic: bool) -> bool:
        x = f[method]
        return (x["reached_at"] is not None and x["settled_at"] is not None
                and x["settled_at"] <= 15.0 and x["returned_at"] is not None)
    return holds


def _v2_depth(method: str) -> Callable[[Figures, bool], bool]:
    return lambda f, realistic: f[method]["depth_error_max"] <= 5e-3


def _v2_still(f: Figures, realistic: bool) -> bool:
    return f["pitch_feedback"]["hold_joint_rate_max"] < 1e-3


def _v2_lag(f: Figures, realistic: bool) -> bool:
    rr = f["RR"]
    return max(rr["ee_x_error_max"], rr["depth_error_max"]) <= 2e-3


def _v2_status(f: Figures, realistic: bool) -> bool:
    return f["RR"]["status_share"][STATUS_LIMITED] <= 0.05


def _case_claims() -> Dict[str, CaseClaim]:
    iv, v2 = "section_iv", "pitch_experiment"
    out = [CaseClaim("iv_tracking", iv, (), None, _tracking),
           CaseClaim("iv_zmp_rr", iv, ("RR",), None, _zmp_rr),
           CaseClaim("iv_zmp_pi", iv, ("PI",), None, _zmp_pi),
           CaseClaim("iv_pitch", iv, ("PI", "RR"), False, _pitch),
           CaseClaim("iv_thruster", iv, ("PI", "RR"), True, _thruster),
           CaseClaim("iv_limits_PI", iv, ("PI",), None, _limits("PI")),
           CaseClaim("iv_limits_RR", iv, ("RR",), None, _limits("RR")),
           CaseClaim("iv_lag", iv, (), None, _iv_lag),
           CaseClaim("iv_status_rr", iv, ("RR",), None, _iv_status)]
    for m in ("RR", "pitch_feedback"):
        out += [CaseClaim(f"v2_{m}_pitch", v2, (m,), None, _v2_pitch(m)),
                CaseClaim(f"v2_{m}_depth", v2, (m,), None, _v2_depth(m))]
    out += [CaseClaim("v2_pitch_feedback_still", v2, ("pitch_feedback",), None, _v2_still),
            CaseClaim("v2_lag", v2, ("RR",), None, _v2_lag),
            CaseClaim("v2_status_rr", v2, ("RR",), None, _v2_status)]
    return {c.id: c for c in out}


CASE_CLAIMS: Dict[str, CaseClaim] = _case_claims()


def judge(claim_id: str, figures: Figures, realistic: bool) -> bool:
    """Whether the claim `claim_id` of CASE_CLAIMS holds on the figures of one case's runs."""
    c = CASE_CLAIMS[claim_id]
    missing = [m for m in c.methods if m not in figures]
    if missing or not figures:
        raise ValueError(f"claim {claim_id} needs the runs {', '.join(c.methods) or 'of a method'}"
                         f", got {', '.join(figures) or 'none'}")
    return bool(c.holds(figures, realistic))


def _mm(x):
    return f"{x * 1e3:.3f} mm"


def _deg(x):
    return f"{math.degrees(x):.3f} deg"


def _s(x):
    return "never" if x is None else f"{x:.2f} s"


def evaluate(fig: Dict[str, dict]) -> List[dict]:
    """The paper's claims (and this project's acceptance bounds) against the figures of the
    main cases, by case name. Each: id, the paper's statement, the measured values, holds."""
    out = []

    def claim(cid, paper, measured, holds):
        out.append({"id": cid, "paper": paper, "measured": measured, "holds": bool(holds)})

    def iv(method, realistic=False, thruster=False):
        return fig[Case("section_iv", method, sc.Plant(realistic=realistic,
                                                        thruster=thruster)).name]

    for realistic in (False, True):
        tag = "realistic" if realistic else "ideal"
        bound = tracking_bound(realistic)
        pi, rr = iv("PI", realistic), iv("RR", realistic)
        pit, rrt = iv("PI", realistic, True), iv("RR", realistic, True)
        claim(f"iv_{tag}_tracking",
              f"EE tracking error at most {bound * 1e3:g} mm ({tag} plant; the paper: 5 mm on hardware)",
              f"RR {_mm(rr['ee_error_max'])}, PI {_mm(pi['ee_error_max'])}",
              judge("iv_tracking", {"PI": pi, "RR": rr}, realistic))
        claim(f"iv_{tag}_zmp_rr",
              "RR makes |x_zmp| decrease monotonically after the first second (judged at "
              f"{ZMP_RES_MM} mm) and end at most 2 mm (Figs. 10, 12)",
              f"RR: largest rise of |x_zmp| after 1 s {_mm(rr['x_zmp_rise_from_1s'])}, "
              f"|x_zmp| after 1 s at most {_mm(rr['x_zmp_max_from_1s'])}, "
              f"at 6 s {_mm(rr['x_zmp_end'])}",
              judge("iv_zmp_rr", {"RR": rr}, realistic))
        claim(f"iv_{tag}_zmp_pi",
              "PI does not decrease |x_zmp| while following the trajectory (Fig. 12): it passes "
              "zero and grows",
              f"PI: largest rise of |x_zmp| after 1 s {_mm(pi['x_zmp_rise_from_1s'])}, "
              f"at 6 s {_mm(pi['x_zmp_end'])}",
              judge("iv_zmp_pi", {"PI": pi}, realistic))
        ratio = pi["pitch_peak_from_1s"] / rr["pitch_peak_from_1s"]
        claim(f"iv_{tag}_pitch",
              "RR keeps the vehicle's posture better: lower peak |pitch| than PI after the "
              "first second (free pitch, no thruster)",
              f"RR {_deg(rr['pitch_peak_from_1s'])}, PI "
              f"{_deg(pi['pitch_peak_from_1s'])}: PI/RR = {ratio:.2f} "
              f"(whole run: both peak at the common start, {_deg(rr['pitch_peak'])}; RMS pitch "
              f"RR {_deg(rr['pitch_rms'])}, PI {_deg(pi['pitch_rms'])})",
              judge("iv_pitch", {"PI": pi, "RR": rr}, realistic))
        ratio = pit["thruster_rms_from_1s"] / rrt["thruster_rms_from_1s"]
        claim(f"iv_{tag}_thruster",
              "RR reduces the moment needed to hold the posture: lower RMS thruster pitch "
              "moment than PI (pitch-hold loop on), after the first second and over the run",
              f"after 1 s: RR {rrt['thruster_rms_from_1s']:.4f} N m, PI "
              f"{pit['thruster_rms_from_1s']:.4f} N m, PI/RR = {ratio:.1f}; whole run: RR "
              f"{rrt['thruster_rms']:.4f} N m, PI {pit['thruster_rms']:.4f} N m, PI/RR = "
              f"{pit['thruster_rms'] / rrt['thruster_rms']:.1f}",
              judge("iv_thruster", {"PI": pit, "RR": rrt}, realistic))
        for m in ("PI", "RR"):
            margin = min(iv(m, realistic)["joint_limit_margin"],
                         iv(m, realistic, True)["joint_limit_margin"])
            claim(f"iv_{tag}_limits_{m}", f"{m} keeps every joint inside its limits",
                  f"smallest margin {margin:.4f} rad",
                  judge(f"iv_limits_{m}", {m: iv(m, realistic)}, realistic)
                  and judge(f"iv_limits_{m}", {m: iv(m, realistic, True)}, realistic))

    for realistic in (False, True):
        tag = "realistic" if realistic else "ideal"
        for method in ("RR", "pitch_feedback"):
            f = fig[Case("pitch_experiment", method, sc.Plant(realistic=realistic)).name]
            who = "RR (the paper's)" if method == "RR" else "pitch feedback (this project's)"
            claim(f"v2_{tag}_{method}_pitch",
                  f"{who}: the pitch goes 0 -> -20 deg and is held (within 1 deg by 15 s; the "
                  "paper: stable at 20 s), back to 0 deg within 1 deg after 48 s (Fig. 13)",
                  f"within 1 deg of -20 deg from {_s(f['settled_at'])} (first at "
                  f"{_s(f['reached_at'])}), {_deg(f['pitch_before_return'])} at 48 s; back "
                  f"within 1 deg of 0 from {_s(f['returned_at'])}, {_deg(f['pitch_end'])} at 70 s",
                  judge(f"v2_{method}_pitch", {method: f}, realistic))
            claim(f"v2_{tag}_{method}_depth",
                  f"{who}: the EE depth held at 650 mm within 5 mm throughout (the paper: 5 mm)",
                  f"up to {_mm(f['depth_error_max'])} off (as the controller measures it: "
                  f"{_mm(f['depth_error_measured_max'])})",
                  judge(f"v2_{method}_depth", {method: f}, realistic))
            if method == "pitch_feedback":
                claim(f"v2_{tag}_{method}_still",
                      f"{who}: the arm is still while the pitch is held, true joint rates below "
                      f"1 mrad/s from {claims.V2_HOLD[0]:g} s to {claims.V2_HOLD[1]:g} s (this "
                      "project's bound: no limit cycle)",
                      f"largest {f['hold_joint_rate_max'] * 1e3:.3f} mrad/s",
                      judge("v2_pitch_feedback_still", {method: f}, realistic))
    # What the servo lead and the pitch estimator are for (this project's bounds, the
    # realistic plant only): the servo lag compensated, the status bit meaningful.
    pi, rr = iv("PI", True), iv("RR", True)
    v2 = fig[Case("pitch_experiment", "RR", sc.Plant(realistic=True)).name]
    claim("iv_realistic_lag",
          "the servo lead: Section IV's true EE error at most 1.5 mm on the realistic plant",
          f"RR {_mm(rr['ee_error_max'])}, PI {_mm(pi['ee_error_max'])}",
          judge("iv_lag", {"PI": pi, "RR": rr}, True))
    claim("v2_realistic_lag",
          "the servo lead: V.2 RR's true EE x and depth errors at most 2 mm on the realistic plant",
          f"x {_mm(v2['ee_x_error_max'])}, depth {_mm(v2['depth_error_max'])}",
          judge("v2_lag", {"RR": v2}, True))
    iv_share = rr["status_share_from_1s"][STATUS_LIMITED]
    v2_share = v2["status_share"][STATUS_LIMITED]
    claim("iv_realistic_status_rr",
          "the pitch estimator: RR's status value 4 (a speed or acceleration bound shaped the "
          "motion) in at most 5 % of the steps after the approach on the realistic plant",
          f"Section IV after 1 s {100 * iv_share:.2f} %, V.2 {100 * v2_share:.2f} %",
          judge("iv_status_rr", {"RR": rr}, True) and judge("v2_status_rr", {"RR": v2}, True))
    return out


ZMP_RES_MM = f"{claims.ZMP_RESOLUTION * 1e3:g}"


def robustness(fig: Dict[str, dict]) -> List[dict]:
    """Which claims still hold with the plant off the controller's model: one row per plant."""
    rows = []
    for p in robustness_plants():
        pi = fig[Case("section_iv", "PI", p).name]
        rr = fig[Case("section_iv", "RR", p).name]
        row = {
            "plant": p.label(),
            "iv_tracking_max_mm": max(rr["ee_error_max"], pi["ee_error_max"]) * 1e3,
            "iv_rr_zmp_holds": judge("iv_zmp_rr", {"RR": rr}, p.realistic),
            "iv_rr_x_zmp_end_mm": rr["x_zmp_end"] * 1e3,
            "iv_pi_x_zmp_end_mm": pi["x_zmp_end"] * 1e3,
            "iv_pitch_ratio": pi["pitch_peak_from_1s"]
            / rr["pitch_peak_from_1s"],
        }
        for m in ("RR", "pitch_feedback"):
            f = fig[Case("pitch_experiment", m, p).name]
            row[f"v2_{m}_pitch_holds"] = judge(f"v2_{m}_pitch", {m: f}, p.realistic)
            row[f"v2_{m}_pitch_at_48s_deg"] = math.degrees(f["pitch_before_return"])
            row[f"v2_{m}_settled_s"] = f["settled_at"]
            row[f"v2_{m}_depth_max_mm"] = f["depth_error_max"] * 1e3
            row[f"v2_{m}_depth_max_from_command_mm"] = f["depth_error_max_from_command"] * 1e3
        rows.append(row)
    return rows


def reproduce(controller_fmu: str, plant_fmu: str, out_dir: Optional[str] = None,
              with_robustness: bool = True, log=print) -> dict:
    cdef, pdef = start_values(controller_fmu), start_values(plant_fmu)
    cases = main_cases() + (robustness_cases() if with_robustness else [])
    fig, speed = {}, {}
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    for case in cases:
        result, f = run_case(case, controller_fmu, plant_fmu, cdef, pdef)
        fig[case.name] = f
        speed[case.name] = {"steps_per_second": result.steps_per_second,
                            "real_time_factor": result.real_time_factor}
        if out_dir and case in main_cases():
            every = V2_CSV_EVERY if case.scenario == "pitch_experiment" else 1
            result.write_csv(os.path.join(out_dir, case.name + ".csv"), every=every)
        log(f"ran {case.name}: {result.steps} steps at {result.steps_per_second:.0f} steps/s")
    report = {"figures": fig, "claims": evaluate(fig), "speed": speed,
              "robustness": robustness(fig) if with_robustness else [],
              "cases": {c.name: {"scenario": c.scenario, "method": c.method,
                                 "plant": c.plant.label()} for c in cases}}
    if out_dir:
        with open(os.path.join(out_dir, "claims.json"), "w") as fh:
            json.dump(report, fh, indent=1)
    return report
