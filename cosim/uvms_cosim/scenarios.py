"""The paper's experiments as closed-loop systems of the controller and the plant FMU.

Each builder returns a `master.System`: the FMUs' parameters by name (everything else keeps the
FMUs' defaults: the controller's Table 1 model, the plant's calibrated floater) and the end time.

- `section_iv(method)`: Section IV / V.1 (Figs. 4-12): the controller FMU's defaults
  (config/testbed.toml): the EE on the cubic line (0, 550) -> (100, 550) mm over 6 s from
  t = 0, in the floater's body frame, x_zmp driven to 0 (RR) or left to the task (PI). The plant takes the Section IV trim (level at x_zmp = 0, `buoyancy_x = 0`) and
  starts at rest in its equilibrium for the controller's start joints: its pitch is free.
- `pitch_experiment(method)`: Section V.2 (Fig. 13): RR with the ZMP target scheduled -110 ->
  -10 mm and the EE held at 650 mm depth in the earth frame, on the plant's default (V.2) trim,
  back at 48 s; or this project's pitch-feedback mode with the pitch setpoint 0 -> -20 deg.

`Plant` options switch the plant's imperfections: ideal (fast servos with velocity
feed-forward, no quantisation, no IMU noise) or realistic (the plant FMU's default
Dynamixel-like servos, 4096-tick encoders, IMU noise); the thruster pitch-hold loop; a payload;
the floater's mass, buoyancy and damping scaled off the controller's model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Optional

from .master import System

PI, RR, PITCH_FEEDBACK = 0, 1, 2
METHODS = {"PI": PI, "RR": RR, "pitch_feedback": PITCH_FEEDBACK}

# The paper's Section V.2 values (Kang et al. 2017, Section V.2, Fig. 13); the timing is this
# project's choice, as in config/pitch_experiment.toml (a test checks they agree).
V2_DELTA_X, V2_DELTA_X_END = -0.110, -0.010
V2_EE_START, V2_EE_END = (-0.21, 0.65), (-0.06, 0.65)
V2_START_TIME, V2_DURATION, V2_RETURN_TIME, V2_T_END = 2.0, 8.0, 48.0, 70.0
V2_PITCH_REF = math.radians(-20.0)
V2_Q1 = -0.7422  # [rad] joint 1 at the start, where x_zmp = -110 mm (config/pitch_experiment.toml)

# The realistic IMU, from the Xsens "MTi and MTx User Manual and Technical Documentation"
# (MT0100P), sections 4.2 and 4.4: orientation "angular resolution 0.05 deg" (1 sigma of the
# zero-mean angular random walk) as the pitch noise per sample and a gyro noise density of
# 0.05 deg/s/sqrt(Hz) over a 40 Hz bandwidth (0.32 deg/s) as the rate noise per sample. Its
# "static accuracy (roll/pitch) 0.5 deg" is a bias, not noise: the realistic plant has none,
# the robustness runs have a fixed 0.5 deg (`Plant.pitch_bias`).
IMU_PITCH_NOISE = math.radians(0.05)
IMU_PITCH_BIAS = math.radians(0.5)
IMU_RATE_NOISE = math.radians(0.05 * math.sqrt(40.0))


@dataclass(frozen=True)
class Plant:
    """The plant's imperfections and how far it is off the controller's model."""
    realistic: bool = False      # servo lag, encoder quantisation and IMU noise
    thruster: bool = False       # the PD pitch-hold loop on
    payload: float = 0.0         # [kg] a mass held at the EE
    payload_in_model: bool = False  # the controller's model knows the payload (payload_mass)
    mass_scale: float = 1.0      # the floater's mass (and its inertia with it)
    buoyancy_scale: float = 1.0  # the floater's displaced volume
    damping_scale: float = 1.0   # every floater damping coefficient
    pitch_bias: float = 0.0      # [rad] a fixed IMU pitch bias
    imu_seed: int = 1

    def label(self) -> str:
        parts = ["realistic" if self.realistic else "ideal"]
        if self.thruster:
            parts.append("thruster")
        if self.payload:
            known = " in the model" if self.payload_in_model else ""
            parts.append(f"payload {self.payload:g} kg{known}")
        if self.pitch_bias:
            parts.append(f"IMU pitch bias {math.degrees(self.pitch_bias):+g} deg")
        if self.imu_seed != 1:
            parts.append(f"IMU seed {self.imu_seed}")
        for name, s in (("mass", self.mass_scale), ("buoyancy", self.buoyancy_scale),
                        ("damping", self.damping_scale)):
            if s != 1.0:
                parts.append(f"{name} {100 * (s - 1):+.0f} %")
        return ", ".join(parts)


def plant_parameters(p: Plant, defaults: Dict[str, float]) -> Dict[str, float]:
    """The plant FMU's parameters for `p`; `defaults` are the FMU's start values by name."""
    out: Dict[str, float] = {"imu_seed": p.imu_seed, "thruster_enabled": int(p.thruster)}
    if p.realistic:
        out.update({"quantise": 1, "imu_pitch_noise_std": IMU_PITCH_NOISE,
                    "imu_rate_noise_std": IMU_RATE_NOISE})
    else:
        out["quantise"] = 0
        for i in (1, 2, 3):
            out[f"servo_natural_frequency_{i}"] = 200.0
            out[f"servo_velocity_feedforward_{i}"] = 1.0
            out[f"servo_acceleration_limit_{i}"] = 200.0
    if p.payload:
        out["payload_mass"] = p.payload
    if p.pitch_bias:
        out["imu_pitch_bias"] = p.pitch_bias
    if p.mass_scale != 1.0:
        out["floater_mass"] = defaults["floater_mass"] * p.mass_scale
    if p.buoyancy_scale != 1.0:
        out["floater_displacement"] = defaults["floater_displacement"] * p.buoyancy_scale
    if p.damping_scale != 1.0:
        for name, value in defaults.items():
            if "_damping_" in name and name.split("_")[0] in ("linear", "quadratic"):
                out[name] = value * p.damping_scale
    return out


def two_link_ik(x: float, z: float, q1: float, c: Dict[str, float], elbow: float = 1.0):
    """Joints 2 and 3 that put the EE at body (x, z) with joint 1 at q1 (the controller's
    kinematics: angles from hanging down, positive swinging forward, each relative to the link
    before). `c` holds the controller's mount_x, mount_z and link_length_1..3."""
    l1, l2, l3 = (c[f"link_length_{i}"] for i in (1, 2, 3))
    # joint 2's position
    x2 = c["mount_x"] + l1 * math.sin(q1)
    z2 = c["mount_z"] + l1 * math.cos(q1)
    dx, dz = x - x2, z - z2
    d2 = dx * dx + dz * dz
    cos3 = (d2 - l2 * l2 - l3 * l3) / (2 * l2 * l3)
    if abs(cos3) > 1:
        raise ValueError(f"EE ({x}, {z}) m out of reach with q1 = {q1} rad")
    q3 = elbow * math.acos(cos3)
    # absolute angle of link 2 from hanging down
    phi = math.atan2(dx, dz) - math.atan2(l3 * math.sin(q3), l2 + l3 * math.cos(q3))
    return q1, phi - q1, q3


def servo_lead(plant_defaults: Dict[str, float], i: int, h: float) -> float:
    """The lead that cancels the realistic servo's lag on joint i [s]: its ramp lag
    2 zeta / omega (from the plant FMU's own servo parameters) and the one communication
    step `h` by which the Jacobi master delays the command."""
    zeta = plant_defaults[f"servo_damping_ratio_{i}"]
    omega = plant_defaults[f"servo_natural_frequency_{i}"]
    return 2.0 * zeta / omega + h


def controller_parameters(p: Plant, plant_defaults: Dict[str, float], h: float) -> Dict[str, float]:
    """What the controller is told of the plant `p`: a payload it knows of, and on the
    realistic plant its servos' lag (`servo_lead_i`; the ideal plant's servos feed the
    velocity command forward themselves and need none, the controller's default)."""
    out: Dict[str, float] = {}
    if p.payload and p.payload_in_model:
        out["payload_mass"] = p.payload
    if p.realistic:
        out.update({f"servo_lead_{i}": servo_lead(plant_defaults, i, h) for i in (1, 2, 3)})
    return out


def _controller_start(q0) -> Dict[str, float]:
    return {f"q_meas_{i + 1}": q for i, q in enumerate(q0)}


def _plant_start(q0) -> Dict[str, float]:
    return {f"q_init_{i + 1}": q for i, q in enumerate(q0)}


def section_iv(method: str, plant: Plant, controller_defaults: Dict[str, float],
               plant_defaults: Dict[str, float], t_end: float = 6.0, h: float = 1e-3) -> System:
    """Section IV / V.1: PI or RR from the controller FMU's own start configuration."""
    q0 = [controller_defaults[f"q_meas_{i}"] for i in (1, 2, 3)]
    ctl = {"mode": METHODS[method], **_controller_start(q0),
           **controller_parameters(plant, plant_defaults, h)}
    pl = {**plant_parameters(plant, plant_defaults), "buoyancy_x": 0.0, **_plant_start(q0)}
    return System(controller=ctl, plant=pl, t_end=t_end, h=h)


def cubic(t: float, t0: float, duration: float) -> float:
    """The paper's cubic timing s(t) in [0, 1], eqs. (18)-(20), zero velocity at both ends."""
    s = min(max((t - t0) / duration, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def v2_pitch_ref(t: float) -> float:
    """The pitch setpoint of the pitch-feedback run: 0 -> -20 deg on the trajectory's timing,
    back from the return time."""
    out = cubic(t, V2_START_TIME, V2_DURATION)
    back = cubic(t, V2_RETURN_TIME, V2_DURATION)
    return V2_PITCH_REF * (out - back)


def v2_start(controller_defaults: Dict[str, float]):
    """The V.2 start joints: EE at (-210, 650) mm (level floater), joint 1 at V2_Q1."""
    return two_link_ik(*V2_EE_START, V2_Q1, controller_defaults)


def pitch_experiment(method: str, plant: Plant, controller_defaults: Dict[str, float],
                     plant_defaults: Dict[str, float], t_end: float = V2_T_END,
                     h: float = 1e-3) -> System:
    """Section V.2: RR (the paper's) or pitch feedback (this project's), on the V.2 trim."""
    q0 = v2_start(controller_defaults)
    timing = {"traj_start_time": V2_START_TIME, "traj_duration": V2_DURATION,
              "traj_return_time": V2_RETURN_TIME}
    if method == "RR":
        ctl = {"mode": RR, "trajectory_frame": 1, "traj_return": 1, "zmp_schedule": 1,
               "traj_start_x": V2_EE_START[0], "traj_start_z": V2_EE_START[1],
               "traj_end_x": V2_EE_END[0], "traj_end_z": V2_EE_END[1],
               "delta_x": V2_DELTA_X, "delta_x_end": V2_DELTA_X_END, **timing}
        inputs = {}
    elif method == "pitch_feedback":
        ctl = {"mode": PITCH_FEEDBACK, "traj_start_z": V2_EE_START[1],
               "traj_end_z": V2_EE_END[1], **timing}
        inputs = {"pitch_ref": v2_pitch_ref}
    else:
        raise ValueError(f"the pitch experiment runs RR or pitch_feedback, not {method}")
    ctl.update(_controller_start(q0))
    ctl.update(controller_parameters(plant, plant_defaults, h))
    pl = {**plant_parameters(plant, plant_defaults), **_plant_start(q0)}
    return System(controller=ctl, plant=pl, inputs=inputs, t_end=t_end, h=h)

