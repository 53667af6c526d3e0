"""python -m uvms_cosim: the closed loop of the controller and plant FMUs on the fmpy master.

  python -m uvms_cosim paper [--out DIR] [--no-robustness] [--no-figures]
      every case of the paper in closed loop: CSVs, claims.json, figures and index.html in DIR
  python -m uvms_cosim run SCENARIO METHOD [--realistic] [--thruster] [--payload KG] --csv FILE
      one run, every signal to FILE
  python -m uvms_cosim hil --log FILE --step S [--plant-param NAME=VALUE ...] [--out DIR]
      a run of the HIL runner (its per-cycle log) next to the co-simulation of the same system
  python -m uvms_cosim twin-run --hil BIN [--rate HZ] [--out DIR]
      the paper's Section IV RR run through `uvms-hil run` against the digital twin: the
      runner's log and summary, and its figure next to the co-simulation
  python -m uvms_cosim sweep SPEC --out DIR [--size NAME] [--workers N] [--scheduler ADDR]
                             [--batch-size K]
      a Monte Carlo or parameter sweep of the closed loop on Dask (docs/sweeps.md): one
      Parquet row per case in DIR/results.parquet; a second run resumes it
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from . import master, paper, scenarios as sc

ROOT = Path(__file__).resolve().parents[2]


def default_fmu_dir() -> Path:
    target = os.environ.get("CARGO_TARGET_DIR")
    base = Path(target).resolve() if target else ROOT / "target"
    return base / "fmu"


def _print_claims(report: dict) -> int:
    failed = 0
    print("\nThe paper's claims in closed loop (controller FMU + plant FMU, fmpy master, 1 ms):")
    for c in report["claims"]:
        mark = "holds " if c["holds"] else "FAILS "
        failed += not c["holds"]
        print(f"  [{mark}] {c['paper']}\n            measured: {c['measured']}")
    if report["robustness"]:
        print("\nRobustness (ideal servos; the plant off the controller's model). Section IV: the "
              "largest EE error, RR's and PI's |x_zmp| at 6 s, the peak-pitch ratio PI/RR. V.2: "
              "the pitch at 48 s, when it settled within 1 deg of -20 deg, the largest depth "
              "error (from the command's start at 2 s):")
        for r in report["robustness"]:
            v2 = []
            for m, name in (("RR", "RR"), ("pitch_feedback", "pitch fb")):
                settled = r[f"v2_{m}_settled_s"]
                v2.append(f"{name} {r[f'v2_{m}_pitch_at_48s_deg']:.1f} deg, settled "
                          f"{'never' if settled is None else f'{settled:.1f} s'}, depth "
                          f"{r[f'v2_{m}_depth_max_mm']:.1f} ({r[f'v2_{m}_depth_max_from_command_mm']:.1f}) mm")
            print(f"  {r['plant']}:\n    IV: EE {r['iv_tracking_max_mm']:.3f} mm, |x_zmp| RR "
                  f"{r['iv_rr_x_zmp_end_mm']:.2f} mm, PI {r['iv_pi_x_zmp_end_mm']:.2f} mm, pitch PI/RR "
                  f"{r['iv_pitch_ratio']:.2f}\n    V.2: " + "; ".join(v2))
    return failed


def main(argv=None) -> int:
    fmus = default_fmu_dir()
    ap = argparse.ArgumentParser(prog="python -m uvms_cosim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default=str(fmus / "UvmsZmpController.fmu"),
                    help="the controller FMU (default: %(default)s)")
    ap.add_argument("--plant", default=str(fmus / "UvmsFloaterPlant.fmu"),
                    help="the plant FMU (default: %(default)s)")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("paper", help="every case of the paper, its claims and figures")
    p.add_argument("--out", default=str(fmus.parent / "figures"),
                   help="output directory (default: %(default)s)")
    p.add_argument("--no-robustness", action="store_true", help="skip the robustness runs")
    p.add_argument("--no-figures", action="store_true", help="CSVs and claims.json only")
    r = sub.add_parser("run", help="one closed-loop run to a CSV")
    r.add_argument("scenario", choices=["section_iv", "pitch_experiment"])
    r.add_argument("method", choices=list(sc.METHODS))
    r.add_argument("--realistic", action="store_true",
                   help="servo lag, 4096-tick encoders and IMU noise (default: ideal plant)")
    r.add_argument("--thruster", action="store_true", help="the plant's pitch-hold loop on")
    r.add_argument("--payload", type=float, default=0.0, help="EE payload in the plant [kg]")
    r.add_argument("--step", type=float, default=1e-3, help="communication step [s]")
    r.add_argument("--csv", required=True, help="output CSV (every signal, SI units)")
    hl = sub.add_parser("hil", help="a uvms-hil run's log next to the co-simulation")
    hl.add_argument("--log", required=True, help="the runner's per-cycle CSV log")
    hl.add_argument("--step", type=float, required=True, help="the runner's period [s]")
    hl.add_argument("--plant-param", action="append", metavar="NAME=VALUE",
                    help="a plant FMU parameter the run used (over the ideal plant's)")
    hl.add_argument("--out", default=str(fmus.parent / "figures"), help="figure folder")
    hl.add_argument("--name", default="hil_twin_section_iv_rr", help="figure file name")
    hl.add_argument("--json", help="write the figures to this JSON file")
    hl.add_argument("--title", default="uvms-hil against the digital twin",
                    help="what ran (the figure's title starts with it)")
    tw = sub.add_parser("twin-run", help="Section IV RR through uvms-hil against the twin")
    tw.add_argument("--hil", required=True, help="the uvms-hil binary")
    tw.add_argument("--rate", type=float, default=200.0,
                    help="the rate of the runner and the twin [Hz] (default 200)")
    tw.add_argument("--out", default=str(fmus.parent / "figures"), help="figure folder")
    tw.add_argument("--work", default=str(fmus.parent / "hil"), help="log and twin folder")
    from .sweep import cli as sweep_cli
    sweep_cli.add_parser(sub)
    args = ap.parse_args(argv)
    for path in (args.controller, args.plant):
        if not Path(path).is_file():
            print(f"error: FMU {path} not found (build it with `cargo xtask fmu`)", file=sys.stderr)
            return 2
    if args.command == "sweep":
        return sweep_cli.main(args)
    if args.command == "run":
        case = paper.Case(args.scenario, args.method,
                          sc.Plant(realistic=args.realistic, thruster=args.thruster,
                                   payload=args.payload))
        cdef, pdef = paper.start_values(args.controller), paper.start_values(args.plant)
        system = paper.system(case, cdef, pdef, h=args.step)
        result = master.run(args.controller, args.plant, system)
        result.write_csv(args.csv)
        print(json.dumps(paper.figures_of(case, result, cdef), indent=1))
        print(f"{result.steps} steps, {result.steps_per_second:.0f} steps/s, "
              f"real-time factor {result.real_time_factor:.1f}; wrote {args.csv}")
        return 0
    if args.command == "twin-run":
        from . import hil_run
        import subprocess
        work = Path(args.work)
        work.mkdir(parents=True, exist_ok=True)
        params = hil_run.section_iv_plant_params(args.controller, args.plant)
        log = work / "twin_section_iv_rr.csv"
        # the runner at the twin's rate: hil/config/twin.toml is at 200 Hz
        cfg = hil_run.twin_config(work / "twin.toml", args.rate, str(fmus.parent), 6.0,
                                  lead=hil_run.servo_lead(args.plant, params, args.rate))
        with hil_run.Twin(args.plant, work, args.rate, params) as twin:
            p = subprocess.run([args.hil, "run", "--config", str(cfg),
                                "--fmu", args.controller, "--ports-file", str(twin.ports),
                                "--log", str(log), "--duration", "6"],
                               capture_output=True, text=True, timeout=300)
        print(p.stdout, end="")
        if p.returncode != 0:
            print(p.stderr, file=sys.stderr, end="")
            print(f"the twin's standard error: {twin.stderr_path}", file=sys.stderr)
            return p.returncode
        (work / "twin_section_iv_rr_summary.txt").write_text(p.stdout)
        argv2 = ["--controller", args.controller, "--plant", args.plant, "hil", "--log",
                 str(log), "--step", repr(1.0 / args.rate), "--out", args.out,
                 "--json", str(Path(args.out) / "hil_twin_section_iv_rr.json")]
        for k, v in params.items():
            argv2 += ["--plant-param", f"{k}={v}"]
        return main(argv2)
    if args.command == "hil":
        from . import hil_run
        log = hil_run.read_log(args.log)
        params = hil_run.parse_params(args.plant_param)
        t_end = round((log["t"][-1] + args.step) / args.step) * args.step
        ref = hil_run.reference(args.controller, args.plant, args.step, params, t_end)
        figs = hil_run.compare(log, ref)
        os.makedirs(args.out, exist_ok=True)
        paths = hil_run.figure(log, ref, args.out, args.name,
                               f"{args.title}, Section IV RR at "
                               f"{1 / args.step:.0f} Hz, next to the co-simulation")
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(figs, fh, indent=1)
        for k, v in figs.items():
            print(f"  {k}: {v:.6g}" if isinstance(v, float) else f"  {k}: {v}")
        print("figures: " + ", ".join(paths))
        return 0
    report = paper.reproduce(args.controller, args.plant, args.out,
                             with_robustness=not args.no_robustness)
    if not args.no_figures:
        from . import figures  # matplotlib only when figures are asked for
        index = figures.make_all(args.out, report)
        print(f"figures: {index}")
    failed = _print_claims(report)
    print(f"\nwrote {args.out}/claims.json and one CSV per run")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
