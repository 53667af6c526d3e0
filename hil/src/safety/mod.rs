//! The runner's safety: every monitor, the typed fault they raise, and the paths that stop the
//! arm when the runner itself cannot (a kill, a crash, a hang).
//!
//! `docs/hil.md` ("Safety") has the table of hazards: each with its monitor here, its bound
//! (a `[safety]` or `[servos]` field), its default and the test that fails without it.
//!
//! - [`Fault`] with its [`Source`]: what stopped the run; the stop policy depends on the source
//!   (a dead bus cannot hold).
//! - [`monitors`]: pure checks the loop runs (late cycles, the start pose, speed and
//!   acceleration of the goals, tracking).
//! - [`freshness`]: the proof that a servo's reply answers this cycle's request (its Realtime
//!   Tick against the time the request was sent).
//! - [`emergency`]: the pre-encoded torque-off packet, the signal handlers that send it (a
//!   second Ctrl-C, SIGSEGV, SIGABRT, ...), and the stall watchdog thread.
//! - [`guardian`]: a second process that holds the servo port and switches the torque off when
//!   the runner dies or stops (SIGKILL, SIGSTOP).

pub mod emergency;
pub mod freshness;
pub mod guardian;
pub mod monitors;

/// Where a fault comes from. The stop after it depends on this: a dead bus cannot hold, and a
/// servo that is already off needs no hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Source {
    /// One servo: missed or stale replies, a hardware error, torque found off, its Bus Watchdog
    /// expired, a model or firmware refused.
    Servo,
    /// The servo bus' port itself (a read or write that failed): nothing more can be sent.
    Bus,
    /// The attitude sensor (IMU).
    Imu,
    /// The controller FMU: an error status, a command that is not finite or outside the limits.
    Controller,
    /// A motion limit: the start pose, a goal's speed or acceleration, the tracking error.
    Motion,
    /// Timing: a cycle too late, too many overruns in a row.
    Timing,
    /// The per-cycle log.
    Log,
    /// The runner: a signal, a panic, its own state.
    Runner,
}

impl Source {
    /// Whether the servos can still be told anything after this fault.
    pub const fn bus_usable(self) -> bool {
        !matches!(self, Source::Bus)
    }
}

/// A fault: its source, the device (or `controller`, `runner`) and what happened, on one line.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// The kind of source.
    pub source: Source,
    /// Which device, or `controller` for the FMU, or `runner`.
    pub device: String,
    /// What happened.
    pub what: String,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.device, self.what)
    }
}

impl Fault {
    /// A fault of `device`, its source taken from the name (`controller`, `log`, `runner`, an
    /// IMU, a servo bus, a servo); use [`Fault::of`] to say it.
    pub fn new(device: impl Into<String>, what: impl Into<String>) -> Self {
        let device = device.into();
        let source = match device.as_str() {
            "controller" => Source::Controller,
            "log" => Source::Log,
            "runner" => Source::Runner,
            d if d.starts_with("imu") => Source::Imu,
            d if d.starts_with("servo") => Source::Servo,
            _ => Source::Runner,
        };
        Fault {
            source,
            device,
            what: what.into(),
        }
    }

    /// A fault of `device` from `source`.
    pub fn of(source: Source, device: impl Into<String>, what: impl Into<String>) -> Self {
        Fault {
            source,
            device: device.into(),
            what: what.into(),
        }
    }
}
