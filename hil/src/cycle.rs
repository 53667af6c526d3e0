//! The runner's loop: read → step → write at a fixed rate, the same for the devices and for
//! the SIL plant.
//!
//! One cycle `k` at the deadline `t_k = k h`:
//! 1. **read**: the devices' reading (joint positions, pitch, pitch rate) at `t_k`;
//! 2. **step**: the reading set on the FMU's inputs, `fmi2DoStep(t_k, h)`, the commands got
//!    from its outputs (the commands for `t_{k+1}`);
//! 3. **check**: every command finite and inside its joint's limits, or a fault: a command
//!    that fails the check is never written;
//! 4. **write**: the commands to the devices;
//! 5. **log**: one binary record into the memory-mapped log ([`crate::cycle_log`]), stored
//!    before the next cycle starts; the CSV is written from it when the loop ends.
//!
//! Real time: absolute deadlines on CLOCK_MONOTONIC (`clock_nanosleep` with TIMER_ABSTIME), so
//! that the error does not accumulate; a cycle that ends after the next deadline is an
//! overrun: it is counted, the missed deadlines are skipped, and the FMU's next step covers the
//! time skipped. Nothing in a cycle allocates: the buffers are sized at start-up.
//!
//! Timing, per cycle: the wake-up jitter, the read/step/write durations, the time in the
//! devices' system calls ([`crate::io_meter`]) and the runner's own time, which is the cycle's
//! wall time from the wake-up to the stored record minus those system calls. The own time is
//! what the runner's code costs (decoding, the FMU, the checks, encoding, the log); it counts a
//! preemption by another process too, so its median is the figure to read.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use crate::config::{Config, OnFault};
use crate::cycle_log::{self, CycleLog};
use crate::fmu_host::Fmu;
use crate::io_meter::{self, monotonic_ns};
use crate::realtime::{sleep_until_ns, thread_usage};
use crate::safety::emergency;
use crate::safety::guardian::{Phase, SharedState};
use crate::safety::monitors::{check_start, LateMonitor, MotionLimiter, TrackingMonitor};

pub use crate::config::{MAX_EXTRA, MAX_JOINTS};
pub use crate::controller_io::{set_parameter, ControllerIo};
pub use crate::realtime::realtime_setup;
pub use crate::status_line::{spawn_status_line, Live};
pub use crate::summary::{Ending, Histogram, Summary};

/// What the devices report at the start of a cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Reading {
    /// Joint positions \[rad\].
    pub q: [f64; MAX_JOINTS],
    /// Pitch \[rad\], positive nose-up.
    pub pitch: f64,
    /// Pitch rate \[rad/s\].
    pub pitch_rate: f64,
}

/// What the cycle sends.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Command {
    /// Goal positions \[rad\].
    pub q: [f64; MAX_JOINTS],
    /// Rate commands \[rad/s\] (zero when the FMU gives none).
    pub qd: [f64; MAX_JOINTS],
}

pub use crate::safety::{Fault, Source};

/// How a stop goes: what it does, and whether the bus can still be used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopPlan {
    /// Hold (for `hold_s`, then torque off) or torque off.
    pub how: OnFault,
    /// The hold's length \[s\].
    pub hold_s: f64,
    /// False after a fault of the bus itself: nothing more can be sent or confirmed.
    pub bus_usable: bool,
}

/// The devices the loop drives: the testbed's servos and IMU, or the SIL plant.
pub trait Devices {
    /// Start-up, nothing moving yet: the first reading (devices found, the stream there).
    fn start(&mut self) -> Result<Reading, Fault>;
    /// Just before motion: the positions read again into `out` (the FMU's initialization may
    /// have taken long), so that the start checks compare the first command with where the arm
    /// is now. Default: `out` as it is.
    fn confirm_start(&mut self, _out: &mut Reading) -> Result<(), Fault> {
        Ok(())
    }
    /// Motion on (torque enable), with the command the FMU gives after its initialization.
    fn enable(&mut self, first: &Command) -> Result<(), Fault>;
    /// The reading at `t` \[s\] into `out`.
    fn read(&mut self, t: f64, out: &mut Reading) -> Result<(), Fault>;
    /// Sends `cmd`; `h` is the time to the next cycle \[s\].
    fn write(&mut self, t: f64, h: f64, cmd: &Command) -> Result<(), Fault>;
    /// The safe stop after a fault, or the orderly stop; an error when it could not be
    /// carried out or confirmed.
    fn stop(&mut self, plan: StopPlan) -> Result<(), Fault>;
    /// What [`stop`](Devices::stop) does with `plan`, in words, for the summary.
    fn stop_words(&self, plan: &StopPlan) -> String {
        match (plan.how, plan.bus_usable) {
            (_, false) => "torque off attempted (the bus failed)".to_string(),
            (OnFault::Hold, true) => {
                format!("held the last goals {} s, then torque off", plan.hold_s)
            }
            (OnFault::TorqueOff, true) => "torque off".to_string(),
        }
    }
    /// Names of extra logged values (e.g. the SIL plant's truth).
    fn extra_names(&self) -> Vec<String> {
        Vec::new()
    }
    /// The extra values, after `write`, into `out` (`extra_names().len()` of them).
    fn extra(&mut self, _out: &mut [f64]) -> Result<(), Fault> {
        Ok(())
    }
}

/// Everything the loop needs besides the devices.
pub struct LoopSpec<'a> {
    /// The configuration.
    pub config: &'a Config,
    /// Keep real time (false: as fast as possible).
    pub realtime: bool,
    /// Set by Ctrl-C / SIGTERM / SIGHUP / SIGQUIT.
    pub stop: &'a AtomicBool,
    /// For the status line.
    pub live: Arc<Live>,
    /// Index of `x_zmp` among the controller's extra outputs, for the status line.
    pub x_zmp_index: Option<usize>,
    /// The heartbeat the stall watchdog and the guardian read (`None`: not watched).
    pub heartbeat: Option<&'a SharedState>,
}

/// The phase of the heartbeat, if there is one.
#[inline]
fn beat(h: Option<&SharedState>, phase: Phase, now_ns: u64) {
    if let Some(h) = h {
        h.enter_at(phase, now_ns);
    }
}

/// Runs the loop until the duration, a signal or a fault; the devices are stopped (safely on a
/// fault) and the log is complete up to the last cycle in every case.
pub fn run<D: Devices>(
    spec: LoopSpec<'_>,
    fmu: &Fmu,
    controller: &mut ControllerIo,
    devices: &mut D,
    log_path: &Path,
) -> Result<Summary, Fault> {
    let config = spec.config;
    let safety = &config.safety;
    let n = config.n_joints();
    let h = 1.0 / config.cycle.rate_hz;
    // the time grid in integer nanoseconds, as the co-simulation masters count it
    let h_ns = (h * 1e9).round() as u64;
    let max_cycles = config.cycle.duration_s.map(|d| (d / h).round() as u64);
    let extra_names: Vec<String> = controller.extra_names().to_vec();
    let device_names = devices.extra_names();
    let mut columns: Vec<String> = [
        "cycle", "t", "h", "wall", "period", "jitter", "read_s", "step_s", "write_s",
    ]
    .map(String::from)
    .to_vec();
    columns.extend(config.signals.q_meas.iter().cloned());
    columns.push("pitch".into());
    columns.push("pitch_rate".into());
    columns.extend(config.signals.q_cmd.iter().cloned());
    columns.extend((1..=n).map(|i| format!("qd_cmd_{i}")));
    columns.push("limited".into());
    columns.extend(extra_names.iter().cloned());
    columns.extend(device_names.iter().cloned());
    let mut values = vec![0.0; columns.len()];
    let exit_plan = |how: OnFault| StopPlan {
        how,
        hold_s: safety.hold_s.get(),
        bus_usable: true,
    };

    // Start-up, nothing moving: the devices' first reading, the FMU initialised from it, its
    // first command checked, the log opened, the positions read again and the first command
    // compared with them; only then motion on. A refusal on the way stops the devices
    // (nothing was enabled) and leaves no log.
    let mut reading = devices.start()?;
    let started = (|| {
        let cmd = controller.initialize(fmu, config, 0.0, &reading)?;
        check_command(config, &cmd)?;
        let bin = cycle_log::binary_path(log_path);
        if bin == log_path {
            return Err(Fault::new(
                "log",
                format!(
                    "{}: the CSV log's path must not end in .bin (that is the binary log's)",
                    log_path.display()
                ),
            ));
        }
        let log = CycleLog::create(&bin, &columns, max_cycles)
            .map_err(|e| Fault::new("log", e.to_string()))?;
        // The CSV now, with its header only: a path that cannot be written is refused before
        // anything moves, and a crash leaves this header, not an earlier run's rows.
        if let Err(e) = std::fs::write(log_path, columns.join(",") + "\n") {
            log.discard();
            return Err(Fault::new("log", format!("{}: {e}", log_path.display())));
        }
        let checked = devices.confirm_start(&mut reading).and_then(|()| {
            check_start(
                &config.joints,
                &reading.q[..n],
                &cmd.q[..n],
                safety.max_start_error.get(),
            )
        });
        if let Err(f) = checked {
            log.discard();
            let _ = std::fs::remove_file(log_path);
            return Err(f);
        }
        if spec.stop.load(Ordering::Relaxed) {
            log.discard();
            let _ = std::fs::remove_file(log_path);
            return Err(Fault::new(
                "runner",
                "stopped by a signal during start-up; nothing moved",
            ));
        }
        Ok((cmd, log))
    })();
    let (mut cmd, mut log) = match started {
        Ok(v) => v,
        Err(f) => {
            let _ = devices.stop(exit_plan(OnFault::TorqueOff));
            return Err(f);
        }
    };
    // the log grows ahead of the loop, in a thread of its own (a run without a duration)
    let _grower = log.spawn_grower();
    if let Err(f) = devices.enable(&cmd) {
        let _ = devices.stop(exit_plan(OnFault::TorqueOff));
        log.discard();
        let _ = std::fs::remove_file(log_path);
        return Err(f);
    }

    let mut late = LateMonitor::new(safety.max_late_periods.get(), safety.max_overruns.get());
    // from the first goals, the ones `enable` sent (within max_start_error of the arm)
    let mut limiter = MotionLimiter::new(
        n,
        safety.max_speed.get(),
        safety.max_accel.get(),
        safety.on_limit,
        &cmd.q[..n],
    );
    let mut tracking = TrackingMonitor::new(
        n,
        safety.max_tracking_error.get(),
        safety.tracking_time_s.get(),
    );
    // the goals sent last (the first command, which enable sent)
    let mut sent = cmd.q;
    let mut extra = [0.0; MAX_EXTRA];
    let mut dev_extra = vec![0.0; device_names.len()];
    let mut summary = Summary {
        cycles: 0,
        overruns: 0,
        skipped: 0,
        limited: 0,
        worst_tracking: 0.0,
        stop_error: None,
        stop_did: String::new(),
        fmu_log: (0, 0),
        jitter: Histogram::new(),
        read: Histogram::new(),
        step: Histogram::new(),
        write: Histogram::new(),
        wall: 0.0,
        t_end: 0.0,
        ending: Ending::Finished,
        realtime: spec.realtime,
        devices: Vec::new(),
        own: Histogram::new(),
        runner: Histogram::new(),
        io: Histogram::new(),
        io_calls: 0,
        user_sys: (0.0, 0.0),
        log: (0, 0.0),
        log_error: None,
        log_grown_in_loop: 0,
    };
    let usage0 = thread_usage();
    let start_wall = Instant::now();
    let start_ns = monotonic_ns();
    let mut deadline_index: u64 = 0;
    let mut cycle: u64 = 0;
    let mut previous_woke: Option<u64> = None;
    let hb = spec.heartbeat;
    beat(hb, Phase::Sleep, start_ns);
    // A panic in the loop (the runner's own code: an FMU's C code cannot unwind into it) ends
    // the loop like a fault, so that the stop below still runs.
    let looped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| loop {
        if spec.stop.load(Ordering::Relaxed) {
            break Ending::Stopped;
        }
        if max_cycles.is_some_and(|m| deadline_index >= m) {
            break Ending::Finished;
        }
        let deadline = start_ns + deadline_index * h_ns;
        if spec.realtime {
            sleep_until_ns(deadline);
        }
        let cycle_start = monotonic_ns();
        beat(hb, Phase::Read, cycle_start);
        let io_start = io_meter::snapshot();
        let woke = if spec.realtime {
            cycle_start
        } else {
            deadline.max(cycle_start)
        };
        let jitter_ns = if spec.realtime {
            woke.saturating_sub(deadline)
        } else {
            0
        };
        let t = (deadline_index * h_ns) as f64 / 1e9;
        // the deadlines missed by the last cycle are skipped: this step covers them
        let mut next_index = deadline_index + 1;
        if spec.realtime {
            let late_by = woke.saturating_sub(start_ns) / h_ns;
            if late_by >= next_index {
                next_index = late_by + 1;
            }
        }
        if let Some(m) = max_cycles {
            next_index = next_index.min(m);
        }
        // the deadlines skipped (none past the end of the run)
        summary.skipped += next_index - deadline_index - 1;
        // no step longer than safety.max_late_periods
        if let Err(f) = late.check_step(next_index - deadline_index, h) {
            break Ending::Fault(f);
        }
        // as libcosim (and the fmpy master) compute it: the difference of the two points
        let step = (next_index * h_ns) as f64 / 1e9 - t;

        let t0 = cycle_start;
        if let Err(f) = devices.read(t, &mut reading) {
            break Ending::Fault(f);
        }
        if let Err(f) = tracking.check(step, &reading.q[..n], &sent[..n]) {
            break Ending::Fault(f);
        }
        let t1 = monotonic_ns();
        beat(hb, Phase::Step, t1);
        if let Err(f) = controller.step(t, step, &reading, &mut cmd, &mut extra) {
            break Ending::Fault(f);
        }
        let t2 = monotonic_ns();
        beat(hb, Phase::Write, t2);
        if let Err(f) = check_command(config, &cmd) {
            break Ending::Fault(f);
        }
        let clamped = match limiter.limit(step, &mut cmd.q[..n]) {
            Ok(c) => c,
            Err(f) => break Ending::Fault(f),
        };
        if clamped {
            // the clamped goal is checked again: braking may carry it past a limit
            if let Err(f) = check_command(config, &cmd) {
                break Ending::Fault(f);
            }
        }
        if emergency::FROZEN.load(Ordering::SeqCst) {
            // the stall watchdog is holding and will end the process: send nothing more
            loop {
                std::thread::park();
            }
        }
        if let Err(f) = devices.write(t, step, &cmd) {
            break Ending::Fault(f);
        }
        sent = cmd.q;
        let t3 = monotonic_ns();
        beat(hb, Phase::Log, t3);
        if let Err(f) = devices.extra(&mut dev_extra) {
            break Ending::Fault(f);
        }
        summary.jitter.add(jitter_ns);
        summary.read.add(t1 - t0);
        summary.step.add(t2 - t1);
        summary.write.add(t3 - t2);

        let mut k = 0;
        let mut put = |v: f64| {
            values[k] = v;
            k += 1;
        };
        put(cycle as f64);
        put(t);
        put(step);
        put((woke - start_ns) as f64 / 1e9);
        put(previous_woke.map_or(0.0, |p| woke.saturating_sub(p) as f64 / 1e9));
        put(jitter_ns as f64 / 1e9);
        put((t1 - t0) as f64 / 1e9);
        put((t2 - t1) as f64 / 1e9);
        put((t3 - t2) as f64 / 1e9);
        for &q in &reading.q[..n] {
            put(q);
        }
        put(reading.pitch);
        put(reading.pitch_rate);
        for &q in &cmd.q[..n] {
            put(q);
        }
        for &qd in &cmd.qd[..n] {
            put(qd);
        }
        put(if clamped { 1.0 } else { 0.0 });
        for &x in &extra[..extra_names.len()] {
            put(x);
        }
        for &x in &dev_extra {
            put(x);
        }
        if let Err(e) = log.record(&values) {
            break Ending::Fault(Fault::new("log", e.to_string()));
        }
        let end = monotonic_ns();
        let io = io_meter::snapshot().since(io_start);
        let own = (end - cycle_start).saturating_sub(io.ns);
        summary.own.add(own);
        summary.runner.add(own.saturating_sub(t2 - t1));
        summary.io.add(io.ns);
        summary.io_calls += io.calls;

        cycle += 1;
        deadline_index = next_index;
        previous_woke = Some(woke);
        if let Some(hb) = hb {
            hb.cycle_done(cycle);
            hb.enter_at(Phase::Sleep, end);
        }
        // an overrun: the cycle ended after the next deadline (`docs/hil.md`)
        let overran = spec.realtime
            && max_cycles.is_none_or(|m| next_index < m)
            && end > start_ns + next_index * h_ns;
        let late_result = late.cycle_ended(overran);
        let live = &spec.live;
        live.cycles.store(cycle, Ordering::Relaxed);
        live.overruns.store(late.overruns(), Ordering::Relaxed);
        live.jitter_max_ns.fetch_max(jitter_ns, Ordering::Relaxed);
        live.pitch_bits
            .store(reading.pitch.to_bits(), Ordering::Relaxed);
        if let Some(i) = spec.x_zmp_index {
            live.x_zmp_bits.store(extra[i].to_bits(), Ordering::Relaxed);
        }
        if let Err(f) = late_result {
            break Ending::Fault(f);
        }
    }));
    beat(hb, Phase::Stopping, monotonic_ns());
    let ending = match looped {
        Ok(e) => e,
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".into());
            Ending::Fault(Fault::of(
                Source::Runner,
                "runner",
                format!("panic in the loop: {what}"),
            ))
        }
    };
    // a fault stops as safety.on_fault says, the orderly end as safety.on_exit
    let plan = match &ending {
        Ending::Fault(f) => StopPlan {
            how: safety.on_fault,
            hold_s: safety.hold_s.get(),
            bus_usable: f.source.bus_usable(),
        },
        _ => exit_plan(safety.on_exit),
    };
    summary.stop_did = devices.stop_words(&plan);
    summary.stop_error = devices.stop(plan).err();
    emergency::disarm();
    controller.terminate();
    summary.fmu_log = controller.finish_log();
    spec.live.done.store(true, Ordering::Relaxed);
    let usage1 = thread_usage();
    summary.user_sys = (usage1.0 - usage0.0, usage1.1 - usage0.1);
    summary.cycles = cycle;
    summary.overruns = late.overruns();
    summary.limited = limiter.limited();
    summary.worst_tracking = tracking.worst();
    summary.devices = device_names
        .iter()
        .cloned()
        .zip(dev_extra.iter().copied())
        .collect();
    summary.wall = start_wall.elapsed().as_secs_f64();
    summary.t_end = (deadline_index * h_ns) as f64 / 1e9;
    // the log: the binary file truncated to its records, then the CSV written from it
    let t_log = Instant::now();
    summary.log.0 = log.records();
    summary.log_grown_in_loop = log.grown_in_loop();
    if log.records() >= 200_000 {
        // (about 0.4 s a 100 000 records of 40 columns) say why the exit waits
        eprintln!(
            "uvms-hil: writing the CSV of {} records to {} (the devices are stopped)",
            log.records(),
            log_path.display()
        );
    }
    let logged = log
        .finish()
        .and_then(|bin| cycle_log::convert(&bin, log_path))
        .map_err(|e| Fault::new("log", e.to_string()));
    summary.log.1 = t_log.elapsed().as_secs_f64();
    summary.log_error = logged.as_ref().err().map(|f| f.what.clone());
    summary.ending = match (ending, logged) {
        // a fault first, and a failed CSV said with it (not dropped)
        (Ending::Fault(f), Err(l)) => Ending::Fault(Fault::of(
            f.source,
            f.device,
            format!("{}; and the CSV was not written: {}", f.what, l.what),
        )),
        (Ending::Fault(f), _) => Ending::Fault(f),
        (_, Err(f)) => Ending::Fault(f),
        (e, Ok(_)) => e,
    };
    beat(hb, Phase::Finished, monotonic_ns());
    Ok(summary)
}

/// A command must be finite and inside its joint's limits; otherwise it is never sent.
pub fn check_command(config: &Config, cmd: &Command) -> Result<(), Fault> {
    for (i, (q, lim)) in cmd.q.iter().zip(&config.joints).enumerate() {
        let name = &config.signals.q_cmd[i];
        if !q.is_finite() {
            return Err(Fault::new(
                "controller",
                format!("{name} = {q} is not finite; not sent"),
            ));
        }
        if *q < lim.min || *q > lim.max {
            return Err(Fault::new(
                "controller",
                format!(
                    "{name} = {q} rad is outside joints[{i}]'s limits [{}, {}]; not sent",
                    lim.min, lim.max
                ),
            ));
        }
    }
    Ok(())
}
