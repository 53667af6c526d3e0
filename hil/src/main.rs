//! `uvms-hil`: runs an FMI 2.0 Co-Simulation controller FMU in a fixed-rate loop against the
//! testbed (`run`: Dynamixel servos and an Xsens IMU on serial ports), or (`sil`) against a plant
//! FMU in this process; `check` validates a configuration (and, with `--ping`, the devices)
//! without moving anything.

#![deny(unsafe_op_in_unsafe_fn)]
#![deny(clippy::undocumented_unsafe_blocks)]

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use clap::{Parser, Subcommand};
use uvms_hil::config::Config;
use uvms_hil::cycle::{self, ControllerIo, Ending, Live, LoopSpec};
use uvms_hil::devices::{self, Testbed};
use uvms_hil::fmu_host::{Fmu, LoadOptions};
use uvms_hil::safety::emergency::{self, EXIT_FAULT, EXIT_REFUSED, EXIT_STOP_FAILED, STOP};
use uvms_hil::safety::guardian::{self, Guardian, GuardianArgs, GuardianSpec, SharedPage};
use uvms_hil::sil::SilPlant;

#[derive(Parser)]
#[command(
    name = "uvms-hil",
    version,
    about = "Hardware-in-the-loop runner: an FMI 2.0 Co-Simulation FMU in a fixed-rate read -> step -> write loop",
    long_about = "Hardware-in-the-loop runner: an FMI 2.0 Co-Simulation FMU (any, not only uvms-zmp's) in a fixed-rate \
                  read -> step -> write loop. `run` runs it against the testbed: Dynamixel X-series servos on one \
                  serial bus (Protocol 2.0) and an Xsens MTi IMU on another port. `sil` runs it against a plant FMU \
                  in this process. `check` validates a configuration and the FMUs it names, and with --ping the \
                  devices, without moving anything. The configuration file is TOML (hil/config/sil.toml and \
                  hil/config/twin.toml are examples, every field documented there); paths in it are relative to \
                  its folder.\n\nExit status: 0 the run ended (duration or a signal) and its stop was carried out, 1 a \
                  fault after the motion was enabled (after the safe stop, the log complete), 2 a refusal before \
                  anything moved (configuration, FMU, a mapped variable, a port, a device check, the start pose), one \
                  line naming the file, variable or port, 3 the stop itself failed or was not confirmed (check the \
                  arm), 4 an emergency stop (a second signal, a fatal signal, a cycle stalled longer than \
                  safety.stall_ms: the torque-off packet sent, unconfirmed). docs/hil.md (\"Safety\") has the \
                  hazards, their monitors and bounds.\n\n\
                  The per-cycle log: while the loop runs, binary records go to a memory-mapped file next to the \
                  CSV path, with .bin for its extension (no formatting and no system call in a cycle; a crash loses \
                  at most the cycle in progress); when the loop ends, however it ends, the CSV is written from it. \
                  After a crash (a kill, a power-off of the PC), `uvms-hil log-csv FILE.bin` writes the CSV."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the controller FMU against the plant FMU of the configuration's [sil] section, in
    /// this process. Exits 0 when the run ends (duration or Ctrl-C), 1 on a fault (after the
    /// safe stop, the log complete), 2 on a refused configuration or FMU, 4 on a second Ctrl-C
    /// or a fatal signal.
    Sil {
        /// The configuration file (TOML).
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// The controller FMU, instead of the configuration's controller.fmu.
        #[arg(long, value_name = "FILE")]
        fmu: Option<PathBuf>,
        /// The plant FMU, instead of the configuration's sil.plant.
        #[arg(long, value_name = "FILE")]
        plant: Option<PathBuf>,
        /// The per-cycle CSV log, instead of the configuration's log.path (the binary log goes
        /// next to it, with .bin for its extension).
        #[arg(long, value_name = "FILE")]
        log: Option<PathBuf>,
        /// Keep real time (absolute deadlines), whatever loop.realtime says.
        #[arg(long, conflicts_with = "fast")]
        realtime: bool,
        /// As fast as possible, whatever loop.realtime says.
        #[arg(long)]
        fast: bool,
        /// Run this long [s], instead of loop.duration_s.
        #[arg(long, value_name = "SECONDS")]
        duration: Option<f64>,
        /// The loop rate [Hz], instead of loop.rate_hz.
        #[arg(long, value_name = "HZ")]
        rate: Option<f64>,
    },
    /// Run the controller FMU against the testbed: the servos of [servos] and the IMU of [imu],
    /// always in real time (SCHED_FIFO and mlockall when permitted, a warning otherwise).
    /// Start-up: the ports opened, the latency timers checked, every servo pinged and checked,
    /// the bus budget printed, Return Delay Time set, the IMU configured or verified and its
    /// stream waited for, the initial positions read; the FMU initialised on that first
    /// reading, the positions read again and the first command compared with them; only then the first
    /// goals, torque enable and the servos' Bus Watchdog armed. Exits 0 when the run ends
    /// (duration or a signal), 1 on a fault (after the safe stop of safety.on_fault, the log
    /// complete), 2 on a refusal before anything moved, 3 when the stop could not be confirmed,
    /// 4 on an emergency stop.
    Run {
        /// The configuration file (TOML) with [servos], [[servos.joint]] and [imu].
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// The controller FMU, instead of the configuration's controller.fmu.
        #[arg(long, value_name = "FILE")]
        fmu: Option<PathBuf>,
        /// The per-cycle CSV log, instead of the configuration's log.path (the binary log goes
        /// next to it, with .bin for its extension).
        #[arg(long, value_name = "FILE")]
        log: Option<PathBuf>,
        /// Run this long [s], instead of loop.duration_s (absent: until Ctrl-C / SIGTERM).
        #[arg(long, value_name = "SECONDS")]
        duration: Option<f64>,
        #[command(flatten)]
        ports: Ports,
    },
    /// Validate a configuration and load the FMUs it names; check every mapped variable and
    /// the device sections. Nothing runs, nothing moves. With --ping, also open the ports,
    /// read the adapters' latency timers, ping every servo and read its registers, print the
    /// bus budget and wait for the IMU's stream: reads only (no torque, no goal, no Return
    /// Delay Time, no IMU configuration). Exits 0 when all is well, 2 otherwise.
    Check {
        /// The configuration file (TOML).
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// The controller FMU, instead of the configuration's controller.fmu.
        #[arg(long, value_name = "FILE")]
        fmu: Option<PathBuf>,
        /// Also check the devices on their ports (reads only, nothing moves).
        #[arg(long)]
        ping: bool,
        #[command(flatten)]
        ports: Ports,
    },
    /// The guardian process `run` starts (not for use by hand): it holds the servo port and
    /// switches the torque off when the runner dies or stops.
    #[command(hide = true)]
    Guardian {
        #[arg(long)]
        bus_fd: i32,
        #[arg(long)]
        state_fd: i32,
        #[arg(long)]
        pipe_fd: i32,
        #[arg(long)]
        parent: i32,
        #[arg(long)]
        stall_ms: f64,
        #[arg(long)]
        on_death: String,
        #[arg(long)]
        hold_s: f64,
        #[arg(long)]
        packet: String,
        #[arg(long)]
        label: String,
    },
    /// Convert a binary per-cycle log (the .bin the loop writes next to its CSV) to CSV: every
    /// record up to the last complete one, so also what a crash or a kill left. Exits 0 on
    /// success, 2 when the file is not such a log or cannot be read or written.
    LogCsv {
        /// The binary log.
        #[arg(value_name = "FILE.bin")]
        bin: PathBuf,
        /// The CSV to write (default: the same name with .csv; `-` for standard output).
        #[arg(short, long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
}

/// The CSV log's path (log.path or --log), before anything runs: its folder must exist, and it
/// must not end in .bin, which is the binary log's name next to it.
fn check_log_path(config: &Path, log_path: &Path) -> Result<(), String> {
    if let Some(dir) = log_path.parent() {
        if !dir.as_os_str().is_empty() && !dir.is_dir() {
            return Err(format!(
                "{}: log.path: the folder {} does not exist",
                config.display(),
                dir.display()
            ));
        }
    }
    if log_path.extension().is_some_and(|e| e == "bin") {
        return Err(format!(
            "{}: the CSV log must not end in .bin (the binary log goes next to it with that extension)",
            log_path.display()
        ));
    }
    Ok(())
}

fn log_csv(bin: &Path, output: Option<PathBuf>) -> Result<ExitCode, String> {
    let csv = output.unwrap_or_else(|| bin.with_extension("csv"));
    if csv == bin {
        return Err(format!(
            "{}: the output would overwrite the binary log; give --output",
            bin.display()
        ));
    }
    if csv.as_os_str() == "-" {
        let out = Path::new("standard output");
        return match uvms_hil::cycle_log::convert_into(bin, std::io::stdout().lock(), out) {
            Ok(_) => Ok(ExitCode::SUCCESS),
            // a closed pipe (`| head`) is the reader's choice, not an error
            Err(e) if e.kind == Some(std::io::ErrorKind::BrokenPipe) => Ok(ExitCode::SUCCESS),
            Err(e) => Err(e.to_string()),
        };
    }
    let rows = uvms_hil::cycle_log::convert(bin, &csv).map_err(|e| e.to_string())?;
    eprintln!("{}: {rows} records -> {}", bin.display(), csv.display());
    Ok(ExitCode::SUCCESS)
}

/// The command line's port overrides (`run` and `check`).
#[derive(clap::Args)]
struct Ports {
    /// The servo bus' serial port, instead of servos.port (and of a ports file).
    #[arg(long = "servo-port", value_name = "PORT")]
    servo: Option<PathBuf>,
    /// The IMU's serial port, instead of imu.port (and of a ports file).
    #[arg(long = "imu-port", value_name = "PORT")]
    imu: Option<PathBuf>,
    /// The digital twin's ports file (python -m uvms_twin --ports-file FILE), instead of the
    /// configuration's twin.ports_file: the servo and IMU ports and the sysfs root.
    #[arg(long = "ports-file", value_name = "FILE")]
    file: Option<PathBuf>,
}

impl Ports {
    /// Applies the ports file (the command line's, else the configuration's) and then the
    /// command line's ports.
    fn apply(&self, c: &mut Config) -> Result<(), String> {
        // both ports on the command line: the configuration's ports file is not needed
        let all_given = self.servo.is_some() && (self.imu.is_some() || c.imu.is_none());
        if self.file.is_some() || !all_given {
            c.apply_ports_file(self.file.as_deref())
                .map_err(|e| e.to_string())?;
        }
        if let Some(p) = &self.servo {
            match &mut c.servos {
                Some(s) => s.port = Some(p.clone()),
                None => return Err(no_section(c, "servos", "--servo-port")),
            }
        }
        if let Some(p) = &self.imu {
            match &mut c.imu {
                Some(m) => m.port = Some(p.clone()),
                None => return Err(no_section(c, "imu", "--imu-port")),
            }
        }
        Ok(())
    }

    fn any(&self) -> bool {
        self.servo.is_some() || self.imu.is_some() || self.file.is_some()
    }
}

fn no_section(c: &Config, section: &str, option: &str) -> String {
    format!(
        "{}: {option} given but the file has no [{section}] section",
        c.file.display()
    )
}

fn load_fmu(path: &Path, guid: Option<&str>) -> Result<Fmu, String> {
    Fmu::load_with(
        path,
        &LoadOptions {
            expected_guid: guid.map(str::to_owned),
            ..LoadOptions::default()
        },
    )
    .map_err(|e| e.to_string())
}

fn with_overrides(
    config: &Path,
    rate: Option<f64>,
    duration: Option<f64>,
) -> Result<Config, String> {
    let mut c = Config::load(config).map_err(|e| e.to_string())?;
    if let Some(r) = rate {
        if !(r.is_finite() && r > 0.0 && r <= 100_000.0) {
            return Err(format!(
                "--rate: must be positive and finite, at most 100000, got {r}"
            ));
        }
        c.cycle.rate_hz = r;
    }
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(format!("--duration: must be positive and finite, got {d}"));
        }
        c.cycle.duration_s = Some(d);
    }
    Ok(c)
}

fn check(config: &Path, fmu: Option<PathBuf>, ping: bool, ports: &Ports) -> Result<(), String> {
    let mut c = with_overrides(config, None, None)?;
    if ping || ports.any() {
        ports.apply(&mut c)?;
    }
    let path = fmu.unwrap_or_else(|| c.resolve(&c.controller.fmu));
    let controller = load_fmu(&path, c.controller.guid.as_deref())?;
    ControllerIo::new(&controller, &c).map_err(|f| f.to_string())?;
    println!(
        "{}: controller {} ({}) has every mapped variable",
        config.display(),
        path.display(),
        controller.model_description().model_name
    );
    if let Some(sil) = &c.sil {
        let p = c.resolve(&sil.plant);
        let plant = load_fmu(&p, None)?;
        SilPlant::new(plant, c.n_joints(), &sil.parameters, &sil.signals)
            .map_err(|f| f.to_string())?;
        println!(
            "{}: sil plant {} has every mapped variable",
            config.display(),
            p.display()
        );
    }
    println!(
        "{}: {} joints, {} Hz, log {}",
        config.display(),
        c.n_joints(),
        c.cycle.rate_hz,
        c.resolve(&c.log.path).display()
    );
    if let Some(s) = &c.servos {
        let port = s.port.as_ref().map_or_else(
            || match &c.twin {
                Some(t) => format!("the port in {}", c.resolve(&t.ports_file).display()),
                None => "none (give --servo-port)".into(),
            },
            |p| p.display().to_string(),
        );
        println!(
            "{}: servos on {port} at {} bps, {:?} read of {}{}, timeout {} ms, fault after {} missed replies in a row or {} CRC errors in {} cycles",
            config.display(),
            s.baud,
            s.read,
            s.present.join(", "),
            if s.present.iter().any(|p| p == "current") {
                format!(" (current in units of {} mA)", s.current_unit_ma)
            } else {
                String::new()
            },
            s.timeout_ms,
            s.max_missed,
            s.max_crc_errors,
            s.crc_window
        );
        for (i, (j, lim)) in s.joint.iter().zip(&c.joints).enumerate() {
            let m = devices::JointMap::new(j.id_u8(), j.offset_ticks, j.direction, *lim);
            println!(
                "{}: joint {} = servo id {}: {} ticks at 0 rad, direction {:+}, limits [{}, {}] rad = ticks [{}, {}]",
                config.display(),
                i + 1,
                j.id,
                j.offset_ticks,
                j.direction,
                lim.min,
                lim.max,
                m.lo_ticks,
                m.hi_ticks
            );
        }
    }
    if let Some(m) = &c.imu {
        println!(
            "{}: imu on {} at {} bps, setup {:?}, orientation {:#06x}, rate of turn {:#06x}, fault after {} ms without a sample",
            config.display(),
            m.port
                .as_ref()
                .map_or("the ports file's port".to_string(), |p| p.display().to_string()),
            m.baud,
            m.setup,
            m.orientation_xdi,
            m.rate_xdi,
            m.max_age_ms
        );
    }
    if ping {
        c.require_devices().map_err(|e| e.to_string())?;
        let mut testbed = Testbed::open(&c, devices::stderr_report()).map_err(|f| f.to_string())?;
        testbed.check().map_err(|f| f.to_string())?;
        println!(
            "{}: the devices answer (nothing was written to them)",
            config.display()
        );
    }
    Ok(())
}

fn run(
    config: &Path,
    fmu: Option<PathBuf>,
    log: Option<PathBuf>,
    duration: Option<f64>,
    ports: &Ports,
) -> Result<ExitCode, String> {
    let mut c = with_overrides(config, None, duration)?;
    ports.apply(&mut c)?;
    c.require_devices().map_err(|e| e.to_string())?;
    let ctl_path = fmu.unwrap_or_else(|| c.resolve(&c.controller.fmu));
    let log_path = log.unwrap_or_else(|| c.resolve(&c.log.path));
    let controller_fmu = load_fmu(&ctl_path, c.controller.guid.as_deref())?;
    let mut controller = ControllerIo::new(&controller_fmu, &c).map_err(|f| f.to_string())?;
    check_log_path(config, &log_path)?;
    let mut devices = Testbed::open(&c, devices::stderr_report())
        .map_err(|f| f.to_string())?
        .with_stop_flag(&STOP);
    // The emergency paths, before anything can move: the torque-off packet for the signal
    // handlers and the stall watchdog, the shared heartbeat, the guardian process.
    let mut packet = [0u8; 64];
    let len = devices
        .bus()
        .torque_off_packet(&mut packet)
        .map_err(|f| f.to_string())?;
    let label = devices.bus().label().to_string();
    emergency::arm(
        devices.bus().raw_fd(),
        &packet[..len],
        c.safety.on_death,
        &label,
    );
    let page = SharedPage::create().map_err(|e| format!("the guardian's shared page: {e}"))?;
    let guardian = Guardian::spawn(
        devices.bus().raw_fd(),
        &page,
        &GuardianSpec {
            stall_ms: c.safety.stall_ms.get(),
            on_death: c.safety.on_death,
            hold_s: c.safety.hold_s.get(),
            packet: packet[..len].to_vec(),
            label: label.clone(),
        },
    )
    .map_err(|e| format!("the guardian process did not start: {e} (nothing moved)"))?;
    let heartbeat = page.leak();
    for w in cycle::realtime_setup(c.cycle.fifo_priority) {
        eprintln!("uvms-hil: {w}");
    }
    emergency::spawn_stall_watchdog(
        heartbeat,
        std::time::Duration::from_secs_f64(c.safety.stall_ms.get() * 1e-3),
        std::time::Duration::from_secs_f64(c.safety.hold_s.get()),
        format!(
            "{} ({})",
            controller_fmu.model_description().model_name,
            ctl_path.display()
        ),
        c.cycle.fifo_priority,
    );
    let result = drive(
        &c,
        true,
        &controller_fmu,
        &mut controller,
        &mut devices,
        &log_path,
        Some(heartbeat),
    );
    guardian.finish(heartbeat);
    let summary = match result {
        Ok(s) => s,
        Err(f) if devices.enable_attempted() => {
            eprintln!("uvms-hil: safe stop after a fault: {f}; exit 1");
            return Ok(ExitCode::from(EXIT_FAULT));
        }
        Err(f) => return Err(format!("{f} (nothing moved)")),
    };
    let bus = devices.bus().stats();
    println!("{}", summary.report());
    println!(
        "servo bus: {} Sync Reads, {} Sync Writes, {} replies missed ({} stale replies refused), {} CRC errors, {} late bytes",
        bus.sync_reads, bus.sync_writes, bus.missed, bus.stale, bus.crc_errors, bus.late_bytes
    );
    if let Some(imu) = devices.imu() {
        let s = imu.stats();
        println!(
            "imu: {} MTData2 packets, {} samples, {} without the mapped outputs, {} unparsable, {} checksum errors; {} repeats and {} older packets refused, {} gaps ({} packets lost), {} superseded in a drain, {} with the filter not valid, {} clock re-anchors",
            s.packets,
            s.samples,
            s.incomplete,
            s.bad_packets,
            imu.checksum_errors(),
            s.repeats,
            s.older,
            s.gaps,
            s.lost,
            s.superseded,
            s.filter_invalid,
            s.reanchors
        );
    }
    println!("log: {}", log_path.display());
    Ok(ending_code(&summary))
}

/// The last line and the exit status: whether the stop was carried out, then how the run
/// ended (`docs/hil.md`, "Exit status").
fn ending_code(summary: &cycle::Summary) -> ExitCode {
    let ended = match &summary.ending {
        Ending::Fault(f) => format!("a fault: {f}"),
        Ending::Finished => "the run finished".to_string(),
        Ending::Stopped => "stopped by a signal".to_string(),
    };
    if let Some(f) = &summary.stop_error {
        eprintln!(
            "uvms-hil: {ended}; the stop ({}) FAILED: {f}; check the arm; exit 3",
            summary.stop_did
        );
        return ExitCode::from(EXIT_STOP_FAILED);
    }
    match &summary.ending {
        Ending::Fault(_) => {
            eprintln!(
                "uvms-hil: safe stop after {ended}: {}; exit 1",
                summary.stop_did
            );
            ExitCode::from(EXIT_FAULT)
        }
        _ => {
            eprintln!("uvms-hil: {ended}; {}; exit 0", summary.stop_did);
            ExitCode::SUCCESS
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn sil(
    config: &Path,
    fmu: Option<PathBuf>,
    plant: Option<PathBuf>,
    log: Option<PathBuf>,
    realtime: Option<bool>,
    duration: Option<f64>,
    rate: Option<f64>,
) -> Result<ExitCode, String> {
    let c = with_overrides(config, rate, duration)?;
    let sil = c.sil.clone().ok_or_else(|| {
        format!(
            "{}: no [sil] section: the SIL mode needs sil.plant (the plant FMU)",
            config.display()
        )
    })?;
    let ctl_path = fmu.unwrap_or_else(|| c.resolve(&c.controller.fmu));
    let plant_path = plant.unwrap_or_else(|| c.resolve(&sil.plant));
    let log_path = log.unwrap_or_else(|| c.resolve(&c.log.path));
    check_log_path(config, &log_path)?;
    let controller_fmu = load_fmu(&ctl_path, c.controller.guid.as_deref())?;
    let plant_fmu = load_fmu(&plant_path, None)?;
    let mut controller = ControllerIo::new(&controller_fmu, &c).map_err(|f| f.to_string())?;
    let mut devices = SilPlant::new(plant_fmu, c.n_joints(), &sil.parameters, &sil.signals)
        .map_err(|f| f.to_string())?;
    let realtime = realtime.unwrap_or(c.cycle.realtime);
    if realtime {
        for w in cycle::realtime_setup(c.cycle.fifo_priority) {
            eprintln!("uvms-hil: {w}");
        }
    }
    let result = drive(
        &c,
        realtime,
        &controller_fmu,
        &mut controller,
        &mut devices,
        &log_path,
        None,
    );
    let summary = result.map_err(|f| f.to_string())?;
    println!("{}", summary.report());
    println!("log: {}", log_path.display());
    Ok(ending_code(&summary))
}

/// The loop with the signal handlers and, in real time on a terminal, the status line.
fn drive<D: uvms_hil::cycle::Devices>(
    c: &Config,
    realtime: bool,
    controller_fmu: &Fmu,
    controller: &mut ControllerIo,
    devices: &mut D,
    log_path: &Path,
    heartbeat: Option<&uvms_hil::safety::guardian::SharedState>,
) -> Result<cycle::Summary, cycle::Fault> {
    emergency::install_signal_handlers();
    let live = Arc::new(Live::default());
    let status = (c.log.status_line && realtime && is_terminal())
        .then(|| cycle::spawn_status_line(live.clone(), c.cycle.rate_hz));
    let spec = LoopSpec {
        config: c,
        realtime,
        stop: &STOP,
        live: live.clone(),
        x_zmp_index: c.signals.log.iter().position(|n| n == "x_zmp"),
        heartbeat,
    };
    let result = cycle::run(spec, controller_fmu, controller, devices, log_path);
    live.done.store(true, Ordering::Relaxed);
    if let Some(s) = status {
        let _ = s.join();
    }
    result
}

fn is_terminal() -> bool {
    // SAFETY: isatty takes a file descriptor number only.
    unsafe { libc::isatty(libc::STDERR_FILENO) == 1 }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Check {
            config,
            fmu,
            ping,
            ports,
        } => check(&config, fmu, ping, &ports).map(|()| ExitCode::SUCCESS),
        Command::Run {
            config,
            fmu,
            log,
            duration,
            ports,
        } => run(&config, fmu, log, duration, &ports),
        Command::Sil {
            config,
            fmu,
            plant,
            log,
            realtime,
            fast,
            duration,
            rate,
        } => {
            let rt = if realtime {
                Some(true)
            } else if fast {
                Some(false)
            } else {
                None
            };
            sil(&config, fmu, plant, log, rt, duration, rate)
        }
        Command::LogCsv { bin, output } => log_csv(&bin, output),
        Command::Guardian {
            bus_fd,
            state_fd,
            pipe_fd,
            parent,
            stall_ms,
            on_death,
            hold_s,
            packet,
            label,
        } => {
            let on_death = if on_death == "hold" {
                uvms_hil::config::OnFault::Hold
            } else {
                uvms_hil::config::OnFault::TorqueOff
            };
            let Some(packet) = guardian::unhex(&packet) else {
                eprintln!("uvms-hil guardian: --packet is not hex");
                return ExitCode::from(EXIT_REFUSED);
            };
            let args = GuardianArgs {
                bus_fd,
                state_fd,
                pipe_fd,
                parent,
                spec: GuardianSpec {
                    stall_ms,
                    on_death,
                    hold_s,
                    packet,
                    label,
                },
            };
            Ok(ExitCode::from(guardian::run_guardian(&args)))
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("uvms-hil: {e}");
            ExitCode::from(EXIT_REFUSED)
        }
    }
}
