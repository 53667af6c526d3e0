"""The sweeps (cosim/uvms_cosim/sweep, docs/sweeps.md): a spec refused with its field named,
the plans deterministic and shaped as asked, and the engine on Dask giving the same table
whatever the number of workers, after a resume and after a worker killed mid-batch.

The runs are Section IV (6 s) at a 5 ms step: about 0.1 s a case of two runs.
"""
import copy
import dataclasses
import io
import math
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "cosim"))

from uvms_cosim import __main__ as cli_main, paper, scenarios as sc  # noqa: E402
from uvms_cosim.sweep import engine, plan, run_case as rc, spec as sp, table  # noqa: E402
from uvms_cosim.sweep.distributions import LogNormal, Normal, Interval  # noqa: E402
from uvms_cosim.sweep.errors import SpecError  # noqa: E402
from uvms_cosim.sweep.variables import Catalog  # noqa: E402

from sweep_faults import CrashOnce  # noqa: E402


@pytest.fixture(scope="module")
def catalog(controller_fmu, plant_fmu):
    return Catalog.from_fmus(controller_fmu, plant_fmu)


def base():
    """A valid spec: Section IV PI and RR, the floater's mass drawn, a grid of two dampings."""
    return {
        "sweep": {"seed": 7, "n": 10, "sampling": "lhs", "step": 0.005},
        "scenarios": [{"scenario": "section_iv", "methods": ["PI", "RR"],
                       "claims": ["iv_tracking", "iv_zmp_rr", "iv_pitch"]}],
        "parameters": {
            "controller": {"kappa": 20.0},
            "plant": {"floater_mass": {"dist": "uniform", "low": 4.0, "high": 6.0},
                      "floater_displacement": {"follows": "plant.floater_mass",
                                               "scale": 0.001, "offset": 0.0035},
                      "linear_damping_pitch": {"grid": [5.0, 15.0]}}},
    }


def with_(path, value, spec=None):
    """`spec` (default: base()) with the value at the dotted `path` set (None: removed)."""
    out = copy.deepcopy(base() if spec is None else spec)
    keys = path.split(".")
    t = out
    for k in keys[:-1]:
        t = t[int(k)] if isinstance(t, list) else t.setdefault(k, {})
    if value is None:
        del t[keys[-1]]
    elif isinstance(t, list):
        t[int(keys[-1])] = value
    else:
        t[keys[-1]] = value
    return out


def test_the_base_spec_parses(catalog):
    s = sp.parse(base(), catalog)
    assert s.n == 10 and s.sampling == "lhs" and s.step == 0.005
    assert [p.name for p in s.parameters] == ["controller.kappa", "plant.floater_mass",
                                              "plant.floater_displacement",
                                              "plant.linear_damping_pitch"]
    assert isinstance(s.parameter("plant.floater_mass"), sp.Drawn)
    assert s.parameter("plant.floater_displacement") == sp.Derived(
        "plant.floater_displacement", "plant.floater_mass", 0.001, 0.0035)


NORMAL_WITHOUT_SIGMA = {"dist": "normal", "mean": 5.0}
REFUSED = [
    # (what, the path set, its value, the field the error names)
    ("unknown scenario", "scenarios.0.scenario", "section_v", "scenarios[0].scenario"),
    ("unknown method", "scenarios.0.methods", ["PI", "QP"], "scenarios[0].methods[1]"),
    ("method of the other scenario", "scenarios.0.methods", ["pitch_feedback"],
     "scenarios[0].methods[0]"),
    ("unknown plant option", "scenarios.0.damping", 1.3, "scenarios[0].damping"),
    ("plant option not a boolean", "scenarios.0.realistic", "yes", "scenarios[0].realistic"),
    ("unknown sampling", "sweep.sampling", "halton", "sweep.sampling"),
    ("unknown FMU variable", "parameters.plant.floater_mas", 5.0, "parameters.plant.floater_mas"),
    ("an output, not a parameter", "parameters.plant.pitch_true", 0.0,
     "parameters.plant.pitch_true"),
    ("an input, not a parameter", "parameters.controller.pitch_ref", 0.0,
     "parameters.controller.pitch_ref"),
    ("the law is the scenario's", "parameters.controller.mode", 1, "parameters.controller.mode"),
    ("unknown FMU", "parameters.thruster.kp", 1.0, "parameters.thruster"),
    ("normal without sigma", "parameters.plant.floater_mass", NORMAL_WITHOUT_SIGMA,
     "parameters.plant.floater_mass.sigma"),
    ("uniform without high", "parameters.plant.floater_mass", {"dist": "uniform", "low": 4.0},
     "parameters.plant.floater_mass.high"),
    ("uniform with a mean", "parameters.plant.floater_mass",
     {"dist": "uniform", "low": 4.0, "high": 6.0, "mean": 5.0},
     "parameters.plant.floater_mass.mean"),
    ("unknown distribution", "parameters.plant.floater_mass", {"dist": "gamma", "k": 2.0},
     "parameters.plant.floater_mass.dist"),
    ("low above high", "parameters.plant.floater_mass", {"dist": "uniform", "low": 6.0, "high": 4.0},
     "parameters.plant.floater_mass.high"),
    ("sigma not positive", "parameters.plant.floater_mass",
     {"dist": "normal", "mean": 5.0, "sigma": 0.0}, "parameters.plant.floater_mass.sigma"),
    ("a draw of an Integer", "parameters.plant.imu_seed", {"dist": "uniform", "low": 0, "high": 9},
     "parameters.plant.imu_seed.dist"),
    ("grid outside the declared range", "parameters.plant.quantise", {"grid": [0, 2]},
     "parameters.plant.quantise.grid[1]"),
    ("fixed outside the declared range", "parameters.controller.trajectory_frame", 3,
     "parameters.controller.trajectory_frame"),
    ("Integer given a float", "parameters.plant.thruster_enabled", 0.5,
     "parameters.plant.thruster_enabled"),
    ("an empty grid", "parameters.plant.linear_damping_pitch", {"grid": []},
     "parameters.plant.linear_damping_pitch.grid"),
    ("n zero", "sweep.n", 0, "sweep.n"),
    ("n not an integer", "sweep.n", 2.5, "sweep.n"),
    ("n a boolean", "sweep.n", True, "sweep.n"),
    ("no seed", "sweep.seed", None, "sweep.seed"),
    ("Sobol n not a power of two", "sweep.sampling", "sobol", "sweep.n"),
    ("a step that does not divide 6 s", "sweep.step", 0.0007, "sweep.step"),
    ("unknown claim", "scenarios.0.claims", ["iv_posture"], "scenarios[0].claims[0]"),
    ("a V.2 claim on Section IV", "scenarios.0.claims", ["iv_pitch", "v2_RR_depth"],
     "scenarios[0].claims[1]"),
    ("unknown metric", "sweep.metrics", ["ee_error_max", "ee_error_mean"], "sweep.metrics[1]"),
    ("follows an unknown parameter", "parameters.plant.floater_displacement",
     {"follows": "plant.floater_weight"}, "parameters.plant.floater_displacement.follows"),
    ("follows a tied parameter", "parameters.plant.metacentric_radius",
     {"follows": "plant.floater_displacement"}, "parameters.plant.metacentric_radius.follows"),
    ("no scale and a zero default", "parameters.plant.imu_rate_noise_std",
     {"follows": "plant.imu_pitch_noise_std"}, "parameters.plant.imu_rate_noise_std.scale"),
    ("unknown section", "sweeps", {"n": 3}, "sweeps"),
]


@pytest.mark.parametrize("what,path,value,field", REFUSED, ids=[r[0] for r in REFUSED])
def test_a_bad_spec_is_refused_naming_the_field(catalog, what, path, value, field):
    spec = with_(path, value)
    if what == "no scale and a zero default":
        spec["parameters"]["plant"]["imu_pitch_noise_std"] = 1e-3
    with pytest.raises(SpecError) as e:
        sp.parse(spec, catalog)
    assert e.value.field == field, str(e.value)
    assert str(e.value).startswith(field + ": ")


def test_the_error_reads_as_the_issue_asks(catalog):
    with pytest.raises(SpecError, match=r"^parameters\.plant\.floater_mass\.sigma: normal "
                                        r"needs sigma$"):
        sp.parse(with_("parameters.plant.floater_mass", NORMAL_WITHOUT_SIGMA), catalog)


def test_a_claim_needs_its_runs_and_its_thruster(catalog):
    rr_only = with_("scenarios.0.methods", ["RR"])
    with pytest.raises(SpecError, match=r"scenarios\[0\]\.claims\[2\]: iv_pitch needs the runs "
                                        "PI, RR: add PI"):
        sp.parse(rr_only, catalog)
    with pytest.raises(SpecError, match=r"scenarios\[0\]\.claims\[0\]: iv_thruster is judged "
                                        "with the thruster on"):
        sp.parse(with_("scenarios.0.claims", ["iv_thruster"]), catalog)
    thruster_on = with_("scenarios.0.thruster", True, with_("scenarios.0.claims", ["iv_thruster"]))
    assert sp.parse(thruster_on, catalog).scenarios[0].claims == ("iv_thruster",)


def test_a_range_outside_a_declared_min_max_is_refused(catalog):
    """The FMUs declare bounds on their Integer parameters only; a Real one with bounds (as a
    modelDescription may declare) is checked on the uniform's ends and the truncation."""
    plant = dict(catalog.plant)
    plant["floater_mass"] = dataclasses.replace(plant["floater_mass"], min=1.0, max=10.0)
    bounded = Catalog(catalog.controller, plant)
    cases = [({"dist": "uniform", "low": 0.5, "high": 6.0}, "parameters.plant.floater_mass.low"),
             ({"dist": "uniform", "low": 4.0, "high": 12.0}, "parameters.plant.floater_mass.high"),
             ({"dist": "normal", "mean": 5.0, "sigma": 1.0},
              "parameters.plant.floater_mass.truncate"),
             ({"dist": "normal", "mean": 5.0, "sigma": 1.0, "truncate": [0.5, 9.0]},
              "parameters.plant.floater_mass.truncate"),
             ({"grid": [2.0, 11.0]}, "parameters.plant.floater_mass.grid[1]")]
    for value, field in cases:
        with pytest.raises(SpecError) as e:
            sp.parse(with_("parameters.plant.floater_mass", value), bounded)
        assert e.value.field == field, str(e.value)
    ok = {"dist": "normal", "mean": 5.0, "sigma": 1.0, "truncate": [2.0, 9.0]}
    sp.parse(with_("parameters.plant.floater_mass", ok), bounded)
    # a tie whose image leaves the derived variable's range
    plant["floater_displacement"] = dataclasses.replace(plant["floater_displacement"], max=0.009)
    with pytest.raises(SpecError) as e:
        sp.parse(base(), Catalog(catalog.controller, plant))
    assert e.value.field == "parameters.plant.floater_displacement"


def test_a_refused_spec_runs_nothing(tmp_path, controller_fmu, plant_fmu, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\nseed = 1\n[[scenarios]]\nscenario = "section_iv"\n'
                   'methods = ["RR"]\n[parameters.plant]\nfloater_mass = { dist = "normal", '
                   'mean = 5.0 }\n')
    out = tmp_path / "out"
    rc_ = cli_main.main(["--controller", controller_fmu, "--plant", plant_fmu, "sweep",
                         str(bad), "--out", str(out)])
    assert rc_ == 2
    assert "parameters.plant.floater_mass.sigma: normal needs sigma" in capsys.readouterr().err
    assert not out.exists()


def test_the_shipped_specs(catalog):
    """Both parse at both sizes, their small size is tens of cases, and they draw the same
    plant."""
    specs = {}
    for name in ("plant_uncertainty", "controller_gains"):
        path = ROOT / "sweeps" / f"{name}.toml"
        full = sp.load(str(path), catalog)
        small = sp.load(str(path), catalog, "small")
        assert full.n >= 100
        assert 10 <= len(plan.expand(small)) <= 50
        specs[name] = full
    plant = [[p for p in s.parameters if p.name.startswith("plant.")] for s in specs.values()]
    assert plant[0] == plant[1] and len(plant[0]) >= 10


def test_the_plan_is_deterministic(catalog):
    s = sp.parse(base(), catalog)
    a, b = plan.table(s, plan.expand(s)), plan.table(s, plan.expand(s))
    assert a.equals(b)
    other = plan.table(dataclasses.replace(s, seed=8), plan.expand(dataclasses.replace(s, seed=8)))
    assert a.column("plant.floater_mass") != other.column("plant.floater_mass")
    assert a.column("seed") != other.column("seed")
    ids = a.column("case_id").to_pylist()
    assert ids == sorted(ids) and len(set(ids)) == len(ids)


def test_the_grid_is_the_product_and_draws_are_shared(catalog):
    spec = with_("parameters.controller.kappa", {"grid": [10.0, 20.0, 40.0]})
    spec["scenarios"].append({"scenario": "section_iv", "methods": ["RR"], "realistic": True})
    s = sp.parse(with_("sweep.n", 2, spec), catalog)
    cases = plan.expand(s)
    assert len(cases) == 2 * 3 * 2 * 2  # draws x kappa x damping x scenario entries
    combos = {(c["sample"], c["controller.kappa"], c["plant.linear_damping_pitch"],
               c["scenario_index"]) for c in cases}
    assert len(combos) == len(cases)
    for c in cases:  # every grid point and entry sees draw i's value and seed
        first = cases[c["sample"] * 12]
        assert (c["plant.floater_mass"], c["seed"]) == (first["plant.floater_mass"], first["seed"])
        assert c["plant.floater_displacement"] == 0.001 * c["plant.floater_mass"] + 0.0035


def test_latin_hypercube_stratifies_every_marginal(catalog):
    spec = with_("sweep.n", 16)
    spec["parameters"]["plant"]["metacentric_radius"] = {"dist": "loguniform", "low": 0.1,
                                                         "high": 0.45}
    spec["parameters"]["plant"]["imu_pitch_bias"] = {"dist": "normal", "mean": 0.0,
                                                     "sigma": 0.01}
    s = sp.parse(spec, catalog)
    u = plan.unit_samples(s)
    assert u.shape == (16, 3)
    for j in range(3):
        assert sorted(np.floor(u[:, j] * 16).astype(int)) == list(range(16))
    d = plan.draws(s)  # the same strata after the inverse CDFs
    strata = np.floor(stats.norm(0.0, 0.01).cdf(d["plant.imu_pitch_bias"]) * 16).astype(int)
    assert sorted(strata) == list(range(16))
    m = d["plant.floater_mass"]
    assert sorted(np.floor((m - 4.0) / 2.0 * 16).astype(int)) == list(range(16))
    sobol = sp.parse(with_("sweep.sampling", "sobol", spec), catalog)
    assert plan.unit_samples(sobol).shape == (16, 3)
    assert np.array_equal(plan.unit_samples(sobol), plan.unit_samples(sobol))


@pytest.mark.parametrize("dist,frozen", [
    (Normal(0.0, 1.0, Interval(1.0, 3.0)), stats.truncnorm(1.0, 3.0)),
    (Normal(2.0, 0.5, Interval(-1.0, 1.9)), stats.truncnorm(-6.0, -0.2, loc=2.0, scale=0.5)),
    (LogNormal(0.26, 0.5, Interval(0.1, 0.2)), None),
])
def test_truncation_by_inverse_cdf_stays_in_range(dist, frozen):
    u = np.random.default_rng(3).random(2000)
    x = dist.ppf(np.concatenate([u, [0.0, 1.0 - 1e-16, 0.5]]))
    t = dist.truncate
    assert np.all((x >= t.low) & (x <= t.high))
    if frozen is not None:  # and it is the truncated distribution
        assert stats.kstest(x[:2000], frozen.cdf).pvalue > 0.01


# The engine: a 20-case sweep (10 draws x 2 dampings, Section IV PI and RR at 5 ms).

@pytest.fixture(scope="module")
def spec20(catalog):
    return sp.parse(base(), catalog)


@pytest.fixture(scope="module")
def reference(spec20, controller_fmu, plant_fmu, tmp_path_factory):
    """The 20 cases on a 1-worker LocalCluster, in batches of 3."""
    out = tmp_path_factory.mktemp("sweep_one_worker")
    o = engine.run(spec20, controller_fmu, plant_fmu, out, workers=1, batch_size=3)
    assert o.complete and o.ran == 7 and o.table.num_rows == 20
    return o.table


@pytest.fixture(scope="module")
def cluster():
    """A 2-worker LocalCluster the engine reaches by its address, as with --scheduler."""
    from dask.distributed import LocalCluster
    import logging
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as c:
        yield c.scheduler_address


def ipc_bytes(t: pa.Table) -> bytes:
    """The table less its wall times, as Arrow IPC bytes: equal bytes, equal content bit for
    bit (NaN payloads included)."""
    sink = io.BytesIO()
    t = table.without_wall_time(t).combine_chunks()
    with pa.ipc.new_stream(sink, t.schema) as w:
        w.write_table(t)
    return sink.getvalue()


def test_the_reference_run(reference, spec20):
    assert reference.schema == table.schema(spec20)
    assert reference.column("error").null_count == 20
    assert all(reference.column("claim.iv_pitch").to_pylist())
    assert all(w > 0 for w in reference.column("wall_time").to_pylist())


def test_two_workers_give_the_same_table(reference, spec20, controller_fmu, plant_fmu, tmp_path):
    o = engine.run(spec20, controller_fmu, plant_fmu, tmp_path, workers=2, batch_size=4)
    assert o.ran == 5
    assert ipc_bytes(o.table) == ipc_bytes(reference)
    on_disk = pq.read_table(tmp_path / engine.RESULTS)
    assert ipc_bytes(on_disk) == ipc_bytes(reference)


def test_resume_runs_only_the_missing_batches(reference, spec20, controller_fmu, plant_fmu,
                                              cluster, tmp_path):
    first = engine.run(spec20, controller_fmu, plant_fmu, tmp_path, scheduler=cluster,
                       batch_size=4, limit=2)
    assert not first.complete and first.ran == 2
    parts = sorted((tmp_path / engine.PARTS).glob("*.parquet"))
    assert len(parts) == 2
    stamps = {p: p.stat().st_mtime_ns for p in parts}
    second = engine.run(spec20, controller_fmu, plant_fmu, tmp_path, scheduler=cluster)
    assert (second.ran, second.skipped) == (3, 2)
    assert {p: p.stat().st_mtime_ns for p in parts} == stamps  # not run again
    ids = second.table.column("case_id").to_pylist()
    assert len(ids) == len(set(ids)) == 20
    assert ipc_bytes(second.table) == ipc_bytes(reference)
    with pytest.raises(engine.SweepError, match="batch size 4, not 3"):
        engine.run(spec20, controller_fmu, plant_fmu, tmp_path, batch_size=3)
    with pytest.raises(engine.SweepError, match="another sweep"):
        engine.run(dataclasses.replace(spec20, seed=8), controller_fmu, plant_fmu, tmp_path)


def test_a_worker_killed_mid_batch_loses_and_doubles_nothing(reference, spec20, controller_fmu,
                                                              plant_fmu, cluster, tmp_path):
    ids = reference.column("case_id").to_pylist()
    marker = tmp_path / "killed"
    out = tmp_path / "out"
    hook = CrashOnce(str(marker), ids[9])  # the second case of the third batch of 4
    o = engine.run(spec20, controller_fmu, plant_fmu, out, scheduler=cluster, batch_size=4,
                   before_case=hook)
    assert marker.is_file(), "the hook did not kill a worker"
    assert o.complete and o.table.column("case_id").to_pylist() == ids
    assert ipc_bytes(o.table) == ipc_bytes(reference)
    assert not list((out / engine.PARTS).glob(".*"))  # no part left half-written


def test_the_command_runs_a_sweep(reference, controller_fmu, plant_fmu, cluster, tmp_path,
                                  capsys):
    import tomli_w
    spec = tmp_path / "spec.toml"
    spec.write_text(tomli_w.dumps(base()))
    out = tmp_path / "out"
    argv = ["--controller", controller_fmu, "--plant", plant_fmu, "sweep", str(spec),
            "--out", str(out), "--scheduler", cluster, "--batch-size", "10"]
    assert cli_main.main(argv) == 0
    printed = capsys.readouterr()
    assert "20 cases, 0 failed to run" in printed.out
    assert "iv_pitch: holds in 20 of 20" in printed.out
    assert "sweep: 2/2 batches, 20/20 cases" in printed.err
    assert ipc_bytes(pq.read_table(out / engine.RESULTS)) == ipc_bytes(reference)
    assert cli_main.main(argv) == 0  # again: everything is there, nothing runs
    assert "ran 0 batches, 2 already done" in capsys.readouterr().out


def test_one_case_alone_reproduces_its_row(reference, spec20, controller_fmu, plant_fmu):
    row = reference.slice(13, 1).to_pylist()[0]
    case = next(c for c in plan.expand(spec20) if c["case_id"] == row["case_id"])
    alone = rc.run_case(case, rc.Context(controller_fmu, plant_fmu, spec20))
    for k, v in row.items():
        if k != "wall_time":
            assert alone.get(k) == v or (isinstance(v, float) and math.isnan(v)
                                         and math.isnan(alone[k])), k


def test_a_nominal_case_has_the_papers_figures(catalog, controller_fmu, plant_fmu):
    """The sweep's metrics and claims are the paper command's: the nominal Section IV case at
    1 ms against paper.run_case and paper.judge."""
    spec = {"sweep": {"seed": 1}, "scenarios": [{"scenario": "section_iv",
                                                 "methods": ["PI", "RR"]}]}
    s = sp.parse(spec, catalog)
    (case,) = plan.expand(s)
    row = rc.run_case(case, rc.Context(controller_fmu, plant_fmu, s))
    figures = {}
    for m in ("PI", "RR"):
        _, figures[m] = paper.run_case(paper.Case("section_iv", m, sc.Plant()), controller_fmu,
                                       plant_fmu)
        assert row[f"section_iv.{m}.ee_error_max"] == figures[m]["ee_error_max"]
        assert row[f"section_iv.{m}.pitch_peak_from_1s"] == figures[m]["pitch_peak_from_1s"]
        assert (row[f"section_iv.{m}.status_share_from_1s.speed_or_acceleration_limit"]
                == figures[m]["status_share_from_1s"]["speed_or_acceleration_limit"])
    for c in s.scenarios[0].claims:
        assert row[f"claim.{c}"] == paper.judge(c, figures, False), c
    assert row["error"] is None


def test_a_failing_case_is_a_row_with_its_error(catalog, controller_fmu, plant_fmu):
    """An FMU that refuses the case's parameters: the row says why, its claims are false."""
    spec = with_("parameters.plant.floater_mass", -1.0, with_("sweep.n", 1))
    s = sp.parse(spec, catalog)
    ctx = rc.Context(controller_fmu, plant_fmu, s)
    row = rc.run_case(plan.expand(s)[0], ctx)
    assert "floater_mass" in row["error"] and "must be positive" in row["error"]
    assert row["claim.iv_pitch"] is False
    assert table.to_table([row], table.schema(s)).num_rows == 1
    # the message does not depend on what the process ran before (no instance serials)
    assert rc.run_case(plan.expand(s)[0], ctx)["error"] == row["error"]
