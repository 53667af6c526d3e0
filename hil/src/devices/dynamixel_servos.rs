//! The Dynamixel X-series servos as the testbed's [`Servos`]: the [`ServoBus`] (Protocol 2.0)
//! and what the start-up does with it.
//!
//! - [`Servos::probe`]: every servo pinged and its registers read (Status Return Level, Torque
//!   Enable, Hardware Error Status, Return Delay Time, Operating Mode, position limits); the
//!   refusals (a hardware error, Fast Sync Read on old firmware, no position control, joint
//!   limits outside the servo's, a Return Delay Time to set with the torque on); the bus budget
//!   printed and a rate the bus cannot carry refused. Reads only.
//! - [`Servos::prepare`]: Return Delay Time set (unless `keep`; only where it differs: it is
//!   EEPROM), each write read back.
//! - [`Servos::enable`]: one Sync Write of the first goals, then Torque Enable = 1 on every
//!   servo, confirmed; on a failure the torque is switched off again.
//! - Per cycle: one Sync Read / Fast Sync Read of Present Position, one Sync Write of Goal
//!   Position ([`ServoBus::read_positions`], [`ServoBus::write_goals`]). With `servos.present`
//!   asking for velocity and/or current the read is the longer span down to Present Velocity
//!   (128, 8 bytes) or Present Current (126, 10 bytes), still one transaction, its replies
//!   counted in the bus budget; the joints' velocities \[rad/s\] and currents \[A\] are
//!   [`Servos::velocities`] and [`Servos::currents`].
//! - The stops: the last goals sent again ([`Servos::hold`]), or the torque off by one Sync
//!   Write and one confirmed Write per servo ([`Servos::torque_off`]).

use crate::config::ServosConfig;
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
        }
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
            read_len: usize::from(self.bus.present_register().len),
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
        // the default read (Present Position) keeps its line as it was
        let what = if reg == ct::PRESENT_POSITION {
            String::new()
        } else {
            format!(" of {} ({}, {} bytes)", reg.name, reg.address, reg.len)
        };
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
                Some(OperatingMode::ExtendedPosition | OperatingMode::CurrentBasedPosition) => {}
                _ => {
                    return Err(Fault::new(
                        name,
                        format!(
                            "Operating Mode is {}: Goal Position needs position control (3, 4 or 5); set Operating Mode (11) with the torque off",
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

    fn initial_positions(&mut self, q: &mut [f64]) -> Result<(), Fault> {
        self.bus.initial_positions(q)
    }

    fn enable(&mut self, first_goals: &[f64]) -> Result<(), Fault> {
        let on = self
            .bus
            .write_goals(first_goals)
            .and_then(|()| self.bus.torque_all(true));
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
        self.bus.torque_all(false)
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
