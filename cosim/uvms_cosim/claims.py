"""The paper's claims measured on closed-loop results (`master.Result` columns).

Every figure is computed from the plant's truth (`plant.pitch_true`, `plant.x_zmp_true`, the EE
from `plant.ee_*_earth`) unless its name says `measured`: what the controller sees through the
encoders and the IMU is its input, not the outcome.

Windows: PI and RR start from the same state (the arm at the controller's start joints, the
floater at rest in its equilibrium for them), so their start pitch is the same and the
whole-run peak |pitch| is that common start. The claims are judged from 1 s on
(`WINDOW_START`, the issue's "after the first second"): the first second is where RR brings
x_zmp from the common start to its target (within 1 mm from 0.8 s). The EE moves from t = 0
to 6 s in both. Whole-run values are reported next to the windowed ones.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Dict, List, Optional, Sequence

WINDOW_START = 1.0      # [s] the claims' window starts (the issue's "after the first second")
ZMP_RESOLUTION = 1e-3   # [m] the scale at which "|x_zmp| decreases monotonically" is judged
V2_TARGET = math.radians(-20.0)
V2_BAND = math.radians(1.0)
V2_RETURN = 48.0        # [s]
V2_COMMAND = 2.0        # [s] the pitch command starts (traj_start_time)
V2_HOLD = (20.0, 48.0)  # [s] the pitch is held: from the paper's "stable at 20 sec" to the return


def index_at(t: Sequence[float], time: float) -> int:
    """The first sample at or after `time`."""
    for i, ti in enumerate(t):
        if ti >= time - 1e-9:
            return i
    return len(t) - 1


def true_ee_error(c: Dict[str, List[float]], frame: str) -> List[float]:
    """|EE reference - true EE| per sample [m], the EE from the plant's earth-frame position
    relative to the floater's CG, turned into the body frame by the true pitch for a body-frame
    task (docs/conventions.md: x_b = cos(th) x_e - sin(th) z_e, z_b = sin(th) x_e + cos(th) z_e)."""
    out = []
    for xe_abs, ze_abs, sx, hz, th, xd, zd in zip(
            c["plant.ee_x_earth"], c["plant.ee_z_earth"], c["plant.surge_x"], c["plant.heave_z"],
            c["plant.pitch_true"], c["controller.ee_x_des"], c["controller.ee_z_des"]):
        xe, ze = xe_abs - sx, ze_abs - hz
        if frame == "body":
            xe, ze = math.cos(th) * xe - math.sin(th) * ze, math.sin(th) * xe + math.cos(th) * ze
        out.append(math.hypot(xd - xe, zd - ze))
    return out


def largest_rise(values: Sequence[float]) -> float:
    """The largest amount by which |value| rises above its running minimum: 0 for a
    monotonically non-increasing |value| [unit of the values]."""
    low, worst = math.inf, 0.0
    for v in values:
        a = abs(v)
        worst = max(worst, a - low)
        low = min(low, a)
    return worst


def rms(values: Sequence[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else 0.0


@dataclass
class SectionIV:
    """Figures of one Section IV run (lengths in m, angles in rad, moments in N m)."""
    ee_error_max: float            # true EE tracking error, whole run
    ee_error_measured_max: float   # the controller's ee_error (from the encoders)
    x_zmp_start: float
    x_zmp_end: float               # |x_zmp| at the end
    x_zmp_max_from_1s: float
    x_zmp_rise_from_1s: float   # largest_rise of x_zmp from WINDOW_START
    pitch_peak_from_1s: float
    pitch_peak: float              # whole run, the start equilibrium included
    pitch_end: float
    thruster_rms_from_1s: float
    thruster_rms: float            # whole run
    pitch_rms: float               # whole run
    joint_limit_margin: float      # smallest distance of a true joint to its limits (< 0: beyond)
    status_share: Dict[str, float]  # share of the steps with each controller status bit set
    status_share_from_1s: Dict[str, float]  # the same after the approach (from WINDOW_START)

    def as_dict(self) -> dict:
        return asdict(self)


STATUS_BITS = {1: "damped", 2: "position_limit", 4: "speed_or_acceleration_limit",
               8: "input_refused", 16: "task_slowed", 32: "out_of_reach"}


def status_share(c: Dict[str, List[float]], t0: float = 0.0) -> Dict[str, float]:
    """The share of the steps (samples after t = t0) with each controller status bit set."""
    s = [int(v) for t, v in zip(c["t"], c["controller.controller_status"]) if t > t0 + 1e-9]
    return {name: sum(1 for v in s if v & bit) / len(s) for bit, name in STATUS_BITS.items()}


def section_iv(c: Dict[str, List[float]], limits: Dict[str, float]) -> SectionIV:
    t = c["t"]
    k = index_at(t, WINDOW_START)
    x = c["plant.x_zmp_true"]
    pitch = c["plant.pitch_true"]
    err = true_ee_error(c, "body")
    margin = math.inf
    for i in (1, 2, 3):
        lo, hi = limits[f"q_min_{i}"], limits[f"q_max_{i}"]
        # the encoder reading (quantised on the realistic plant: within half a tick of the joint)
        for q in c[f"plant.q_{i}"]:
            margin = min(margin, q - lo, hi - q)
    return SectionIV(
        ee_error_max=max(err),
        ee_error_measured_max=max(c["controller.ee_error"]),
        x_zmp_start=x[0],
        x_zmp_end=abs(x[-1]),
        x_zmp_max_from_1s=max(abs(v) for v in x[k:]),
        x_zmp_rise_from_1s=largest_rise(x[k:]),
        pitch_peak_from_1s=max(abs(v) for v in pitch[k:]),
        pitch_peak=max(abs(v) for v in pitch),
        pitch_end=pitch[-1],
        thruster_rms_from_1s=rms(c["plant.thruster_pitch_moment"][k:]),
        thruster_rms=rms(c["plant.thruster_pitch_moment"]),
        pitch_rms=rms(pitch),
        joint_limit_margin=margin,
        status_share=status_share(c),
        status_share_from_1s=status_share(c, WINDOW_START),
    )


@dataclass
class PitchExperiment:
    """Figures of one Section V.2 run."""
    reached_at: Optional[float]    # first time within V2_BAND of -20 deg [s]
    settled_at: Optional[float]    # from then on within the band until the return [s]
    pitch_before_return: float     # [rad] at V2_RETURN
    pitch_end: float
    returned_at: Optional[float]   # after V2_RETURN: from then on within the band of 0 [s]
    depth_error_max: float         # true EE depth (earth frame of the CG) off 650 mm, whole run
    depth_error_max_from_command: float  # the same from the command's start (V2_COMMAND)
    depth_error_measured_max: float
    ee_x_error_max: float          # true EE x off the controller's ee_x_des (earth frame)
    x_zmp_error_max: float         # true x_zmp off the controller's zmp_target after 1 s
    hold_joint_rate_max: float     # largest true joint rate while the pitch is held (V2_HOLD)
    status_share: Dict[str, float]

    def as_dict(self) -> dict:
        return asdict(self)


def _settled(t, values, target, band, t0, t1) -> Optional[float]:
    since = None
    for ti, v in zip(t, values):
        if ti < t0:
            continue
        if ti > t1:
            break
        if abs(v - target) > band:
            since = None
        elif since is None:
            since = ti
    return since


def pitch_experiment(c: Dict[str, List[float]], depth: float) -> PitchExperiment:
    t = c["t"]
    pitch = c["plant.pitch_true"]
    reached = next((ti for ti, p in zip(t, pitch) if abs(p - V2_TARGET) <= V2_BAND), None)
    z = [a - b for a, b in zip(c["plant.ee_z_earth"], c["plant.heave_z"])]
    x = [a - b for a, b in zip(c["plant.ee_x_earth"], c["plant.surge_x"])]
    k1 = index_at(t, 1.0)
    h0, h1 = index_at(t, V2_HOLD[0]), index_at(t, V2_HOLD[1])
    hold_rate = max(abs(v) for i in (1, 2, 3) for v in c[f"plant.qd_{i}"][h0:h1])
    return PitchExperiment(
        reached_at=reached,
        settled_at=_settled(t, pitch, V2_TARGET, V2_BAND, 0.0, V2_RETURN),
        pitch_before_return=pitch[index_at(t, V2_RETURN)],
        pitch_end=pitch[-1],
        returned_at=_settled(t, pitch, 0.0, V2_BAND, V2_RETURN, t[-1]),
        depth_error_max=max(abs(v - depth) for v in z),
        depth_error_max_from_command=max(abs(v - depth) for v in z[index_at(t, V2_COMMAND):]),
        depth_error_measured_max=max(abs(v - depth) for v in c["controller.ee_z"]),
        ee_x_error_max=max(abs(a - b) for a, b in zip(x, c["controller.ee_x_des"])),
        x_zmp_error_max=max(abs(a - b) for a, b in
                            zip(c["plant.x_zmp_true"][k1:], c["controller.zmp_target"][k1:])),
        hold_joint_rate_max=hold_rate,
        status_share=status_share(c),
    )
