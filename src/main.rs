//! `uvms-zmp`: the command-line edge of the library (the only place in `src/` that does I/O).
//!
//! `uvms-zmp simulate` runs the paper's section IV reproduction, PI and RR from the same start,
//! prints the figures side by side and writes every signal to a CSV (and the figures to JSON).

use std::fs;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use uvms_zmp::simulation::{self, method_name, Run, CSV_HEADER};
use uvms_zmp::{Config, Mode};

#[derive(Parser)]
#[command(
    name = "uvms-zmp",
    version,
    about = "ZMP redundancy resolution for an underwater vehicle-manipulator system"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The kinematic reproduction of the paper's section IV: PI vs RR.
    Simulate {
        /// Config file (TOML); default: the built-in defaults (= config/testbed.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Where to write every signal of both runs.
        #[arg(long, default_value = "target/reproduction.csv")]
        csv: PathBuf,
        /// Where to write the summary figures as JSON.
        #[arg(long, default_value = "target/reproduction.json")]
        json: PathBuf,
    },
    /// Print the default configuration as TOML.
    DefaultConfig,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::DefaultConfig => {
            print!("{}", Config::default().to_toml_string());
            ExitCode::SUCCESS
        }
        Command::Simulate { config, csv, json } => match simulate(config, csv, json) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("uvms-zmp: {e}");
                ExitCode::FAILURE
            }
        },
    }
}

fn simulate(config: Option<PathBuf>, csv: PathBuf, json: PathBuf) -> Result<(), String> {
    let config = match &config {
        Some(path) => {
            let text = fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
            Config::from_toml_str(&text).map_err(|e| format!("{}: {e}", path.display()))?
        }
        None => Config::default(),
    };
    let runs: Vec<Run> = [Mode::PseudoInverse, Mode::RedundancyResolution]
        .into_iter()
        .map(|m| simulation::run(&config, m).map_err(|e| e.to_string()))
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
    write(&csv, &text)?;
    write(&json, &summary_json(&runs))?;
    print!("{}", summary_table(&runs));
    println!("signals: {}  figures: {}", csv.display(), json.display());
    Ok(())
}

fn write(path: &PathBuf, text: &str) -> Result<(), String> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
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
