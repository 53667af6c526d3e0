//! The runner's configuration file (TOML): the FMU under control and its parameters, which of
//! its variables carry the joints and the pitch, the joint limits, the loop's rate, the log, the
//! safety reaction, the in-process plant of the SIL mode, and the testbed's devices (`[servos]`
//! with one `[[servos.joint]]` per joint, `[imu]`, and `[twin]` for the digital twin's ports
//! file).
//!
//! Every field is checked at load, before anything runs; an error names the file and the field
//! (`hil/config/sil.toml: loop.rate_hz: must be positive and finite, got 0`). Paths are
//! relative to the configuration file's folder.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// Most joints a configuration may have (the loop's buffers are fixed arrays).
pub const MAX_JOINTS: usize = 8;
/// Most extra logged outputs per FMU.
pub const MAX_EXTRA: usize = 32;

/// A parameter value for an FMU: a TOML float sets a Real, an integer an Integer (or a Real
/// when the variable is one), a boolean a Boolean.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum ParamValue {
    /// A TOML boolean.
    Bool(bool),
    /// A TOML integer.
    Int(i64),
    /// A TOML float.
    Real(f64),
}

impl ParamValue {
    /// The value as a Real, if it is a number.
    pub fn as_real(self) -> Option<f64> {
        match self {
            ParamValue::Real(v) => Some(v),
            ParamValue::Int(v) => Some(v as f64),
            ParamValue::Bool(_) => None,
        }
    }
}

/// The FMU under control (`[controller]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// The .fmu file.
    pub fmu: PathBuf,
    /// Refuse the FMU unless its GUID is this one.
    #[serde(default)]
    pub guid: Option<String>,
    /// The instance name given to fmi2Instantiate.
    #[serde(default = "default_controller_instance")]
    pub instance: String,
    /// Parameters (and start values) set in initialization mode, by variable name.
    #[serde(default)]
    pub parameters: BTreeMap<String, ParamValue>,
}

fn default_controller_instance() -> String {
    "controller".into()
}

/// Which variables of the controller FMU carry what (`[signals]`); the defaults are those of
/// `UvmsZmpController.fmu`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Signals {
    /// The joint commands \[rad\] (outputs), one per joint.
    pub q_cmd: Vec<String>,
    /// The joint rate commands \[rad/s\] (outputs), one per joint, or none.
    pub qd_cmd: Vec<String>,
    /// The measured joints \[rad\] (inputs), one per joint.
    pub q_meas: Vec<String>,
    /// The measured pitch \[rad\] (input), if the FMU takes it.
    pub pitch: Option<String>,
    /// The measured pitch rate \[rad/s\] (input), if the FMU takes it.
    pub pitch_rate: Option<String>,
    /// More outputs to log each cycle (Real or Integer).
    pub log: Vec<String>,
}

impl Default for Signals {
    fn default() -> Self {
        let three = |p: &str| (1..=3).map(|i| format!("{p}_{i}")).collect();
        Signals {
            q_cmd: three("q_cmd"),
            qd_cmd: three("qd_cmd"),
            q_meas: three("q_meas"),
            pitch: Some("pitch_meas".into()),
            pitch_rate: Some("pitch_rate_meas".into()),
            log: [
                "x_zmp",
                "x_zmp_meas",
                "zmp_target",
                "ee_x",
                "ee_z",
                "ee_x_des",
                "ee_z_des",
                "ee_error",
                "xi",
                "controller_status",
            ]
            .map(String::from)
            .to_vec(),
        }
    }
}

/// One joint's limits (`[[joints]]`), in radians as the FMU sees them: no command outside
/// them is ever sent.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointLimits {
    /// Lower limit \[rad\].
    pub min: f64,
    /// Upper limit \[rad\].
    pub max: f64,
}

/// The loop (`[loop]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// Cycle rate \[Hz\]. Default 200.
    pub rate_hz: f64,
    /// Run this long \[s\], or until Ctrl-C / SIGTERM when absent.
    pub duration_s: Option<f64>,
    /// Keep real time (absolute deadlines). Devices always do; in SIL mode false runs as fast
    /// as possible. Default true.
    pub realtime: bool,
    /// Ask for SCHED_FIFO at this priority (1-99), and mlockall; a warning when not permitted.
    /// Default 80; 0 leaves the scheduler alone.
    pub fifo_priority: i32,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            rate_hz: 200.0,
            duration_s: None,
            realtime: true,
            fifo_priority: 80,
        }
    }
}

/// The per-cycle log (`[log]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogConfig {
    /// The CSV file (one row per cycle). While the loop runs the records go to the binary log
    /// next to it, the same name with `.bin` for its extension (`crate::cycle_log`); the CSV
    /// is written from that when the loop ends.
    pub path: PathBuf,
    /// Print a status line on the terminal (from its own thread, twice a second).
    pub status_line: bool,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            path: PathBuf::from("uvms-hil-log.csv"),
            status_line: true,
        }
    }
}

/// What a stop does with the servos (`[safety] on_fault`, `on_exit`, `on_death`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnFault {
    /// Keep the last goal positions with the torque on for `safety.hold_s`, then switch the
    /// torque off.
    Hold,
    /// Switch the torque off at once.
    TorqueOff,
}

/// What a goal beyond `safety.max_speed` or `safety.max_accel` does (`[safety] on_limit`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnLimit {
    /// The goal is moved to the nearest one inside the limits, sent, and counted.
    Clamp,
    /// The goal is not sent; the run stops with a fault naming the joint.
    Fault,
}

/// A number that must be positive and finite (parsed as such: a bad value names its field).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Deserialize)]
#[serde(try_from = "f64")]
pub struct Positive(f64);

impl Positive {
    /// The value.
    pub const fn get(self) -> f64 {
        self.0
    }
    /// `v`, which the caller knows to be positive and finite (for defaults).
    const fn known(v: f64) -> Positive {
        Positive(v)
    }
}

impl TryFrom<f64> for Positive {
    type Error = String;
    fn try_from(v: f64) -> Result<Self, Self::Error> {
        if v.is_finite() && v > 0.0 {
            Ok(Positive(v))
        } else {
            Err(format!("must be positive and finite, got {v}"))
        }
    }
}

/// A number that must be zero or positive, and finite.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Deserialize)]
#[serde(try_from = "f64")]
pub struct NonNegative(f64);

impl NonNegative {
    /// The value.
    pub const fn get(self) -> f64 {
        self.0
    }
}

impl TryFrom<f64> for NonNegative {
    type Error = String;
    fn try_from(v: f64) -> Result<Self, Self::Error> {
        if v.is_finite() && v >= 0.0 {
            Ok(NonNegative(v))
        } else {
            Err(format!("must be zero or positive, and finite, got {v}"))
        }
    }
}

/// The servos' Bus Watchdog (98) in milliseconds: a multiple of its 20 ms unit from 20 to
/// 2540 ms (1..=127 units).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(try_from = "i64")]
pub struct BusWatchdogMs(u32);

impl BusWatchdogMs {
    /// The register's value (20 ms units, 1..=127).
    pub const fn units(self) -> u8 {
        (self.0 / 20) as u8
    }
    /// Milliseconds.
    pub const fn ms(self) -> u32 {
        self.0
    }
}

impl TryFrom<i64> for BusWatchdogMs {
    type Error = String;
    fn try_from(v: i64) -> Result<Self, Self::Error> {
        if (20..=2540).contains(&v) && v % 20 == 0 {
            Ok(BusWatchdogMs(v as u32))
        } else {
            Err(format!(
                "must be a multiple of 20 ms (the register's unit) from 20 to 2540, got {v}"
            ))
        }
    }
}

/// A count that must be at least 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Deserialize)]
#[serde(try_from = "i64")]
pub struct AtLeastOne(u32);

impl AtLeastOne {
    /// The value.
    pub const fn get(self) -> u32 {
        self.0
    }
}

impl TryFrom<i64> for AtLeastOne {
    type Error = String;
    fn try_from(v: i64) -> Result<Self, Self::Error> {
        match u32::try_from(v) {
            Ok(n) if (1..=1_000_000).contains(&n) => Ok(AtLeastOne(n)),
            _ => Err(format!("must be 1 to 1000000, got {v}")),
        }
    }
}

/// Safety (`[safety]`): how the runner stops, and the bounds its monitors hold
/// ([`crate::safety`] has the monitors; `docs/hil.md` the table of hazards).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// What the stop after a fault does. Default hold (for `hold_s`, then torque off).
    pub on_fault: OnFault,
    /// What the orderly end does (the duration reached, Ctrl-C, SIGTERM, SIGHUP, SIGQUIT).
    /// Default hold (for `hold_s`, then torque off).
    pub on_exit: OnFault,
    /// What happens when the runner dies or hangs (a kill, a crash, a second Ctrl-C, a cycle
    /// stalled longer than `stall_ms`): the guardian process and the emergency paths either
    /// switch the torque off (default), or let the servos hold (their Bus Watchdog stops them)
    /// for `hold_s` and then switch it off.
    pub on_death: OnFault,
    /// How long a hold lasts before the torque goes off \[s\]. Default 3.
    pub hold_s: NonNegative,
    /// A cycle (a read, an FMU step, a write) that has not ended this long after it began
    /// \[ms\] is a stall: the torque goes off (`on_death`) and the runner exits. Default 100.
    pub stall_ms: Positive,
    /// The servos' Bus Watchdog \[ms\]: a servo that hears no instruction for this long stops
    /// on its own. Armed after Torque Enable. Default 100.
    pub bus_watchdog_ms: BusWatchdogMs,
    /// The most periods one FMU step may cover: a cycle that starts later than that after
    /// the previous one is a fault, and the step is not taken. Default 10 (50 ms at 200 Hz: a
    /// desktop's scheduling hiccup of 20 ms passes, a stall does not).
    pub max_late_periods: AtLeastOne,
    /// This many cycles in a row that end after the next deadline (overruns) is a fault.
    /// Default 10.
    pub max_overruns: AtLeastOne,
    /// The farthest the FMU's first command may be from the measured start position, per
    /// joint \[rad\]. Default 0.05.
    pub max_start_error: Positive,
    /// The fastest a goal may move, per joint \[rad/s\]; also written to the servos as their
    /// Profile Velocity. Default 2.
    pub max_speed: Positive,
    /// The largest change of a goal's speed, per joint \[rad/s²\]; also written to the servos
    /// as their Profile Acceleration. Default 20.
    pub max_accel: Positive,
    /// A goal beyond `max_speed` or `max_accel`: clamped (default) or a fault.
    pub on_limit: OnLimit,
    /// The largest |q_meas − q_cmd| of a joint, between the goal sent in one cycle and the
    /// position read in the next \[rad\], that may last `tracking_time_s`. Default 0.3.
    pub max_tracking_error: Positive,
    /// How long the tracking error may stay above its bound \[s\]. Default 0.25.
    pub tracking_time_s: Positive,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            on_fault: OnFault::Hold,
            on_exit: OnFault::Hold,
            on_death: OnFault::TorqueOff,
            hold_s: NonNegative(3.0),
            stall_ms: Positive::known(100.0),
            bus_watchdog_ms: BusWatchdogMs(100),
            max_late_periods: AtLeastOne(10),
            max_overruns: AtLeastOne(10),
            max_start_error: Positive::known(0.05),
            max_speed: Positive::known(2.0),
            max_accel: Positive::known(20.0),
            on_limit: OnLimit::Clamp,
            max_tracking_error: Positive::known(0.3),
            tracking_time_s: Positive::known(0.25),
        }
    }
}

/// The in-process plant of the SIL mode (`[sil]`): an FMU whose inputs take the commands and
/// whose outputs stand for the servos' and the IMU's readings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SilConfig {
    /// The plant .fmu.
    pub plant: PathBuf,
    /// Parameters set in initialization mode, by name.
    #[serde(default)]
    pub parameters: BTreeMap<String, ParamValue>,
    /// The plant's variables; the defaults are `UvmsFloaterPlant.fmu`'s.
    #[serde(default)]
    pub signals: PlantSignals,
}

/// The SIL plant's variables.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantSignals {
    /// Inputs taking the joint commands.
    pub q_cmd: Vec<String>,
    /// Inputs taking the joint rate commands (may be empty).
    pub qd_cmd: Vec<String>,
    /// Outputs read as the servos' positions.
    pub q: Vec<String>,
    /// Output read as the IMU's pitch.
    pub pitch: Option<String>,
    /// Output read as the IMU's pitch rate.
    pub pitch_rate: Option<String>,
    /// More outputs to log each cycle.
    pub log: Vec<String>,
}

impl Default for PlantSignals {
    fn default() -> Self {
        let three = |p: &str| (1..=3).map(|i| format!("{p}_{i}")).collect();
        PlantSignals {
            q_cmd: three("q_cmd"),
            qd_cmd: three("qd_cmd"),
            q: three("q"),
            pitch: Some("pitch".into()),
            pitch_rate: Some("pitch_rate".into()),
            log: [
                "pitch_true",
                "x_zmp_true",
                "surge_x",
                "heave_z",
                "ee_x_earth",
                "ee_z_earth",
                "thruster_pitch_moment",
            ]
            .map(String::from)
            .to_vec(),
        }
    }
}

/// Which read instruction the servo bus uses every cycle (`servos.read`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReadMode {
    /// Fast Sync Read (0x8A): one combined reply (X430/X540 firmware v45+, X330 v46+).
    FastSync,
    /// Sync Read (0x82): one status packet per servo (every X-series firmware).
    Sync,
}

/// What to do when a USB-serial adapter's latency timer is above 1 ms (`latency_timer`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LatencyPolicy {
    /// Refuse to start, naming the sysfs file and the command that fixes it.
    Refuse,
    /// Print a warning and go on.
    Warn,
}

/// How the IMU is brought up (`imu.setup`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImuSetup {
    /// GoToConfig, SetOutputConfiguration (packet counter, SampleTimeFine, orientation, rate
    /// of turn, StatusWord), GoToMeasurement, then the stream is checked.
    Configure,
    /// Nothing is written to the IMU; its stream must carry what is mapped.
    Verify,
}

/// `servos.return_delay_time`: a register value (units of 2 µs) set at start-up, or `"keep"`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum ReturnDelaySpec {
    /// A value for Return Delay Time (9), 0..=254.
    Units(i64),
    /// A word: only `"keep"` is valid.
    Word(String),
}

impl ReturnDelaySpec {
    /// The value to set, or `None` for `"keep"` (valid after [`Config`] validation).
    pub fn units(&self) -> Option<u8> {
        match self {
            ReturnDelaySpec::Units(v) => u8::try_from(*v).ok(),
            ReturnDelaySpec::Word(_) => None,
        }
    }
}

/// One servo (`[[servos.joint]]`), in the order of `[[joints]]`: its ID and how its ticks map to
/// the joint angle, `ticks = offset_ticks + direction * rad * 4096 / (2 pi)`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoJoint {
    /// The Dynamixel ID, 0..=252.
    pub id: i64,
    /// Ticks at 0 rad. Default 2048 (the middle of one turn).
    #[serde(default = "default_offset_ticks")]
    pub offset_ticks: i64,
    /// +1: ticks increase with the joint angle; -1: they decrease. Default +1.
    #[serde(default = "default_direction")]
    pub direction: i64,
    /// The servo is homed for a multi-turn mode: in Extended Position (4) or Current-based
    /// Position (5) its Present Position counts turns, so `offset_ticks` is 0 rad only if the
    /// servo's Homing Offset (20) was set for it (by a homing procedure). Only with this set are
    /// those modes accepted; their positions are then taken as read, not within one turn.
    /// Default false.
    #[serde(default)]
    pub homed: bool,
}

fn default_offset_ticks() -> i64 {
    2048
}

fn default_direction() -> i64 {
    1
}

impl ServoJoint {
    /// The ID (valid after [`Config`] validation).
    pub fn id_u8(&self) -> u8 {
        self.id as u8
    }
}

/// The Dynamixel bus (`[servos]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServosConfig {
    /// The serial port (e.g. `/dev/ttyUSB0`, or a `/dev/serial/by-id/...` link).
    #[serde(default)]
    pub port: Option<PathBuf>,
    /// Bits per second: an X-series rate from 57600 to 4500000. Default 1000000.
    #[serde(default = "default_servo_baud")]
    pub baud: u32,
    /// The Dynamixel protocol: 2 (the only one the runner drives). Default 2.
    #[serde(default = "default_protocol")]
    pub protocol: i64,
    /// The per-cycle read instruction. Default "sync".
    #[serde(default = "default_read_mode")]
    pub read: ReadMode,
    /// Return Delay Time (9) set at start-up (0..=254, 2 µs units), or "keep". Default 0.
    #[serde(default = "default_return_delay")]
    pub return_delay_time: ReturnDelaySpec,
    /// A USB-serial latency timer above 1 ms: "refuse" (default) or "warn".
    #[serde(default = "default_refuse")]
    pub latency_timer: LatencyPolicy,
    /// The sysfs root the latency timer is read under (for tests). Default "/sys".
    #[serde(default = "default_sysfs_root")]
    pub sysfs_root: PathBuf,
    /// How long one transaction (a read request and its replies) may take \[ms\]. Default 3.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: f64,
    /// This many replies of one servo missed in a row is a fault. Default 3.
    #[serde(default = "default_max_missed")]
    pub max_missed: u32,
    /// This many CRC errors within `crc_window` cycles is a fault. Default 5.
    #[serde(default = "default_max_crc_errors")]
    pub max_crc_errors: u32,
    /// The window of `max_crc_errors` \[cycles\]. Default 100.
    #[serde(default = "default_crc_window")]
    pub crc_window: u32,
    /// The share of the period the bus may be busy (the bus budget), 0 < u <= 1. Default 0.8.
    #[serde(default = "default_utilisation")]
    pub utilisation: f64,
    /// Host turnaround per read transaction for the bus budget \[µs\]; default: the adapter's
    /// latency timer when it has one, else 0.
    #[serde(default)]
    pub turnaround_us: Option<f64>,
    /// What the per-cycle read gets from every servo: `"position"` (always; it must be listed),
    /// and, opt-in, `"velocity"` (Present Velocity, logged as `joint_<i>_velocity` \[rad/s\])
    /// and `"current"` (Present Current, logged as `joint_<i>_current` \[A\]). Still one Sync
    /// Read (or Fast Sync Read) a cycle: of 132/4 bytes (position), 128/8 (with velocity) or
    /// 126/10 (with current), the longer replies counted in the bus budget. Default
    /// `["position"]`.
    #[serde(default = "default_present")]
    pub present: Vec<String>,
    /// The unit of Present Current (126) \[mA per unit\], 0.01 to 100: 2.69 on XM430/XM540
    /// (the default); other models differ (XL430/XC430 have Present Load, 0.1 %, there: check
    /// the model's e-Manual). Used only with `"current"` in `present`.
    #[serde(default = "default_current_unit_ma")]
    pub current_unit_ma: f64,
    /// How much older than this cycle's request a reply's Realtime Tick may be before the
    /// reply is refused as an earlier request's \[ms\], 1.5 to 50 (see
    /// [`crate::safety::freshness`]). Default 2.5.
    #[serde(default = "default_freshness_ms")]
    pub freshness_ms: f64,
    /// The Model Numbers (address 0) the runner may drive; a servo of another model is refused
    /// at start-up by name. Default: the X430 and X540 models, whose control table the runner
    /// implements ([`DEFAULT_MODELS`]).
    #[serde(default = "default_models")]
    pub models: Vec<u16>,
    /// One entry per joint, in the order of `[[joints]]`.
    #[serde(default)]
    pub joint: Vec<ServoJoint>,
}

/// The Model Numbers of the X430 and X540 series (XH430-W350 1000, XH430-W210 1010, XM430-W350
/// 1020, XM430-W210 1030, XH430-V350 1040, XH430-V210 1050, XL430-W250 1060, XC430-W150 1070,
/// XC430-W240 1080, 2XL430-W250 1090, XH540-W270 1100, XH540-W150 1110, XM540-W270 1120,
/// XM540-W150 1130, XH540-V270 1140, XH540-V150 1150, 2XC430-W250 1160), the family whose
/// control table [`crate::dynamixel::control_table`] has. The X330 series shares the addresses
/// the runner uses; add its numbers to `servos.models` after checking its e-Manual page.
pub const DEFAULT_MODELS: [u16; 17] = [
    1000, 1010, 1020, 1030, 1040, 1050, 1060, 1070, 1080, 1090, 1100, 1110, 1120, 1130, 1140, 1150,
    1160,
];

fn default_freshness_ms() -> f64 {
    2.5
}

fn default_models() -> Vec<u16> {
    DEFAULT_MODELS.to_vec()
}

/// The items of `servos.present`, in the order the control table has them.
pub const PRESENT_ITEMS: [&str; 3] = ["current", "velocity", "position"];

impl ServosConfig {
    /// What `present` asks for, as the span of the control table one read covers (valid after
    /// [`Config`] validation).
    pub fn present_span(&self) -> crate::dynamixel::control_table::PresentSpan {
        let has = |k: &str| self.present.iter().any(|p| p == k);
        crate::dynamixel::control_table::PresentSpan {
            velocity: has("velocity"),
            current: has("current"),
        }
    }
}

fn default_present() -> Vec<String> {
    vec!["position".into()]
}
fn default_current_unit_ma() -> f64 {
    crate::dynamixel::control_table::CURRENT_UNIT_MA
}
fn default_servo_baud() -> u32 {
    1_000_000
}
fn default_protocol() -> i64 {
    2
}
fn default_read_mode() -> ReadMode {
    ReadMode::Sync
}
fn default_return_delay() -> ReturnDelaySpec {
    ReturnDelaySpec::Units(0)
}
fn default_refuse() -> LatencyPolicy {
    LatencyPolicy::Refuse
}
fn default_warn() -> LatencyPolicy {
    LatencyPolicy::Warn
}
fn default_sysfs_root() -> PathBuf {
    PathBuf::from("/sys")
}
fn default_timeout_ms() -> f64 {
    3.0
}
fn default_max_missed() -> u32 {
    3
}
fn default_max_crc_errors() -> u32 {
    5
}
fn default_crc_window() -> u32 {
    100
}
fn default_utilisation() -> f64 {
    0.8
}

/// The Xsens IMU (`[imu]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuConfig {
    /// The serial port.
    #[serde(default)]
    pub port: Option<PathBuf>,
    /// Bits per second (the MTi's factory setting is 115200). Default 115200.
    #[serde(default = "default_imu_baud")]
    pub baud: u32,
    /// "configure" (default: write the output configuration) or "verify" (write nothing).
    #[serde(default = "default_imu_setup")]
    pub setup: ImuSetup,
    /// A latest sample older than this, counted from when it was taken (SampleTimeFine), is a
    /// fault, and so is an orientation filter not valid for longer \[ms\]. Default 50.
    #[serde(default = "default_max_age_ms")]
    pub max_age_ms: f64,
    /// How the sensor is mounted: `{ forward = "+x", starboard = "-y" }` (the default: upright,
    /// x to the bow).
    #[serde(default)]
    pub mounting: crate::xsens::Mounting,
    /// The orientation output: Euler angles 0x2030 (default; 0x2034 NED, 0x2038 NWU, low bits
    /// the precision) or a quaternion 0x201x.
    #[serde(default = "default_orientation_xdi")]
    pub orientation_xdi: u16,
    /// The rate-of-turn output, 0x8020 (default; low bits the precision).
    #[serde(default = "default_rate_xdi")]
    pub rate_xdi: u16,
    /// With "configure": the output rate of orientation and rate of turn \[Hz\]. Default 100.
    #[serde(default = "default_output_hz")]
    pub output_hz: u16,
    /// How long the handshake and the wait for the stream may take \[ms\]. Default 3000.
    #[serde(default = "default_startup_timeout_ms")]
    pub startup_timeout_ms: f64,
    /// A USB-serial latency timer above 1 ms: "refuse" or "warn" (default; it delays the
    /// samples, the age check catches a stream that stops).
    #[serde(default = "default_warn")]
    pub latency_timer: LatencyPolicy,
    /// The sysfs root the latency timer is read under (for tests). Default "/sys".
    #[serde(default = "default_sysfs_root")]
    pub sysfs_root: PathBuf,
}

fn default_imu_baud() -> u32 {
    115_200
}
fn default_imu_setup() -> ImuSetup {
    ImuSetup::Configure
}
fn default_max_age_ms() -> f64 {
    50.0
}
fn default_orientation_xdi() -> u16 {
    crate::xsens::mtdata2::xdi::EULER_ANGLES
}
fn default_rate_xdi() -> u16 {
    crate::xsens::mtdata2::xdi::RATE_OF_TURN
}
fn default_output_hz() -> u16 {
    100
}
fn default_startup_timeout_ms() -> f64 {
    3000.0
}

/// The digital twin (`[twin]`): where it writes its ports file (`python -m uvms_twin
/// --ports-file FILE`); `servos.port`, `imu.port` and, when the file has one, the sysfs root are
/// then taken from that file at start-up.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwinConfig {
    /// The ports file (flat TOML: `servo_port = "/dev/pts/3"`, `imu_port = ...`,
    /// `sysfs_root = ...`).
    pub ports_file: PathBuf,
}

/// The ports the digital twin announces in its ports file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TwinPorts {
    /// The servo bus' pseudo-terminal.
    pub servo_port: PathBuf,
    /// The IMU's pseudo-terminal.
    pub imu_port: PathBuf,
    /// The fake sysfs tree with the latency timers, if the twin made one.
    #[serde(default)]
    pub sysfs_root: Option<PathBuf>,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The FMU under control.
    pub controller: ControllerConfig,
    /// Its variables.
    #[serde(default)]
    pub signals: Signals,
    /// One entry per joint, in the order of `signals.q_cmd`.
    pub joints: Vec<JointLimits>,
    /// The loop.
    #[serde(default, rename = "loop")]
    pub cycle: LoopConfig,
    /// The log.
    #[serde(default)]
    pub log: LogConfig,
    /// Safety.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// The SIL mode's plant.
    #[serde(default)]
    pub sil: Option<SilConfig>,
    /// The servo bus (device mode).
    #[serde(default)]
    pub servos: Option<ServosConfig>,
    /// The IMU (device mode).
    #[serde(default)]
    pub imu: Option<ImuConfig>,
    /// The digital twin's ports file (device mode against the twin).
    #[serde(default)]
    pub twin: Option<TwinConfig>,
    /// The folder paths are relative to (the file's own; not in the file).
    #[serde(skip)]
    pub base: PathBuf,
    /// The file it was read from (for errors; not in the file).
    #[serde(skip)]
    pub file: PathBuf,
}

/// A configuration error: the file and what is wrong, on one line.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// The file.
    pub file: PathBuf,
    /// The field (dotted path), if one is to blame.
    pub field: Option<String>,
    /// What is wrong.
    pub reason: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.field {
            Some(field) => write!(f, "{}: {field}: {}", self.file.display(), self.reason),
            None => write!(f, "{}: {}", self.file.display(), self.reason),
        }
    }
}

impl std::error::Error for ConfigError {}

impl Config {
    /// Reads and validates the file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_path_buf(),
            field: None,
            reason: format!("cannot read it: {e}"),
        })?;
        let base = path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        Config::from_toml(&text, path, &base)
    }

    /// Parses and validates `text` (named `file` in errors); relative paths are taken from
    /// `base`.
    pub fn from_toml(text: &str, file: &Path, base: &Path) -> Result<Config, ConfigError> {
        let mut c: Config = toml::from_str(text).map_err(|e| ConfigError {
            file: file.to_path_buf(),
            field: unknown_key(text, e.message(), e.span()).or_else(|| key_at(text, e.span())),
            reason: e.message().to_string() + &location(text, e.span()),
        })?;
        c.base = base.to_path_buf();
        c.file = file.to_path_buf();
        c.validate().map_err(|(field, reason)| ConfigError {
            file: file.to_path_buf(),
            field: Some(field),
            reason,
        })?;
        Ok(c)
    }

    /// A path of the file, resolved against its folder.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base.join(p)
        }
    }

    /// The number of joints.
    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let err = |f: &str, r: String| Err((f.to_string(), r));
        let n = self.joints.len();
        if n == 0 || n > MAX_JOINTS {
            return err(
                "joints",
                format!("give 1 to {} [[joints]] entries, got {n}", MAX_JOINTS),
            );
        }
        for (i, j) in self.joints.iter().enumerate() {
            if !(j.min.is_finite() && j.max.is_finite() && j.min < j.max) {
                return err(
                    &format!("joints[{i}]"),
                    format!(
                        "min and max must be finite with min < max, got {} and {}",
                        j.min, j.max
                    ),
                );
            }
        }
        let s = &self.signals;
        for (name, list) in [("signals.q_cmd", &s.q_cmd), ("signals.q_meas", &s.q_meas)] {
            if list.len() != n {
                return err(
                    name,
                    format!("needs one name per joint ({n}), got {}", list.len()),
                );
            }
        }
        if !s.qd_cmd.is_empty() && s.qd_cmd.len() != n {
            return err(
                "signals.qd_cmd",
                format!(
                    "needs one name per joint ({n}) or none, got {}",
                    s.qd_cmd.len()
                ),
            );
        }
        if s.log.len() > MAX_EXTRA {
            return err("signals.log", format!("at most {} names", MAX_EXTRA));
        }
        let l = &self.cycle;
        if !(l.rate_hz.is_finite() && l.rate_hz > 0.0 && l.rate_hz <= 100_000.0) {
            return err(
                "loop.rate_hz",
                format!(
                    "must be positive and finite, at most 100000, got {}",
                    l.rate_hz
                ),
            );
        }
        if let Some(d) = l.duration_s {
            if !(d.is_finite() && d > 0.0) {
                return err(
                    "loop.duration_s",
                    format!("must be positive and finite, got {d}"),
                );
            }
        }
        if !(0..=99).contains(&l.fifo_priority) {
            return err(
                "loop.fifo_priority",
                format!("must be 0 (off) to 99, got {}", l.fifo_priority),
            );
        }
        if self.log.path.as_os_str().is_empty() {
            return err("log.path", "must not be empty".into());
        }
        if self.log.path.extension().is_some_and(|e| e == "bin") {
            return err(
                "log.path",
                "is the CSV; the binary log goes next to it with .bin for its extension, so the CSV must not end in .bin".into(),
            );
        }
        for (k, v) in &self.controller.parameters {
            if let ParamValue::Real(x) = v {
                if !x.is_finite() {
                    return err(
                        &format!("controller.parameters.{k}"),
                        format!("must be finite, got {x}"),
                    );
                }
            }
        }
        if let Some(sil) = &self.sil {
            let p = &sil.signals;
            for (name, list) in [("sil.signals.q_cmd", &p.q_cmd), ("sil.signals.q", &p.q)] {
                if list.len() != n {
                    return err(
                        name,
                        format!("needs one name per joint ({n}), got {}", list.len()),
                    );
                }
            }
            if !p.qd_cmd.is_empty() && p.qd_cmd.len() != n {
                return err(
                    "sil.signals.qd_cmd",
                    format!(
                        "needs one name per joint ({n}) or none, got {}",
                        p.qd_cmd.len()
                    ),
                );
            }
            if p.log.len() > MAX_EXTRA {
                return err("sil.signals.log", format!("at most {} names", MAX_EXTRA));
            }
        }
        self.validate_devices()?;
        Ok(())
    }

    fn validate_devices(&self) -> Result<(), (String, String)> {
        let err = |f: &str, r: String| Err((f.to_string(), r));
        let n = self.joints.len();
        let period_ms = 1000.0 / self.cycle.rate_hz;
        if let Some(s) = &self.servos {
            if s.protocol != 2 {
                return err(
                    "servos.protocol",
                    format!(
                        "only Dynamixel Protocol 2.0 is driven (2), got {}",
                        s.protocol
                    ),
                );
            }
            let ok_baud = (57_600..=4_500_000).contains(&s.baud)
                && crate::dynamixel::control_table::BaudRate::from_bps(s.baud).is_some();
            if !ok_baud {
                return err(
                    "servos.baud",
                    format!(
                        "must be an X-series rate from 57600 to 4500000 (57600, 115200, 1000000, 2000000, 3000000, 4000000, 4500000), got {}",
                        s.baud
                    ),
                );
            }
            match &s.return_delay_time {
                ReturnDelaySpec::Units(v) if (0..=254).contains(v) => {}
                ReturnDelaySpec::Word(w) if w == "keep" => {}
                other => {
                    return err(
                        "servos.return_delay_time",
                        format!(
                            "must be 0..=254 (units of 2 us) or \"keep\", got {}",
                            match other {
                                ReturnDelaySpec::Units(v) => v.to_string(),
                                ReturnDelaySpec::Word(w) => format!("\"{w}\""),
                            }
                        ),
                    )
                }
            }
            if !(s.timeout_ms.is_finite() && s.timeout_ms > 0.0 && s.timeout_ms < period_ms) {
                return err(
                    "servos.timeout_ms",
                    format!(
                        "must be positive and below the loop period ({period_ms} ms at {} Hz), got {}",
                        self.cycle.rate_hz, s.timeout_ms
                    ),
                );
            }
            for (name, v) in [
                ("servos.max_missed", s.max_missed),
                ("servos.max_crc_errors", s.max_crc_errors),
            ] {
                if v == 0 {
                    return err(name, "must be at least 1".into());
                }
            }
            if !(s.freshness_ms.is_finite() && (1.5..=50.0).contains(&s.freshness_ms)) {
                return err(
                    "servos.freshness_ms",
                    format!("must be 1.5 to 50 ms, got {}", s.freshness_ms),
                );
            }
            if s.models.is_empty() {
                return err(
                    "servos.models",
                    "must list at least one Model Number".into(),
                );
            }
            if !(1..=100_000).contains(&s.crc_window) {
                return err(
                    "servos.crc_window",
                    format!("must be 1 to 100000 cycles, got {}", s.crc_window),
                );
            }
            if !(s.utilisation.is_finite() && s.utilisation > 0.0 && s.utilisation <= 1.0) {
                return err(
                    "servos.utilisation",
                    format!("must be in (0, 1], got {}", s.utilisation),
                );
            }
            if let Some(t) = s.turnaround_us {
                if !(t.is_finite() && t >= 0.0) {
                    return err(
                        "servos.turnaround_us",
                        format!("must be finite and not negative, got {t}"),
                    );
                }
            }
            for (i, p) in s.present.iter().enumerate() {
                if !PRESENT_ITEMS.contains(&p.as_str()) {
                    return err(
                        &format!("servos.present[{i}]"),
                        format!("must be \"position\", \"velocity\" or \"current\", got \"{p}\""),
                    );
                }
                if let Some(k) = s.present[..i].iter().position(|o| o == p) {
                    return err(
                        &format!("servos.present[{i}]"),
                        format!("\"{p}\" is also servos.present[{k}]"),
                    );
                }
            }
            if !s.present.iter().any(|p| p == "position") {
                return err(
                    "servos.present",
                    format!(
                        "must list \"position\" (every cycle reads it), got {:?}",
                        s.present
                    ),
                );
            }
            let u = s.current_unit_ma;
            if !(u.is_finite() && (0.01..=100.0).contains(&u)) {
                return err(
                    "servos.current_unit_ma",
                    format!("must be 0.01 to 100 mA per unit (2.69 on XM430/XM540), got {u}"),
                );
            }
            if s.joint.len() != n {
                return err(
                    "servos.joint",
                    format!(
                        "needs one [[servos.joint]] per joint ({n}), got {}",
                        s.joint.len()
                    ),
                );
            }
            for (i, j) in s.joint.iter().enumerate() {
                let f = |k: &str| format!("servos.joint[{i}].{k}");
                if !(0..=i64::from(crate::dynamixel::packet::MAX_DEVICE_ID)).contains(&j.id) {
                    return err(&f("id"), format!("must be 0..=252, got {}", j.id));
                }
                if let Some(k) = s.joint[..i].iter().position(|o| o.id == j.id) {
                    return err(&f("id"), format!("{} is also servos.joint[{k}]'s id", j.id));
                }
                if j.direction != 1 && j.direction != -1 {
                    return err(
                        &f("direction"),
                        format!("must be 1 or -1, got {}", j.direction),
                    );
                }
                if j.offset_ticks.abs() > 1 << 30 {
                    return err(
                        &f("offset_ticks"),
                        format!("must be within +-2^30, got {}", j.offset_ticks),
                    );
                }
            }
        }
        if let Some(m) = &self.imu {
            const BAUDS: [u32; 14] = [
                4_800, 9_600, 14_400, 19_200, 28_800, 38_400, 57_600, 76_800, 115_200, 230_400,
                460_800, 921_600, 2_000_000, 4_000_000,
            ];
            if !BAUDS.contains(&m.baud) {
                return err(
                    "imu.baud",
                    format!("must be an Xsens rate ({BAUDS:?}), got {}", m.baud),
                );
            }
            use crate::xsens::mtdata2::xdi;
            let o = m.orientation_xdi;
            if !matches!(o & xdi::TYPE_MASK, xdi::EULER_ANGLES | xdi::QUATERNION)
                || o & xdi::COORD_MASK == xdi::COORD_MASK
            {
                return err(
                    "imu.orientation_xdi",
                    format!("must be Euler angles 0x203X or a quaternion 0x201X (X: frame and precision bits, not 0xC), got {o:#06x}"),
                );
            }
            if m.rate_xdi & xdi::TYPE_MASK != xdi::RATE_OF_TURN {
                return err(
                    "imu.rate_xdi",
                    format!("must be the rate of turn 0x802X, got {:#06x}", m.rate_xdi),
                );
            }
            if m.output_hz == 0 || m.output_hz > 2000 {
                return err(
                    "imu.output_hz",
                    format!("must be 1 to 2000, got {}", m.output_hz),
                );
            }
            if !(m.max_age_ms.is_finite() && m.max_age_ms > 0.0) {
                return err(
                    "imu.max_age_ms",
                    format!("must be positive and finite, got {}", m.max_age_ms),
                );
            }
            let sample_ms = 1000.0 / f64::from(m.output_hz);
            if m.setup == ImuSetup::Configure && m.max_age_ms <= sample_ms {
                return err(
                    "imu.max_age_ms",
                    format!(
                        "{} ms is not above the IMU's sample period ({sample_ms} ms at imu.output_hz = {})",
                        m.max_age_ms, m.output_hz
                    ),
                );
            }
            if !(m.startup_timeout_ms.is_finite()
                && m.startup_timeout_ms > 0.0
                && m.startup_timeout_ms <= 60_000.0)
            {
                return err(
                    "imu.startup_timeout_ms",
                    format!(
                        "must be positive, at most 60000, got {}",
                        m.startup_timeout_ms
                    ),
                );
            }
        }
        Ok(())
    }

    /// Device mode: `[servos]` must be there with a port, and `[imu]` with a port when the
    /// controller takes a pitch or a pitch rate. Call after the ports are final (the ports file
    /// read, the command line's overrides applied).
    pub fn require_devices(&self) -> Result<(), ConfigError> {
        let e = |field: &str, reason: &str| ConfigError {
            file: self.file.clone(),
            field: Some(field.to_string()),
            reason: reason.to_string(),
        };
        let Some(s) = &self.servos else {
            return Err(e(
                "servos",
                "device mode needs a [servos] section (port, baud, one [[servos.joint]] per joint)",
            ));
        };
        if s.port.is_none() {
            return Err(e(
                "servos.port",
                "no port: give servos.port, [twin] ports_file or --servo-port",
            ));
        }
        if self.signals.pitch.is_some() || self.signals.pitch_rate.is_some() {
            match &self.imu {
                None => {
                    return Err(e(
                        "imu",
                        "the controller takes the pitch (signals.pitch / signals.pitch_rate): device mode needs an [imu] section",
                    ))
                }
                Some(m) if m.port.is_none() => {
                    return Err(e(
                        "imu.port",
                        "no port: give imu.port, [twin] ports_file or --imu-port",
                    ))
                }
                Some(_) => {}
            }
        }
        Ok(())
    }

    /// Reads the digital twin's ports file (`[twin] ports_file`, or `file` instead) and takes
    /// the servo and IMU ports and the sysfs root from it. Nothing happens without either.
    pub fn apply_ports_file(&mut self, file: Option<&Path>) -> Result<(), ConfigError> {
        let path = match (file, &self.twin) {
            (Some(f), _) => f.to_path_buf(),
            (None, Some(t)) => self.resolve(&t.ports_file),
            (None, None) => return Ok(()),
        };
        let fail = |reason: String| ConfigError {
            file: path.clone(),
            field: None,
            reason,
        };
        let text = std::fs::read_to_string(&path).map_err(|e| {
            fail(format!(
                "cannot read the twin's ports file ({e}); start the twin first: python -m uvms_twin --ports-file {}",
                path.display()
            ))
        })?;
        let ports: TwinPorts = toml::from_str(&text).map_err(|e| {
            fail(format!(
                "not a twin ports file: {}{}",
                e.message(),
                location(&text, e.span())
            ))
        })?;
        if let Some(s) = &mut self.servos {
            s.port = Some(ports.servo_port.clone());
            if let Some(r) = &ports.sysfs_root {
                s.sysfs_root = r.clone();
            }
        }
        if let Some(m) = &mut self.imu {
            m.port = Some(ports.imu_port.clone());
            if let Some(r) = &ports.sysfs_root {
                m.sysfs_root = r.clone();
            }
        }
        Ok(())
    }
}

/// For an "unknown field `k`" error: `table.k`, the table being the last `[header]` before the
/// key (so that the error names the section as well as the key).
fn unknown_key(text: &str, message: &str, span: Option<std::ops::Range<usize>>) -> Option<String> {
    let key = message.strip_prefix("unknown field `")?.split('`').next()?;
    let before = &text[..span?.start.min(text.len())];
    let table = before
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| {
            let l = l.split('#').next().unwrap_or("").trim();
            l.trim_start_matches('[')
                .trim_end_matches(']')
                .trim()
                .to_string()
        });
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

/// The dotted key whose value starts at a byte span (`safety.max_speed`), for an error about
/// that value: the key on the span's line and the table header above it.
fn key_at(text: &str, span: Option<std::ops::Range<usize>>) -> Option<String> {
    let start = span?.start.min(text.len());
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line = &text[line_start..start];
    let key = line.split('=').next()?.trim();
    if key.is_empty() || key.starts_with('[') || !line.contains('=') {
        return None;
    }
    let table = text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| {
            let l = l.split('#').next().unwrap_or("").trim();
            l.trim_start_matches('[')
                .trim_end_matches(']')
                .trim()
                .to_string()
        });
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

/// " (line L, column C)" of a byte span, for TOML errors.
fn location(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    let Some(span) = span else {
        return String::new();
    };
    let before = &text[..span.start.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    format!(" (line {line}, column {col})")
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
[controller]
fmu = "c.fmu"

[[joints]]
min = -1.0
max = 1.0
[[joints]]
min = -2.0
max = 2.0
[[joints]]
min = -3.0
max = 3.0
"#;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::from_toml(text, Path::new("x.toml"), Path::new("/base"))
    }

    #[test]
    fn a_minimal_file_takes_the_defaults() {
        let c = parse(MINIMAL).unwrap();
        assert_eq!(c.cycle.rate_hz, 200.0);
        assert_eq!(c.signals.q_cmd, ["q_cmd_1", "q_cmd_2", "q_cmd_3"]);
        assert_eq!(c.resolve(&c.controller.fmu), Path::new("/base/c.fmu"));
        assert!(c.sil.is_none());
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        let bad = MINIMAL.replace("max = 2.0", "max = -5.0");
        let e = parse(&bad).unwrap_err().to_string();
        assert!(e.starts_with("x.toml: joints[1]: "), "{e}");
        let e = parse(&format!("{MINIMAL}\n[loop]\nrate_hz = 0\n"))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("x.toml: loop.rate_hz: must be positive"),
            "{e}"
        );
        let e = parse(&format!("{MINIMAL}\n[loop]\nrate = 5\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `rate`"), "{e}");
        assert!(e.contains("line"), "{e}");
        let e = parse(&format!("{MINIMAL}\n[signals]\nq_meas = [\"a\"]\n"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.toml: signals.q_meas: needs one name per joint (3), got 1"));
        let e = parse(&format!("{MINIMAL}\n[log]\npath = \"run.bin\"\n"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.toml: log.path: is the CSV;"), "{e}");
        assert!(parse(&format!("{MINIMAL}\n[log]\npath = \"run.csv\"\n")).is_ok());
    }

    #[test]
    fn parameter_values_keep_their_toml_type() {
        let text = MINIMAL.replace(
            "fmu = \"c.fmu\"\n",
            "fmu = \"c.fmu\"\n[controller.parameters]\nmode = 1\nkappa = 20.0\nflag = true\n",
        );
        let c = parse(&text).unwrap();
        assert_eq!(c.controller.parameters["mode"], ParamValue::Int(1));
        assert_eq!(c.controller.parameters["kappa"], ParamValue::Real(20.0));
        assert_eq!(c.controller.parameters["flag"], ParamValue::Bool(true));
        let nan = text.replace("kappa = 20.0", "kappa = nan");
        let e = parse(&nan).unwrap_err().to_string();
        assert!(
            e.starts_with("x.toml: controller.parameters.kappa: must be finite"),
            "{e}"
        );
    }

    const DEVICES: &str = r#"
[servos]
port = "/dev/ttyUSB0"
[[servos.joint]]
id = 1
[[servos.joint]]
id = 2
direction = -1
[[servos.joint]]
id = 3
offset_ticks = 1000

[imu]
port = "/dev/ttyUSB1"
"#;

    #[test]
    fn the_device_sections_take_the_defaults() {
        let c = parse(&format!("{MINIMAL}{DEVICES}")).unwrap();
        let s = c.servos.as_ref().unwrap();
        assert_eq!(s.baud, 1_000_000);
        assert_eq!(s.read, ReadMode::Sync);
        assert_eq!(s.return_delay_time.units(), Some(0));
        assert_eq!(s.latency_timer, LatencyPolicy::Refuse);
        assert_eq!(s.sysfs_root, Path::new("/sys"));
        assert_eq!((s.max_missed, s.max_crc_errors, s.crc_window), (3, 5, 100));
        assert_eq!(s.present, ["position"]);
        assert_eq!(
            s.present_span(),
            crate::dynamixel::control_table::PresentSpan::POSITION
        );
        assert_eq!(s.current_unit_ma, 2.69);
        assert_eq!(s.joint[0].offset_ticks, 2048);
        assert_eq!(s.joint[1].direction, -1);
        assert_eq!(s.joint[2].offset_ticks, 1000);
        let m = c.imu.as_ref().unwrap();
        assert_eq!(m.setup, ImuSetup::Configure);
        assert_eq!(m.baud, 115_200);
        assert_eq!(m.mounting, crate::xsens::Mounting::XSENS_Z_UP);
        assert_eq!((m.orientation_xdi, m.rate_xdi), (0x2030, 0x8020));
        c.require_devices().unwrap();
        let keep = format!("{MINIMAL}{DEVICES}").replace(
            "[servos]\n",
            "[servos]\nreturn_delay_time = \"keep\"\nread = \"fast_sync\"\n",
        );
        let c = parse(&keep).unwrap();
        assert_eq!(c.servos.as_ref().unwrap().return_delay_time.units(), None);
        assert_eq!(c.servos.unwrap().read, ReadMode::FastSync);
    }

    #[test]
    fn present_selects_the_span_of_the_read() {
        use crate::dynamixel::control_table::PresentSpan;
        let with = |list: &str| {
            let text = format!("{MINIMAL}{DEVICES}").replace(
                "[servos]\n",
                &format!("[servos]\npresent = {list}\ncurrent_unit_ma = 1.34\n"),
            );
            let s = parse(&text).unwrap().servos.unwrap();
            assert_eq!(s.current_unit_ma, 1.34);
            let span = s.present_span();
            (span, span.register().address, span.register().len)
        };
        let span = |velocity, current| PresentSpan { velocity, current };
        assert_eq!(with(r#"["position"]"#), (span(false, false), 132, 4));
        assert_eq!(
            with(r#"["position", "velocity"]"#),
            (span(true, false), 128, 8)
        );
        // current without velocity: the span still starts at 126 (one contiguous read)
        assert_eq!(
            with(r#"["current", "position"]"#),
            (span(false, true), 126, 10)
        );
        assert_eq!(
            with(r#"["position", "velocity", "current"]"#),
            (span(true, true), 126, 10)
        );
    }

    #[test]
    fn device_errors_name_the_field() {
        let all = format!("{MINIMAL}{DEVICES}");
        for (from, to, want) in [
            ("[servos]\n", "[servos]\nbaud = 9600\n", "x.toml: servos.baud: must be an X-series rate"),
            ("[servos]\n", "[servos]\nbaud = 2500000\n", "x.toml: servos.baud: "),
            ("[servos]\n", "[servos]\nprotocol = 1\n", "x.toml: servos.protocol: only Dynamixel Protocol 2.0"),
            ("[servos]\n", "[servos]\nreturn_delay_time = 255\n", "x.toml: servos.return_delay_time: must be 0..=254"),
            ("[servos]\n", "[servos]\ntimeout_ms = 5\n", "x.toml: servos.timeout_ms: must be positive and below the loop period (5 ms at 200 Hz), got 5"),
            ("[servos]\n", "[servos]\nmax_missed = 0\n", "x.toml: servos.max_missed: must be at least 1"),
            ("id = 3\n", "id = 2\n", "x.toml: servos.joint[2].id: 2 is also servos.joint[1]'s id"),
            ("id = 3\n", "id = 253\n", "x.toml: servos.joint[2].id: must be 0..=252, got 253"),
            ("direction = -1", "direction = 0", "x.toml: servos.joint[1].direction: must be 1 or -1, got 0"),
            ("[imu]\n", "[imu]\nmax_age_ms = 5\n", "x.toml: imu.max_age_ms: 5 ms is not above the IMU's sample period"),
            ("[imu]\n", "[imu]\norientation_xdi = 0x4020\n", "x.toml: imu.orientation_xdi: must be Euler angles"),
            ("[imu]\n", "[imu]\nbaud = 1000\n", "x.toml: imu.baud: must be an Xsens rate"),
            ("[servos]\n", "[servos]\nbaudrate = 1\n", "x.toml: servos.baudrate: unknown field `baudrate`"),
            ("[servos]\n", "[servos]\npresent = [\"position\", \"torque\"]\n", "x.toml: servos.present[1]: must be \"position\", \"velocity\" or \"current\", got \"torque\""),
            ("[servos]\n", "[servos]\npresent = [\"position\", \"current\", \"current\"]\n", "x.toml: servos.present[2]: \"current\" is also servos.present[1]"),
            ("[servos]\n", "[servos]\npresent = [\"velocity\"]\n", "x.toml: servos.present: must list \"position\" (every cycle reads it), got [\"velocity\"]"),
            ("[servos]\n", "[servos]\npresent = []\n", "x.toml: servos.present: must list \"position\""),
            ("[servos]\n", "[servos]\npresent = \"position\"\n", "x.toml: servos.present: invalid type: string \"position\", expected a sequence"),
            ("[servos]\n", "[servos]\ncurrent_unit_ma = 0\n", "x.toml: servos.current_unit_ma: must be 0.01 to 100 mA per unit (2.69 on XM430/XM540), got 0"),
            ("[servos]\n", "[servos]\ncurrent_unit_ma = 0.00269\n", "x.toml: servos.current_unit_ma: must be 0.01 to 100"),
            ("[servos]\n", "[servos]\ncurrent_unit_ma = nan\n", "x.toml: servos.current_unit_ma: must be 0.01 to 100"),
            ("[imu]\n", "[imu]\nsetup = \"auto\"\n", "x.toml: imu.setup: unknown variant `auto`"),
            ("[servos]\n", "[servos]\nmodels = []\n", "x.toml: servos.models: must list at least one Model Number"),
            ("[servos]\n", "[servos]\nfreshness_ms = 0.5\n", "x.toml: servos.freshness_ms: must be 1.5 to 50 ms, got 0.5"),
            ("[servos]\n", "[safety]\nmax_speed = -1.0\n[servos]\n", "x.toml: safety.max_speed: must be positive and finite, got -1"),
            ("[servos]\n", "[safety]\nbus_watchdog_ms = 30\n[servos]\n", "x.toml: safety.bus_watchdog_ms: must be a multiple of 20 ms"),
            ("[servos]\n", "[safety]\nmax_late_periods = 0\n[servos]\n", "x.toml: safety.max_late_periods: must be 1 to 1000000, got 0"),
            ("[servos]\n", "[safety]\nhold_s = nan\n[servos]\n", "x.toml: safety.hold_s: must be zero or positive, and finite, got NaN"),
            ("[servos]\n", "[safety]\non_exit = \"drop\"\n[servos]\n", "x.toml: safety.on_exit: unknown variant `drop`"),
        ] {
            let text = all.replacen(from, to, 1);
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.starts_with(want), "{want}\n{e}");
        }
        let two = all.replace("[[servos.joint]]\nid = 3\noffset_ticks = 1000\n", "");
        let e = parse(&two).unwrap_err().to_string();
        assert!(
            e.starts_with("x.toml: servos.joint: needs one [[servos.joint]] per joint (3), got 2"),
            "{e}"
        );
    }

    #[test]
    fn device_mode_needs_the_sections_and_the_ports() {
        let c = parse(MINIMAL).unwrap();
        let e = c.require_devices().unwrap_err().to_string();
        assert!(
            e.starts_with("x.toml: servos: device mode needs a [servos] section"),
            "{e}"
        );
        let no_imu = format!("{MINIMAL}{DEVICES}").replace("[imu]\nport = \"/dev/ttyUSB1\"\n", "");
        let e = parse(&no_imu)
            .unwrap()
            .require_devices()
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("x.toml: imu: the controller takes the pitch"),
            "{e}"
        );
        let no_port = format!("{MINIMAL}{DEVICES}").replace("port = \"/dev/ttyUSB0\"\n", "");
        let e = parse(&no_port)
            .unwrap()
            .require_devices()
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.toml: servos.port: no port"), "{e}");
    }

    #[test]
    fn the_twins_ports_file_gives_the_ports() {
        let dir = tempfile::tempdir().unwrap();
        let ports = dir.path().join("ports.toml");
        std::fs::write(
            &ports,
            "servo_port = \"/dev/pts/7\"\nimu_port = \"/dev/pts/8\"\ncontrol_socket = \"/tmp/x\"\nids = [1, 2, 3]\nsysfs_root = \"/tmp/sys\"\n",
        )
        .unwrap();
        let text = format!("{MINIMAL}{DEVICES}").replace(
            "[servos]\n",
            &format!("[twin]\nports_file = \"{}\"\n\n[servos]\n", ports.display()),
        );
        let mut c = parse(&text).unwrap();
        c.apply_ports_file(None).unwrap();
        let s = c.servos.as_ref().unwrap();
        assert_eq!(s.port.as_deref(), Some(Path::new("/dev/pts/7")));
        assert_eq!(s.sysfs_root, Path::new("/tmp/sys"));
        assert_eq!(
            c.imu.as_ref().unwrap().port.as_deref(),
            Some(Path::new("/dev/pts/8"))
        );
        let missing = dir.path().join("none.toml");
        let e = c.apply_ports_file(Some(&missing)).unwrap_err().to_string();
        assert!(
            e.contains("start the twin first: python -m uvms_twin --ports-file"),
            "{e}"
        );
    }
}
