"""fmpy's simulate_fmu runs the controller FMU closed loop with ideal servos
(q_meas fed back from q_cmd every step) in PI and RR mode and reproduces the
core library's section IV run: its figures, computed from the Rust
simulation's CSV by the same function, within 0.1 mm (the zero crossing
within one step), and every signal that the CSV and the FMU name alike at
every sample."""
import math

import pytest
from fmpy import simulate_fmu

import importer_support as sup

TOL_M = 1e-4            # 0.1 mm
TOL_CROSSING_S = sup.H  # one communication step


@pytest.fixture(scope="module")
def fmu_runs(controller_fmu, core_run):
    runs = {}
    for method, mode in sup.MODES.items():
        core = core_run[method]
        q0 = [core[f"q_cmd_{i}"][0] for i in (1, 2, 3)]
        runs[method] = sup.closed_loop_run(controller_fmu, mode, q0)
    return runs


@pytest.mark.parametrize("method", list(sup.MODES))
def test_core_figures_from_csv_equal_its_summary(method, core_run):
    """The figures function used below agrees with the core binary's own JSON summary."""
    summary = core_run.get("_summary")
    if summary is None:
        pytest.fail("the core simulation wrote no JSON summary")
    ours = sup.core_figures(core_run[method])
    theirs = summary[method]
    assert ours.max_tracking_error == pytest.approx(theirs["max_tracking_error"], rel=1e-9, abs=1e-12)
    assert ours.x_zmp_zero_crossing == pytest.approx(theirs["x_zmp_zero_crossing"], abs=1e-9)
    assert ours.zmp_error_at_6s == pytest.approx(theirs["final_zmp_error"], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("method", list(sup.MODES))
def test_max_tracking_error_matches_core(method, fmu_runs, core_run):
    ours = sup.fmu_figures(fmu_runs[method]).max_tracking_error
    core = sup.core_figures(core_run[method]).max_tracking_error
    assert abs(ours - core) <= TOL_M, f"{method}: FMU {ours * 1e3:.4f} mm vs core {core * 1e3:.4f} mm"


def test_pi_x_zmp_zero_crossing_matches_core(fmu_runs, core_run):
    ours = sup.fmu_figures(fmu_runs["PI"]).x_zmp_zero_crossing
    core = sup.core_figures(core_run["PI"]).x_zmp_zero_crossing
    assert not math.isnan(core), "the core run's PI x_zmp never crosses zero"
    assert not math.isnan(ours), "the FMU's PI x_zmp never crosses zero"
    assert abs(ours - core) <= TOL_CROSSING_S, f"FMU {ours:.4f} s vs core {core:.4f} s"


@pytest.mark.parametrize("method", list(sup.MODES))
def test_zmp_error_at_6s_matches_core(method, fmu_runs, core_run):
    ours = sup.fmu_figures(fmu_runs[method]).zmp_error_at_6s
    core = sup.core_figures(core_run[method]).zmp_error_at_6s
    assert abs(ours - core) <= TOL_M, f"{method}: FMU {ours * 1e3:.4f} mm vs core {core * 1e3:.4f} mm"


# The CSV's columns that are the FMU's outputs of the same name, and how closely they must agree
# at every sample (the CSV prints 12 significant digits or decimals; the FMU's clock adds up its
# steps where the simulation multiplies, which moves the internal reference by rounding only).
# ee_x, ee_z and ee_error are not compared: the CSV's are those of the commanded joints at the end
# of the step, the FMU's those of the measured joints (ideal servos: one step behind).
SAME_SIGNALS = {name: 1e-9 for name in (
    "q_cmd_1", "q_cmd_2", "q_cmd_3", "qd_cmd_1", "qd_cmd_2", "qd_cmd_3",
    "ee_x_des", "ee_z_des", "x_zmp", "zmp_target", "xi", "sigma_min")}


@pytest.mark.parametrize("method", list(sup.MODES))
def test_trajectories_match_core_at_every_step(method, fmu_runs, core_run):
    """Stronger than the figures: every signal both name agrees at every sample."""
    ours, core = fmu_runs[method], core_run[method]
    assert len(ours["t"]) == len(core["t"]), (len(ours["t"]), len(core["t"]))
    worst_t = max(abs(a - b) for a, b in zip(ours["t"], core["t"]))
    assert worst_t < 1e-9, f"time grids differ by {worst_t}"
    for name, tol in SAME_SIGNALS.items():
        worst = max(abs(a - b) for a, b in zip(ours[name], core[name]))
        assert worst <= tol, f"{method}: {name} differs by up to {worst:.3g}"
    # and the status bits exactly
    differ = [t for t, a, b in zip(core["t"], ours["controller_status"], core["controller_status"])
              if int(a) != int(b)]
    assert differ == [], f"{method}: controller_status differs at t = {differ[:10]}"


@pytest.mark.parametrize("mode", [0, 1, 2])
def test_simulate_fmu_default_experiment(controller_fmu, mode):
    """simulate_fmu's own loop (default experiment, fmpy's validation on) runs
    every mode open loop and every output stays finite."""
    result = simulate_fmu(controller_fmu, start_values={"mode": mode}, stop_time=1.0,
                          output_interval=0.01)
    assert len(result) > 50
    for name in result.dtype.names:
        assert all(math.isfinite(float(x)) for x in result[name]), f"{name} not finite (mode {mode})"


def test_simulate_fmu_reference(reference_fmu):
    """The harness itself: fmpy runs the trivial reference FMU."""
    result = simulate_fmu(reference_fmu, stop_time=0.1, output_interval=0.001)
    assert len(result) == 101
