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

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::config::{Config, OnFault, ParamValue};
use crate::cycle_log::{self, CycleLog};
use crate::fmu_host::log_ring::Drain;
use crate::fmu_host::{Causality, Fmu, Instance, RingSink, ValueReference, VariableType};
use crate::io_meter::{self, monotonic_ns};
use crate::safety::emergency;
use crate::safety::guardian::{Phase, SharedState};
use crate::safety::monitors::{check_start, LateMonitor, MotionLimiter, TrackingMonitor};

/// Most joints a configuration may have (the buffers are fixed arrays).
pub const MAX_JOINTS: usize = 8;
/// Most extra logged outputs per FMU.
pub const MAX_EXTRA: usize = 32;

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
    /// Names of extra logged values (e.g. the SIL plant's truth).
    fn extra_names(&self) -> Vec<String> {
        Vec::new()
    }
    /// The extra values, after `write`, into `out` (`extra_names().len()` of them).
    fn extra(&mut self, _out: &mut [f64]) -> Result<(), Fault> {
        Ok(())
    }
}

/// The controller FMU with its variables resolved from the configuration.
pub struct ControllerIo {
    instance: Instance,
    n: usize,
    q_meas: Vec<ValueReference>,
    inputs_vr: Vec<ValueReference>,
    inputs: Vec<f64>,
    outputs_vr: Vec<ValueReference>,
    outputs: Vec<f64>,
    has_qd: bool,
    extra_real: Vec<(usize, ValueReference)>,
    extra_int: Vec<(usize, ValueReference)>,
    extra_names: Vec<String>,
    ints: Vec<i32>,
    int_vr: Vec<ValueReference>,
    log_drain: Option<Drain>,
}

fn lookup(
    fmu: &Fmu,
    what: &str,
    name: &str,
    causality: &[Causality],
) -> Result<(ValueReference, VariableType), Fault> {
    let v = fmu
        .variable(name)
        .map_err(|e| Fault::new(what, e.to_string()))?;
    if !causality.contains(&v.causality) {
        return Err(Fault::new(
            what,
            format!(
                "{}: variable '{name}' is {:?}, expected {:?}",
                fmu.path().display(),
                v.causality,
                causality
            ),
        ));
    }
    Ok((v.value_reference, v.var_type))
}

fn real_vr(fmu: &Fmu, what: &str, name: &str, c: Causality) -> Result<ValueReference, Fault> {
    let (vr, t) = lookup(fmu, what, name, &[c])?;
    if t != VariableType::Real {
        return Err(Fault::new(
            what,
            format!(
                "{}: variable '{name}' is {t:?}, expected Real",
                fmu.path().display()
            ),
        ));
    }
    Ok(vr)
}

/// Sets a parameter (or start value) by name with the variable's own type.
pub fn set_parameter(
    fmu: &Fmu,
    inst: &mut Instance,
    what: &str,
    name: &str,
    value: ParamValue,
) -> Result<(), Fault> {
    let (vr, t) = lookup(fmu, what, name, &[Causality::Parameter, Causality::Input])?;
    let bad = |why: &str| {
        Fault::new(
            what,
            format!("parameter '{name}' = {value:?}: {why} ({t:?})"),
        )
    };
    let r = match (t, value) {
        (VariableType::Real, v) => {
            inst.set_real(&[vr], &[v.as_real().ok_or_else(|| bad("not a number"))?])
        }
        (VariableType::Integer | VariableType::Enumeration, ParamValue::Int(i)) => {
            let i = i32::try_from(i).map_err(|_| bad("out of range"))?;
            inst.set_integer(&[vr], &[i])
        }
        (VariableType::Boolean, ParamValue::Bool(b)) => inst.set_boolean(&[vr], &[b]),
        _ => return Err(bad("the wrong type")),
    };
    r.map_err(|e| Fault::new(what, e.to_string()))
}

impl ControllerIo {
    /// Instantiates the controller FMU and resolves every configured variable (a missing one
    /// is an error naming it).
    pub fn new(fmu: &Fmu, config: &Config) -> Result<ControllerIo, Fault> {
        const W: &str = "controller";
        let s = &config.signals;
        let n = config.n_joints();
        let q_meas = s
            .q_meas
            .iter()
            .map(|name| real_vr(fmu, W, name, Causality::Input))
            .collect::<Result<Vec<_>, _>>()?;
        let mut inputs_vr = q_meas.clone();
        for name in [&s.pitch, &s.pitch_rate].into_iter().flatten() {
            inputs_vr.push(real_vr(fmu, W, name, Causality::Input)?);
        }
        let mut outputs_vr = Vec::new();
        for name in s.q_cmd.iter().chain(&s.qd_cmd) {
            outputs_vr.push(real_vr(fmu, W, name, Causality::Output)?);
        }
        let mut extra_real = Vec::new();
        let mut extra_int = Vec::new();
        for (i, name) in s.log.iter().enumerate() {
            let (vr, t) = lookup(fmu, W, name, &[Causality::Output, Causality::Local])?;
            match t {
                VariableType::Real => extra_real.push((i, vr)),
                VariableType::Integer | VariableType::Enumeration => extra_int.push((i, vr)),
                other => {
                    return Err(Fault::new(
                        W,
                        format!(
                            "signals.log: '{name}' is {other:?}; only Real and Integer are logged"
                        ),
                    ))
                }
            }
        }
        for (_, vr) in &extra_real {
            outputs_vr.push(*vr);
        }
        let int_vr: Vec<_> = extra_int.iter().map(|&(_, vr)| vr).collect();
        // its log lines through a ring, printed by a thread of its own: an FMU that logs in its
        // step costs the loop no allocation, lock or terminal write
        let sink = RingSink::new();
        let instance = fmu
            .instantiate_with_sink(&config.controller.instance, false, Arc::new(sink.clone()))
            .map_err(|e| Fault::new(W, e.to_string()))?;
        let log_drain = Some(sink.spawn_drain());
        Ok(ControllerIo {
            instance,
            n,
            inputs: vec![0.0; inputs_vr.len()],
            outputs: vec![0.0; outputs_vr.len()],
            q_meas,
            inputs_vr,
            outputs_vr,
            has_qd: !s.qd_cmd.is_empty(),
            extra_names: s.log.clone(),
            ints: vec![0; int_vr.len()],
            int_vr,
            extra_real,
            extra_int,
            log_drain,
        })
    }

    /// The FMU's log lines so far and those dropped because the ring was full, once the run is
    /// over (the rest printed).
    pub fn finish_log(&mut self) -> (u64, u64) {
        self.log_drain.take().map_or((0, 0), |d| d.finish())
    }

    /// The names of the extra logged outputs.
    pub fn extra_names(&self) -> &[String] {
        &self.extra_names
    }

    /// Initialization: the parameters, then the first reading on the inputs, then
    /// fmi2ExitInitializationMode; returns the first command.
    pub fn initialize(
        &mut self,
        fmu: &Fmu,
        config: &Config,
        t0: f64,
        first: &Reading,
    ) -> Result<Command, Fault> {
        const W: &str = "controller";
        let e = |e: crate::fmu_host::Error| Fault::new(W, e.to_string());
        self.instance.setup_experiment(None, t0, None).map_err(e)?;
        self.instance.enter_initialization_mode().map_err(e)?;
        for (name, v) in &config.controller.parameters {
            set_parameter(fmu, &mut self.instance, W, name, *v)?;
        }
        self.set_inputs(first)?;
        self.instance.exit_initialization_mode().map_err(e)?;
        let mut cmd = Command::default();
        let mut extra = [0.0; MAX_EXTRA];
        self.outputs(&mut cmd, &mut extra)?;
        debug_assert_eq!(self.q_meas.len(), self.n);
        Ok(cmd)
    }

    fn set_inputs(&mut self, r: &Reading) -> Result<(), Fault> {
        let n = self.n;
        self.inputs[..n].copy_from_slice(&r.q[..n]);
        let mut k = n;
        for v in [r.pitch, r.pitch_rate] {
            if k < self.inputs.len() {
                self.inputs[k] = v;
                k += 1;
            }
        }
        self.instance
            .set_real(&self.inputs_vr, &self.inputs)
            .map_err(|e| Fault::new("controller", e.to_string()))
    }

    fn outputs(&mut self, cmd: &mut Command, extra: &mut [f64]) -> Result<(), Fault> {
        let e = |e: crate::fmu_host::Error| Fault::new("controller", e.to_string());
        self.instance
            .get_real(&self.outputs_vr, &mut self.outputs)
            .map_err(e)?;
        let n = self.n;
        cmd.q[..n].copy_from_slice(&self.outputs[..n]);
        let mut k = n;
        if self.has_qd {
            cmd.qd[..n].copy_from_slice(&self.outputs[n..2 * n]);
            k = 2 * n;
        }
        for (j, &(i, _)) in self.extra_real.iter().enumerate() {
            extra[i] = self.outputs[k + j];
        }
        if !self.int_vr.is_empty() {
            self.instance
                .get_integer(&self.int_vr, &mut self.ints)
                .map_err(e)?;
            for (j, &(i, _)) in self.extra_int.iter().enumerate() {
                extra[i] = f64::from(self.ints[j]);
            }
        }
        Ok(())
    }

    /// One step: the reading in, fmi2DoStep(t, h), the command and the extra outputs out.
    pub fn step(
        &mut self,
        t: f64,
        h: f64,
        r: &Reading,
        cmd: &mut Command,
        extra: &mut [f64],
    ) -> Result<(), Fault> {
        self.set_inputs(r)?;
        match self.instance.do_step(t, h, true) {
            Ok(crate::fmu_host::StepOutcome::Completed) => {}
            Ok(other) => {
                return Err(Fault::new(
                    "controller",
                    format!("fmi2DoStep at t = {t} s: {other:?}"),
                ))
            }
            Err(e) => return Err(Fault::new("controller", e.to_string())),
        }
        self.outputs(cmd, extra)
    }

    /// fmi2Terminate (after the loop).
    pub fn terminate(&mut self) {
        let _ = self.instance.terminate();
    }
}

/// Live values for the status line, written by the loop, read by the status thread.
#[derive(Default)]
pub struct Live {
    cycles: AtomicU64,
    overruns: AtomicU64,
    jitter_max_ns: AtomicU64,
    pitch_bits: AtomicU64,
    x_zmp_bits: AtomicU64,
    /// Set when the loop ends.
    pub done: AtomicBool,
}

impl Live {
    /// One line for a person at the rig.
    pub fn line(&self, rate_hz: f64, elapsed: f64) -> String {
        let cycles = self.cycles.load(Ordering::Relaxed);
        format!(
            "t {elapsed:7.2} s  cycles {cycles}  rate {:.0} Hz (set {rate_hz:.0})  jitter max {:.1} us  overruns {}  pitch {:+.2} deg  x_zmp {:+.2} mm",
            if elapsed > 0.0 { cycles as f64 / elapsed } else { 0.0 },
            self.jitter_max_ns.load(Ordering::Relaxed) as f64 / 1e3,
            self.overruns.load(Ordering::Relaxed),
            f64::from_bits(self.pitch_bits.load(Ordering::Relaxed)).to_degrees(),
            f64::from_bits(self.x_zmp_bits.load(Ordering::Relaxed)) * 1e3,
        )
    }
}

/// A histogram of durations \[ns\] in log-linear bins: exact below 128 ns, then 128 bins per
/// power of two, so a quantile is within 1/128 (0.8 %) of the true value at any size, from a
/// 2 µs cycle to a 100 ms stall, in 60 KB allocated once.
pub struct Histogram {
    bins: Vec<u64>,
    count: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl Histogram {
    const SUB: u64 = 128;
    const BINS: usize = (Self::SUB + 57 * Self::SUB) as usize;

    /// An empty histogram (allocated here, not per sample).
    pub fn new() -> Self {
        Histogram {
            bins: vec![0; Self::BINS],
            count: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }

    /// The bin of `ns`.
    fn bin(ns: u64) -> usize {
        if ns < Self::SUB {
            return ns as usize;
        }
        let e = 63 - u64::from(ns.leading_zeros()); // >= 7
        let mantissa = ns >> (e - 7); // 128..=255
        (Self::SUB + (e - 7) * Self::SUB + (mantissa - Self::SUB)) as usize
    }

    /// The largest value in bin `i` \[ns\].
    fn upper(i: usize) -> u64 {
        let i = i as u64;
        if i < Self::SUB {
            return i;
        }
        let shift = (i - Self::SUB) / Self::SUB;
        let mantissa = Self::SUB + (i - Self::SUB) % Self::SUB;
        ((mantissa + 1) << shift).wrapping_sub(1) // the last bin ends at u64::MAX
    }

    /// Adds one duration.
    pub fn add(&mut self, ns: u64) {
        self.bins[Self::bin(ns)] += 1;
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
    }

    /// The `p`-quantile (0..=1): the upper edge of its bin, at most the largest value \[s\].
    pub fn quantile(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let want = ((p * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += c;
            if seen >= want {
                return Self::upper(i).min(self.max_ns) as f64 * 1e-9;
            }
        }
        self.max_ns as f64 * 1e-9
    }

    /// The largest duration \[s\].
    pub fn max(&self) -> f64 {
        self.max_ns as f64 * 1e-9
    }

    /// The mean \[s\].
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64 * 1e-9
        }
    }
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

/// How the loop ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// The configured duration ran out.
    Finished,
    /// Ctrl-C or SIGTERM.
    Stopped,
    /// A fault, after the safe stop.
    Fault(Fault),
}

/// The summary printed at the end.
pub struct Summary {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that ended after the next deadline.
    pub overruns: u64,
    /// Deadlines skipped (a late cycle's next step covers them).
    pub skipped: u64,
    /// Cycles whose goals the speed and acceleration limits clamped.
    pub limited: u64,
    /// The largest tracking error |q_meas − q_cmd| seen \[rad\].
    pub worst_tracking: f64,
    /// How the stop went: `None` when it was carried out (and confirmed where the devices
    /// confirm), else why not.
    pub stop_error: Option<Fault>,
    /// What the stop did, in words.
    pub stop_did: String,
    /// The controller FMU's log lines: printed, and dropped because the ring was full.
    pub fmu_log: (u64, u64),
    /// Wake-up jitter (time after the deadline).
    pub jitter: Histogram,
    /// Read, step and write durations.
    pub read: Histogram,
    /// FMU step durations.
    pub step: Histogram,
    /// Device write durations.
    pub write: Histogram,
    /// Wall-clock time of the loop \[s\].
    pub wall: f64,
    /// Simulated time at the end \[s\].
    pub t_end: f64,
    /// How it ended.
    pub ending: Ending,
    /// Whether the loop kept real time.
    pub realtime: bool,
    /// The devices' extra values after the last cycle, by name (the servo bus's missed replies
    /// and CRC errors, for example: the retries of the run).
    pub devices: Vec<(String, f64)>,
    /// The runner's own time per cycle: the wall time from the wake-up to the stored log
    /// record, minus the devices' system calls (module doc).
    pub own: Histogram,
    /// `own` without the controller FMU's step (fmi2SetReal, fmi2DoStep, fmi2Get*: the `step`
    /// column): the runner's code alone (the devices' codecs and drivers, the checks, the log);
    /// in SIL the plant FMU's step too.
    pub runner: Histogram,
    /// The time in the devices' system calls per cycle (their waits for replies included).
    pub io: Histogram,
    /// The devices' system calls over the run.
    pub io_calls: u64,
    /// The loop thread's user and system CPU time over the run \[s\] (getrusage; the kernel
    /// samples it at its tick, so it is an estimate).
    pub user_sys: (f64, f64),
    /// The binary log's records and the time its conversion to CSV took \[s\].
    pub log: (u64, f64),
    /// Why the CSV was not written, if it was not (the binary log still has the records).
    pub log_error: Option<String>,
}

impl Summary {
    /// The lines printed at the end.
    pub fn report(&self) -> String {
        let us = |s: f64| s * 1e6;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "cycles {}  overruns {} (deadlines skipped {})  goals limited {}  worst tracking error {:.4} rad  simulated {:.3} s in {:.3} s wall ({:.1}x real time)",
            self.cycles,
            self.overruns,
            self.skipped,
            self.limited,
            self.worst_tracking,
            self.t_end,
            self.wall,
            if self.wall > 0.0 {
                self.t_end / self.wall
            } else {
                f64::INFINITY
            }
        );
        if self.realtime {
            let _ = writeln!(
                out,
                "jitter p50 {:.1} us  p99 {:.1} us  max {:.1} us",
                us(self.jitter.quantile(0.5)),
                us(self.jitter.quantile(0.99)),
                us(self.jitter.max())
            );
        } else {
            let _ = writeln!(out, "jitter: none (as fast as possible, no deadlines)");
        }
        let _ = writeln!(
            out,
            "read mean {:.2} us max {:.1} us; step mean {:.2} us max {:.1} us; write mean {:.2} us max {:.1} us",
            us(self.read.mean()),
            us(self.read.max()),
            us(self.step.mean()),
            us(self.step.max()),
            us(self.write.mean()),
            us(self.write.max())
        );
        let per = |x: f64| {
            if self.cycles > 0 {
                us(x) / self.cycles as f64
            } else {
                0.0
            }
        };
        let _ = writeln!(
            out,
            "runner own time per cycle (device system calls excluded): p50 {:.2} us  mean {:.2} us  p99 {:.1} us  max {:.1} us",
            us(self.own.quantile(0.5)),
            us(self.own.mean()),
            us(self.own.quantile(0.99)),
            us(self.own.max())
        );
        // no device system call at all: the SIL plant, whose step is then in the rest
        let sil = self.io_calls == 0;
        let _ = writeln!(
            out,
            "of it without the controller FMU's step ({}): p50 {:.2} us  mean {:.2} us  p99 {:.1} us",
            if sil {
                "the loop, the log and the SIL plant FMU's step"
            } else {
                "the runner's code alone"
            },
            us(self.runner.quantile(0.5)),
            us(self.runner.mean()),
            us(self.runner.quantile(0.99)),
        );
        let cpu = format!(
            "the loop thread's CPU: user {:.2} us and system {:.2} us a cycle (getrusage, sampled by the kernel tick: an estimate)",
            per(self.user_sys.0),
            per(self.user_sys.1)
        );
        if sil {
            let _ = writeln!(out, "device system calls: none; {cpu}");
        } else {
            let _ = writeln!(
                out,
                "device system calls per cycle: {:.2} calls, time p50 {:.1} us  mean {:.1} us (their waits included); {cpu}",
                self.io_calls as f64 / self.cycles.max(1) as f64,
                us(self.io.quantile(0.5)),
                us(self.io.mean()),
            );
        }
        if !self.devices.is_empty() {
            let list: Vec<String> = self
                .devices
                .iter()
                .map(|(n, v)| format!("{n} {v}"))
                .collect();
            let _ = writeln!(out, "devices at the end: {}", list.join(", "));
        }
        if self.fmu_log != (0, 0) {
            let _ = writeln!(
                out,
                "fmu log: {} lines, {} dropped (the ring was full)",
                self.fmu_log.0, self.fmu_log.1
            );
        }
        match &self.log_error {
            None => {
                let _ = writeln!(
                    out,
                    "log: {} records, the CSV written from the binary log in {:.1} ms after the loop",
                    self.log.0,
                    self.log.1 * 1e3
                );
            }
            Some(e) => {
                let _ = writeln!(
                    out,
                    "log: {} records in the binary log; the CSV was not written ({e}): uvms-hil log-csv writes it",
                    self.log.0
                );
            }
        }
        let _ = write!(
            out,
            "ending: {}; stop: {}",
            match &self.ending {
                Ending::Finished => "finished".to_string(),
                Ending::Stopped => "stopped (signal)".to_string(),
                Ending::Fault(f) => format!("fault: {f}"),
            },
            match &self.stop_error {
                None => format!("{} (done)", self.stop_did),
                Some(f) => format!("{} FAILED: {f}", self.stop_did),
            }
        );
        out
    }
}

/// Asks for SCHED_FIFO and locks memory; returns the warnings (not permitted, for example).
pub fn realtime_setup(priority: i32) -> Vec<String> {
    let mut warnings = Vec::new();
    if priority == 0 {
        return warnings;
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads `param`, a valid struct on the stack; pid 0 = this thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        warnings.push(format!(
            "warning: SCHED_FIFO priority {priority} not set ({}); running with the default scheduler (give the binary CAP_SYS_NICE or run it as root for real-time priority)",
            std::io::Error::last_os_error()
        ));
    }
    // SAFETY: mlockall takes flags only.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        warnings.push(format!(
            "warning: mlockall failed ({}); pages may be swapped out (raise RLIMIT_MEMLOCK or give CAP_IPC_LOCK)",
            std::io::Error::last_os_error()
        ));
    }
    warnings
}

/// This thread's user and system CPU time so far \[s\].
fn thread_usage() -> (f64, f64) {
    // SAFETY: an all-zero rusage is a valid value of the plain C struct getrusage fills.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage writes the rusage we own.
    unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) };
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    (s(u.ru_utime), s(u.ru_stime))
}

fn sleep_until_ns(deadline: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: clock_nanosleep reads `ts`; the remaining-time pointer may be NULL with
        // TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            break;
        }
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
fn beat(h: Option<&SharedState>, phase: Phase) {
    if let Some(h) = h {
        h.enter(phase);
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
    if let Err(f) = devices.enable(&cmd) {
        let _ = devices.stop(exit_plan(OnFault::TorqueOff));
        log.discard();
        let _ = std::fs::remove_file(log_path);
        return Err(f);
    }

    let mut late = LateMonitor::new(safety.max_late_periods.get(), safety.max_overruns.get());
    let mut limiter = MotionLimiter::new(
        n,
        safety.max_speed.get(),
        safety.max_accel.get(),
        safety.on_limit,
        &reading.q[..n],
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
    };
    let usage0 = thread_usage();
    let start_wall = Instant::now();
    let start_ns = monotonic_ns();
    let mut deadline_index: u64 = 0;
    let mut cycle: u64 = 0;
    let mut previous_woke: Option<u64> = None;
    let hb = spec.heartbeat;
    beat(hb, Phase::Sleep);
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
        beat(hb, Phase::Read);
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
        beat(hb, Phase::Step);
        if let Err(f) = controller.step(t, step, &reading, &mut cmd, &mut extra) {
            break Ending::Fault(f);
        }
        let t2 = monotonic_ns();
        beat(hb, Phase::Write);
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
        beat(hb, Phase::Log);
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
            hb.enter(Phase::Sleep);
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
    beat(hb, Phase::Stopping);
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
    summary.stop_did = match (plan.how, plan.bus_usable) {
        (_, false) => "torque off attempted (the bus failed)".to_string(),
        (OnFault::Hold, true) => format!("held the last goals {} s, then torque off", plan.hold_s),
        (OnFault::TorqueOff, true) => "torque off".to_string(),
    };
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
    beat(hb, Phase::Finished);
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

/// Prints the live line twice a second until the loop is done (its own thread, so a slow
/// terminal never delays a cycle).
pub fn spawn_status_line(live: Arc<Live>, rate_hz: f64) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        // not the loop's SCHED_FIFO (threads inherit it): a slow terminal must not compete
        let p = libc::sched_param { sched_priority: 0 };
        // SAFETY: pthread_setschedparam on this thread with a valid sched_param.
        unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &p) };
        let start = Instant::now();
        let mut err = std::io::stderr();
        while !live.done.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(500));
            let _ = write!(
                err,
                "\r{}",
                live.line(rate_hz, start.elapsed().as_secs_f64())
            );
            let _ = err.flush();
        }
        let _ = writeln!(err);
    })
}

#[cfg(test)]
mod tests {
    use super::Histogram;
    use proptest::prelude::*;

    #[test]
    fn bins_cover_every_value_in_order() {
        assert_eq!(Histogram::bin(u64::MAX), Histogram::BINS - 1);
        for i in 0..Histogram::BINS {
            assert_eq!(Histogram::bin(Histogram::upper(i)), i);
            if i + 1 < Histogram::BINS {
                assert_eq!(Histogram::bin(Histogram::upper(i) + 1), i + 1);
            }
        }
    }

    proptest! {
        // A quantile is the true one (of the sorted samples) to within 1/128 above it, never
        // below it, and never above the largest sample.
        #[test]
        fn quantile_is_within_a_bin(
            mut v in proptest::collection::vec(0u64..200_000_000, 1..300),
            p in 0.0f64..=1.0,
        ) {
            let mut h = Histogram::new();
            for &x in &v {
                h.add(x);
            }
            v.sort_unstable();
            let k = ((p * v.len() as f64).ceil() as usize).max(1) - 1;
            let exact = v[k] as f64 * 1e-9;
            let q = h.quantile(p);
            prop_assert!(q >= exact - 1e-18, "{q} < {exact}");
            prop_assert!(q <= exact * (1.0 + 1.0 / 128.0) + 1e-18, "{q} vs {exact}");
            prop_assert!(q <= h.max());
            prop_assert_eq!(h.max(), *v.last().unwrap() as f64 * 1e-9);
        }
    }
}
