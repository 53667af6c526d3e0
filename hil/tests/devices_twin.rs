//! End to end against the digital twin (hil/twin, `python -m uvms_twin`): the twin started on
//! its pseudo-terminals with a fake sysfs tree, then `uvms-hil check --ping` (reads only) and
//! `uvms-hil run` for 2 s at 200 Hz with hil/config/twin.toml, the ports from the twin's ports
//! file; the same run with `servos.present` reading Present Velocity and Current, the logged
//! velocity checked against the logged position's difference quotient. Skipped (with a note)
//! when the venv's python, the twin or the plant FMU is missing.

mod devices_support;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use devices_support::{find_fmu, workspace_root};

/// The twin tests one at a time: each is a Python twin and a real-time runner, on what may be a
/// two-core machine.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

struct Twin(Child);

impl Drop for Twin {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn prerequisites() -> Option<(PathBuf, PathBuf, PathBuf)> {
    let root = workspace_root();
    let python = root.join(".venv/bin/python");
    let twin = root.join("hil/twin");
    let plant = find_fmu("UvmsFloaterPlant.fmu");
    let controller = find_fmu("UvmsZmpController.fmu");
    match (
        python.is_file(),
        twin.join("uvms_twin/__main__.py").is_file(),
        plant,
        controller,
    ) {
        (true, true, Some(p), Some(c)) => Some((python, p, c)),
        _ => {
            let msg = format!(
                "needs {}, hil/twin/uvms_twin and target/fmu/*.fmu (cargo xtask fmu)",
                python.display()
            );
            // under CI the test command makes all of them first: missing is a failure
            if std::env::var_os("CI").is_some_and(|v| !v.is_empty() && v != "false") {
                panic!("{msg}");
            }
            eprintln!("skipped: {msg}");
            None
        }
    }
}

/// Starts the twin with `extra` arguments in `dir`; returns it and its ports file, once written.
fn start_twin(python: &Path, plant: &Path, dir: &Path, extra: &[&str]) -> (Twin, PathBuf) {
    let root = workspace_root();
    let ports = dir.join("ports.toml");
    let child = Command::new(python)
        .args(["-m", "uvms_twin", "--quiet", "--plant"])
        .arg(plant)
        .arg("--ports-file")
        .arg(&ports)
        .arg("--sysfs-root")
        .arg(dir.join("sys"))
        .args([
            "--step",
            "0.005",
            "--plant-param",
            "q_init_1=0.1375",
            "--plant-param",
            "q_init_2=-1.429283110697596",
            "--plant-param",
            "q_init_3=2.2885074460962604",
        ])
        .args(extra)
        .current_dir(root.join("hil/twin"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the twin");
    let mut twin = Twin(child);
    let t0 = Instant::now();
    while !ports.is_file() {
        if let Ok(Some(status)) = twin.0.try_wait() {
            let mut err = String::new();
            if let Some(mut e) = twin.0.stderr.take() {
                use std::io::Read;
                let _ = e.read_to_string(&mut err);
            }
            panic!("the twin exited ({status}): {err}");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no ports file from the twin"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    (twin, ports)
}

/// hil/config/twin.toml as shipped, but tolerant of a loaded machine (the twin is Python on a
/// shared CI box): more missed replies in a row and an older IMU sample before a fault.
fn tolerant_config(dir: &Path) -> PathBuf {
    let shipped = std::fs::read_to_string(workspace_root().join("hil/config/twin.toml")).unwrap();
    let tolerant = shipped
        .replace("\nmax_missed = 5 ", "\nmax_missed = 40 ")
        .replace("\nmax_age_ms = 50.0 ", "\nmax_age_ms = 200.0 ");
    assert_ne!(tolerant, shipped);
    let config = dir.join("twin.toml");
    std::fs::write(&config, tolerant).unwrap();
    config
}

/// `uvms-hil run` of `config` against the twin's `ports` for 2 s, logging to `log`; must exit 0.
/// Returns its standard output and error.
fn run_two_seconds(config: &Path, controller: &Path, ports: &Path, log: &Path) -> (String, String) {
    let run = Command::new(env!("CARGO_BIN_EXE_uvms-hil"))
        .arg("run")
        .arg("--config")
        .arg(config)
        .arg("--fmu")
        .arg(controller)
        .arg("--ports-file")
        .arg(ports)
        .arg("--log")
        .arg(log)
        .args(["--duration", "2"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&run.stdout).into_owned();
    let err = String::from_utf8_lossy(&run.stderr).into_owned();
    assert_eq!(run.status.code(), Some(0), "{out}{err}");
    (out, err)
}

#[test]
fn two_seconds_at_200_hz_against_the_twin() {
    let Some((python, plant, controller)) = prerequisites() else {
        return;
    };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (_twin, ports) = start_twin(&python, &plant, dir.path(), &[]);
    let config = tolerant_config(dir.path());
    let bin = env!("CARGO_BIN_EXE_uvms-hil");
    let check = Command::new(bin)
        .arg("check")
        .arg("--config")
        .arg(&config)
        .arg("--fmu")
        .arg(&controller)
        .arg("--ports-file")
        .arg(&ports)
        .arg("--ping")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&check.stderr);
    assert_eq!(check.status.code(), Some(0), "{err}");
    assert!(err.contains("latency timer 1 ms"), "{err}");
    assert!(err.contains("every mapped output is there"), "{err}");

    let log = dir.path().join("twin.csv");
    let (out, err) = run_two_seconds(&config, &controller, &ports, &log);
    // real time on a shared machine: a late cycle is an overrun, its deadline skipped
    let number = |after: &str| -> u64 {
        let at = out
            .find(after)
            .unwrap_or_else(|| panic!("{after} in {out}"))
            + after.len();
        out[at..]
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let (cycles, overruns) = (number("cycles "), number("overruns "));
    assert!(out.contains("ending: finished"), "{out}");
    assert!(out.contains("simulated 2.000 s"), "{out}");
    assert!(cycles <= 400 && cycles + overruns >= 400, "{out}");
    assert!(overruns <= 40, "{out}");
    assert!(
        out.contains(&format!(
            "servo bus: {} Sync Reads, {} Sync Writes",
            cycles + 2,
            cycles + 2
        )),
        "{out}"
    );
    assert!(err.contains(": configured (GoToConfig"), "{err}");
    assert!(err.contains("torque on, the first goals sent"), "{err}");
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len() as u64, cycles);
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (q1, cmd1, age) = (col("q_meas_1"), col("q_cmd_1"), col("imu_age_s"));
    for r in &rows {
        assert!(r[q1].is_finite() && r[col("pitch")].is_finite());
        assert!(r[age] < 0.2, "imu age {}", r[age]);
    }
    // the twin's joint follows the controller's command (one cycle late, a servo's lag)
    let last = &rows[rows.len() - 1];
    assert!(
        (last[q1] - last[cmd1]).abs() < 0.05,
        "{} vs {}",
        last[q1],
        last[cmd1]
    );
}

#[test]
fn the_twins_faults_refused_or_stopped() {
    let Some((python, plant, controller)) = prerequisites() else {
        return;
    };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (_twin, ports) = start_twin(
        &python,
        &plant,
        dir.path(),
        &[
            "--fault",
            "latency_timer=16,port=servo",
            "--fault",
            "hw_error=2,after=0.5",
        ],
    );
    let config = tolerant_config(dir.path());
    let bin = env!("CARGO_BIN_EXE_uvms-hil");
    let run = |extra: &[&str]| {
        Command::new(bin)
            .arg("run")
            .arg("--config")
            .arg(&config)
            .arg("--fmu")
            .arg(&controller)
            .arg("--ports-file")
            .arg(&ports)
            .arg("--log")
            .arg(dir.path().join("fault.csv"))
            .args(["--duration", "2"])
            .args(extra)
            .output()
            .unwrap()
    };
    // the twin's fake sysfs says 16 ms: refused before anything is sent
    let o = run(&[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("latency timer is 16 ms"), "{err}");
    assert!(err.contains("echo 1 | sudo tee "), "{err}");
    // with "warn" it runs, until servo 2's overload at plant time 0.5 s: a fault, exit 1
    let warned = std::fs::read_to_string(&config)
        .unwrap()
        .replace("latency_timer = \"refuse\"", "latency_timer = \"warn\"")
        .replace("# turnaround_us = 1000 ", "turnaround_us = 0 ");
    std::fs::write(&config, warned).unwrap();
    let o = run(&[]);
    let err = String::from_utf8_lossy(&o.stderr);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert!(
        err.contains("warning: the USB-serial latency timer is 16 ms"),
        "{err}"
    );
    assert!(
        err.contains("safe stop after a fault: servo 2 (id 2): hardware error: Overload Error"),
        "{err}"
    );
    assert!(
        err.contains("stop: holding the last goals with the torque on for 1 s"),
        "{err}"
    );
}

#[test]
fn velocity_and_current_against_the_twin() {
    let Some((python, plant, controller)) = prerequisites() else {
        return;
    };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (_twin, ports) = start_twin(&python, &plant, dir.path(), &[]);
    let config = tolerant_config(dir.path());
    let text = std::fs::read_to_string(&config).unwrap();
    let with = text.replace(
        "\npresent = [\"position\"] ",
        "\npresent = [\"position\", \"velocity\", \"current\"] ",
    );
    assert_ne!(with, text);
    std::fs::write(&config, with).unwrap();
    let log = dir.path().join("present.csv");
    let (out, err) = run_two_seconds(&config, &controller, &ports, &log);
    assert!(
        err.contains(
            "bus budget: 3 servos, Fast Sync Read of the cycle block (15 bytes at 224: health, Realtime Tick, Present Current..Present Position) + Sync Write: 111 bytes per cycle"
        ),
        "{err}"
    );
    assert!(out.contains("ending: finished"), "{out}");

    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("{name} in {header:?}"))
    };
    let missed = col("bus_missed");
    assert!(rows.len() > 300, "{} rows", rows.len());

    // The twin steps its plant once per Sync Write of Goal Position (lock-step, --step 0.005),
    // and every row is one read then one write: consecutive rows are h = 5 ms of plant time
    // apart whatever the runner's wall clock did (an overrun skips deadlines, not steps).
    //
    // Over a window of m rows, the position's difference quotient (q_{k+m} - q_k) / (m h)
    // and the trapezoidal mean of the logged velocities differ by at most:
    // - the trapezoid's error: per step |integral - trapezoid| <= a_max h^2 / 4 for a rate
    //   whose derivative is within a_max (the plant's servo clamps its acceleration to
    //   servo_acceleration_limit = 20 rad/s^2), so a_max h / 4 = 0.025 rad/s on the mean;
    // - Present Velocity's rounding to 0.229 rpm = 0.0240 rad/s: 0.012 rad/s;
    // - Present Position's rounding to 1 tick = 2 pi / 4096 = 1.53 mrad, half at each end:
    //   1 tick / (m h) = 0.0153 rad/s at m = 20.
    // That is 0.052 rad/s; 0.06 is the bound. A twin without the velocity (0), a runner that
    // drops the direction or reads the wrong bytes, or one plant step per row too many or too
    // few breaks it by far more while the arm moves (up to 4 rad/s).
    const H: f64 = 0.005;
    const M: usize = 20;
    const BOUND: f64 = 0.06;
    let mut compared = 0;
    let mut fastest: f64 = 0.0;
    for j in 1..=3 {
        let (q, qd, amps) = (
            col(&format!("q_meas_{j}")),
            col(&format!("joint_{j}_velocity")),
            col(&format!("joint_{j}_current")),
        );
        let mut nonzero = 0;
        for r in &rows {
            assert!(r[qd].is_finite(), "{r:?}");
            // The twin's Present Current is the plant's tau_j over the torque constant, in
            // units of 2.69 mA: the runner's amperes are whole units, and the arm holding
            // itself in water against gravity and buoyancy needs a torque at joints 1 and 2
            let units = r[amps] / 2.69e-3;
            assert!(
                r[amps].is_finite() && (units - units.round()).abs() < 1e-6,
                "joint {j}: {} A is not a whole number of 2.69 mA units",
                r[amps]
            );
            nonzero += usize::from(r[amps] != 0.0);
        }
        if j < 3 {
            assert!(
                nonzero > rows.len() / 2,
                "joint {j}: {nonzero} of {} rows with a current",
                rows.len()
            );
        }
        for k in 1..rows.len() - M {
            // every reply of the window fresh (a missed one keeps the last values)
            if rows[k + M][missed] != rows[k - 1][missed] {
                continue;
            }
            let dq = (rows[k + M][q] - rows[k][q]) / (M as f64 * H);
            let trapezoid = (0.5 * rows[k][qd]
                + rows[k + 1..k + M].iter().map(|r| r[qd]).sum::<f64>()
                + 0.5 * rows[k + M][qd])
                / M as f64;
            assert!(
                (dq - trapezoid).abs() <= BOUND,
                "joint {j}, rows {k}..{}: position difference {dq} rad/s, logged velocity {trapezoid} rad/s",
                k + M
            );
            compared += 1;
            fastest = fastest.max(trapezoid.abs());
        }
    }
    assert!(compared > 3 * 200, "{compared} windows compared");
    // the controller moves the arm in these 2 s: the comparison is not of zeros
    assert!(fastest > 0.2, "the fastest joint {fastest} rad/s");
}
