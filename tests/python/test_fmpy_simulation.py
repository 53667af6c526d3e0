"""fmpy's simulate_fmu runs the controller FMU closed loop with ideal servos
(q_meas fed back from q_cmd every step) in PI and RR mode and reproduces the
core library's section IV figures, computed from the Rust simulation's CSV by
the same function, within 0.1 mm (and the zero crossing within one step)."""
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
        q0 = [core[f"q_{i}"][0] for i in (1, 2, 3)]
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


@pytest.mark.parametrize("method", list(sup.MODES))
def test_trajectories_match_core_at_every_step(method, fmu_runs, core_run):
    """Stronger than the figures: x_zmp and the commanded joints agree at every sample."""
    ours, core = fmu_runs[method], core_run[method]
    assert len(ours["t"]) == len(core["t"]), (len(ours["t"]), len(core["t"]))
    worst_t = max(abs(a - b) for a, b in zip(ours["t"], core["t"]))
    assert worst_t < 1e-9, f"time grids differ by {worst_t}"
    worst_zmp = max(abs(a - b) for a, b in zip(ours["x_zmp"], core["x_zmp"]))
    assert worst_zmp <= TOL_M, f"{method}: x_zmp differs by up to {worst_zmp * 1e3:.4f} mm"
    for i in (1, 2, 3):
        worst_q = max(abs(a - b) for a, b in zip(ours[f"q_cmd_{i}"], core[f"q_{i}"]))
        assert worst_q <= 1e-4, f"{method}: q_cmd_{i} differs by up to {worst_q:.3g} rad"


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
