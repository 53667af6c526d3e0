//! X-series control table items the runner uses, with their units.
//!
//! Addresses and sizes are those of the X430/X540 series under Protocol 2.0 (e.g. e-Manual
//! "XM430-W350", §Control Table of EEPROM Area and §Control Table of RAM Area,
//! <https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/#control-table>); the X330 series shares
//! them. Other families (PRO, P, MX 1.0, AX) use different addresses and are not covered.

use core::f64::consts::TAU;

/// A control table item: where it is and how many bytes it has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Register {
    /// Address.
    pub address: u16,
    /// Size in bytes.
    pub len: u16,
    /// Name as in the e-Manual.
    pub name: &'static str,
}

const fn reg(address: u16, len: u16, name: &'static str) -> Register {
    Register { address, len, name }
}

/// Model Number (EEPROM, read only), e.g. 1020 for XM430-W350.
pub const MODEL_NUMBER: Register = reg(0, 2, "Model Number");
/// Firmware Version (EEPROM, read only). Fast Sync Read needs v45+ on X430/X540, v46+ on X330.
pub const FIRMWARE_VERSION: Register = reg(6, 1, "Firmware Version");
/// ID (EEPROM).
pub const ID: Register = reg(7, 1, "ID");
/// Baud Rate (EEPROM): a code, see [`BaudRate`]. Takes effect at once; write it with torque off.
pub const BAUD_RATE: Register = reg(8, 1, "Baud Rate");
/// Return Delay Time (EEPROM): the delay before a status packet, in units of 2 µs (0..=254,
/// default 250 = 500 µs). Each servo replying to a Sync Read waits it, so it multiplies with the
/// number of servos in the bus budget; set it to 0 for a fast bus.
pub const RETURN_DELAY_TIME: Register = reg(9, 1, "Return Delay Time");
/// Drive Mode (EEPROM).
pub const DRIVE_MODE: Register = reg(10, 1, "Drive Mode");
/// Operating Mode (EEPROM): see [`OperatingMode`].
pub const OPERATING_MODE: Register = reg(11, 1, "Operating Mode");
/// Shutdown (EEPROM): which hardware errors turn the torque off (same bits as
/// [`HardwareErrorStatus`]).
pub const SHUTDOWN: Register = reg(63, 1, "Shutdown");
/// Torque Enable (RAM): 1 on, 0 off. EEPROM items can only be written while it is 0.
pub const TORQUE_ENABLE: Register = reg(64, 1, "Torque Enable");
/// LED (RAM).
pub const LED: Register = reg(65, 1, "LED");
/// Status Return Level (RAM): 0 ping only, 1 ping and reads, 2 all (default).
pub const STATUS_RETURN_LEVEL: Register = reg(68, 1, "Status Return Level");
/// Hardware Error Status (RAM, read only): see [`HardwareErrorStatus`].
pub const HARDWARE_ERROR_STATUS: Register = reg(70, 1, "Hardware Error Status");
/// Bus Watchdog (RAM): stops the servo when no instruction arrives for this many 20 ms units.
pub const BUS_WATCHDOG: Register = reg(98, 1, "Bus Watchdog");
/// Goal Current (RAM).
pub const GOAL_CURRENT: Register = reg(102, 2, "Goal Current");
/// Goal Velocity (RAM).
pub const GOAL_VELOCITY: Register = reg(104, 4, "Goal Velocity");
/// Profile Acceleration (RAM).
pub const PROFILE_ACCELERATION: Register = reg(108, 4, "Profile Acceleration");
/// Profile Velocity (RAM).
pub const PROFILE_VELOCITY: Register = reg(112, 4, "Profile Velocity");
/// Goal Position (RAM), in ticks of 1/4096 turn, signed 32-bit.
pub const GOAL_POSITION: Register = reg(116, 4, "Goal Position");
/// Moving (RAM).
pub const MOVING: Register = reg(122, 1, "Moving");
/// Present Current (RAM), signed 16-bit, model-dependent unit: [`CURRENT_UNIT_MA`] (2.69 mA)
/// on XM430/XM540; XL430/XC430 have Present Load (0.1 % of the maximum torque) at this address
/// instead. Positive: torque towards increasing ticks.
pub const PRESENT_CURRENT: Register = reg(126, 2, "Present Current");
/// Present Velocity (RAM), signed 32-bit, in units of [`VELOCITY_UNIT_RPM`]; positive: ticks
/// increasing.
pub const PRESENT_VELOCITY: Register = reg(128, 4, "Present Velocity");
/// Present Position (RAM), signed 32-bit ticks.
pub const PRESENT_POSITION: Register = reg(132, 4, "Present Position");
/// Present Velocity and Present Position, contiguous (128..136): one read of 8 bytes at 128.
pub const PRESENT_VELOCITY_POSITION: Register = reg(128, 8, "Present Velocity..Present Position");
/// Present Input Voltage (RAM), in 0.1 V.
pub const PRESENT_INPUT_VOLTAGE: Register = reg(144, 2, "Present Input Voltage");
/// Present Temperature (RAM), in °C.
pub const PRESENT_TEMPERATURE: Register = reg(146, 1, "Present Temperature");

/// Present Current, Present Velocity and Present Position are contiguous (126..136), so one read
/// of 10 bytes at 126 gets all three; decode it with [`PresentState::from_bytes`].
pub const PRESENT_STATE: Register = reg(126, 10, "Present Current..Present Position");

/// Encoder ticks per output revolution (12-bit absolute encoder, 0.088° per tick).
pub const TICKS_PER_TURN: u32 = 4096;
/// Unit of Present/Goal Velocity: 0.229 rpm.
pub const VELOCITY_UNIT_RPM: f64 = 0.229;
/// Unit of Present Current on XM430 and XM540 (e-Manual, "Present Current(126)"): 2.69 mA.
/// Other models differ (check the model's e-Manual); the runner takes it from
/// `servos.current_unit_ma`, whose default this is.
pub const CURRENT_UNIT_MA: f64 = 2.69;
/// Unit of Return Delay Time: 2 µs.
pub const RETURN_DELAY_UNIT_US: u32 = 2;

/// Position in ticks → angle in radians (0 ticks = 0 rad; offsets are the caller's business).
pub fn ticks_to_rad(ticks: i32) -> f64 {
    f64::from(ticks) * TAU / f64::from(TICKS_PER_TURN)
}

/// Angle in radians → nearest position in ticks (saturating at the `i32` range).
pub fn rad_to_ticks(rad: f64) -> i32 {
    // `as` saturates (and maps NaN to 0), which is the wanted behaviour for a setpoint.
    (rad * f64::from(TICKS_PER_TURN) / TAU).round() as i32
}

/// Present Velocity in its raw unit → rad/s.
pub fn velocity_to_rad_s(raw: i32) -> f64 {
    f64::from(raw) * VELOCITY_UNIT_RPM * TAU / 60.0
}

/// Present Current in its raw unit → amperes, for a unit of `unit_ma` mA (e.g.
/// [`CURRENT_UNIT_MA`]).
pub fn current_to_amps(raw: i16, unit_ma: f64) -> f64 {
    f64::from(raw) * unit_ma * 1e-3
}

/// Return Delay Time register value → microseconds.
pub const fn return_delay_us(register: u8) -> u32 {
    register as u32 * RETURN_DELAY_UNIT_US
}

/// Present Current, Velocity and Position as read together at [`PRESENT_STATE`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PresentState {
    /// Present Current, raw.
    pub current: i16,
    /// Present Velocity, raw (0.229 rpm).
    pub velocity: i32,
    /// Present Position, ticks.
    pub position: i32,
}

impl PresentState {
    /// Decodes the 10 bytes read at [`PRESENT_STATE`]; `None` for any other length.
    pub fn from_bytes(data: &[u8]) -> Option<Self> {
        let data: &[u8; 10] = data.try_into().ok()?;
        Some(PresentState {
            current: i16::from_le_bytes([data[0], data[1]]),
            velocity: i32::from_le_bytes([data[2], data[3], data[4], data[5]]),
            position: i32::from_le_bytes([data[6], data[7], data[8], data[9]]),
        })
    }
}

/// Which of Present Current, Present Velocity and Present Position one read covers: the
/// contiguous span from the lowest item asked for to the end of Present Position (136), so that
/// one Sync Read (or Fast Sync Read) gets all of them. Present Position is always in it.
///
/// | asked for | register read |
/// |---|---|
/// | position | [`PRESENT_POSITION`], 132, 4 bytes |
/// | + velocity | [`PRESENT_VELOCITY_POSITION`], 128, 8 bytes |
/// | + current (with or without velocity) | [`PRESENT_STATE`], 126, 10 bytes |
///
/// ```
/// use uvms_hil::dynamixel::control_table::{PresentSpan, PresentState};
/// let span = PresentSpan { velocity: true, current: true };
/// assert_eq!((span.register().address, span.register().len), (126, 10));
/// let mut data = [0u8; 10];
/// data[0..2].copy_from_slice(&(-12i16).to_le_bytes());
/// data[2..6].copy_from_slice(&(-300i32).to_le_bytes());
/// data[6..10].copy_from_slice(&2079i32.to_le_bytes());
/// assert_eq!(
///     span.decode(&data),
///     Some(PresentState { current: -12, velocity: -300, position: 2079 })
/// );
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct PresentSpan {
    /// Present Velocity asked for.
    pub velocity: bool,
    /// Present Current asked for.
    pub current: bool,
}

impl PresentSpan {
    /// Present Position only (the runner's default).
    pub const POSITION: PresentSpan = PresentSpan {
        velocity: false,
        current: false,
    };

    /// The register to read: where the span starts and how many bytes it has.
    pub const fn register(self) -> Register {
        if self.current {
            PRESENT_STATE
        } else if self.velocity {
            PRESENT_VELOCITY_POSITION
        } else {
            PRESENT_POSITION
        }
    }

    /// Decodes the bytes read at [`register`](Self::register); `None` for any other length.
    /// What the span does not cover is 0 (Present Velocity is decoded whenever it is in the
    /// span, asked for or not).
    pub fn decode(self, data: &[u8]) -> Option<PresentState> {
        let n = usize::from(self.register().len);
        if data.len() != n {
            return None;
        }
        let i32_at =
            |i: usize| i32::from_le_bytes([data[i], data[i + 1], data[i + 2], data[i + 3]]);
        Some(PresentState {
            current: if n >= 10 {
                i16::from_le_bytes([data[0], data[1]])
            } else {
                0
            },
            velocity: if n >= 8 { i32_at(n - 8) } else { 0 },
            position: i32_at(n - 4),
        })
    }
}

/// Realtime Tick (RAM, read only): the servo's own millisecond clock, 0..=32767, wrapping.
pub const REALTIME_TICK: Register = reg(120, 2, "Realtime Tick");
/// Indirect Address 1 (RAM): 28 two-byte addresses from 168, each naming the control-table
/// byte that Indirect Data 1 + k stands for (e-Manual, X series "Indirect Address").
pub const INDIRECT_ADDRESS_1: u16 = 168;
/// Indirect Data 1 (RAM): 28 bytes from 224, each the byte its Indirect Address names.
pub const INDIRECT_DATA_1: u16 = 224;
/// Indirect Address/Data entries 1..=28 (the ones reachable from 168/224).
pub const INDIRECT_ENTRIES: usize = 28;
/// Period of the Realtime Tick \[ticks\]: it counts milliseconds modulo 32768.
pub const REALTIME_TICK_PERIOD: u16 = 32768;
/// Lowest firmware with Bus Watchdog (98) on X430/X540 (e-Manual, "Bus Watchdog(98)": "available
/// from firmware v38").
pub const BUS_WATCHDOG_MIN_FIRMWARE: u8 = 38;
/// Unit of Bus Watchdog \[ms\].
pub const BUS_WATCHDOG_UNIT_MS: u32 = 20;
/// The value Bus Watchdog (98) reads after it expired (Bus Watchdog Error): −1.
pub const BUS_WATCHDOG_EXPIRED: u8 = 0xFF;
/// Unit of Profile Velocity (112): 0.229 rev/min.
pub const PROFILE_VELOCITY_UNIT_RPM: f64 = 0.229;
/// Unit of Profile Acceleration (108): 214.577 rev/min².
pub const PROFILE_ACCELERATION_UNIT_RPM2: f64 = 214.577;

/// Profile Velocity units for `rad_s` \[rad/s\] (rounded down, at least 1 so that 0, which
/// means "no limit", is never written for a finite cap).
pub fn profile_velocity_units(rad_s: f64) -> u32 {
    let rpm = rad_s * 60.0 / TAU;
    ((rpm / PROFILE_VELOCITY_UNIT_RPM).floor() as u32).max(1)
}

/// Profile Acceleration units for `rad_s2` \[rad/s²\] (rounded down, at least 1).
pub fn profile_acceleration_units(rad_s2: f64) -> u32 {
    let rpm2 = rad_s2 * 3600.0 / TAU;
    ((rpm2 / PROFILE_ACCELERATION_UNIT_RPM2).floor() as u32).max(1)
}

/// What one servo says in each cycle's read: the health bytes, the Realtime Tick and the
/// present values, from one contiguous run of Indirect Data mapped at start-up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CycleState {
    /// Torque Enable (64).
    pub torque: u8,
    /// Hardware Error Status (70).
    pub hardware_error: u8,
    /// Bus Watchdog (98): 0 off, 1..=127 armed, 0xFF expired.
    pub bus_watchdog: u8,
    /// Realtime Tick (120) \[ms, modulo 32768\].
    pub tick: u16,
    /// Present Current, Velocity, Position as the span has them.
    pub present: PresentState,
}

/// The per-cycle read through Indirect Address: Torque Enable (64), Hardware Error Status
/// (70), Bus Watchdog (98), Realtime Tick (120, 2 bytes), then the [`PresentSpan`]'s bytes, at
/// Indirect Data 1 (224). One Sync Read (or Fast Sync Read) of [`len`](Self::len) bytes at 224
/// then gets all of it.
///
/// ```
/// use uvms_hil::dynamixel::control_table::{CycleBlock, PresentSpan};
/// let b = CycleBlock::new(PresentSpan::POSITION);
/// assert_eq!(b.len(), 9);
/// assert_eq!(&b.targets()[..9], &[64, 70, 98, 120, 121, 132, 133, 134, 135]);
/// let s = b.decode(&[1, 0, 5, 0x34, 0x12, 0x00, 0x08, 0, 0]).unwrap();
/// assert_eq!((s.torque, s.bus_watchdog, s.tick, s.present.position), (1, 5, 0x1234, 2048));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CycleBlock {
    span: PresentSpan,
}

impl CycleBlock {
    /// Bytes before the present values.
    const HEAD: usize = 5;

    /// The block for `span`.
    pub const fn new(span: PresentSpan) -> CycleBlock {
        CycleBlock { span }
    }

    /// The present values' span.
    pub const fn span(self) -> PresentSpan {
        self.span
    }

    /// Bytes per servo.
    pub const fn len(self) -> usize {
        Self::HEAD + self.span.register().len as usize
    }

    /// Never empty.
    pub const fn is_empty(self) -> bool {
        false
    }

    /// The register read each cycle: Indirect Data 1, [`len`](Self::len) bytes.
    pub const fn register(self) -> Register {
        reg(
            INDIRECT_DATA_1,
            self.len() as u16,
            "Indirect Data (the cycle block)",
        )
    }

    /// The control-table address each Indirect Data byte stands for, in order (the first
    /// [`len`](Self::len) entries are used).
    pub fn targets(self) -> [u16; INDIRECT_ENTRIES] {
        let mut t = [0u16; INDIRECT_ENTRIES];
        t[0] = TORQUE_ENABLE.address;
        t[1] = HARDWARE_ERROR_STATUS.address;
        t[2] = BUS_WATCHDOG.address;
        t[3] = REALTIME_TICK.address;
        t[4] = REALTIME_TICK.address + 1;
        let r = self.span.register();
        for k in 0..r.len {
            t[Self::HEAD + usize::from(k)] = r.address + k;
        }
        t
    }

    /// The Write that maps the block: the bytes to write at Indirect Address 1 (two per entry,
    /// little-endian), `2 * len` of them.
    pub fn mapping(self) -> ([u8; 2 * INDIRECT_ENTRIES], usize) {
        let mut b = [0u8; 2 * INDIRECT_ENTRIES];
        let t = self.targets();
        for k in 0..self.len() {
            b[2 * k..2 * k + 2].copy_from_slice(&t[k].to_le_bytes());
        }
        (b, 2 * self.len())
    }

    /// Decodes one servo's bytes; `None` for any other length.
    pub fn decode(self, data: &[u8]) -> Option<CycleState> {
        if data.len() != self.len() {
            return None;
        }
        Some(CycleState {
            torque: data[0],
            hardware_error: data[1],
            bus_watchdog: data[2],
            tick: u16::from_le_bytes([data[3], data[4]]),
            present: self.span.decode(&data[Self::HEAD..])?,
        })
    }
}

/// Operating Mode (address 11) values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum OperatingMode {
    /// Current (torque) control.
    Current = 0,
    /// Velocity control.
    Velocity = 1,
    /// Position control within one turn (default).
    Position = 3,
    /// Multi-turn position control.
    ExtendedPosition = 4,
    /// Multi-turn position control with a current limit.
    CurrentBasedPosition = 5,
    /// PWM (voltage) control.
    Pwm = 16,
}

impl OperatingMode {
    /// The mode for a register value.
    pub const fn from_register(value: u8) -> Option<Self> {
        Some(match value {
            0 => Self::Current,
            1 => Self::Velocity,
            3 => Self::Position,
            4 => Self::ExtendedPosition,
            5 => Self::CurrentBasedPosition,
            16 => Self::Pwm,
            _ => return None,
        })
    }
}

/// The X-series baud rates and their Baud Rate (address 8) codes (e-Manual, X430/X540 "Baud
/// Rate(8)"). X330 models stop at 4 Mbps (code 6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum BaudRate {
    /// 9 600 bps.
    B9600 = 0,
    /// 57 600 bps (factory default).
    B57600 = 1,
    /// 115 200 bps.
    B115200 = 2,
    /// 1 Mbps.
    B1M = 3,
    /// 2 Mbps.
    B2M = 4,
    /// 3 Mbps.
    B3M = 5,
    /// 4 Mbps.
    B4M = 6,
    /// 4.5 Mbps (X430/X540 only).
    B4M5 = 7,
}

impl BaudRate {
    /// Every rate, slowest first.
    pub const ALL: [BaudRate; 8] = [
        Self::B9600,
        Self::B57600,
        Self::B115200,
        Self::B1M,
        Self::B2M,
        Self::B3M,
        Self::B4M,
        Self::B4M5,
    ];

    /// Bits per second.
    pub const fn bps(self) -> u32 {
        match self {
            Self::B9600 => 9_600,
            Self::B57600 => 57_600,
            Self::B115200 => 115_200,
            Self::B1M => 1_000_000,
            Self::B2M => 2_000_000,
            Self::B3M => 3_000_000,
            Self::B4M => 4_000_000,
            Self::B4M5 => 4_500_000,
        }
    }

    /// The value to write to Baud Rate (address 8).
    pub const fn register(self) -> u8 {
        self as u8
    }

    /// The rate for a Baud Rate register value.
    pub const fn from_register(value: u8) -> Option<Self> {
        if (value as usize) < Self::ALL.len() {
            Some(Self::ALL[value as usize])
        } else {
            None
        }
    }

    /// The rate for a speed in bits per second, if the X series supports exactly that speed.
    pub fn from_bps(bps: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.bps() == bps)
    }
}

/// One bit of Hardware Error Status (address 70) / Shutdown (address 63).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum HardwareErrorBit {
    /// Bit 0: input voltage outside the configured range.
    InputVoltage = 0,
    /// Bit 2: internal temperature above the configured limit.
    Overheating = 2,
    /// Bit 3: motor encoder malfunction.
    MotorEncoder = 3,
    /// Bit 4: electrical shock on the circuit, or insufficient power for the motor.
    ElectricalShock = 4,
    /// Bit 5: persistent load above the maximum output.
    Overload = 5,
}

impl HardwareErrorBit {
    /// Every defined bit, lowest first.
    pub const ALL: [HardwareErrorBit; 5] = [
        Self::InputVoltage,
        Self::Overheating,
        Self::MotorEncoder,
        Self::ElectricalShock,
        Self::Overload,
    ];

    /// The bit mask.
    pub const fn mask(self) -> u8 {
        1 << self as u8
    }

    /// The e-Manual's name for the bit.
    pub const fn name(self) -> &'static str {
        match self {
            Self::InputVoltage => "Input Voltage Error",
            Self::Overheating => "Overheating Error",
            Self::MotorEncoder => "Motor Encoder Error",
            Self::ElectricalShock => "Electrical Shock Error",
            Self::Overload => "Overload Error",
        }
    }
}

/// The Hardware Error Status byte (address 70), read when a status packet has the alert bit set
/// (e-Manual, X series "Shutdown(63)" / "Hardware Error Status(70)"). Any of these errors
/// normally turns the torque off until a reboot.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct HardwareErrorStatus(pub u8);

impl HardwareErrorStatus {
    /// Whether `bit` is set.
    pub const fn has(self, bit: HardwareErrorBit) -> bool {
        self.0 & bit.mask() != 0
    }

    /// The set bits among the defined ones.
    pub fn iter(self) -> impl Iterator<Item = HardwareErrorBit> {
        HardwareErrorBit::ALL
            .into_iter()
            .filter(move |&b| self.has(b))
    }

    /// Bits set that the e-Manual does not define (1, 6, 7).
    pub const fn undefined_bits(self) -> u8 {
        self.0 & !0b0011_1101
    }

    /// No error.
    pub const fn is_clear(self) -> bool {
        self.0 == 0
    }
}

impl core::fmt::Display for HardwareErrorStatus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.is_clear() {
            return f.write_str("no hardware error");
        }
        let mut first = true;
        for bit in self.iter() {
            if !first {
                f.write_str(", ")?;
            }
            f.write_str(bit.name())?;
            first = false;
        }
        if self.undefined_bits() != 0 {
            if !first {
                f.write_str(", ")?;
            }
            write!(f, "undefined bits {:#04x}", self.undefined_bits())?;
        }
        Ok(())
    }
}
