"""python -m uvms_twin --plant FMU [options]: serve the digital twin until killed."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .faults import FaultError, parse as parse_fault
from .plant import PlantError
from .servo import TICK_PLANT, TICK_WALL, TORQUE_CONSTANT_NM_PER_A
from .twin import LOCKSTEP, REALTIME, Config, TwinError, run

REPO = Path(__file__).resolve().parents[3]
DEFAULT_FMU = REPO / "target" / "fmu" / "UvmsFloaterPlant.fmu"


def _param(text: str):
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"'{text}' is not name=value")
    try:
        v = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{value}' is not a number") from None
    return name.strip(), v


def _fault(text: str) -> str:
    try:
        parse_fault(text)
    except FaultError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _imu_rate(text: str):
    if text in ("step", "every-step"):
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a rate in Hz or 'step'") from None
    if v <= 0:
        raise argparse.ArgumentTypeError("the IMU rate must be positive")
    return v


def _int0(text: str) -> int:
    return int(text, 0)


def _id_value(text: str):
    """ID=VALUE (both integers) as (id, value)."""
    dxl_id, sep, value = text.partition("=")
    try:
        if not sep:
            raise ValueError
        return int(dxl_id, 0), int(value, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not ID=INTEGER") from None


def _model(text: str):
    """NUM (every servo) or ID=NUM (one servo) as (None or id, model number)."""
    if "=" in text:
        return _id_value(text)
    try:
        return None, int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a Model Number or ID=NUM") from None


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m uvms_twin",
        description="Digital twin of the uvms-zmp testbed: the floater plant FMU behind "
                    "emulated Dynamixel X servos and an Xsens MTi on pseudo-terminals.")
    p.add_argument("--plant", default=str(DEFAULT_FMU),
                   help="the plant FMU (default: %(default)s, built by `cargo xtask fmu`)")
    p.add_argument("--ports-file", help="write the PTY paths and the control socket here "
                   "(JSON if the name ends in .json, else TOML); removed at exit")
    m = p.add_mutually_exclusive_group()
    m.add_argument("--lockstep", dest="mode", action="store_const", const=LOCKSTEP,
                   help="one plant step per Sync Write of Goal Position (default)")
    m.add_argument("--realtime", dest="mode", action="store_const", const=REALTIME,
                   help="step the plant from the monotonic clock")
    p.add_argument("--step", type=float, default=1e-3, help="plant step [s] (%(default)s)")
    p.add_argument("--ids", type=int, nargs="+", default=[1, 2, 3],
                   help="servo ids of joints 1, 2, 3 (%(default)s)")
    p.add_argument("--zero-ticks", type=int, nargs="+", default=[2048],
                   help="ticks at q = 0 rad, one for all or one per id (%(default)s)")
    p.add_argument("--direction", type=int, nargs="+", default=[1],
                   help="+1: ticks increase with q, -1: decrease; one or one per id")
    p.add_argument("--model", type=_model, action="append", default=[], metavar="[ID=]NUM",
                   help="Model Number of every servo (NUM, default 1020 XM430-W350) or of servo "
                        "ID (ID=NUM, repeatable; e.g. 2=350 an XL-320); only the number "
                        "differs, the control table stays the X series'")
    p.add_argument("--firmware", type=int, default=46, help="Firmware Version (%(default)s)")
    p.add_argument("--baud", type=int, default=1_000_000,
                   help="bus speed, sets Baud Rate (8) (%(default)s; a PTY has no speed)")
    p.add_argument("--return-delay", type=int, default=250,
                   help="initial Return Delay Time (9), 2 us units (%(default)s, factory)")
    p.add_argument("--torque-output", metavar="PATTERN",
                   help="plant outputs read as the joint torques [N m] for Present Current, "
                        "{i} the joint (1, 2, 3); default tau_{i} if the plant has it, else "
                        "Present Current reads 0 (UvmsFloaterPlant.fmu has it: tau_1..3)")
    p.add_argument("--torque-constant", type=float, default=TORQUE_CONSTANT_NM_PER_A,
                   help="Present Current = torque / this [N m/A], in 2.69 mA units "
                        "(default %(default).3f: XM430-W350, 4.1 N m at 2.3 A)")
    p.add_argument("--imu-rate", type=_imu_rate, default=100.0,
                   help="MTData2 rate [Hz] of the power-on output configuration, or 'step' "
                        "for one packet per plant step (%(default)s)")
    p.add_argument("--imu-idle", type=float, default=0.1,
                   help="lock-step: after this long [s] without a plant step the IMU keeps "
                        "streaming the current sample on the wall clock (%(default)s)")
    p.add_argument("--imu-device-id", type=_int0, default=0x03781234,
                   help="DeviceID answered to ReqDID (0x%(default)08x)")
    p.add_argument("--command-delay", type=int, default=0,
                   help="plant steps between a Goal Position and the step it acts in: 0 "
                        "(default) the next step, 1 as the Jacobi co-simulation master")
    p.add_argument("--tick", choices=(TICK_WALL, TICK_PLANT), default=TICK_WALL,
                   help="Realtime Tick (120): 'wall' milliseconds since the twin started "
                        "(default, as a servo's own clock) or 'plant' the plant time in ms "
                        "(deterministic in lock-step)")
    p.add_argument("--tick-offset", type=_id_value, action="append", default=[],
                   metavar="ID=MS", help="servo ID's Realtime Tick starts at MS (repeatable)")
    p.add_argument("--present-turns", type=_id_value, action="append", default=[],
                   metavar="ID=K", help="servo ID's Present Position reads K more turns "
                   "(ticks + K * 4096) until the turns are reset: torque on in Position "
                   "Control Mode, a switch to it, a reboot (repeatable)")
    p.add_argument("--fault", type=_fault, action="append", default=[],
                   metavar="NAME[=VALUE]", help="switch a fault on at start (repeatable); "
                   "see README.md")
    p.add_argument("--plant-param", type=_param, action="append", default=[],
                   metavar="NAME=VALUE", help="a plant FMU parameter (repeatable)")
    p.add_argument("--control", help="path of the control UNIX socket (default: a new "
                   "temporary directory)")
    p.add_argument("--sysfs-root", help="create DIR/bus/usb-serial/devices/<tty>/"
                   "latency_timer for both PTYs")
    p.add_argument("--log", help="log every packet both ways as JSON lines to this file")
    p.add_argument("--log-imu", action="store_true", help="also log the MTData2 stream")
    p.add_argument("--quiet", action="store_true", help="do not print the ports")
    return p


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    if not os.path.isfile(a.plant):
        print(f"uvms_twin: no plant FMU at {a.plant} (build it with `cargo xtask fmu`)",
              file=sys.stderr)
        return 2
    if a.command_delay < 0:
        print("uvms_twin: --command-delay must be >= 0", file=sys.stderr)
        return 2
    model = 1020
    models = {}
    for dxl_id, number in a.model:
        if dxl_id is None:
            model = number
        else:
            models[dxl_id] = number
    cfg = Config(plant=a.plant, mode=a.mode or LOCKSTEP, step=a.step, ids=a.ids,
                 zero_ticks=a.zero_ticks, directions=a.direction, model=model, models=models,
                 firmware=a.firmware, baud=a.baud, return_delay=a.return_delay,
                 imu_rate=a.imu_rate, imu_idle=a.imu_idle, imu_device_id=a.imu_device_id,
                 command_delay=a.command_delay, faults=a.fault,
                 plant_params=dict(a.plant_param), ports_file=a.ports_file,
                 control=a.control, sysfs_root=a.sysfs_root, log=a.log, log_imu=a.log_imu,
                 quiet=a.quiet, torque_output=a.torque_output,
                 torque_constant=a.torque_constant, tick=a.tick,
                 tick_offsets=dict(a.tick_offset), present_turns=dict(a.present_turns))
    try:
        return run(cfg)
    except (TwinError, PlantError, FaultError, OSError) as e:
        print(f"uvms_twin: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
