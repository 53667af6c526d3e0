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
use uvms_zmp::config::DEFAULT_CONFIG_TOML;
use uvms_zmp::simulation::{self, method_name, Run, CSV_HEADER};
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
    /// The kinematic reproduction of the paper's section IV: PI vs RR.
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
        /// Where to write every signal of both runs (CSV, one row per millisecond and method);
        /// by default in the current directory.
        #[arg(long, value_name = "FILE", default_value = "reproduction.csv")]
        csv: PathBuf,
        /// Where to write the summary figures of both runs (JSON); by default in the current
        /// directory.
        #[arg(long, value_name = "FILE", default_value = "reproduction.json")]
        json: PathBuf,
    },
    /// Print the default configuration file (TOML, with its comments) to standard output.
    ///
    /// The same file as config/testbed.toml and the same values as the built-in defaults;
    /// `uvms-zmp default-config > my.toml` gives a file to edit for `simulate --config`.
    DefaultConfig,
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
        Command::DefaultConfig => emit(&mut out, DEFAULT_CONFIG_TOML),
        Command::Simulate { config, csv, json } => {
            simulate(&mut out, config.as_deref(), &csv, &json)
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

fn simulate(
    out: &mut impl Write,
    config: Option<&Path>,
    csv: &Path,
    json: &Path,
) -> Result<(), Failure> {
    let config = match config {
        Some(path) => {
            let text = fs::read_to_string(path)
                .map_err(|e| Failure::Message(format!("{}: {e}", path.display())))?;
            Config::from_toml_str(&text)
                .map_err(|e| Failure::Message(format!("{}: {e}", path.display())))?
        }
        None => Config::default(),
    };
    let runs: Vec<Run> = [Mode::PseudoInverse, Mode::RedundancyResolution]
        .into_iter()
        .map(|m| simulation::run(&config, m).map_err(|e| Failure::Message(e.to_string())))
        .collect::<Result<_, _>>()?;

    let mut text = String::with_capacity(runs.len() * runs[0].rows.len() * 300);
    text.push_str(CSV_HEADER);
    text.push('\n');
    for run in &runs {
        for row in &run.rows {
            text.push_str(&row.csv(method_name(run.mode)));
            text.push('\n');
        }
    }
    write_file(csv, &text)?;
    write_file(json, &summary_json(&runs))?;
    emit(
        out,
        &format!(
            "{}signals: {}  figures: {}\n",
            summary_table(&runs),
            csv.display(),
            json.display()
        ),
    )
}

fn write_file(path: &Path, text: &str) -> Result<(), Failure> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| Failure::Message(format!("{}: {e}", dir.display())))?;
    }
    fs::write(path, text).map_err(|e| Failure::Message(format!("{}: {e}", path.display())))
}

fn summary_table(runs: &[Run]) -> String {
    let mm = |v: f64| format!("{:.4} mm", v * 1e3);
    let opt_s = |v: Option<f64>| v.map_or("none".to_string(), |t| format!("{t:.3} s"));
    type Figure<'a> = Box<dyn Fn(&Run) -> String + 'a>;
    let lines: [(&str, Figure); 9] = [
        (
            "max EE tracking error",
            Box::new(|r| mm(r.summary.max_tracking_error)),
        ),
        ("x_zmp at t = 0", Box::new(|r| mm(r.summary.initial_x_zmp))),
        (
            "x_zmp zero crossing",
            Box::new(|r| opt_s(r.summary.x_zmp_zero_crossing)),
        ),
        ("x_zmp at the end", Box::new(|r| mm(r.summary.final_x_zmp))),
        (
            "|x_zmp - delta_x| at the end",
            Box::new(|r| mm(r.summary.final_zmp_error)),
        ),
        (
            "max |qd| / qd_max",
            Box::new(|r| format!("{:.3}", r.summary.max_speed_ratio)),
        ),
        (
            "min joint-limit margin",
            Box::new(|r| format!("{:.3} rad", r.summary.min_limit_margin)),
        ),
        (
            "limits respected",
            Box::new(|r| r.summary.limits_respected.to_string()),
        ),
        (
            "max |quasi-static - dynamic ZMP|",
            Box::new(|r| mm(r.summary.max_dynamic_zmp_difference)),
        ),
    ];
    let mut out = format!("{:<34}", "figure");
    for r in runs {
        out.push_str(&format!("{:>16}", method_name(r.mode)));
    }
    out.push('\n');
    for (name, f) in &lines {
        out.push_str(&format!("{name:<34}"));
        for r in runs {
            out.push_str(&format!("{:>16}", f(r)));
        }
        out.push('\n');
    }
    out
}

fn summary_json(runs: &[Run]) -> String {
    let num = |v: f64| {
        if v.is_finite() {
            format!("{v:e}")
        } else {
            "null".into()
        }
    };
    let mut out = String::from("{\n");
    for (k, r) in runs.iter().enumerate() {
        let s = &r.summary;
        out.push_str(&format!(
            "  \"{}\": {{\"max_tracking_error\": {}, \"x_zmp_zero_crossing\": {}, \"initial_x_zmp\": {}, \"final_x_zmp\": {}, \"final_zmp_error\": {}, \"max_speed_ratio\": {}, \"min_limit_margin\": {}, \"limits_respected\": {}, \"max_dynamic_zmp_difference\": {}, \"status_seen\": {}}}{}\n",
            method_name(r.mode),
            num(s.max_tracking_error),
            s.x_zmp_zero_crossing.map_or("null".into(), num),
            num(s.initial_x_zmp),
            num(s.final_x_zmp),
            num(s.final_zmp_error),
            num(s.max_speed_ratio),
            num(s.min_limit_margin),
            s.limits_respected,
            num(s.max_dynamic_zmp_difference),
            s.status_seen,
            if k + 1 < runs.len() { "," } else { "" }
        ));
    }
    out.push_str("}\n");
    out
}
