//! The `uvms-zmp` binary as a user runs it: its output, its files, and how it ends when the
//! reader of its standard output goes away.

use std::fs;
use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use uvms_zmp::config::{DEFAULT_CONFIG_TOML, PITCH_EXPERIMENT_TOML};
use uvms_zmp::Config;

fn uvms_zmp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uvms-zmp"))
}

/// A fresh, empty directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{name}"));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The write end of a pipe whose read end is already closed: every write to it fails with
/// EPIPE, deterministically (no race with a reader that closes "early enough").
fn pipe_without_reader() -> Stdio {
    let mut reader = Command::new("true")
        .stdin(Stdio::piped())
        .spawn()
        .expect("`true` runs");
    let write_end = reader.stdin.take().unwrap();
    assert!(reader.wait().unwrap().success());
    Stdio::from(write_end)
}

fn assert_quiet_success(out: &Output, what: &str) {
    let err = stderr(out);
    assert!(!err.contains("panicked"), "{what} panicked: {err}");
    assert!(
        out.status.success(),
        "{what}: {:?}, stderr: {err}",
        out.status
    );
    assert!(err.is_empty(), "{what} wrote to stderr: {err}");
}

#[test]
fn default_config_prints_the_commented_default_file() {
    let out = uvms_zmp().arg("default-config").output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text, DEFAULT_CONFIG_TOML);
    assert!(
        text.lines().any(|l| l.trim_start().starts_with('#')),
        "no comment line in:\n{text}"
    );
    assert_eq!(Config::from_toml_str(&text).unwrap(), Config::default());
}

#[test]
fn closed_pipe_ends_default_config_quietly() {
    let out = uvms_zmp()
        .arg("default-config")
        .stdout(pipe_without_reader())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert_quiet_success(&out, "default-config into a closed pipe");
}

#[test]
fn closed_pipe_ends_simulate_quietly() {
    let dir = scratch("closed-pipe");
    let out = uvms_zmp()
        .current_dir(&dir)
        .arg("simulate")
        .stdout(pipe_without_reader())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert_quiet_success(&out, "simulate into a closed pipe");
    // The files are written before the table is printed.
    assert!(dir.join("reproduction.csv").is_file());
}

/// Like `uvms-zmp ... | head -1`: the reader takes one line and closes its end.
#[test]
fn reader_that_stops_after_one_line() {
    let dir = scratch("head");
    for args in [&["default-config"][..], &["simulate"][..]] {
        let mut child = uvms_zmp()
            .current_dir(&dir)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut first = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut first)
            .unwrap();
        // the reader (and with it the pipe's read end) is dropped here
        let mut err = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        let status = child.wait().unwrap();
        assert!(!first.is_empty(), "{args:?}: no first line");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert!(status.success(), "{args:?}: {status:?}, stderr: {err}");
    }
}

#[test]
fn other_write_errors_fail_with_a_message() {
    let full = fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let out = uvms_zmp()
        .arg("default-config")
        .stdout(full)
        .output()
        .unwrap();
    let err = stderr(&out);
    assert!(!out.status.success(), "writing to /dev/full succeeded");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.starts_with("uvms-zmp: writing to standard output:"),
        "{err}"
    );
}

#[test]
fn simulate_writes_its_default_files_into_the_current_directory() {
    let dir = scratch("defaults");
    let out = uvms_zmp()
        .current_dir(&dir)
        .arg("simulate")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.starts_with("figure"), "{table}");
    assert!(
        table.contains("signals: reproduction.csv  figures: reproduction.json"),
        "{table}"
    );
    let csv = fs::read_to_string(dir.join("reproduction.csv")).unwrap();
    assert!(csv.starts_with(&uvms_zmp::simulation::csv_header()));
    assert!(
        csv.lines().count() > 2 * 6000,
        "{} lines",
        csv.lines().count()
    );
    let json = fs::read_to_string(dir.join("reproduction.json")).unwrap();
    assert!(json.contains("\"PI\"") && json.contains("\"RR\""), "{json}");
}

#[test]
fn help_names_the_default_paths() {
    let out = uvms_zmp().args(["simulate", "--help"]).output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "--config <FILE>",
        "--csv <FILE>",
        "--json <FILE>",
        "[default: reproduction.csv]",
        "[default: reproduction.json]",
        "current directory",
    ] {
        assert!(help.contains(needle), "no {needle:?} in:\n{help}");
    }
}

#[test]
fn explicit_paths_and_the_last_of_a_repeated_option() {
    let dir = scratch("explicit");
    let config = dir.join("my.toml");
    fs::write(&config, DEFAULT_CONFIG_TOML).unwrap();
    let out = uvms_zmp()
        .current_dir(&dir)
        .arg("simulate")
        .arg("--config")
        .arg(&config)
        .args(["--csv", "first.csv", "--csv", "out/signals.csv"])
        .args(["--json", "out/figures.json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(dir.join("out/signals.csv").is_file());
    assert!(dir.join("out/figures.json").is_file());
    assert!(!dir.join("first.csv").exists());
    assert!(!dir.join("reproduction.csv").exists());
}

#[test]
fn a_bad_config_fails_naming_the_file() {
    let dir = scratch("bad-config");
    let bad = dir.join("bad.toml");
    fs::write(&bad, "gravity = -1.0\n").unwrap();
    for (path, what) in [(bad, "gravity"), (dir.join("missing.toml"), "missing.toml")] {
        let out = uvms_zmp()
            .current_dir(&dir)
            .arg("simulate")
            .arg("--config")
            .arg(&path)
            .output()
            .unwrap();
        let err = stderr(&out);
        assert!(!out.status.success(), "{path:?} accepted");
        assert!(
            err.starts_with("uvms-zmp: ") && err.contains(&*path.to_string_lossy()),
            "{err}"
        );
        assert!(err.contains(what), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!dir.join("reproduction.csv").exists());
}

#[test]
fn default_config_prints_the_pitch_experiment_on_request() {
    let out = uvms_zmp()
        .args(["default-config", "--pitch-experiment"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        PITCH_EXPERIMENT_TOML
    );
}

/// Runs `uvms-zmp simulate --config FILE` in a fresh directory, FILE holding `toml`; returns the
/// directory and the output.
fn simulate_with(name: &str, file: &str, toml: &str) -> (PathBuf, Output) {
    let dir = scratch(name);
    let path = dir.join(file);
    fs::write(&path, toml).unwrap();
    let out = uvms_zmp()
        .current_dir(&dir)
        .arg("simulate")
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    (dir, out)
}

#[test]
fn simulate_refuses_the_pitch_feedback_mode_and_says_where_it_runs() {
    let (dir, out) = simulate_with(
        "pitch-mode",
        "pitch.toml",
        "[controller]\nmode = \"pitch_control\"\n",
    );
    let err = stderr(&out);
    assert!(!out.status.success());
    assert!(
        err.contains("pitch.toml") && err.contains("pitch-experiment"),
        "{err}"
    );
    assert!(!dir.join("reproduction.csv").exists());
}

#[test]
fn an_unreachable_trajectory_is_refused_with_the_file_and_the_distances() {
    let (_, out) = simulate_with("reach", "far.toml", "[trajectory]\nend = [1.0, 0.55]\n");
    let err = stderr(&out);
    assert!(!out.status.success());
    for needle in [
        "far.toml",
        "trajectory.end",
        "1.0966 m",
        "reach of 0.6800 m",
    ] {
        assert!(err.contains(needle), "no {needle:?} in {err}");
    }
}

#[test]
fn a_start_out_of_reach_names_the_file_and_the_field() {
    let (_, out) = simulate_with("start", "start.toml", "[simulation]\nq1 = -1.5\n");
    let err = stderr(&out);
    assert!(!out.status.success());
    for needle in ["start.toml", "simulation.q1", "out of reach"] {
        assert!(err.contains(needle), "no {needle:?} in {err}");
    }
}

#[test]
fn the_pitch_experiment_runs_both_laws_and_writes_its_files() {
    let dir = scratch("pitch-experiment");
    let out = uvms_zmp()
        .current_dir(&dir)
        .arg("pitch-experiment")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.contains("RR") && table.contains("pitch"), "{table}");
    assert!(table.contains("pitch held"), "{table}");
    assert!(!table.contains("warning"), "{table}");
    let csv = fs::read_to_string(dir.join("pitch_experiment.csv")).unwrap();
    assert!(csv.lines().count() > 2 * 70_000);
    let json = fs::read_to_string(dir.join("pitch_experiment.json")).unwrap();
    assert!(json.contains("\"pitch_held\""), "{json}");
}

#[test]
fn a_slowed_task_prints_a_warning_and_a_status_row() {
    // Joints too slow for the line: the task is slowed, and the table and a warning say so.
    let (_, out) = simulate_with(
        "slow",
        "slow.toml",
        "[trajectory]\nduration = 0.5\n[simulation]\nt_end = 1.0\n",
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.contains("status values seen"), "{table}");
    assert!(
        table.contains("warning: PI: the task was slowed") && table.contains("(status value 16)"),
        "{table}"
    );
}
