//! `uvms-hil run` and `uvms-hil check` on the command line: every refusal before anything
//! moves is exit 2 with one line naming the file, variable or port (a port that does not
//! exist or is busy, an unknown device key, a missing FMU, a wrong GUID, a mapped variable the
//! FMU lacks); `check --ping` against the fakes reads only; `--help` explains every option.

mod devices_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use devices_support::{capture, Event, Rig, Setup};
use uvms_hil::devices::Testbed;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_uvms-hil")
}

fn hil(args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .output()
        .expect("run uvms-hil")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The refusal: exit 2 and exactly one line on stderr, containing `what`.
fn refused(o: &Output, what: &str) -> String {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert_eq!(e.trim_end().lines().count(), 1, "one line: {e}");
    assert!(e.contains(what), "{what} not in: {e}");
    e
}

fn write_config(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("hil.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn fmu() -> String {
    devices_support::controller_fmu().display().to_string()
}

#[test]
fn a_port_that_does_not_exist_is_refused_naming_it() {
    let rig = Rig::new();
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(
        dir.path(),
        &Setup::default().toml(rig.bus.path(), rig.imu.path(), rig.sysfs.path()),
    );
    let c = cfg.to_str().unwrap();
    let f = fmu();
    let o = hil(&[
        "run",
        "--config",
        c,
        "--fmu",
        &f,
        "--servo-port",
        "/dev/ttyNOPE7",
    ]);
    refused(&o, "servo bus: cannot open /dev/ttyNOPE7: no such port");
    let o = hil(&[
        "run",
        "--config",
        c,
        "--fmu",
        &f,
        "--imu-port",
        "/dev/ttyNOPE8",
    ]);
    refused(&o, "imu: cannot open /dev/ttyNOPE8: no such port");
    let o = hil(&[
        "check",
        "--config",
        c,
        "--fmu",
        &f,
        "--ping",
        "--servo-port",
        "/dev/ttyNOPE9",
    ]);
    refused(&o, "/dev/ttyNOPE9");
    std::thread::sleep(Duration::from_millis(30));
    assert!(rig.bus.state.lock().unwrap().log.is_empty(), "nothing sent");
}

#[test]
fn a_busy_port_is_refused_naming_it() {
    let rig = Rig::new();
    let dir = tempfile::tempdir().unwrap();
    let text = Setup::default().toml(rig.bus.path(), rig.imu.path(), rig.sysfs.path());
    let cfg = write_config(dir.path(), &text);
    let config = rig.config(&Setup::default());
    let _holder = Testbed::open(&config, capture().0).unwrap();
    let o = hil(&["run", "--config", cfg.to_str().unwrap(), "--fmu", &fmu()]);
    refused(
        &o,
        &format!("cannot open {}: busy", rig.bus.path().display()),
    );
}

#[test]
fn an_unknown_device_key_is_refused_naming_it() {
    let rig = Rig::new();
    let dir = tempfile::tempdir().unwrap();
    let text = Setup::default()
        .toml(rig.bus.path(), rig.imu.path(), rig.sysfs.path())
        .replace("max_missed = 3", "max_mised = 3");
    let cfg = write_config(dir.path(), &text);
    let o = hil(&["run", "--config", cfg.to_str().unwrap()]);
    let e = refused(&o, "servos.max_mised: unknown field `max_mised`");
    assert!(e.contains("hil.toml"), "{e}");
    let text = Setup::default()
        .toml(rig.bus.path(), rig.imu.path(), rig.sysfs.path())
        .replace("output_hz = 100", "output_hz = 100\nrate = 5");
    let cfg = write_config(dir.path(), &text);
    let o = hil(&["check", "--config", cfg.to_str().unwrap()]);
    refused(&o, "imu.rate: unknown field `rate`");
}

#[test]
fn the_fmu_refusals_name_the_file_or_the_variable() {
    let rig = Rig::new();
    let dir = tempfile::tempdir().unwrap();
    let text = Setup::default().toml(rig.bus.path(), rig.imu.path(), rig.sysfs.path());
    let cfg = write_config(dir.path(), &text);
    let c = cfg.to_str().unwrap();
    let o = hil(&["run", "--config", c, "--fmu", "/nonexistent/Nope.fmu"]);
    refused(&o, "/nonexistent/Nope.fmu");
    let guid = text.replace(
        "[controller.parameters]",
        "guid = \"{not-this-one}\"\n[controller.parameters]",
    );
    let cfg = write_config(dir.path(), &guid);
    let o = hil(&["run", "--config", cfg.to_str().unwrap(), "--fmu", &fmu()]);
    refused(&o, "{not-this-one}");
    let lacks = text.replace(
        "[loop]",
        "[signals]\nq_meas = [\"q_meas_1\", \"q_meas_2\", \"no_such_input\"]\n\n[loop]",
    );
    let cfg = write_config(dir.path(), &lacks);
    let o = hil(&["run", "--config", cfg.to_str().unwrap(), "--fmu", &fmu()]);
    refused(&o, "no_such_input");
    std::thread::sleep(Duration::from_millis(30));
    assert!(
        rig.bus.state.lock().unwrap().log.is_empty(),
        "the FMU is refused before the ports are opened"
    );
}

#[test]
fn check_ping_reads_only_and_run_refuses_a_missing_ports_file() {
    let rig = Rig::new();
    let dir = tempfile::tempdir().unwrap();
    let text = Setup::default().toml(rig.bus.path(), rig.imu.path(), rig.sysfs.path());
    let cfg = write_config(dir.path(), &text);
    let o = hil(&[
        "check",
        "--config",
        cfg.to_str().unwrap(),
        "--fmu",
        &fmu(),
        "--ping",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("the devices answer (nothing was written to them)"),
        "{out}"
    );
    let log = rig.bus.log_after(Duration::from_millis(30));
    assert!(
        log.iter()
            .all(|e| matches!(e, Event::Ping(_) | Event::Read { .. })),
        "{log:?}"
    );
    assert!(rig.imu.state.lock().unwrap().received.is_empty());

    let ports = dir.path().join("no-ports.toml");
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--fmu",
        &fmu(),
        "--ports-file",
        ports.to_str().unwrap(),
    ]);
    refused(&o, "python -m uvms_twin --ports-file");
}

#[test]
fn a_short_run_against_the_fakes() {
    let rig = Rig::new();
    let dir = tempfile::tempdir().unwrap();
    // generous timeouts: the tests share two cores with the fakes and the kernel's pty work
    let text = Setup {
        max_missed: 10,
        ..Setup::default()
    }
    .toml(rig.bus.path(), rig.imu.path(), rig.sysfs.path());
    let cfg = write_config(dir.path(), &text);
    let log = dir.path().join("run.csv");
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--fmu",
        &fmu(),
        "--log",
        log.to_str().unwrap(),
        "--duration",
        "1",
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    // real time: a cycle late on a loaded machine is an overrun, its deadline skipped
    let number = |after: &str| -> usize {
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
    assert!(cycles <= 20 && cycles + overruns >= 20, "{out}");
    assert!(
        out.contains(&format!(
            "servo bus: {} Sync Reads, {} Sync Writes, ",
            cycles + 2,
            cycles + 2
        )),
        "{out}"
    );

    // a fault after the enable: exit 1, the safe stop, the log complete
    let rig2 = Rig::new();
    let text = Setup {
        max_missed: 10,
        on_fault: "torque_off",
        ..Setup::default()
    }
    .toml(rig2.bus.path(), rig2.imu.path(), rig2.sysfs.path());
    let cfg = write_config(dir.path(), &text);
    let state = rig2.bus.state.clone();
    let silencer = std::thread::spawn(move || {
        // once the torque is on, servo 2 goes silent
        for _ in 0..400 {
            std::thread::sleep(Duration::from_millis(5));
            let mut st = state.lock().unwrap();
            if st.servos.iter().all(|s| s.table[64] == 1) {
                st.silent.push(2);
                return;
            }
        }
    });
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--fmu",
        &fmu(),
        "--log",
        log.to_str().unwrap(),
        "--duration",
        "2",
    ]);
    silencer.join().unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("safe stop after a fault: servo 2 (id 2): 10 replies missed or stale in a row"),
        "{e}"
    );
    assert!(e.contains("stop: torque off"), "{e}");
    assert!(rig2.bus.every_servo(|s| s.table[64] == 0));
}

#[test]
fn help_explains_every_option() {
    let o = hil(&["run", "--help"]);
    let h = String::from_utf8_lossy(&o.stdout);
    for opt in [
        "--config",
        "--fmu",
        "--log",
        "--duration",
        "--servo-port",
        "--imu-port",
        "--ports-file",
    ] {
        assert!(h.contains(opt), "{opt} in {h}");
    }
    let o = hil(&["check", "--help"]);
    let h = String::from_utf8_lossy(&o.stdout);
    for opt in [
        "--config",
        "--fmu",
        "--ping",
        "--servo-port",
        "--imu-port",
        "--ports-file",
    ] {
        assert!(h.contains(opt), "{opt} in {h}");
    }
    let o = hil(&["--help"]);
    let h = String::from_utf8_lossy(&o.stdout);
    assert!(
        h.contains("run") && h.contains("sil") && h.contains("check"),
        "{h}"
    );
}
