//! `uvms-zmp`: the command-line edge of the `uvms_zmp` library (which itself does no I/O).
//!
//! `uvms-zmp simulate` runs the paper's section IV reproduction, PI and RR from the same start,
//! prints the figures side by side and writes every signal to a CSV (and the figures to JSON).
//! `uvms-zmp default-config` prints the commented default configuration file.
//!
//! Standard output is written through one lock; a closed pipe (`uvms-zmp simulate | head -1`)
//! ends the program quietly and successfully, any other write error is reported and fails.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use uvms_zmp::config::{DEFAULT_CONFIG_TOML, PITCH_EXPERIMENT_TOML};
use uvms_zmp::redundancy::Flags;
use uvms_zmp::simulation::{self, csv_header, method_name, Run};
use uvms_zmp::{Config, Mode};

#[derive(Parser)]
#[command(
    name = "uvms-zmp",
    version,
    about = "ZMP redundancy resolution for an underwater vehicle-manipulator system (Kang et al. 2017)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The paper's Section IV simulation: PI vs RR on the cubic line, floater level.
    ///
    /// Runs the pseudo-inverse baseline and the redundancy resolution from the same start,
    /// prints the figures side by side, and writes every signal (CSV) and the figures (JSON).
    /// Relative output paths are relative to the current directory; missing parent
    /// directories are created. An option given twice takes its last value.
    #[command(args_override_self = true)]
    Simulate {
        /// The configuration file (TOML; keys left out keep their defaults). Without it: the
        /// built-in defaults, which `uvms-zmp default-config` prints.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Where to write every signal of both runs (CSV, one row per step and method; the
        /// columns and their units: docs/reproduction.md); by default in the current directory.
        #[arg(long, value_name = "FILE", default_value = "reproduction.csv")]
        csv: PathBuf,
        /// Where to write the summary figures of both runs (JSON); by default in the current
        /// directory.
        #[arg(long, value_name = "FILE", default_value = "reproduction.json")]
        json: PathBuf,
    },
    /// The paper's Section V.2 experiment on the hydrostatic pitch model: RR with the ZMP
    /// target moved from -110 to -10 mm and the EE from (-210, 650) to (-60, 650) mm in the
    /// earth frame, and back at 48 s; next to it this project's pitch-feedback mode on the same
    /// scenario.
    ///
    /// Writes every signal (CSV) and the figures (JSON) like `simulate`.
    #[command(args_override_self = true)]
    PitchExperiment {
        /// The scenario file (TOML). Without it: the built-in scenario, which
        /// `uvms-zmp default-config --pitch-experiment` prints (= config/pitch_experiment.toml).
        /// A file's keys left out keep the defaults of config/testbed.toml.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Where to write every signal of both runs (CSV); by default in the current directory.
        #[arg(long, value_name = "FILE", default_value = "pitch_experiment.csv")]
        csv: PathBuf,
        /// Where to write the figures (JSON); by default in the current directory.
        #[arg(long, value_name = "FILE", default_value = "pitch_experiment.json")]
        json: PathBuf,
    },
    /// Print the default configuration file (TOML, with its comments) to standard output.
    ///
    /// The same file as config/testbed.toml and the same values as the built-in defaults;
    /// `uvms-zmp default-config > my.toml` gives a file to edit for `simulate --config`.
    DefaultConfig {
        /// Print the Section V.2 scenario instead (config/pitch_experiment.toml).
        #[arg(long)]
        pitch_experiment: bool,
    },
}

/// Why the program fails.
enum Failure {
    /// Writing to standard output failed (a closed pipe is not reported).
    Stdout(io::Error),
    /// Anything else, as the message to print.
    Message(String),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let stdout = io::stdout();
    let mut out = stdout.lock();
    let result = match cli.command {
        Command::DefaultConfig { pitch_experiment } => emit(
            &mut out,
            if pitch_experiment {
                PITCH_EXPERIMENT_TOML
            } else {
                DEFAULT_CONFIG_TOML
            },
        ),
        Command::Simulate { config, csv, json } => {
            simulate(&mut out, config.as_deref(), &csv, &json)
        }
        Command::PitchExperiment { config, csv, json } => {
            pitch_experiment(&mut out, config.as_deref(), &csv, &json)
        }
    };
    let message = match result {
        Ok(()) => return ExitCode::SUCCESS,
        // The reader went away (`| head`): nothing left to tell anyone.
        Err(Failure::Stdout(e)) if e.kind() == io::ErrorKind::BrokenPipe => {
            return ExitCode::SUCCESS
        }
        Err(Failure::Stdout(e)) => format!("writing to standard output: {e}"),
        Err(Failure::Message(m)) => m,
    };
    // Not `eprintln!`, which panics when standard error is closed too.
    let _ = writeln!(io::stderr(), "uvms-zmp: {message}");
    ExitCode::FAILURE
}

/// Writes `text` to standard output and flushes it.
fn emit(out: &mut impl Write, text: &str) -> Result<(), Failure> {
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(Failure::Stdout)
}

/// Reads a config file (or takes `default`), every error prefixed with the file's name.
fn load(path: Option<&Path>, default: Config) -> Result<(Config, String), Failure> {
    match path {
        Some(path) => {
            let name = path.display().to_string();
            let text =
                fs::read_to_string(path).map_err(|e| Failure::Message(format!("{name}: {e}")))?;
            let config = Config::from_toml_str(&text)
                .map_err(|e| Failure::Message(format!("{name}: {e}")))?;
            Ok((config, name))
        }
        None => Ok((default, "the built-in configuration".into())),
    }
}

/// Runs `modes` on `config`; an error names the file.
fn run_all(config: &Config, source: &str, modes: &[Mode]) -> Result<Vec<Run>, Failure> {
    modes
        .iter()
        .map(|m| {
            simulation::run(config, *m).map_err(|e| Failure::Message(format!("{source}: {e}")))
        })
        .collect()
}

fn simulate(
    out: &mut impl Write,
    config: Option<&Path>,
    csv: &Path,
    json: &Path,
) -> Result<(), Failure> {
    let (config, source) = load(config, Config::default())?;
    if config.controller.mode == Mode::PitchControl {
        return Err(Failure::Message(format!(
            "{source}: controller.mode = \"pitch_control\" is not a Section IV method (simulate compares PI and RR on a level floater); run it with `uvms-zmp pitch-experiment --config FILE`"
        )));
    }
    let runs = run_all(
        &config,
        &source,
        &[Mode::PseudoInverse, Mode::RedundancyResolution],
    )?;
    write_outputs(out, &runs, section_iv_figures(), csv, json)
}

fn pitch_experiment(
    out: &mut impl Write,
    config: Option<&Path>,
    csv: &Path,
    json: &Path,
) -> Result<(), Failure> {
    let (config, source) = load(config, Config::pitch_experiment())?;
    if config.simulation.pitch_model != uvms_zmp::config::PitchModel::Hydrostatic {
        return Err(Failure::Message(format!(
            "{source}: the pitch experiment needs simulation.pitch_model = \"hydrostatic\""
        )));
    }
    let runs = run_all(
        &config,
        &source,
        &[Mode::RedundancyResolution, Mode::PitchControl],
    )?;
    write_outputs(out, &runs, pitch_figures(&config), csv, json)
}

/// Writes the CSV and JSON, prints the table, the warnings and where the files went.
fn write_outputs(
    out: &mut impl Write,
    runs: &[Run],
    figures: Vec<Named>,
    csv: &Path,
    json: &Path,
) -> Result<(), Failure> {
    let mut text = String::with_capacity(runs.len() * runs[0].rows.len() * 300);
    text.push_str(&csv_header());
    text.push('\n');
    for run in runs {
        for row in &run.rows {
            text.push_str(&row.csv(method_name(run.mode)));
            text.push('\n');
        }
    }
    write_file(csv, &text)?;
    write_file(json, &figures_json(runs, &figures))?;
    emit(
        out,
        &format!(
            "{}{}signals: {}  figures: {}\n",
            table(runs, &figures),
            warnings(runs),
            csv.display(),
            json.display()
        ),
    )
}

/// One figure of a run: its text for the table and its number (SI units) for the JSON.
type Figure = Box<dyn Fn(&Run) -> (String, Option<f64>)>;

/// A figure with its table label and its JSON key.
type Named = (&'static str, &'static str, Figure);

fn mm(v: f64) -> (String, Option<f64>) {
    (format!("{:.4} mm", v * 1e3), Some(v))
}

fn seconds(v: Option<f64>) -> (String, Option<f64>) {
    (v.map_or("never".to_string(), |t| format!("{t:.3} s")), v)
}

fn ratio(v: f64) -> (String, Option<f64>) {
    (format!("{v:.3}"), Some(v))
}

fn degrees(v: f64) -> (String, Option<f64>) {
    (format!("{:.2} deg", v.to_degrees()), Some(v))
}

fn yes_no(b: bool) -> (String, Option<f64>) {
    (
        if b { "yes" } else { "NO" }.into(),
        Some(f64::from(u8::from(b))),
    )
}

/// The status values seen, as a sum of the bits' values (docs/conventions.md).
fn status(v: u32) -> (String, Option<f64>) {
    let parts: Vec<String> = (0..6)
        .map(|b| 1u32 << b)
        .filter(|b| v & b != 0)
        .map(|b| b.to_string())
        .collect();
    let text = if parts.is_empty() {
        "0".into()
    } else {
        parts.join("+")
    };
    (text, Some(f64::from(v)))
}

fn section_iv_figures() -> Vec<Named> {
    vec![
        (
            "max EE tracking error",
            "max_tracking_error",
            Box::new(|r| mm(r.summary.max_tracking_error)),
        ),
        (
            "x_zmp at t = 0",
            "initial_x_zmp",
            Box::new(|r| mm(r.summary.initial_x_zmp)),
        ),
        (
            "x_zmp zero crossing",
            "x_zmp_zero_crossing",
            Box::new(|r| seconds(r.summary.x_zmp_zero_crossing)),
        ),
        (
            "|x_zmp - delta_x| within 2 mm from",
            "time_to_2mm",
            Box::new(|r| seconds(r.summary.time_to_2mm)),
        ),
        (
            "peak opposite-sign excursion",
            "opposite_excursion",
            Box::new(|r| mm(r.summary.opposite_excursion)),
        ),
        (
            "|x_zmp - delta_x| over 2-6 s, min",
            "band_2_6_s_min",
            Box::new(|r| mm(r.summary.band_2_6_s.0)),
        ),
        (
            "|x_zmp - delta_x| over 2-6 s, max",
            "band_2_6_s_max",
            Box::new(|r| mm(r.summary.band_2_6_s.1)),
        ),
        (
            "|x_zmp - delta_x| at the end",
            "final_zmp_error",
            Box::new(|r| mm(r.summary.final_zmp_error)),
        ),
        (
            "max |qd| / qd_max",
            "max_speed_ratio",
            Box::new(|r| ratio(r.summary.max_speed_ratio)),
        ),
        (
            "max |qdd| / qdd_max",
            "max_accel_ratio",
            Box::new(|r| ratio(r.summary.max_accel_ratio)),
        ),
        (
            "min joint-limit margin",
            "min_limit_margin",
            Box::new(|r| {
                let v = r.summary.min_limit_margin;
                (format!("{v:.3} rad"), Some(v))
            }),
        ),
        (
            "limits respected",
            "limits_respected",
            Box::new(|r| yes_no(r.summary.limits_respected)),
        ),
        (
            "max |quasi-static - dynamic ZMP|",
            "max_dynamic_zmp_difference",
            Box::new(|r| mm(r.summary.max_dynamic_zmp_difference)),
        ),
        (
            "status values seen",
            "status_seen",
            Box::new(|r| status(r.summary.status_seen)),
        ),
    ]
}

fn pitch_figures(config: &Config) -> Vec<Named> {
    let t = &config.trajectory;
    let out_end = t.start_time + t.duration;
    let hold_end = t.return_time.unwrap_or(config.simulation.t_end);
    let sample = move |r: &Run, time: f64| {
        r.rows
            .iter()
            .find(|row| row.t >= time - 1e-9)
            .or(r.rows.last())
            .copied()
            .expect("a run has rows")
    };
    vec![
        (
            "pitch at the end of the outward motion",
            "pitch_after_outward_motion",
            Box::new(move |r| degrees(sample(r, out_end).pitch)),
        ),
        (
            "pitch held (before the return)",
            "pitch_held",
            Box::new(move |r| degrees(sample(r, hold_end).pitch)),
        ),
        (
            "within 1 deg of it from",
            "time_within_1_deg",
            Box::new(move |r| {
                let held = sample(r, hold_end).pitch;
                let last_out = r
                    .rows
                    .iter()
                    .filter(|row| row.t <= hold_end && (row.pitch - held).abs() > 1f64.to_radians())
                    .map(|row| row.t)
                    .fold(None, |_, t| Some(t));
                seconds(last_out.or(Some(0.0)))
            }),
        ),
        (
            "pitch at the end",
            "final_pitch",
            Box::new(|r| degrees(r.rows.last().expect("rows").pitch)),
        ),
        (
            "max EE error (x, depth; pitch feedback: depth)",
            "max_tracking_error",
            Box::new(|r| mm(r.summary.max_tracking_error)),
        ),
        (
            "max |x_zmp - zmp_target|",
            "max_zmp_error",
            Box::new(|r| {
                mm(r.rows
                    .iter()
                    .map(|row| (row.x_zmp - row.delta_x).abs())
                    .fold(0.0, f64::max))
            }),
        ),
        (
            "zmp_target held",
            "zmp_target_held",
            Box::new(move |r| mm(sample(r, hold_end).delta_x)),
        ),
        (
            "max |qd| / qd_max",
            "max_speed_ratio",
            Box::new(|r| ratio(r.summary.max_speed_ratio)),
        ),
        (
            "max |qdd| / qdd_max",
            "max_accel_ratio",
            Box::new(|r| ratio(r.summary.max_accel_ratio)),
        ),
        (
            "limits respected",
            "limits_respected",
            Box::new(|r| yes_no(r.summary.limits_respected)),
        ),
        (
            "status values seen",
            "status_seen",
            Box::new(|r| status(r.summary.status_seen)),
        ),
    ]
}

fn table(runs: &[Run], figures: &[Named]) -> String {
    let width = figures.iter().map(|f| f.0.len()).max().unwrap_or(10) + 2;
    let mut out = format!("{:<width$}", "figure");
    for r in runs {
        out.push_str(&format!("{:>16}", method_name(r.mode)));
    }
    out.push('\n');
    for (name, _, f) in figures {
        out.push_str(&format!("{name:<width$}"));
        for r in runs {
            out.push_str(&format!("{:>16}", f(r).0));
        }
        out.push('\n');
    }
    out
}

/// A line for each run in which the task was slowed or the reference out of reach.
fn warnings(runs: &[Run]) -> String {
    let mut out = String::new();
    for r in runs {
        let count = |bit: u32| r.rows.iter().filter(|row| row.status & bit != 0).count();
        let n = r.rows.len();
        let slowed = count(Flags::TASK_INFEASIBLE);
        if slowed > 0 {
            out.push_str(&format!(
                "warning: {}: the task was slowed to keep the joint limits in {slowed} of {n} steps (status value 16)\n",
                method_name(r.mode)
            ));
        }
        let far = count(Flags::OUT_OF_REACH);
        if far > 0 {
            out.push_str(&format!(
                "warning: {}: the EE reference was out of the arm's reach in {far} of {n} steps (status value 32)\n",
                method_name(r.mode)
            ));
        }
    }
    out
}

fn write_file(path: &Path, text: &str) -> Result<(), Failure> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| Failure::Message(format!("{}: {e}", dir.display())))?;
    }
    fs::write(path, text).map_err(|e| Failure::Message(format!("{}: {e}", path.display())))
}

/// The figures as JSON: `{"PI": {"key": number (SI units) or null, ...}, ...}`.
fn figures_json(runs: &[Run], figures: &[Named]) -> String {
    let num = |v: Option<f64>| match v {
        Some(v) if v.is_finite() => format!("{v:e}"),
        _ => "null".into(),
    };
    let mut out = String::from("{\n");
    for (k, r) in runs.iter().enumerate() {
        out.push_str(&format!("  \"{}\": {{\n", method_name(r.mode)));
        for (j, (_, key, f)) in figures.iter().enumerate() {
            let comma = if j + 1 < figures.len() { "," } else { "" };
            out.push_str(&format!("    \"{key}\": {}{comma}\n", num(f(r).1)));
        }
        out.push_str(if k + 1 < runs.len() {
            "  },\n"
        } else {
            "  }\n"
        });
    }
    out.push_str("}\n");
    out
}
