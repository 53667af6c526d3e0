//! The Dynamixel X-series servos as the testbed's [`Servos`]: the [`ServoBus`] (Protocol 2.0)
//! and what the start-up does with it.
//!
//! - [`Servos::probe`]: every servo pinged and its registers read (Status Return Level, Torque
//!   Enable, Hardware Error Status, Return Delay Time, Operating Mode, position limits, Bus
//!   Watchdog); the refusals (a Model Number not in `servos.models`, firmware without Bus
//!   Watchdog, a hardware error, Fast Sync Read on old firmware, no Position mode, joint limits
//!   outside the servo's, a Return Delay Time to set with the torque on); the bus budget printed
//!   and a rate the bus cannot carry refused. Reads only.
//! - [`Servos::prepare`]: Return Delay Time set (unless `keep`; only where it differs: it is
//!   EEPROM), the cycle block mapped through Indirect Address, a Bus Watchdog left armed or
//!   expired by an earlier session cleared (an expired one makes Goal Position read-only),
//!   Profile Acceleration and Profile Velocity written from `safety.max_accel` and
//!   `safety.max_speed` (the servos' own cap on every goal); each write read back.
//! - [`Servos::enable`]: one Sync Write of the first goals, Goal Position read back, Torque
//!   Enable = 1 on every servo, confirmed, then Bus Watchdog armed (`safety.bus_watchdog_ms`):
//!   from then on a servo that hears nothing for that long stops on its own. On a failure the
//!   torque is switched off again.
//! - Per cycle: one Sync Read / Fast Sync Read of the cycle block (the health bytes, the
//!   Realtime Tick and the present values), one Sync Write of Goal Position
//!   ([`ServoBus::read_positions`], [`ServoBus::write_goals`]). With `servos.present` asking for
//!   velocity and/or current the block is longer, still one transaction, its replies counted in
//!   the bus budget; the joints' velocities \[rad/s\] and currents \[A\] are
//!   [`Servos::velocities`] and [`Servos::currents`].
//! - The stops: the last goals sent again ([`Servos::hold`]), or the torque off by one Sync
//!   Write and one confirmed Write per servo, then Bus Watchdog cleared
//!   ([`Servos::torque_off`]).

use crate::config::{SafetyConfig, ServosConfig};
use crate::cycle::Fault;
use crate::dynamixel::budget::{BusCycle, ReadKind};
use crate::dynamixel::control_table::{self as ct, HardwareErrorStatus, OperatingMode};

use super::servo_bus::{ServoBus, ServoInfo};
use super::{ServoCounters, Servos};

/// Lowest firmware with Fast Sync Read on X430/X540 (X330: 46).
pub const FAST_SYNC_MIN_FIRMWARE: u8 = 45;

/// The Dynamixel servos on their bus, with the settings the start-up needs.
pub struct DynamixelServos {
    bus: ServoBus,
    config: ServosConfig,
    rate_hz: f64,
    latency_ms: Option<u32>,
    infos: Vec<ServoInfo>,
    safety: SafetyConfig,
}

impl std::fmt::Debug for DynamixelServos {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DynamixelServos")
            .field("bus", &self.bus.label())
            .field("infos", &self.infos)
            .finish()
    }
}

impl DynamixelServos {
    /// The servos on `bus` (built from `config`), for a loop at `rate_hz`, the adapter's latency
    /// timer `latency_ms` (the host turnaround of the budget when `servos.turnaround_us` is not
    /// given). Sends nothing.
    pub fn new(
        bus: ServoBus,
        config: &ServosConfig,
        rate_hz: f64,
        latency_ms: Option<u32>,
    ) -> DynamixelServos {
        DynamixelServos {
            bus,
            config: config.clone(),
            rate_hz,
            latency_ms,
            infos: Vec::new(),
            safety: SafetyConfig::default(),
        }
    }

    /// The safety bounds the servos take (Bus Watchdog, Profile Velocity and Acceleration).
    pub fn with_safety(mut self, safety: &SafetyConfig) -> DynamixelServos {
        self.safety = *safety;
        self
    }

    /// The servo bus (for its counters).
    pub fn bus(&self) -> &ServoBus {
        &self.bus
    }

    /// What the servos said at [`probe`](Servos::probe) (Return Delay Time as set by
    /// [`prepare`](Servos::prepare)).
    pub fn infos(&self) -> &[ServoInfo] {
        &self.infos
    }

    fn read_kind_name(&self) -> &'static str {
        if self.bus.is_fast() {
            "Fast Sync Read"
        } else {
            "Sync Read"
        }
    }

    /// Prints the bus budget at the Return Delay Time `rdt` and refuses a rate the bus cannot
    /// carry.
    fn budget(&mut self, rdt: u8, report: &mut dyn FnMut(&str)) -> Result<(), Fault> {
        let n = self.bus.len();
        let turnaround_us = self
            .config
            .turnaround_us
            .unwrap_or_else(|| self.latency_ms.map_or(0.0, |ms| f64::from(ms) * 1e3));
        let cycle = BusCycle {
            baud: self.config.baud,
            servos: n,
            write_len: usize::from(ct::GOAL_POSITION.len),
            read_len: self.bus.read_len(),
            read_kind: if self.bus.is_fast() {
                ReadKind::FastSyncRead
            } else {
                ReadKind::SyncRead
            },
            return_delay_us: f64::from(ct::return_delay_us(rdt)),
            host_turnaround_us: turnaround_us,
        };
        let cost = cycle.cost();
        let period = 1.0 / self.rate_hz;
        let reg = self.bus.present_register();
        let rotations = self.bus.rotation_count();
        let what = format!(
            " of the cycle block ({} bytes at {}: health, Realtime Tick, {}{})",
            self.bus.block().len(),
            ct::INDIRECT_DATA_1,
            reg.name,
            if rotations > 1 {
                format!(
                    "; {rotations} lengths in turn, up to {} bytes, so that a late reply of the last {} cycles is refused",
                    self.bus.read_len(),
                    rotations - 1
                )
            } else {
                String::new()
            }
        );
        let line = format!(
            "{}: bus budget: {} servos, {}{what} + Sync Write: {} bytes per cycle at {} bps = {:.0} us on the wire + {:.0} us Return Delay Time + {:.0} us host turnaround = {:.0} us of the {:.0} us period at {} Hz ({:.0}%, allowed {:.0}%); the bus could carry {:.0} Hz",
            self.bus.label(),
            n,
            self.read_kind_name(),
            cost.wire_bytes,
            self.config.baud,
            cost.wire_s * 1e6,
            cost.return_delay_s * 1e6,
            cost.turnaround_s * 1e6,
            cost.total_s * 1e6,
            period * 1e6,
            self.rate_hz,
            cost.total_s / period * 100.0,
            self.config.utilisation * 100.0,
            cost.max_rate_hz()
        );
        report(&line);
        cycle
            .check_rate(self.rate_hz, self.config.utilisation)
            .map(|_| ())
            .map_err(|e| {
                Fault::new(
                    self.bus.label().to_string(),
                    format!(
                        "{e}: lower loop.rate_hz, raise servos.baud, set Return Delay Time to 0, lower the adapter's latency timer{}",
                        if reg == ct::PRESENT_POSITION {
                            ""
                        } else {
                            ", or read less (servos.present)"
                        }
                    ),
                )
            })
    }
}

impl DynamixelServos {
    /// Return Delay Time set on every servo where it differs (unless `keep`), read back.
    fn set_return_delay(&mut self, report: &mut dyn FnMut(&str)) -> Result<(), Fault> {
        let Some(v) = self.config.return_delay_time.units() else {
            return Ok(());
        };
        for i in 0..self.bus.len() {
            let was = self.infos[i].return_delay;
            if was == v {
                continue;
            }
            self.bus
                .write_register(i, ct::RETURN_DELAY_TIME, &[v], None)?;
            let now = self.bus.read_register(i, ct::RETURN_DELAY_TIME)?.data()[0];
            if now != v {
                return Err(Fault::new(
                    self.bus.name(i).to_string(),
                    format!("Return Delay Time reads {now} after writing {v}"),
                ));
            }
            self.infos[i].return_delay = v;
            let name = self.bus.name(i).to_string();
            report(&format!(
                "{name}: Return Delay Time {was} -> {v} ({} us)",
                ct::return_delay_us(v)
            ));
        }
        Ok(())
    }
}

impl Servos for DynamixelServos {
    fn label(&self) -> &str {
        self.bus.label()
    }

    fn joints(&self) -> usize {
        self.bus.len()
    }

    fn group_read_name(&self) -> &str {
        self.read_kind_name()
    }

    /// Every servo pinged and its registers read, the refusals, the bus budget: reads only,
    /// nothing written.
    fn probe(&mut self, report: &mut dyn FnMut(&str)) -> Result<(), Fault> {
        let n = self.bus.len();
        let set_rdt = self.config.return_delay_time.units();
        let mut infos = Vec::with_capacity(n);
        for i in 0..n {
            let info = self.bus.probe(i)?;
            let name = self.bus.name(i).to_string();
            let mode = OperatingMode::from_register(info.operating_mode);
            report(&format!(
                "{name}: model {}, firmware v{}, operating mode {} ({}), torque {}, Return Delay Time {} ({} us), Status Return Level {}",
                info.model,
                info.firmware,
                info.operating_mode,
                mode.map_or("unknown".to_string(), |m| format!("{m:?}")),
                if info.torque != 0 { "on" } else { "off" },
                info.return_delay,
                ct::return_delay_us(info.return_delay),
                info.status_return_level
            ));
            if !self.config.models.contains(&info.model) {
                return Err(Fault::new(
                    name,
                    format!(
                        "Model Number {} is not one the runner drives (servos.models = {:?}): its control table may differ from the X430/X540 one{}",
                        info.model,
                        self.config.models,
                        if info.model == 350 { " (350 is an XL-320, whose table differs)" } else { "" }
                    ),
                ));
            }
            if info.firmware < ct::BUS_WATCHDOG_MIN_FIRMWARE {
                return Err(Fault::new(
                    name,
                    format!(
                        "firmware v{} has no Bus Watchdog (98; v{}+), without which the servo would keep its last goal if the runner died: update the firmware (DYNAMIXEL Wizard)",
                        info.firmware,
                        ct::BUS_WATCHDOG_MIN_FIRMWARE
                    ),
                ));
            }
            if info.hardware_error != 0 {
                return Err(Fault::new(
                    name,
                    format!(
                        "hardware error: {} (clear it by rebooting the servo: power-cycle it, or send it the Reboot instruction)",
                        HardwareErrorStatus(info.hardware_error)
                    ),
                ));
            }
            if self.bus.is_fast() && info.firmware < FAST_SYNC_MIN_FIRMWARE {
                return Err(Fault::new(
                    name,
                    format!(
                        "firmware v{} has no Fast Sync Read (X430/X540 need v45+, X330 v46+): set servos.read = \"sync\" or update the firmware",
                        info.firmware
                    ),
                ));
            }
            match mode {
                Some(OperatingMode::Position) => {
                    let j = *self.bus.joint(i);
                    let (lo, hi) = (i64::from(info.min_position), i64::from(info.max_position));
                    if j.lo_ticks < lo || j.hi_ticks > hi {
                        return Err(Fault::new(
                            name,
                            format!(
                                "joints[{i}]'s limits [{}, {}] rad are ticks [{}, {}], outside the servo's Min/Max Position Limit [{lo}, {hi}]: the servo would refuse those goals (check servos.joint[{i}].offset_ticks and direction)",
                                j.min_rad, j.max_rad, j.lo_ticks, j.hi_ticks
                            ),
                        ));
                    }
                }
                Some(OperatingMode::ExtendedPosition | OperatingMode::CurrentBasedPosition)
                    if self.config.joint[i].homed => {}
                Some(OperatingMode::ExtendedPosition | OperatingMode::CurrentBasedPosition) => {
                    return Err(Fault::new(
                        name,
                        format!(
                            "Operating Mode is {} (multi-turn): its Present Position counts turns, so offset_ticks means 0 rad only after homing; set servos.joint[{i}].homed = true once its Homing Offset (20) is set for offset_ticks, or set Operating Mode (11) to 3 (Position) with the torque off",
                            info.operating_mode
                        ),
                    ))
                }
                _ => {
                    return Err(Fault::new(
                        name,
                        format!(
                            "Operating Mode is {}: the runner drives Position mode (3) only; set Operating Mode (11) with the torque off",
                            info.operating_mode
                        ),
                    ))
                }
            }
            if let Some(v) = set_rdt {
                if info.return_delay != v && info.torque != 0 {
                    return Err(Fault::new(
                        name,
                        format!(
                            "Return Delay Time is {} and cannot be set to {v} while the torque is on (it is EEPROM): switch the torque off, or set servos.return_delay_time = \"keep\"",
                            info.return_delay
                        ),
                    ));
                }
            }
            self.bus
                .set_one_turn(i, mode == Some(OperatingMode::Position));
            infos.push(info);
        }
        let rdt = match set_rdt {
            Some(v) => v,
            None => infos.iter().map(|i| i.return_delay).max().unwrap_or(0),
        };
        self.infos = infos;
        self.budget(rdt, report)
    }

    /// Return Delay Time set on every servo where it differs (unless `keep`), read back.
    fn prepare(&mut self, report: &mut dyn FnMut(&str)) -> Result<(), Fault> {
        self.set_return_delay(report)?;
        let accel = ct::profile_acceleration_units(self.safety.max_accel.get());
        let speed = ct::profile_velocity_units(self.safety.max_speed.get());
        let mut profile = [0u8; 8];
        profile[..4].copy_from_slice(&accel.to_le_bytes());
        profile[4..].copy_from_slice(&speed.to_le_bytes());
        let profile_reg = crate::dynamixel::control_table::Register {
            address: ct::PROFILE_ACCELERATION.address,
            len: 8,
            name: "Profile Acceleration..Profile Velocity",
        };
        for i in 0..self.bus.len() {
            let name = self.bus.name(i).to_string();
            self.bus.map_cycle_block(i)?;
            let wd = self.infos[i].bus_watchdog;
            if wd != 0 {
                self.bus.write_confirmed(i, ct::BUS_WATCHDOG, &[0])?;
                report(&format!(
                    "{name}: Bus Watchdog was {} ({}), cleared",
                    wd as i8,
                    if wd == ct::BUS_WATCHDOG_EXPIRED {
                        "expired in an earlier session: goals were read-only"
                    } else {
                        "left armed by an earlier session"
                    }
                ));
                self.infos[i].bus_watchdog = 0;
            }
            self.bus.write_confirmed(i, profile_reg, &profile)?;
        }
        report(&format!(
            "{}: cycle block mapped ({} bytes at Indirect Data 1), Profile Acceleration {accel} ({} rad/s^2) and Profile Velocity {speed} ({} rad/s) on every servo",
            self.bus.label(),
            self.bus.block().len(),
            self.safety.max_accel.get(),
            self.safety.max_speed.get()
        ));
        Ok(())
    }
    fn initial_positions(&mut self, q: &mut [f64]) -> Result<(), Fault> {
        self.bus.initial_positions(q)
    }

    fn enable(&mut self, first_goals: &[f64]) -> Result<(), Fault> {
        let units = self.safety.bus_watchdog_ms.units();
        let on = self
            .bus
            .write_goals(first_goals)
            .and_then(|()| self.bus.confirm_goals())
            .and_then(|()| self.bus.torque_all(true))
            .and_then(|()| {
                (0..self.bus.len())
                    .try_for_each(|i| self.bus.write_confirmed(i, ct::BUS_WATCHDOG, &[units]))
            });
        if let Err(f) = on {
            // the loop does not stop the devices after a failed enable: switch off what is on
            let _ = self.bus.torque_all(false);
            return Err(f);
        }
        Ok(())
    }

    fn read_positions(&mut self, q: &mut [f64]) -> Result<(), Fault> {
        self.bus.read_positions(q)
    }

    /// Present Velocity at the joints \[rad/s\], with `"velocity"` in `servos.present`.
    fn velocities(&self) -> Option<&[f64]> {
        self.bus.velocities()
    }

    /// Present Current at the joints \[A\], with `"current"` in `servos.present`.
    fn currents(&self) -> Option<&[f64]> {
        self.bus.currents()
    }

    fn write_goals(&mut self, q: &[f64]) -> Result<(), Fault> {
        self.bus.write_goals(q)
    }

    fn hold(&mut self) -> Result<(), Fault> {
        self.bus.resend_goals()
    }

    fn torque_off(&mut self) -> Result<(), Fault> {
        let off = self.bus.torque_all(false);
        // the watchdog cleared for the next session (an expired one keeps goals read-only)
        for i in 0..self.bus.len() {
            let _ = self.bus.write_register(i, ct::BUS_WATCHDOG, &[0], None);
        }
        off
    }

    fn counters(&self) -> ServoCounters {
        let s = self.bus.stats();
        ServoCounters {
            missed: s.missed,
            crc_errors: s.crc_errors,
            late_bytes: s.late_bytes,
        }
    }
}
