//! The Xsens IMU: the start-up handshake (configure or verify) driven from a non-blocking read
//! loop with a deadline, and the per-cycle drain.
//!
//! Per cycle the port is drained without waiting (what the kernel has queued, no more) through
//! the streaming decoder; every MTData2 packet that carries what is mapped (the pitch, the pitch
//! rate) becomes the latest sample, stamped with the time it was read. The loop never waits on
//! the IMU: it takes the latest sample, and a sample older than `imu.max_age_ms` is a fault
//! naming the port.
//!
//! [`Imu`] is the testbed's [`AttitudeSensor`]: [`Imu::bring_up`], [`Imu::watch`] and
//! [`Imu::read`].

use std::time::{Duration, Instant};

use crate::config::{ImuConfig, ImuSetup};
use crate::cycle::Fault;
use crate::xsens::handshake::{Handshake, Step, Timing};
use crate::xsens::messages::{mid, OutputConfig, FREQ_EVERY_PACKET};
use crate::xsens::mtdata2::{self, xdi, XdiList};
use crate::xsens::{Decoder, Mounting, Outcome};

use super::port::Port;
use super::AttitudeSensor;

pub use super::Sample;

/// Counters since start-up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ImuStats {
    /// Frames decoded (any message).
    pub frames: u64,
    /// MTData2 packets decoded.
    pub packets: u64,
    /// Packets taken as samples.
    pub samples: u64,
    /// MTData2 packets without what is mapped, or not finite.
    pub incomplete: u64,
    /// MTData2 payloads that did not parse.
    pub bad_packets: u64,
}

/// The IMU on its port.
pub struct Imu {
    port: Port,
    label: String,
    decoder: Decoder,
    rx: [u8; 1024],
    mounting: Mounting,
    need_pitch: bool,
    need_rate: bool,
    orientation_xdi: u16,
    rate_xdi: u16,
    output_hz: u16,
    setup: ImuSetup,
    max_age: Duration,
    startup_timeout: Duration,
    latest: Option<Sample>,
    seen: XdiList,
    stats: ImuStats,
}

/// Takes one MTData2 payload: the sample, the counters, the XDIs seen.
#[allow(clippy::too_many_arguments)]
fn take_packet(
    payload: &[u8],
    now: Instant,
    mounting: &Mounting,
    need: (bool, bool),
    latest: &mut Option<Sample>,
    seen: &mut XdiList,
    stats: &mut ImuStats,
) {
    let packet = match mtdata2::parse(payload) {
        Ok(p) => p,
        Err(_) => {
            stats.bad_packets += 1;
            return;
        }
    };
    stats.packets += 1;
    for &x in packet.xdis.as_slice() {
        seen.insert(x);
    }
    let bp = mounting.body_pitch(&packet);
    let (need_pitch, need_rate) = need;
    if (need_pitch && bp.pitch.is_none()) || (need_rate && bp.pitch_rate.is_none()) {
        stats.incomplete += 1;
        return;
    }
    stats.samples += 1;
    *latest = Some(Sample {
        pitch: bp.pitch.unwrap_or(0.0),
        pitch_rate: bp.pitch_rate.unwrap_or(0.0),
        counter: packet.packet_counter,
        at: now,
    });
}

impl Imu {
    /// The IMU on an open port; `need_pitch` / `need_rate`: what the controller takes.
    pub fn new(port: Port, config: &ImuConfig, need_pitch: bool, need_rate: bool) -> Imu {
        Imu {
            label: format!("imu {}", port.path().display()),
            port,
            // MTData2 of a few items is short: a false preamble costs one short frame at most
            decoder: Decoder::with_max_payload(254),
            rx: [0; 1024],
            mounting: config.mounting,
            need_pitch,
            need_rate,
            orientation_xdi: config.orientation_xdi,
            rate_xdi: config.rate_xdi,
            output_hz: config.output_hz,
            setup: config.setup,
            max_age: Duration::from_secs_f64(config.max_age_ms * 1e-3),
            startup_timeout: Duration::from_secs_f64(config.startup_timeout_ms * 1e-3),
            latest: None,
            seen: XdiList::new(),
            stats: ImuStats::default(),
        }
    }

    /// "imu PORT", the device named in its faults.
    pub fn label(&self) -> &str {
        &self.label
    }

    /// The counters.
    pub fn stats(&self) -> ImuStats {
        self.stats
    }

    /// Frames with a bad checksum so far.
    pub fn checksum_errors(&self) -> u64 {
        self.decoder.stats().bad_checksum
    }

    /// The latest sample.
    pub fn latest(&self) -> Option<Sample> {
        self.latest
    }

    /// Reads what is queued, without waiting, through the decoder (and `hs`, during the
    /// start-up); returns the frames decoded.
    fn pump(&mut self, mut hs: Option<&mut Handshake>, now: Instant) -> Result<u64, Fault> {
        let before = self.stats.frames;
        // bounded: a babbling port cannot hold the cycle
        for _ in 0..8 {
            let n = self
                .port
                .read_available(&mut self.rx)
                .map_err(|e| Fault::new(self.label.clone(), format!("read: {e}")))?;
            if n == 0 {
                break;
            }
            let need = (self.need_pitch, self.need_rate);
            let (mounting, latest, seen, stats) = (
                &self.mounting,
                &mut self.latest,
                &mut self.seen,
                &mut self.stats,
            );
            self.decoder.feed(&self.rx[..n], |frame| {
                stats.frames += 1;
                if let Some(h) = hs.as_deref_mut() {
                    h.on_frame(&frame);
                }
                if frame.mid == mid::MTDATA2 {
                    take_packet(frame.payload, now, mounting, need, latest, seen, stats);
                }
            });
            // a short read took all that was queued: no second read(2) to hear EAGAIN
            if n < self.rx.len() {
                break;
            }
        }
        Ok(self.stats.frames - before)
    }

    /// The per-cycle drain; then the latest sample, or a fault if it is older than
    /// `imu.max_age_ms` (or there is none).
    pub fn read(&mut self) -> Result<Sample, Fault> {
        let now = Instant::now();
        self.pump(None, now)?;
        match self.latest {
            Some(s) if now.saturating_duration_since(s.at) <= self.max_age => Ok(s),
            Some(s) => Err(Fault::new(
                self.label.clone(),
                format!(
                    "no sample for {:.0} ms (limit imu.max_age_ms = {:.0})",
                    now.saturating_duration_since(s.at).as_secs_f64() * 1e3,
                    self.max_age.as_secs_f64() * 1e3
                ),
            )),
            None => Err(Fault::new(self.label.clone(), "no sample yet")),
        }
    }

    /// The XDIs the controller needs from the stream.
    pub fn required(&self) -> Vec<u16> {
        let mut r = Vec::new();
        if self.need_pitch {
            r.push(self.orientation_xdi);
        }
        if self.need_rate {
            r.push(self.rate_xdi);
        }
        if r.is_empty() {
            r.push(self.orientation_xdi);
        }
        r
    }

    /// The output configuration written with `imu.setup = "configure"`.
    pub fn outputs(&self) -> [OutputConfig; 3] {
        [
            OutputConfig {
                xdi: xdi::PACKET_COUNTER,
                frequency: FREQ_EVERY_PACKET,
            },
            OutputConfig {
                xdi: self.orientation_xdi,
                frequency: self.output_hz,
            },
            OutputConfig {
                xdi: self.rate_xdi,
                frequency: self.output_hz,
            },
        ]
    }

    fn timeout_fault(&self, what: &str) -> Fault {
        Fault::new(
            self.label.clone(),
            format!(
                "{what} within {:.0} ms (imu.startup_timeout_ms); is it the IMU's port and baud rate ({})?",
                self.startup_timeout.as_secs_f64() * 1e3,
                self.port.path().display()
            ),
        )
    }

    /// Start-up: the handshake (configure or verify, as configured), then the wait for a
    /// sample carrying what is mapped. Returns the line saying which was done.
    pub fn bring_up(&mut self) -> Result<String, Fault> {
        let polls = (self.startup_timeout.as_secs_f64() * 1e3).ceil() as u32;
        let timing = Timing {
            resend_after: 100,
            stage_timeout: polls,
            verify_timeout: polls,
        };
        let outputs = self.outputs();
        let required = self.required();
        let mut hs = match self.setup {
            ImuSetup::Configure => Handshake::configure(&outputs, timing),
            ImuSetup::Verify => Handshake::verify(&required, timing),
        }
        .map_err(|e| Fault::new(self.label.clone(), e.to_string()))?;
        let deadline = Instant::now() + self.startup_timeout;
        let outcome = loop {
            self.pump(Some(&mut hs), Instant::now())?;
            match hs.poll() {
                Step::Send(bytes) => self
                    .port
                    .write_all(bytes, Duration::from_millis(100))
                    .map_err(|e| Fault::new(self.label.clone(), format!("write: {e}")))?,
                Step::Pending => {}
                Step::Done(o) => break o,
                Step::Failed(e) => {
                    return Err(Fault::new(
                        self.label.clone(),
                        format!(
                            "{e}{}",
                            if self.setup == ImuSetup::Verify {
                                " (imu.setup = \"verify\" writes nothing: configure the outputs with MT Manager, or set imu.setup = \"configure\")"
                            } else {
                                ""
                            }
                        ),
                    ))
                }
            }
            if Instant::now() > deadline {
                return Err(self.timeout_fault("no handshake"));
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        if matches!(outcome, Outcome::Configured { .. }) {
            // samples of the configuration before do not count
            self.latest = None;
        }
        while self.latest.is_none() {
            self.pump(None, Instant::now())?;
            if self.latest.is_some() {
                break;
            }
            if Instant::now() > deadline {
                return Err(self.timeout_fault("no MTData2 sample with the mapped outputs"));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let s = self.latest.unwrap_or(Sample {
            pitch: 0.0,
            pitch_rate: 0.0,
            counter: None,
            at: Instant::now(),
        });
        let what = match outcome {
            Outcome::Configured {
                packets,
                echo_matched,
            } => format!(
                "configured (GoToConfig, SetOutputConfiguration: packet counter, orientation {:#06x} and rate of turn {:#06x} at {} Hz{}, GoToMeasurement); {packets} packets checked",
                self.orientation_xdi,
                self.rate_xdi,
                self.output_hz,
                if echo_matched {
                    ""
                } else {
                    "; the device adjusted the configuration in its reply"
                }
            ),
            Outcome::Verified { packets } => format!(
                "verified, nothing written: the stream carries {} ({packets} packets)",
                xdi_list(&required)
            ),
        };
        Ok(format!(
            "{}: {what}; first sample: pitch {:+.2} deg, pitch rate {:+.2} deg/s",
            self.label,
            s.pitch.to_degrees(),
            s.pitch_rate.to_degrees()
        ))
    }

    /// For `check --ping`: waits for the MTData2 stream without writing anything and says what
    /// it carries; with `imu.setup = "verify"` a stream without what is mapped is a fault.
    pub fn watch(&mut self) -> Result<String, Fault> {
        let deadline = Instant::now() + self.startup_timeout;
        let required = self.required();
        loop {
            self.pump(None, Instant::now())?;
            let all = required.iter().all(|&x| self.seen.contains(x));
            if self.stats.packets >= 3 && all {
                break;
            }
            if Instant::now() > deadline {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        if self.stats.packets == 0 {
            return Err(self.timeout_fault("no MTData2 stream"));
        }
        let missing: Vec<u16> = required
            .iter()
            .copied()
            .filter(|&x| !self.seen.contains(x))
            .collect();
        let carries = format!(
            "{} MTData2 packets carrying {}",
            self.stats.packets,
            xdi_list(self.seen.as_slice())
        );
        if missing.is_empty() {
            return Ok(format!(
                "{}: {carries}: every mapped output is there",
                self.label
            ));
        }
        match self.setup {
            ImuSetup::Verify => Err(Fault::new(
                self.label.clone(),
                format!(
                    "{carries}, not {} (imu.setup = \"verify\" writes nothing: configure the outputs with MT Manager, or set imu.setup = \"configure\")",
                    xdi_list(&missing)
                ),
            )),
            ImuSetup::Configure => Ok(format!(
                "{}: {carries}; {} missing, which `run` configures (imu.setup = \"configure\")",
                self.label,
                xdi_list(&missing)
            )),
        }
    }
}

impl AttitudeSensor for Imu {
    fn label(&self) -> &str {
        Imu::label(self)
    }

    fn bring_up(&mut self) -> Result<String, Fault> {
        Imu::bring_up(self)
    }

    fn watch(&mut self) -> Result<String, Fault> {
        Imu::watch(self)
    }

    fn read(&mut self) -> Result<Sample, Fault> {
        Imu::read(self)
    }
}

/// XDIs as a person reads them in a start-up line: `0x2030, 0x8020`.
fn xdi_list(l: &[u16]) -> String {
    l.iter()
        .map(|x| format!("{x:#06x}"))
        .collect::<Vec<_>>()
        .join(", ")
}
