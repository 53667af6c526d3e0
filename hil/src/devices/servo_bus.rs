//! The Dynamixel bus: start-up transactions (ping, read, write, each awaiting its status packet),
//! and the two per-cycle transactions, one Sync Read (or Fast Sync Read) of the cycle block
//! from every servo and one Sync Write of Goal Position to every servo. Never per-servo round
//! trips in a cycle.
//!
//! The cycle block ([`CycleBlock`]) is mapped through Indirect Address at start-up: Torque
//! Enable, Hardware Error Status, Bus Watchdog, Realtime Tick, then the present values, so that
//! the one read per cycle also proves each reply fresh (its tick against the request's send
//! time, [`crate::safety::freshness`]) and the servo healthy (torque on, no hardware error, the
//! watchdog not expired). A stale reply counts as a missed one; torque found off or an expired
//! watchdog is a fault naming the servo. In Position mode (3) the positions are taken within
//! one turn (0..4095), as the servo itself reports them once the torque is on.
//!
//! With `servos.present` asking for velocity and/or current, the same one read covers the
//! contiguous span down to Present Velocity (128, 8 bytes) or Present Current (126, 10 bytes)
//! ([`PresentSpan`]); the joint velocities \[rad/s\] (`direction * raw * 0.229 rpm`) and
//! currents \[A\] (`direction * raw * servos.current_unit_ma`) are kept for the log
//! ([`ServoBus::velocities`], [`ServoBus::currents`]). Offsets do not apply to either.
//!
//! The per-cycle read: input left over from the cycle before (a reply that came after its
//! deadline) is discarded (every cycle: see `collect`), the request sent, and the replies collected until every servo has
//! answered or the transaction's timeout (`servos.timeout_ms`) has passed; a partial Fast Sync
//! Read reply is salvaged block by block (each block has its own CRC). A servo that did not
//! answer keeps its last position (and velocity and current); `servos.max_missed` misses in a
//! row is a fault naming it. A reply with the hardware error alert is a fault naming the servo
//! and its Hardware Error Status bits. Frames with a bad CRC are counted over the last
//! `servos.crc_window` cycles; `servos.max_crc_errors` of them is a fault.
//!
//! The write: every goal is checked again against its joint's limits, in radians and, after the
//! conversion, in ticks (`ticks = offset_ticks + direction * rad * 4096 / (2 pi)`); a goal that
//! fails is a fault and nothing is sent.
//!
//! Nothing here allocates per cycle: the packets, the decoder, the reply plan (room for the
//! longest read, 10 bytes a servo) and the velocities and currents are fixed-size fields built at
//! start-up.

use std::f64::consts::TAU;
use std::time::{Duration, Instant};

use crate::config::{JointLimits, ReadMode, ServosConfig};
use crate::cycle::{Fault, MAX_JOINTS};
use crate::dynamixel::control_table::{
    self as ct, CycleBlock, CycleState, HardwareErrorStatus, PresentSpan, PresentState, Register,
    TICKS_PER_TURN,
};
use crate::dynamixel::decoder::StreamDecoder;
use crate::dynamixel::packet;
use crate::dynamixel::status::StatusError;
use crate::dynamixel::transaction::SyncReadPlan;
use crate::dynamixel::FrameError;
use crate::io_meter::monotonic_ns;
use crate::safety::freshness::{TickClock, Verdict};
use crate::safety::Source;

use super::port::Port;

/// Bytes read per servo every cycle with `servos.present = ["position"]` (the default): Present
/// Position. With velocity or current the read is longer: [`ServoBus::present_register`].
pub const READ_LEN: u16 = ct::PRESENT_POSITION.len;
/// The most request lengths the per-cycle read rotates through ([`rotations`]).
pub const MAX_ROTATIONS: usize = 4;
/// The most bytes per servo a cycle's read may have: the cycle block with Present
/// Current..Present Position, and the longest rotation's padding.
pub const MAX_READ_LEN: usize = 5 + ct::PRESENT_STATE.len as usize + MAX_ROTATIONS - 1;

/// How many request lengths the per-cycle read rotates through at `rate_hz`, so that a reply to
/// any of the `rotations − 1` requests before this one has another length and is refused, and
/// an older one is older than the Realtime Tick's tolerance `freshness_ms` by a millisecond or
/// more: 1 at 200 Hz (the tick alone tells a reply one period old), 4 at 1 kHz.
pub fn rotations(rate_hz: f64, freshness_ms: f64) -> usize {
    let period_ms = 1e3 / rate_hz;
    (((freshness_ms + 1.0) / period_ms).ceil() as usize).clamp(1, MAX_ROTATIONS)
}
/// Max Position Limit (48) and Min Position Limit (52), 4 bytes each, read together.
pub const POSITION_LIMITS: Register = Register {
    address: 48,
    len: 8,
    name: "Max/Min Position Limit",
};

/// One servo's ID and the map between its ticks and its joint's angle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointMap {
    /// The Dynamixel ID.
    pub id: u8,
    /// Ticks at 0 rad.
    pub offset: i64,
    /// +1 or -1.
    pub direction: i64,
    /// The joint's lower limit \[rad\].
    pub min_rad: f64,
    /// The joint's upper limit \[rad\].
    pub max_rad: f64,
    /// The limits in ticks, the smaller one.
    pub lo_ticks: i64,
    /// The limits in ticks, the larger one.
    pub hi_ticks: i64,
}

impl JointMap {
    /// The map of a servo of the configuration and its joint's limits.
    pub fn new(id: u8, offset: i64, direction: i64, limits: JointLimits) -> JointMap {
        let mut m = JointMap {
            id,
            offset,
            direction,
            min_rad: limits.min,
            max_rad: limits.max,
            lo_ticks: 0,
            hi_ticks: 0,
        };
        let (a, b) = (m.to_ticks(limits.min), m.to_ticks(limits.max));
        m.lo_ticks = a.min(b);
        m.hi_ticks = a.max(b);
        m
    }

    /// The nearest tick of an angle (rounding is monotonic, so an angle inside the limits has
    /// its tick inside the limits' ticks).
    pub fn to_ticks(&self, rad: f64) -> i64 {
        let t = (rad * f64::from(TICKS_PER_TURN) / TAU).round();
        // `as` saturates; the limits are checked before this is sent
        self.offset + self.direction * (t as i64)
    }

    /// The angle of a tick count.
    pub fn to_rad(&self, ticks: i32) -> f64 {
        (self.direction * (i64::from(ticks) - self.offset)) as f64 * TAU / f64::from(TICKS_PER_TURN)
    }

    /// The joint's rate \[rad/s\] of a Present Velocity (0.229 rpm units): the direction
    /// applies, the offset does not.
    pub fn velocity_rad_s(&self, raw: i32) -> f64 {
        self.direction as f64 * ct::velocity_to_rad_s(raw)
    }

    /// The joint's current \[A\] of a Present Current in units of `unit_ma` mA: signed, a
    /// torque-producing current, so the direction applies (positive: torque towards increasing
    /// joint angle).
    pub fn current_a(&self, raw: i16, unit_ma: f64) -> f64 {
        self.direction as f64 * ct::current_to_amps(raw, unit_ma)
    }

    /// The goal in ticks for `rad`, or why it must not be sent.
    pub fn goal(&self, rad: f64) -> Result<i32, GoalError> {
        if !rad.is_finite() {
            return Err(GoalError::NotFinite(rad));
        }
        if rad < self.min_rad || rad > self.max_rad {
            return Err(GoalError::OutsideRad(rad));
        }
        let t = self.to_ticks(rad);
        if t < self.lo_ticks || t > self.hi_ticks {
            return Err(GoalError::OutsideTicks(t));
        }
        i32::try_from(t).map_err(|_| GoalError::OutsideTicks(t))
    }
}

/// Why a goal was not sent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GoalError {
    /// NaN or infinite.
    NotFinite(f64),
    /// Outside the joint's limits in radians.
    OutsideRad(f64),
    /// Outside the limits' ticks after the conversion.
    OutsideTicks(i64),
}

/// Counters of the bus since start-up (for the log and the tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Sync Read / Fast Sync Read requests sent in cycles.
    pub sync_reads: u64,
    /// Sync Writes of Goal Position sent.
    pub sync_writes: u64,
    /// Replies missed (servo-cycles).
    pub missed: u64,
    /// Frames with a bad CRC.
    pub crc_errors: u64,
    /// Bytes left over from earlier transactions, discarded.
    pub late_bytes: u64,
    /// Well-formed packets that answered nothing asked.
    pub stray_packets: u64,
    /// Replies refused as stale: their Realtime Tick shows they answer an earlier request
    /// (counted in `missed` too).
    pub stale: u64,
}

/// A status packet's error byte and up to 64 data bytes, copied out of the decoder.
#[derive(Clone, Copy, Debug)]
pub struct Status {
    /// The error byte.
    pub error: StatusError,
    data: [u8; 64],
    len: usize,
}

impl Status {
    /// The data after the error byte.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len]
    }
}

/// What one servo said at start-up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServoInfo {
    /// Model Number.
    pub model: u16,
    /// Firmware Version.
    pub firmware: u8,
    /// Torque Enable.
    pub torque: u8,
    /// Status Return Level.
    pub status_return_level: u8,
    /// Hardware Error Status.
    pub hardware_error: u8,
    /// Return Delay Time (2 µs units).
    pub return_delay: u8,
    /// Operating Mode.
    pub operating_mode: u8,
    /// Min Position Limit.
    pub min_position: i32,
    /// Max Position Limit.
    pub max_position: i32,
    /// Bus Watchdog (0 off, 1..=127 armed, 0xFF expired: an earlier session's).
    pub bus_watchdog: u8,
}

/// The servo bus.
pub struct ServoBus {
    port: Port,
    label: String,
    n: usize,
    joints: [JointMap; MAX_JOINTS],
    names: Vec<String>,
    fast: bool,
    span: PresentSpan,
    present: Register,
    current_unit_ma: f64,
    decoder: StreamDecoder<1024>,
    plans: [SyncReadPlan<MAX_JOINTS, MAX_READ_LEN>; MAX_ROTATIONS],
    requests: [[u8; 64]; MAX_ROTATIONS],
    request_lens: [usize; MAX_ROTATIONS],
    /// How many of `plans` are used, and which one this cycle's is.
    rotations: usize,
    turn: usize,
    rx: [u8; 512],
    tx: [u8; 128],
    timeout: Duration,
    startup_timeout: Duration,
    max_missed: u32,
    missed: [u32; MAX_JOINTS],
    miss_reason: [Miss; MAX_JOINTS],
    ticks: [i32; MAX_JOINTS],
    qd: [f64; MAX_JOINTS],
    amps: [f64; MAX_JOINTS],
    write_replies: [bool; MAX_JOINTS],
    crc_ring: Vec<u32>,
    crc_pos: usize,
    crc_sum: u64,
    max_crc: u32,
    last_crc_id: Option<u8>,
    goals: [i32; MAX_JOINTS],
    goals_sent: bool,
    stats: BusStats,
    block: CycleBlock,
    clocks: [TickClock; MAX_JOINTS],
    /// CLOCK_MONOTONIC when the last group read's request was sent \[ns\].
    sent_ns: u64,
    /// The last cycle state of each servo.
    health: [CycleState; MAX_JOINTS],
    /// Positions within one turn (Position mode), per servo.
    one_turn: [bool; MAX_JOINTS],
    /// Torque Enable has been confirmed on: torque found off is then a fault.
    enabled: bool,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
enum Miss {
    #[default]
    Silent,
    BadCrc,
    Refused(StatusError),
    Stale(f64),
}

impl ServoBus {
    /// The bus on an open port, for the configured servos and the joints' limits.
    pub fn new(
        port: Port,
        config: &ServosConfig,
        limits: &[JointLimits],
        rate_hz: f64,
    ) -> Result<ServoBus, Fault> {
        let label = format!("servo bus {}", port.path().display());
        let n = config.joint.len();
        let mut joints = [JointMap::default(); MAX_JOINTS];
        let mut ids = [0u8; MAX_JOINTS];
        for (i, (j, lim)) in config.joint.iter().zip(limits).enumerate() {
            joints[i] = JointMap::new(j.id_u8(), j.offset_ticks, j.direction, *lim);
            ids[i] = j.id_u8();
        }
        let fast = config.read == ReadMode::FastSync;
        let span = config.present_span();
        let reg = span.register();
        let block = CycleBlock::new(span);
        let read = block.register();
        let rotations = rotations(rate_hz, config.freshness_ms);
        let mut requests = [[0u8; 64]; MAX_ROTATIONS];
        let mut request_lens = [0usize; MAX_ROTATIONS];
        let mut plans = Vec::with_capacity(MAX_ROTATIONS);
        for k in 0..MAX_ROTATIONS {
            // rotation k reads k bytes of padding after the block
            let plan = SyncReadPlan::new(read.address, read.len + k as u16, &ids[..n], fast)
                .map_err(|e| Fault::new(label.clone(), e.to_string()))?;
            request_lens[k] = plan
                .encode_request(&mut requests[k])
                .map_err(|e| Fault::new(label.clone(), e.to_string()))?;
            plans.push(plan);
        }
        let plans: [SyncReadPlan<MAX_JOINTS, MAX_READ_LEN>; MAX_ROTATIONS] = plans
            .try_into()
            .map_err(|_| Fault::new(label.clone(), "the read plans"))?;
        let timeout = Duration::from_secs_f64(config.timeout_ms * 1e-3);
        Ok(ServoBus {
            port,
            label,
            n,
            joints,
            names: (0..n)
                .map(|i| format!("servo {} (id {})", i + 1, ids[i]))
                .collect(),
            fast,
            span,
            present: reg,
            current_unit_ma: config.current_unit_ma,
            decoder: StreamDecoder::new(),
            plans,
            requests,
            request_lens,
            rotations,
            turn: 0,
            rx: [0; 512],
            tx: [0; 128],
            timeout,
            startup_timeout: timeout.max(Duration::from_millis(100)),
            max_missed: config.max_missed,
            missed: [0; MAX_JOINTS],
            miss_reason: [Miss::Silent; MAX_JOINTS],
            ticks: [0; MAX_JOINTS],
            qd: [f64::NAN; MAX_JOINTS],
            amps: [f64::NAN; MAX_JOINTS],
            write_replies: [true; MAX_JOINTS],
            crc_ring: vec![0; config.crc_window as usize],
            crc_pos: 0,
            crc_sum: 0,
            max_crc: config.max_crc_errors,
            last_crc_id: None,
            goals: [0; MAX_JOINTS],
            goals_sent: false,
            stats: BusStats::default(),
            block,
            clocks: [TickClock::new(config.freshness_ms); MAX_JOINTS],
            sent_ns: 0,
            health: [CycleState::default(); MAX_JOINTS],
            one_turn: [false; MAX_JOINTS],
            enabled: false,
        })
    }

    /// "servo bus PORT", the device named in its faults.
    pub fn label(&self) -> &str {
        &self.label
    }

    /// "servo I (id N)" of the servo at `index`.
    pub fn name(&self, index: usize) -> &str {
        &self.names[index]
    }

    /// The number of servos.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there is no servo (never, after validation).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The map of the servo at `index`.
    pub fn joint(&self, index: usize) -> &JointMap {
        &self.joints[index]
    }

    /// Whether the per-cycle read is a Fast Sync Read.
    pub fn is_fast(&self) -> bool {
        self.fast
    }

    /// What the per-cycle read gets (`servos.present`).
    pub fn present_span(&self) -> PresentSpan {
        self.span
    }

    /// The present values the per-cycle read covers: Present Position (132, 4 bytes), or down
    /// to Present Velocity (128, 8) or Present Current (126, 10).
    pub fn present_register(&self) -> Register {
        self.present
    }

    /// What the per-cycle read gets from each servo: the cycle block at Indirect Data 1.
    pub fn block(&self) -> CycleBlock {
        self.block
    }

    /// The longest read per servo: the block and the longest rotation's padding \[bytes\].
    pub fn read_len(&self) -> usize {
        self.block.len() + self.rotations - 1
    }

    /// How many request lengths the per-cycle read rotates through ([`rotations`]).
    pub fn rotation_count(&self) -> usize {
        self.rotations
    }

    /// The last cycle state of the servo at `index`.
    pub fn health(&self, index: usize) -> CycleState {
        self.health[index]
    }

    /// Takes positions within one turn for the servo at `index` (Position mode).
    pub fn set_one_turn(&mut self, index: usize, on: bool) {
        self.one_turn[index] = on;
    }

    /// The port's descriptor (for the emergency paths and the guardian).
    pub fn raw_fd(&self) -> std::os::fd::RawFd {
        self.port.raw_fd()
    }

    /// The Sync Write of Torque Enable = 0 to every servo, encoded into `buf` (the emergency
    /// paths send it without this struct); its length.
    pub fn torque_off_packet(&self, buf: &mut [u8]) -> Result<usize, Fault> {
        let entries: [(u8, [u8; 1]); MAX_JOINTS] =
            core::array::from_fn(|i| (self.joints[i].id, [0u8]));
        let slices: [(u8, &[u8]); MAX_JOINTS] =
            core::array::from_fn(|i| (entries[i].0, &entries[i].1[..]));
        packet::sync_write(buf, ct::TORQUE_ENABLE.address, 1, &slices[..self.n])
            .map_err(|e| Fault::new(self.label.clone(), e.to_string()))
    }

    /// The joints' velocities \[rad/s\] of the last read (a servo that did not answer keeps its
    /// last one; NaN before the first), when `servos.present` asks for them.
    pub fn velocities(&self) -> Option<&[f64]> {
        self.span.velocity.then_some(&self.qd[..self.n])
    }

    /// The joints' currents \[A\] of the last read (as [`velocities`](Self::velocities)), when
    /// `servos.present` asks for them.
    pub fn currents(&self) -> Option<&[f64]> {
        self.span.current.then_some(&self.amps[..self.n])
    }

    /// Takes the present state of the servo at `index` and converts it at the joint.
    fn take_present(&mut self, index: usize, p: PresentState) {
        let j = &self.joints[index];
        self.ticks[index] = if self.one_turn[index] {
            p.position.rem_euclid(TICKS_PER_TURN as i32)
        } else {
            p.position
        };
        self.qd[index] = j.velocity_rad_s(p.velocity);
        self.amps[index] = j.current_a(p.current, self.current_unit_ma);
    }

    /// The counters.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// Whether a goal has been written.
    pub fn goals_sent(&self) -> bool {
        self.goals_sent
    }

    /// Whether the servo at `index` answers Write instructions (Status Return Level 2).
    pub fn set_write_replies(&mut self, index: usize, on: bool) {
        self.write_replies[index] = on;
    }

    fn io_fault(&self, what: &str, e: std::io::Error) -> Fault {
        Fault::of(Source::Bus, self.label.clone(), format!("{what}: {e}"))
    }

    fn count_crc(&mut self, e: &FrameError) {
        if let FrameError::BadCrc { id, .. } = e {
            self.stats.crc_errors += 1;
            self.last_crc_id = Some(*id);
        }
    }

    /// Discards the input queued now (the tail of a transaction that ended early), counted as
    /// late bytes.
    fn drain(&mut self) -> Result<(), Fault> {
        let late = self
            .port
            .discard_input(&mut self.rx)
            .map_err(|e| self.io_fault("read", e))?;
        self.stats.late_bytes += late as u64;
        Ok(())
    }

    /// Sends `self.tx[..len]` and waits for the status packet of `id`, at most `timeout`; `None`
    /// when it does not come.
    fn transact(&mut self, len: usize, id: u8, timeout: Duration) -> Result<Option<Status>, Fault> {
        self.drain()?;
        self.decoder.clear();
        self.port
            .write_all(&self.tx[..len], timeout)
            .map_err(|e| self.io_fault("write", e))?;
        let deadline = Instant::now() + timeout;
        loop {
            let got = self
                .port
                .read_until(&mut self.rx, deadline)
                .map_err(|e| self.io_fault("read", e))?;
            if got == 0 {
                return Ok(None);
            }
            let mut found = None;
            let mut crc = None;
            let mut data = &self.rx[..got];
            while !data.is_empty() {
                let taken = self.decoder.push(data);
                data = &data[taken..];
                while let Some(item) = self.decoder.next_packet() {
                    match item {
                        Ok(p) if p.id == id && p.is_status() && found.is_none() => {
                            if let Ok(st) = p.status() {
                                let mut s = Status {
                                    error: st.error,
                                    data: [0; 64],
                                    len: st.params.len().min(64),
                                };
                                s.data[..s.len].copy_from_slice(&st.params[..s.len]);
                                found = Some(s);
                            }
                        }
                        Ok(_) => {}
                        Err(e) => crc = Some(e),
                    }
                }
                if taken == 0 {
                    break;
                }
            }
            if let Some(e) = crc {
                self.count_crc(&e);
            }
            if found.is_some() {
                return Ok(found);
            }
        }
    }

    /// Ping: model number and firmware, `None` after `attempts` unanswered pings.
    pub fn ping(&mut self, index: usize, attempts: u32) -> Result<Option<(u16, u8)>, Fault> {
        let id = self.joints[index].id;
        let len = packet::ping(&mut self.tx, id)
            .map_err(|e| Fault::new(self.label.clone(), e.to_string()))?;
        for _ in 0..attempts {
            if let Some(st) = self.transact(len, id, self.startup_timeout)? {
                if let [lo, hi, fw] = *st.data() {
                    return Ok(Some((u16::from_le_bytes([lo, hi]), fw)));
                }
            }
        }
        Ok(None)
    }

    /// Reads `reg` of the servo at `index` (start-up: three attempts); a servo that does not
    /// answer or reports an error is a fault naming it.
    pub fn read_register(&mut self, index: usize, reg: Register) -> Result<Status, Fault> {
        let id = self.joints[index].id;
        let len = packet::read(&mut self.tx, id, reg.address, reg.len)
            .map_err(|e| Fault::new(self.label.clone(), e.to_string()))?;
        for _ in 0..3 {
            if let Some(st) = self.transact(len, id, self.startup_timeout)? {
                if let Some(f) = st.error.fault() {
                    return Err(Fault::new(
                        self.names[index].clone(),
                        format!("Read of {} ({}): {f}", reg.name, reg.address),
                    ));
                }
                if st.data().len() != usize::from(reg.len) {
                    return Err(Fault::new(
                        self.names[index].clone(),
                        format!(
                            "Read of {} ({}): {} bytes back, {} asked",
                            reg.name,
                            reg.address,
                            st.data().len(),
                            reg.len
                        ),
                    ));
                }
                return Ok(st);
            }
        }
        Err(Fault::new(
            self.names[index].clone(),
            format!(
                "no reply to a Read of {} ({}) on {} (Status Return Level 0? it must be 1 or 2)",
                reg.name,
                reg.address,
                self.port.path().display()
            ),
        ))
    }

    /// Writes `data` at `reg` of the servo at `index`, and waits for its reply when it sends
    /// one (Status Return Level 2); an error in the reply is a fault naming the servo.
    pub fn write_register(
        &mut self,
        index: usize,
        reg: Register,
        data: &[u8],
        timeout: Option<Duration>,
    ) -> Result<(), Fault> {
        let id = self.joints[index].id;
        let len = packet::write(&mut self.tx, id, reg.address, data)
            .map_err(|e| Fault::new(self.label.clone(), e.to_string()))?;
        let timeout = timeout.unwrap_or(self.startup_timeout);
        if !self.write_replies[index] {
            // Status Return Level 1: no reply to a Write; read the value back instead
            self.port
                .write_all(&self.tx[..len], timeout)
                .map_err(|e| self.io_fault("write", e))?;
            let back = Register {
                len: data.len() as u16,
                ..reg
            };
            let st = self.read_register(index, back)?;
            if st.data() != data {
                return Err(Fault::new(
                    self.names[index].clone(),
                    format!(
                        "Write of {} ({}) = {data:?} did not take: it reads {:?}",
                        reg.name,
                        reg.address,
                        st.data()
                    ),
                ));
            }
            return Ok(());
        }
        match self.transact(len, id, timeout)? {
            Some(st) => match st.error.fault() {
                Some(f) => Err(Fault::new(
                    self.names[index].clone(),
                    format!("Write of {} ({}) = {data:?}: {f}", reg.name, reg.address),
                )),
                None => Ok(()),
            },
            None => Err(Fault::new(
                self.names[index].clone(),
                format!("no reply to a Write of {} ({})", reg.name, reg.address),
            )),
        }
    }

    /// What the servo at `index` is: ping, then the registers the start-up needs. Reads only.
    pub fn probe(&mut self, index: usize) -> Result<ServoInfo, Fault> {
        let Some((model, firmware)) = self.ping(index, 3)? else {
            return Err(Fault::new(
                self.names[index].clone(),
                format!(
                    "no reply to ping on {} (check the power, the ID and the baud rate)",
                    self.port.path().display()
                ),
            ));
        };
        let byte = |s: Status| s.data()[0];
        let status_return_level = byte(self.read_register(index, ct::STATUS_RETURN_LEVEL)?);
        let torque = byte(self.read_register(index, ct::TORQUE_ENABLE)?);
        let hardware_error = byte(self.read_register(index, ct::HARDWARE_ERROR_STATUS)?);
        let return_delay = byte(self.read_register(index, ct::RETURN_DELAY_TIME)?);
        let operating_mode = byte(self.read_register(index, ct::OPERATING_MODE)?);
        let lim = self.read_register(index, POSITION_LIMITS)?;
        let d = lim.data();
        let max_position = i32::from_le_bytes([d[0], d[1], d[2], d[3]]);
        let min_position = i32::from_le_bytes([d[4], d[5], d[6], d[7]]);
        let bus_watchdog = byte(self.read_register(index, ct::BUS_WATCHDOG)?);
        self.write_replies[index] = status_return_level >= 2;
        Ok(ServoInfo {
            model,
            firmware,
            torque,
            status_return_level,
            hardware_error,
            return_delay,
            operating_mode,
            min_position,
            max_position,
            bus_watchdog,
        })
    }

    /// Maps the cycle block through Indirect Address on the servo at `index` and reads the
    /// mapping back.
    pub fn map_cycle_block(&mut self, index: usize) -> Result<(), Fault> {
        let (mut bytes, mut len) = self.block.mapping();
        // the rotations' padding: Moving (122), a byte any read may have
        for _ in 1..MAX_ROTATIONS {
            bytes[len..len + 2].copy_from_slice(&ct::MOVING.address.to_le_bytes());
            len += 2;
        }
        let reg = Register {
            address: ct::INDIRECT_ADDRESS_1,
            len: len as u16,
            name: "Indirect Address",
        };
        self.write_register(index, reg, &bytes[..len], None)?;
        let back = self.read_register(index, reg)?;
        if back.data() != &bytes[..len] {
            return Err(Fault::new(
                self.names[index].clone(),
                format!(
                    "Indirect Address 1.. reads {:?} after writing {:?}",
                    back.data(),
                    &bytes[..len]
                ),
            ));
        }
        Ok(())
    }

    /// Writes `data` at `reg` of the servo at `index` and reads it back; a different value is
    /// a fault naming the servo and the register.
    pub fn write_confirmed(
        &mut self,
        index: usize,
        reg: Register,
        data: &[u8],
    ) -> Result<(), Fault> {
        self.write_register(index, reg, data, None)?;
        let back = self.read_register(index, reg)?;
        if back.data() != data {
            return Err(Fault::new(
                self.names[index].clone(),
                format!(
                    "{} ({}) reads {:?} after writing {data:?}",
                    reg.name,
                    reg.address,
                    back.data()
                ),
            ));
        }
        Ok(())
    }

    /// The hardware error of the servo at `index`, named ("Overload Error"), for a fault.
    pub fn hardware_error_text(&mut self, index: usize) -> String {
        match self.read_register(index, ct::HARDWARE_ERROR_STATUS) {
            Ok(st) => HardwareErrorStatus(st.data()[0]).to_string(),
            Err(_) => "the alert bit is set (Hardware Error Status unreadable)".into(),
        }
    }

    /// One Sync Read (or Fast Sync Read) of the cycle block from every servo: the positions
    /// \[rad\] into `q`, the velocities and currents kept ([`velocities`](Self::velocities),
    /// [`currents`](Self::currents)), the health bytes checked; a servo that did not answer, or
    /// whose reply answers an earlier request (its Realtime Tick), keeps its last values.
    /// Faults: a hardware error, torque found off or the Bus Watchdog expired (after Torque
    /// Enable), a Realtime Tick that jumped (the servo restarted), `max_missed` replies of one
    /// servo missed or stale in a row, `max_crc_errors` CRC errors in the window.
    #[allow(clippy::needless_range_loop)] // parallel fixed arrays, by servo index
    pub fn read_positions(&mut self, q: &mut [f64]) -> Result<(), Fault> {
        let bl = self.block.len();
        let crc_before = self.stats.crc_errors;
        self.collect(self.timeout)?;
        let crc_now = (self.stats.crc_errors - crc_before) as u32;
        let mut alert = None;
        for i in 0..self.n {
            let reply = self.plans[self.turn]
                .reply_at(i)
                .map(|r| (r.error, self.block.decode(&r.data[..r.data.len().min(bl)])));
            match reply {
                Some((error, Some(st))) => {
                    let hw = error.hardware_alert() || st.hardware_error != 0;
                    if hw {
                        alert.get_or_insert(i);
                    }
                    match self.clocks[i].check(st.tick, self.sent_ns) {
                        Verdict::Fresh => {}
                        Verdict::Stale { age_ms } => {
                            self.missed[i] += 1;
                            self.stats.missed += 1;
                            self.stats.stale += 1;
                            self.miss_reason[i] = Miss::Stale(age_ms);
                            q[i] = self.joints[i].to_rad(self.ticks[i]);
                            continue;
                        }
                        Verdict::Jumped { ahead_ms } => {
                            return Err(Fault::new(
                                self.names[i].clone(),
                                format!(
                                    "its Realtime Tick jumped {ahead_ms:.0} ms ahead of this cycle's request: the servo restarted (a brown-out?)"
                                ),
                            ));
                        }
                    }
                    self.health[i] = st;
                    self.take_present(i, st.present);
                    self.missed[i] = 0;
                    // (a hardware error is said below, and it explains a torque found off)
                    if self.enabled && !hw {
                        if st.bus_watchdog == ct::BUS_WATCHDOG_EXPIRED {
                            return Err(Fault::new(
                                self.names[i].clone(),
                                "its Bus Watchdog expired (no instruction for longer than safety.bus_watchdog_ms): the servo stopped and refuses goals",
                            ));
                        }
                        if st.torque == 0 {
                            return Err(Fault::new(
                                self.names[i].clone(),
                                "torque found off (a brown-out or a reboot clears it; the runner did not): the joint is not driven",
                            ));
                        }
                    }
                }
                Some((error, None)) => {
                    self.missed[i] += 1;
                    self.miss_reason[i] = Miss::Refused(error);
                    self.stats.missed += 1;
                    if error.hardware_alert() {
                        alert.get_or_insert(i);
                    }
                }
                None => {
                    self.missed[i] += 1;
                    self.stats.missed += 1;
                    self.miss_reason[i] =
                        if self.last_crc_id == Some(self.joints[i].id) && crc_now > 0 {
                            Miss::BadCrc
                        } else {
                            Miss::Silent
                        };
                }
            }
            q[i] = self.joints[i].to_rad(self.ticks[i]);
        }
        if let Some(i) = alert {
            let what = self.hardware_error_text(i);
            return Err(Fault::new(
                self.names[i].clone(),
                format!("hardware error: {what}"),
            ));
        }
        // the CRC window
        let w = self.crc_ring.len();
        self.crc_sum -= u64::from(self.crc_ring[self.crc_pos]);
        self.crc_ring[self.crc_pos] = crc_now;
        self.crc_sum += u64::from(crc_now);
        self.crc_pos = (self.crc_pos + 1) % w;
        if self.crc_sum >= u64::from(self.max_crc) {
            return Err(Fault::new(
                self.label.clone(),
                format!(
                    "{} CRC errors in the last {w} cycles (limit servos.max_crc_errors = {}; the last in a frame from id {})",
                    self.crc_sum,
                    self.max_crc,
                    self.last_crc_id.map_or("?".to_string(), |i| i.to_string())
                ),
            ));
        }
        for i in 0..self.n {
            if self.missed[i] >= self.max_missed {
                let why = match self.miss_reason[i] {
                    Miss::Silent => String::new(),
                    Miss::BadCrc => " (the last one arrived with a bad CRC)".into(),
                    Miss::Refused(e) => format!(" (the last one: {e})"),
                    Miss::Stale(age) => format!(
                        " (the last one answered an earlier request: its Realtime Tick is {age:.1} ms older than this cycle's request; a late reply, an adapter's latency timer?)"
                    ),
                };
                return Err(Fault::new(
                    self.names[i].clone(),
                    format!("{} replies missed or stale in a row{why}", self.missed[i]),
                ));
            }
        }
        Ok(())
    }

    /// Sends the read request and collects the replies into the plan until all are there or
    /// `timeout` passes.
    fn collect(&mut self, timeout: Duration) -> Result<(), Fault> {
        // Bytes still queued can only be the tail of a transaction that ended early (a reply
        // after the timeout, a stray packet): drop them. Every cycle, even after a complete
        // transaction: a reply of cycle k that comes after cycle k+1's drain would complete
        // k+1's plan; its Realtime Tick then shows it stale, and k+1's own reply waits in the
        // queue until the next drain.
        self.drain()?;
        self.decoder.clear();
        // the next length: a reply to one of the last `rotations - 1` requests has another
        self.turn = (self.turn + 1) % self.rotations;
        let turn = self.turn;
        self.plans[turn].begin_cycle();
        self.sent_ns = monotonic_ns();
        self.port
            .write_all(&self.requests[turn][..self.request_lens[turn]], timeout)
            .map_err(|e| self.io_fault("write", e))?;
        self.stats.sync_reads += 1;
        let deadline = Instant::now() + timeout;
        while !self.plans[turn].is_complete() {
            let got = self
                .port
                .read_until(&mut self.rx, deadline)
                .map_err(|e| self.io_fault("read", e))?;
            if got == 0 {
                break;
            }
            let mut data = &self.rx[..got];
            while !data.is_empty() {
                let taken = self.decoder.push(data);
                data = &data[taken..];
                while let Some(item) = self.decoder.next_packet() {
                    match item {
                        Ok(p) => {
                            if self.plans[turn].accept(&p).is_err() {
                                self.stats.stray_packets += 1;
                            }
                        }
                        Err(FrameError::BadCrc { id, .. }) => {
                            self.stats.crc_errors += 1;
                            self.last_crc_id = Some(id);
                        }
                        Err(_) => {}
                    }
                }
                if taken == 0 {
                    break;
                }
            }
        }
        if self.fast && !self.plans[turn].is_complete() {
            self.plans[turn].salvage_fast(self.decoder.pending());
        }
        Ok(())
    }

    /// The positions before the motion: one Sync Read with every servo answering (three
    /// attempts, the start-up's long timeout, so that each reply is paired with its request
    /// for certain), which also sets each servo's clock reference for the freshness check; a
    /// hardware error is a fault.
    #[allow(clippy::needless_range_loop)] // parallel fixed arrays, by servo index
    pub fn initial_positions(&mut self, q: &mut [f64]) -> Result<(), Fault> {
        let bl = self.block.len();
        for attempt in 0..3 {
            self.collect(self.startup_timeout)?;
            if self.plans[self.turn].is_complete() || attempt == 2 {
                break;
            }
        }
        let read = if self.fast {
            "Fast Sync Read"
        } else {
            "Sync Read"
        };
        for i in 0..self.n {
            let reply = self.plans[self.turn]
                .reply_at(i)
                .map(|r| (r.error, self.block.decode(&r.data[..r.data.len().min(bl)])));
            match reply {
                Some((error, st))
                    if error.hardware_alert() || st.is_some_and(|s| s.hardware_error != 0) =>
                {
                    let what = self.hardware_error_text(i);
                    return Err(Fault::new(
                        self.names[i].clone(),
                        format!("hardware error: {what}"),
                    ));
                }
                Some((_, Some(st))) => {
                    self.clocks[i].calibrate(st.tick, self.sent_ns);
                    self.health[i] = st;
                    self.take_present(i, st.present);
                    q[i] = self.joints[i].to_rad(self.ticks[i]);
                }
                Some((error, None)) => {
                    return Err(Fault::new(
                        self.names[i].clone(),
                        format!("the {read} of {}: {error}", self.block.register().name),
                    ))
                }
                None => {
                    return Err(Fault::new(
                        self.names[i].clone(),
                        format!(
                            "no reply to the {read} of {} (3 attempts, {} ms each)",
                            self.block.register().name,
                            self.startup_timeout.as_secs_f64() * 1e3
                        ),
                    ))
                }
            }
        }
        Ok(())
    }

    /// The last Present Position of the servo at `index`, in ticks.
    pub fn ticks(&self, index: usize) -> i32 {
        self.ticks[index]
    }

    /// One Sync Write of Goal Position, every goal checked in radians and in ticks first; a
    /// goal that fails is a fault naming the servo, and nothing is sent.
    pub fn write_goals(&mut self, q: &[f64]) -> Result<(), Fault> {
        let mut entries = [(0u8, 0i32); MAX_JOINTS];
        for i in 0..self.n {
            let j = &self.joints[i];
            let t = j.goal(q[i]).map_err(|e| {
                let what = match e {
                    GoalError::NotFinite(v) => format!("goal {v} rad is not finite; not sent"),
                    GoalError::OutsideRad(v) => format!(
                        "goal {v} rad is outside the joint's limits [{}, {}]; not sent",
                        j.min_rad, j.max_rad
                    ),
                    GoalError::OutsideTicks(t) => format!(
                        "goal {} rad is {t} ticks, outside the limits' ticks [{}, {}]; not sent",
                        q[i], j.lo_ticks, j.hi_ticks
                    ),
                };
                Fault::new(self.names[i].clone(), what)
            })?;
            entries[i] = (j.id, t);
        }
        self.send_goals(&entries[..self.n])?;
        for (g, (_, t)) in self.goals.iter_mut().zip(&entries[..self.n]) {
            *g = *t;
        }
        self.goals_sent = true;
        Ok(())
    }

    fn send_goals(&mut self, entries: &[(u8, i32)]) -> Result<(), Fault> {
        let len = packet::sync_write_i32(&mut self.tx, ct::GOAL_POSITION.address, entries)
            .map_err(|e| Fault::new(self.label.clone(), e.to_string()))?;
        self.port
            .write_all(&self.tx[..len], self.timeout)
            .map_err(|e| self.io_fault("write", e))?;
        self.stats.sync_writes += 1;
        Ok(())
    }

    /// Sends the last goals again (the hold of a safe stop), if any was sent.
    pub fn resend_goals(&mut self) -> Result<(), Fault> {
        if !self.goals_sent {
            return Ok(());
        }
        let mut entries = [(0u8, 0i32); MAX_JOINTS];
        for (i, e) in entries.iter_mut().enumerate().take(self.n) {
            *e = (self.joints[i].id, self.goals[i]);
        }
        self.send_goals(&entries[..self.n])
    }

    /// Torque Enable on every servo: one Write per servo, confirmed by its reply (with Status
    /// Return Level 2); to switch it off, one Sync Write first (all servos at once). The first
    /// failure is returned, after every servo has been tried.
    pub fn torque_all(&mut self, on: bool) -> Result<(), Fault> {
        let mut first_error = None;
        if !on {
            first_error = self.torque_off_broadcast().err();
        }
        for i in 0..self.n {
            if let Err(f) = self.write_register(i, ct::TORQUE_ENABLE, &[u8::from(on)], None) {
                first_error.get_or_insert(f);
            }
        }
        self.enabled = on && first_error.is_none();
        match first_error {
            None => Ok(()),
            Some(f) => Err(f),
        }
    }

    /// Reads Goal Position back from every servo and compares it with the goals sent last.
    pub fn confirm_goals(&mut self) -> Result<(), Fault> {
        for i in 0..self.n {
            let st = self.read_register(i, ct::GOAL_POSITION)?;
            let d = st.data();
            let got = i32::from_le_bytes([d[0], d[1], d[2], d[3]]);
            if got != self.goals[i] {
                return Err(Fault::new(
                    self.names[i].clone(),
                    format!(
                        "Goal Position reads {got} ticks after the first goal {} ticks was sent (a tripped Bus Watchdog or a position limit refuses goals)",
                        self.goals[i]
                    ),
                ));
            }
        }
        Ok(())
    }

    fn torque_off_broadcast(&mut self) -> Result<(), Fault> {
        let mut packet = [0u8; 64];
        let len = self.torque_off_packet(&mut packet)?;
        self.port
            .write_all(&packet[..len], self.startup_timeout)
            .map_err(|e| self.io_fault("write", e))
    }
}
