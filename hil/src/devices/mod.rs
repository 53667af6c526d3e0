//! The testbed's devices: three (up to [`MAX_JOINTS`]) servos and an attitude sensor, as the
//! loop's [`Devices`]. On the rig: Dynamixel X-series servos on one serial bus (Protocol 2.0)
//! and an Xsens MTi on another port.
//!
//! - [`Servos`]: what the loop needs of a servo family (the start-up, one group read and one
//!   group write per cycle, the stops, the counters).
//! - [`AttitudeSensor`]: what it needs of an IMU (bring-up, a read-only check, the latest
//!   sample without waiting).
//! - [`Testbed`]: the two in the loop's order, for any [`Servos`] and [`AttitudeSensor`].
//!
//! The rig's implementations and what they stand on:
//!
//! - [`dynamixel_servos`]: [`DynamixelServos`], the Dynamixel [`Servos`] (the control table's
//!   probe and refusals, the bus budget, Return Delay Time) over [`servo_bus`].
//! - [`servo_bus`]: the bus' start-up transactions and its two per-cycle transactions.
//! - [`imu`]: [`Imu`], the Xsens [`AttitudeSensor`]: its handshake and its per-cycle drain.
//! - [`port`]: a serial port opened exclusively in raw mode; reads with a deadline, a
//!   non-blocking drain.
//! - [`latency`]: the USB-serial adapter's latency timer in sysfs.
//!
//! [`Testbed`] puts them in the loop's order:
//!
//! 1. [`Testbed::open`] (the rig's [`DynamixelXsens`]): both ports (a port that does not exist
//!    or is busy is a one-line error naming it), the latency timers (refused or warned above
//!    1 ms, with the file and the fix). Nothing is sent. Any other pair is built with
//!    [`Testbed::new`].
//! 2. [`Devices::start`]: [`Servos::probe`] (for Dynamixel: every servo pinged and its
//!    registers read, Status Return Level, Torque Enable, Hardware Error Status, Return Delay
//!    Time, Operating Mode, position limits; refusals: a hardware error, no position control,
//!    joint limits outside the servo's, Fast Sync Read on old firmware; the bus budget printed
//!    and a rate the bus cannot carry refused); [`Servos::prepare`] (Return Delay Time set,
//!    unless `keep`, only when it differs: it is EEPROM); [`AttitudeSensor::bring_up`] (the IMU
//!    configured or verified and its stream waited for); [`Servos::initial_positions`] (one
//!    Sync Read); the first sample. Returns the first reading, with which the loop initialises
//!    the FMU. Nothing moves: no Torque Enable, no Goal Position.
//! 3. [`Devices::enable`] (the loop calls it once the FMU is initialised, and not at all once a
//!    stop was asked for): [`Servos::enable`], for Dynamixel one Sync Write of the FMU's first
//!    command as Goal Position, then Torque Enable = 1 on every servo, confirmed.
//! 4. Per cycle, [`Devices::read`]: [`Servos::read_positions`] (one Sync Read / Fast Sync Read
//!    of Present Position, and of Present Velocity and Current when `servos.present` asks for
//!    them) and [`AttitudeSensor::read`] (a non-blocking drain of the IMU);
//!    [`Devices::write`]: [`Servos::write_goals`] (one Sync Write of Goal Position, every goal
//!    checked against the joint's limits in radians and in ticks).
//! 5. [`Devices::stop`]: `Hold` is [`Servos::hold`] (the last goals again, the torque on);
//!    `TorqueOff` is [`Servos::torque_off`] (for Dynamixel a Sync Write, then one confirmed
//!    Write per servo). Best effort; nothing is done before `enable`.
//!
//! The log's extra columns: `imu_age_s`, `imu_counter` (from the latest [`Sample`]),
//! `bus_missed`, `bus_crc_errors`, `bus_late_bytes` (from [`Servos::counters`]), then, for a
//! family that measures them (for Dynamixel: `servos.present`), `joint_<i>_velocity` \[rad/s\]
//! for every joint `i = 1..n` (from [`Servos::velocities`]) and `joint_<i>_current` \[A\] (from
//! [`Servos::currents`]), the joints numbered from 1 as `joint <i>` of `uvms-hil check`.
//!
//! # Adding a servo family or an IMU
//!
//! Implement [`Servos`] (or [`AttitudeSensor`]) in one new file under `devices/` and build a
//! [`Testbed`] from it with [`Testbed::new`], next to the other device (e.g.
//! `Testbed::new(MyServos::new(..), Some(imu), report)`). Nothing else changes: the start-up
//! order, the stop flag, the state checks (no goal before `enable`, nothing after a stop), the
//! safe stops' lines and the log's columns are [`Testbed`]'s, the same for every family.
//! `hil/tests/devices_traits.rs` drives a [`Testbed`] of two in-memory devices through
//! [`Devices`] and shows the whole contract.

pub mod dynamixel_servos;
pub mod imu;
pub mod latency;
pub mod port;
pub mod servo_bus;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::{Config, OnFault};
use crate::cycle::{Command, Devices, Fault, Reading, StopPlan, MAX_JOINTS};

pub use dynamixel_servos::{DynamixelServos, FAST_SYNC_MIN_FIRMWARE};
pub use imu::Imu;
pub use port::Port;
pub use servo_bus::{BusStats, JointMap, ServoBus, ServoInfo};

/// Where the devices' lines for a person go (start-up notes, warnings, the budget).
pub type Report = Box<dyn FnMut(&str) + Send>;

/// Lines to stderr, prefixed `uvms-hil: `.
pub fn stderr_report() -> Report {
    Box::new(|line| eprintln!("uvms-hil: {line}"))
}

/// The servos' counters since start-up, logged every cycle (`bus_missed`, `bus_crc_errors`,
/// `bus_late_bytes`). A family without one of them leaves it 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServoCounters {
    /// Replies missed (servo-cycles).
    pub missed: u64,
    /// Frames with a bad checksum.
    pub crc_errors: u64,
    /// Bytes left over from earlier transactions, discarded.
    pub late_bytes: u64,
}

/// A servo family: the joints' actuators as [`Testbed`] drives them.
///
/// Angles are the joints' \[rad\] in the order of `[[joints]]`; every slice has
/// [`joints`](Servos::joints) entries. A fault names the device (one servo, or the bus) and says
/// what to do about it. [`Testbed`] calls, in this order:
///
/// 1. [`probe`](Servos::probe): find every servo, identify it, refuse what the loop cannot run
///    with (errors, the wrong mode, limits the servo would refuse, a rate the link cannot
///    carry). Reads only: it is also `check --ping`, which must write nothing.
/// 2. [`prepare`](Servos::prepare): one-time configuration writes (e.g. Dynamixel's Return
///    Delay Time), with the torque still off. Optional.
/// 3. [`initial_positions`](Servos::initial_positions): every servo's position, all of them
///    answering.
/// 4. [`enable`](Servos::enable): the first goals, then the torque on. On a failure it undoes
///    what it did (the torque off, best effort) before returning the fault: the loop does not
///    call a stop after a failed enable.
/// 5. Per cycle, [`read_positions`](Servos::read_positions) then
///    [`write_goals`](Servos::write_goals): one group transaction each, never a round trip per
///    servo, and no allocation. A goal that is not finite or is outside its joint's limits is a
///    fault and nothing is sent.
/// 6. Once, after `enable` only, a stop: [`hold`](Servos::hold) or
///    [`torque_off`](Servos::torque_off). Best effort: try every servo, return the first fault.
///
/// [`counters`](Servos::counters), [`velocities`](Servos::velocities) and
/// [`currents`](Servos::currents) are read every cycle for the log (after the cycle's
/// `read_positions`; no allocation, no bus traffic: they return what that read got).
pub trait Servos {
    /// The device named in faults and in the start-up lines (`"servo bus /dev/ttyUSB0"`).
    fn label(&self) -> &str;
    /// The number of joints (servos), at most [`MAX_JOINTS`].
    fn joints(&self) -> usize;
    /// The per-cycle group read's name, for the line of the initial positions
    /// (`"Sync Read"`).
    fn group_read_name(&self) -> &str {
        "group read"
    }
    /// Ping, identify, refuse; the lines for a person into `report`. Reads only.
    fn probe(&mut self, report: &mut dyn FnMut(&str)) -> Result<(), Fault>;
    /// One-time configuration writes after [`probe`](Servos::probe), the torque off; the lines
    /// for a person (what was changed) into `report`.
    fn prepare(&mut self, _report: &mut dyn FnMut(&str)) -> Result<(), Fault> {
        Ok(())
    }
    /// The initial positions into `q`: one group read with every servo answering.
    fn initial_positions(&mut self, q: &mut [f64]) -> Result<(), Fault>;
    /// `first_goals` sent, then the torque on, confirmed; undone on a failure.
    fn enable(&mut self, first_goals: &[f64]) -> Result<(), Fault>;
    /// The cycle's positions into `q`: one group read (which also gets the velocities and the
    /// currents of a family that measures them).
    fn read_positions(&mut self, q: &mut [f64]) -> Result<(), Fault>;
    /// The cycle's goals: one group write, every goal checked against its joint's limits first.
    fn write_goals(&mut self, q: &[f64]) -> Result<(), Fault>;
    /// The stop `Hold`: the last goals again, the torque left on.
    fn hold(&mut self) -> Result<(), Fault>;
    /// The stop `TorqueOff`: the torque off on every servo.
    fn torque_off(&mut self) -> Result<(), Fault>;
    /// The counters since start-up, for the log.
    fn counters(&self) -> ServoCounters {
        ServoCounters::default()
    }
    /// The joints' velocities \[rad/s\] as of the last group read, one per joint, for the log's
    /// `joint_<i>_velocity` columns; `None` (the default) when the family does not measure them.
    /// `Some` or `None` from construction on (the log's columns are fixed before the start-up);
    /// the values before the first read are NaN.
    fn velocities(&self) -> Option<&[f64]> {
        None
    }
    /// The joints' currents \[A\] (signed, torque-producing: positive towards increasing joint
    /// angle) as of the last group read, for the log's `joint_<i>_current` columns; as
    /// [`velocities`](Servos::velocities) otherwise.
    fn currents(&self) -> Option<&[f64]> {
        None
    }
}

/// The latest sample of an [`AttitudeSensor`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Pitch \[rad\], positive nose-up (0 when not mapped).
    pub pitch: f64,
    /// Pitch rate \[rad/s\] (0 when not mapped).
    pub pitch_rate: f64,
    /// The packet counter, if the packet had one (logged as `imu_counter`).
    pub counter: Option<u16>,
    /// When the sample was taken, on the host clock: the IMU's SampleTimeFine mapped through
    /// the offset estimated from the arrivals ([`crate::xsens::freshness`]), or, without
    /// SampleTimeFine, when it was read (its age is logged as `imu_age_s`).
    pub at: Instant,
}

/// An IMU: the body's pitch and pitch rate, as [`Testbed`] takes them.
///
/// A new sensor must provide [`bring_up`](AttitudeSensor::bring_up) for `run` (configure the
/// device or verify its configuration, then wait for a first sample),
/// [`watch`](AttitudeSensor::watch) for `check --ping` (writes nothing), and
/// [`read`](AttitudeSensor::read) for every cycle: it never waits (drain what has arrived, take
/// the latest), allocates nothing, and a sample older than the sensor's limit (or none at all)
/// is a fault naming the device.
pub trait AttitudeSensor {
    /// The device named in faults and lines (`"imu /dev/ttyUSB1"`).
    fn label(&self) -> &str;
    /// Start-up: configure or verify, then the stream waited for; the line saying which was
    /// done (and the first sample), prefixed with the label.
    fn bring_up(&mut self) -> Result<String, Fault>;
    /// `check --ping`: the stream watched without writing anything; the line saying what it
    /// carries, or a fault when it cannot serve `run`.
    fn watch(&mut self) -> Result<String, Fault>;
    /// The latest sample without waiting; a fault when it is stale or there is none.
    fn read(&mut self) -> Result<Sample, Fault>;
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Opened,
    Started,
    Enabled,
    Stopped,
}

/// The testbed: the servos and the attitude sensor (if any), as the loop's [`Devices`]. Static
/// dispatch: the per-cycle calls are direct calls into `S` and `A`.
///
/// Without type arguments it is the rig's [`DynamixelXsens`].
pub struct Testbed<S = DynamixelServos, A = Imu> {
    servos: S,
    attitude: Option<A>,
    n: usize,
    report: Report,
    state: State,
    q: [f64; MAX_JOINTS],
    imu_age: f64,
    imu_counter: f64,
    stop_flag: Option<&'static AtomicBool>,
    enable_attempted: bool,
}

/// The rig's testbed: Dynamixel servos and an Xsens MTi.
pub type DynamixelXsens = Testbed<DynamixelServos, Imu>;

impl<S: Servos, A: AttitudeSensor> std::fmt::Debug for Testbed<S, A> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Testbed")
            .field("bus", &self.servos.label())
            .field(
                "imu",
                &self.attitude.as_ref().map(|i| i.label().to_string()),
            )
            .field("state", &self.state)
            .finish()
    }
}

impl DynamixelXsens {
    /// Opens both ports and checks their latency timers; sends nothing. The configuration's
    /// ports must be final ([`Config::apply_ports_file`], the command line's overrides).
    pub fn open(config: &Config, mut report: Report) -> Result<DynamixelXsens, Fault> {
        config
            .require_devices()
            .map_err(|e| Fault::new("configuration", e.to_string()))?;
        let servos = config.servos.clone().expect("checked by require_devices");
        let servo_path = servos.port.clone().expect("checked by require_devices");
        let need_pitch = config.signals.pitch.is_some();
        let need_rate = config.signals.pitch_rate.is_some();
        let port = Port::open("servo bus", &servo_path, servos.baud)?;
        let imu_port = match &config.imu {
            Some(m) => {
                let path = m.port.clone().ok_or_else(|| {
                    Fault::new(
                        "configuration",
                        format!(
                            "{}: imu.port: no port: give imu.port, [twin] ports_file or --imu-port",
                            config.file.display()
                        ),
                    )
                })?;
                Some(Port::open("imu", &path, m.baud)?)
            }
            None => None,
        };
        let bus_label = format!("servo bus {}", servo_path.display());
        let (lat, line) = latency::check(
            &config.resolve(&servos.sysfs_root),
            &servo_path,
            servos.latency_timer,
            "servos.latency_timer",
        )
        .map_err(|e| Fault::new(bus_label.clone(), e))?;
        report(&format!("{bus_label}: {line}"));
        if let (Some(m), Some(p)) = (&config.imu, &imu_port) {
            let label = format!("imu {}", p.path().display());
            let (_, line) = latency::check(
                &config.resolve(&m.sysfs_root),
                p.path(),
                m.latency_timer,
                "imu.latency_timer",
            )
            .map_err(|e| Fault::new(label.clone(), e))?;
            report(&format!("{label}: {line}"));
        }
        let bus = ServoBus::new(port, &servos, &config.joints, config.cycle.rate_hz)?;
        let imu = match (imu_port, &config.imu) {
            (Some(p), Some(m)) => Some(Imu::new(p, m, need_pitch, need_rate)),
            _ => None,
        };
        let servos = DynamixelServos::new(bus, &servos, config.cycle.rate_hz, lat.ms())
            .with_safety(&config.safety);
        Ok(Testbed::new(servos, imu, report))
    }

    /// The servo bus (for its counters).
    pub fn bus(&self) -> &ServoBus {
        self.servos.bus()
    }

    /// The IMU, if configured.
    pub fn imu(&self) -> Option<&Imu> {
        self.attitude.as_ref()
    }

    /// What the servos said at start-up.
    pub fn servo_infos(&self) -> &[ServoInfo] {
        self.servos.infos()
    }
}

impl<S: Servos, A: AttitudeSensor> Testbed<S, A> {
    /// The testbed of `servos` and `attitude` (`None`: no IMU configured), its lines for a
    /// person into `report`. Sends nothing.
    ///
    /// # Panics
    ///
    /// When `servos` has more than [`MAX_JOINTS`] joints.
    pub fn new(servos: S, attitude: Option<A>, report: Report) -> Testbed<S, A> {
        let n = servos.joints();
        assert!(
            n <= MAX_JOINTS,
            "{}: {n} joints, at most {MAX_JOINTS}",
            servos.label()
        );
        Testbed {
            servos,
            attitude,
            n,
            report,
            state: State::Opened,
            q: [0.0; MAX_JOINTS],
            imu_age: f64::NAN,
            imu_counter: f64::NAN,
            stop_flag: None,
            enable_attempted: false,
        }
    }

    /// A flag (set by SIGINT / SIGTERM) that, once set, makes [`Devices::enable`] refuse: a
    /// stop asked for during the start-up leaves the torque off.
    pub fn with_stop_flag(mut self, flag: &'static AtomicBool) -> Testbed<S, A> {
        self.stop_flag = Some(flag);
        self
    }

    /// Whether [`Devices::enable`] was called: from then on something may have moved (a fault
    /// after it is a safe stop, not a refusal).
    pub fn enable_attempted(&self) -> bool {
        self.enable_attempted
    }

    /// The servos.
    pub fn servos(&self) -> &S {
        &self.servos
    }

    /// The attitude sensor, if configured.
    pub fn attitude(&self) -> Option<&A> {
        self.attitude.as_ref()
    }

    fn say(&mut self, line: &str) {
        (self.report)(line);
    }

    /// [`Servos::probe`]: every servo found and identified, the refusals: reads only, nothing
    /// written.
    pub fn probe(&mut self) -> Result<(), Fault> {
        self.servos.probe(&mut *self.report)
    }

    /// `check --ping`: [`probe`](Self::probe) and the IMU's stream watched
    /// ([`AttitudeSensor::watch`]); nothing written to any device (no torque, no goal, no
    /// configuration).
    pub fn check(&mut self) -> Result<(), Fault> {
        self.probe()?;
        if let Some(imu) = &mut self.attitude {
            let line = imu.watch()?;
            self.say(&line);
        }
        Ok(())
    }
}

impl<S: Servos, A: AttitudeSensor> Devices for Testbed<S, A> {
    fn start(&mut self) -> Result<Reading, Fault> {
        if self.state != State::Opened {
            return Err(Fault::new("runner", "the testbed was started twice"));
        }
        self.probe()?;
        self.servos.prepare(&mut *self.report)?;
        let mut r = Reading::default();
        // the IMU first: its handshake may take a while, and the positions must be fresh
        if let Some(imu) = &mut self.attitude {
            let line = imu.bring_up()?;
            self.say(&line);
        }
        self.servos.initial_positions(&mut self.q[..self.n])?;
        r.q[..self.n].copy_from_slice(&self.q[..self.n]);
        let joints = (0..self.n)
            .map(|i| format!("{:+.4}", self.q[i]))
            .collect::<Vec<_>>()
            .join(", ");
        let line = format!(
            "{}: initial positions [{joints}] rad (one {})",
            self.servos.label(),
            self.servos.group_read_name()
        );
        self.say(&line);
        if let Some(imu) = &mut self.attitude {
            let s = imu.read()?;
            r.pitch = s.pitch;
            r.pitch_rate = s.pitch_rate;
        }
        self.state = State::Started;
        Ok(r)
    }

    fn enable(&mut self, first: &Command) -> Result<(), Fault> {
        if self.state != State::Started {
            return Err(Fault::new("runner", "torque enable before the start-up"));
        }
        if self.stop_flag.is_some_and(|f| f.load(Ordering::Relaxed)) {
            self.state = State::Stopped;
            return Err(Fault::new(
                "runner",
                "stopped by a signal during the start-up; the torque was not enabled",
            ));
        }
        self.enable_attempted = true;
        if let Err(f) = self.servos.enable(&first.q[..self.n]) {
            // the servos switched off what they had switched on
            self.state = State::Stopped;
            return Err(f);
        }
        self.state = State::Enabled;
        let line = format!(
            "{}: torque on, the first goals sent (the controller is initialised)",
            self.servos.label()
        );
        self.say(&line);
        Ok(())
    }

    fn read(&mut self, _t: f64, out: &mut Reading) -> Result<(), Fault> {
        let n = self.n;
        self.servos.read_positions(&mut self.q[..n])?;
        out.q[..n].copy_from_slice(&self.q[..n]);
        if let Some(imu) = &mut self.attitude {
            let s = imu.read()?;
            out.pitch = s.pitch;
            out.pitch_rate = s.pitch_rate;
            self.imu_age = Instant::now().saturating_duration_since(s.at).as_secs_f64();
            self.imu_counter = s.counter.map_or(f64::NAN, f64::from);
        }
        Ok(())
    }

    fn write(&mut self, _t: f64, _h: f64, cmd: &Command) -> Result<(), Fault> {
        if self.state != State::Enabled {
            return Err(Fault::new("runner", "a goal write before torque enable"));
        }
        self.servos.write_goals(&cmd.q[..self.n])
    }

    fn confirm_start(&mut self, out: &mut Reading) -> Result<(), Fault> {
        if self.state != State::Started {
            return Err(Fault::new(
                "runner",
                "the start was confirmed before the start-up",
            ));
        }
        self.servos.initial_positions(&mut self.q[..self.n])?;
        out.q[..self.n].copy_from_slice(&self.q[..self.n]);
        let joints = (0..self.n)
            .map(|i| format!("{:+.4}", self.q[i]))
            .collect::<Vec<_>>()
            .join(", ");
        let line = format!(
            "{}: positions read again before Torque Enable [{joints}] rad",
            self.servos.label()
        );
        self.say(&line);
        Ok(())
    }

    fn stop(&mut self, plan: StopPlan) -> Result<(), Fault> {
        if self.state != State::Enabled {
            self.state = State::Stopped;
            return Ok(());
        }
        self.state = State::Stopped;
        let label = self.servos.label().to_string();
        if plan.how == OnFault::Hold && plan.bus_usable {
            let r = self.servos.hold();
            let line = format!(
                "{label}: stop: holding the last goals with the torque on for {} s (safety.hold_s){}",
                plan.hold_s,
                if r.is_err() { " (the resend failed)" } else { "" }
            );
            self.say(&line);
            if let Err(f) = r {
                // a hold that cannot be sent is no hold: off at once
                let _ = self.servos.torque_off();
                return Err(f);
            }
            std::thread::sleep(Duration::from_secs_f64(plan.hold_s));
        }
        let r = self.servos.torque_off();
        let line = format!(
            "{label}: stop: torque off{}",
            match &r {
                Ok(()) => " (confirmed by every servo)".to_string(),
                Err(f) => format!(" NOT confirmed: {f}"),
            }
        );
        self.say(&line);
        r
    }

    /// `imu_age_s`, `imu_counter`, `bus_missed`, `bus_crc_errors`, `bus_late_bytes`, then
    /// `joint_<i>_velocity` \[rad/s\] and `joint_<i>_current` \[A\] for `i = 1..n` when the
    /// servos measure them ([`Servos::velocities`], [`Servos::currents`]).
    fn extra_names(&self) -> Vec<String> {
        let mut names: Vec<String> = [
            "imu_age_s",
            "imu_counter",
            "bus_missed",
            "bus_crc_errors",
            "bus_late_bytes",
        ]
        .map(String::from)
        .to_vec();
        if self.servos.velocities().is_some() {
            names.extend((1..=self.n).map(|i| format!("joint_{i}_velocity")));
        }
        if self.servos.currents().is_some() {
            names.extend((1..=self.n).map(|i| format!("joint_{i}_current")));
        }
        names
    }

    /// The values of [`extra_names`](Devices::extra_names), in its order; copies only.
    fn extra(&mut self, out: &mut [f64]) -> Result<(), Fault> {
        let s = self.servos.counters();
        let values = [
            self.imu_age,
            self.imu_counter,
            s.missed as f64,
            s.crc_errors as f64,
            s.late_bytes as f64,
        ];
        // n values per measured quantity, NaN for any a family left out, so that the columns
        // stay where extra_names put them
        fn joints(v: Option<&[f64]>, n: usize) -> impl Iterator<Item = f64> + '_ {
            let len = if v.is_some() { n } else { 0 };
            (0..len).map(move |i| v.and_then(|v| v.get(i).copied()).unwrap_or(f64::NAN))
        }
        let all = values
            .into_iter()
            .chain(joints(self.servos.velocities(), self.n))
            .chain(joints(self.servos.currents(), self.n));
        for (o, v) in out.iter_mut().zip(all) {
            *o = v;
        }
        Ok(())
    }
}
