//! The Xsens IMU: the start-up handshake (configure or verify) driven from a non-blocking read
//! loop with a deadline, and the per-cycle drain.
//!
//! Per cycle the port is drained without waiting (what the kernel has queued, no more) through
//! the streaming decoder. Every MTData2 packet goes through the freshness monitor
//! ([`Freshness`]), which refuses repeats, packets older than the newest one, and packets whose
//! StatusWord says the orientation filter is not valid, and counts the gaps in the packet
//! counter. A packet it takes that carries what is mapped (the pitch, the pitch rate) becomes
//! the latest sample. Of a burst of queued packets the newest is the sample, and the older ones
//! are passed over.
//!
//! A sample's time ([`Sample::at`]) is when it was taken, on the host clock: its SampleTimeFine
//! mapped through the offset the monitor estimates from the arrivals. So a sample that waited
//! in a queue during a stall shows its true age when it arrives. Without SampleTimeFine in the
//! stream it is the time the packet was read, and the start-up line says so.
//!
//! The loop never waits on the IMU: it takes the latest sample, and a sample older than
//! `imu.max_age_ms` is a fault naming the port. Filter-invalid packets are not used, so a
//! filter that stays invalid makes the latest valid sample too old: that fault says the filter
//! is not valid.
//!
//! With `imu.setup = "configure"` the output configuration asks for the packet counter,
//! SampleTimeFine, the orientation, the rate of turn and the StatusWord. With `"verify"` the
//! monitor uses whichever of the three stamps the stream carries.
//!
//! [`Imu`] is the testbed's [`AttitudeSensor`]: [`Imu::bring_up`], [`Imu::watch`] and
//! [`Imu::read`].

use std::time::{Duration, Instant};

use crate::config::{ImuConfig, ImuSetup};
use crate::cycle::Fault;
use crate::xsens::freshness::{Freshness, Stamp, Verdict};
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
    /// Packets refused: the same packet counter or SampleTimeFine as the newest before them.
    pub repeats: u64,
    /// Packets refused: a packet counter or SampleTimeFine behind the newest before them.
    pub older: u64,
    /// Packet-counter jumps of more than one.
    pub gaps: u64,
    /// Packets missing in those jumps.
    pub lost: u64,
    /// Packets refused: the StatusWord's Filter Valid bit was clear.
    pub filter_invalid: u64,
    /// Samples passed over for a newer one read in the same drain (a burst's older samples).
    pub superseded: u64,
    /// Times the SampleTimeFine offset started afresh after the device's clock stood still.
    pub reanchors: u64,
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
    freshness: Freshness,
    /// The stamps of the latest sample's packet.
    stamp: Stamp,
    /// The host-clock origin of the monitor's nanoseconds.
    epoch: Instant,
}

/// Nanoseconds from `epoch` to `t` (0 before it).
fn ns_since(epoch: Instant, t: Instant) -> u64 {
    u64::try_from(t.saturating_duration_since(epoch).as_nanos()).unwrap_or(u64::MAX)
}

/// Milliseconds of `d`, for a message.
fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// What one drain hands each packet.
struct Drain<'a> {
    arrival: Instant,
    epoch: Instant,
    mounting: &'a Mounting,
    need: (bool, bool),
    freshness: &'a mut Freshness,
    latest: &'a mut Option<Sample>,
    stamp: &'a mut Stamp,
    seen: &'a mut XdiList,
    stats: &'a mut ImuStats,
    taken: u64,
}

/// Takes one MTData2 payload: the counters, the XDIs seen, the monitor's verdict, the sample.
fn take_packet(payload: &[u8], d: &mut Drain<'_>) {
    let packet = match mtdata2::parse(payload) {
        Ok(p) => p,
        Err(_) => {
            d.stats.bad_packets += 1;
            return;
        }
    };
    d.stats.packets += 1;
    for &x in packet.xdis.as_slice() {
        d.seen.insert(x);
    }
    let stamp = Stamp::of(&packet);
    let taken = match d.freshness.on_packet(stamp, ns_since(d.epoch, d.arrival)) {
        Verdict::Taken(t) => t,
        Verdict::Refused(_) => return,
    };
    let bp = d.mounting.body_pitch(&packet);
    let (need_pitch, need_rate) = d.need;
    if (need_pitch && bp.pitch.is_none()) || (need_rate && bp.pitch_rate.is_none()) {
        d.stats.incomplete += 1;
        return;
    }
    d.stats.samples += 1;
    d.taken += 1;
    *d.stamp = stamp;
    *d.latest = Some(Sample {
        pitch: bp.pitch.unwrap_or(0.0),
        pitch_rate: bp.pitch_rate.unwrap_or(0.0),
        counter: packet.packet_counter,
        at: d.epoch + Duration::from_nanos(taken.at_ns),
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
            freshness: Freshness::new(),
            stamp: Stamp::default(),
            epoch: Instant::now(),
        }
    }

    /// "imu PORT", the device named in its faults.
    pub fn label(&self) -> &str {
        &self.label
    }

    /// The counters.
    pub fn stats(&self) -> ImuStats {
        let f = self.freshness.stats();
        ImuStats {
            repeats: f.repeats,
            older: f.older,
            gaps: f.gaps,
            lost: f.lost,
            filter_invalid: f.filter_invalid,
            reanchors: f.reanchors,
            ..self.stats
        }
    }

    /// The freshness monitor (its offset estimate, its state since the latest sample).
    pub fn freshness(&self) -> &Freshness {
        &self.freshness
    }

    /// Frames with a bad checksum so far.
    pub fn checksum_errors(&self) -> u64 {
        self.decoder.stats().bad_checksum
    }

    /// The latest sample; its `at` is when it was taken, on the host clock (see the module
    /// documentation).
    pub fn latest(&self) -> Option<Sample> {
        self.latest
    }

    /// Reads what is queued, without waiting, through the decoder (and `hs`, during the
    /// start-up) and the freshness monitor; returns the frames decoded. The bytes of one read
    /// arrived before it returned: the time then is their arrival for the monitor.
    fn pump(&mut self, mut hs: Option<&mut Handshake>) -> Result<u64, Fault> {
        let before = self.stats.frames;
        let mut drain = Drain {
            arrival: self.epoch,
            epoch: self.epoch,
            mounting: &self.mounting,
            need: (self.need_pitch, self.need_rate),
            freshness: &mut self.freshness,
            latest: &mut self.latest,
            stamp: &mut self.stamp,
            seen: &mut self.seen,
            stats: &mut self.stats,
            taken: 0,
        };
        // bounded: a babbling port cannot hold the cycle
        for _ in 0..8 {
            let n = self
                .port
                .read_available(&mut self.rx)
                .map_err(|e| Fault::new(self.label.clone(), format!("read: {e}")))?;
            if n == 0 {
                break;
            }
            drain.arrival = Instant::now();
            self.decoder.feed(&self.rx[..n], |frame| {
                drain.stats.frames += 1;
                if let Some(h) = hs.as_deref_mut() {
                    h.on_frame(&frame);
                }
                if frame.mid == mid::MTDATA2 {
                    take_packet(frame.payload, &mut drain);
                }
            });
            // a short read took all that was queued: no second read(2) to hear EAGAIN
            if n < self.rx.len() {
                break;
            }
        }
        drain.stats.superseded += drain.taken.saturating_sub(1);
        Ok(self.stats.frames - before)
    }

    /// The per-cycle drain; then the latest sample, or a fault if it is older than
    /// `imu.max_age_ms` (or there is none). The age is the time since the sample was taken
    /// ([`Sample::at`]).
    pub fn read(&mut self) -> Result<Sample, Fault> {
        self.pump(None)?;
        let now = Instant::now();
        match self.latest {
            Some(s) if now.saturating_duration_since(s.at) <= self.max_age => Ok(s),
            Some(s) => Err(self.stale_fault(now.saturating_duration_since(s.at), now)),
            None => Err(Fault::new(self.label.clone(), "no sample yet")),
        }
    }

    /// The fault of a latest sample `age` old at `now`: why there is no newer one, when the
    /// monitor knows.
    fn stale_fault(&self, age: Duration, now: Instant) -> Fault {
        let limit = format!("(limit imu.max_age_ms = {:.0})", ms(self.max_age));
        let what = if let Some(since) = self.freshness.invalid_since_ns() {
            let invalid = now.saturating_duration_since(self.epoch + Duration::from_nanos(since));
            format!(
                "the orientation filter is not valid (StatusWord bit 1 clear) for {:.0} ms; the latest valid sample is {:.0} ms old {limit}",
                ms(invalid),
                ms(age)
            )
        } else if self.freshness.refused_since_taken() > 0 {
            format!(
                "no sample for {:.0} ms: the {} packets since repeated the latest or were older than it {limit}",
                ms(age),
                self.freshness.refused_since_taken()
            )
        } else {
            format!("no sample for {:.0} ms {limit}", ms(age))
        };
        Fault::new(self.label.clone(), what)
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

    /// The output configuration written with `imu.setup = "configure"`: the packet counter,
    /// SampleTimeFine, the orientation, the rate of turn, the StatusWord.
    pub fn outputs(&self) -> [OutputConfig; 5] {
        let every = |xdi| OutputConfig {
            xdi,
            frequency: FREQ_EVERY_PACKET,
        };
        [
            every(xdi::PACKET_COUNTER),
            every(xdi::SAMPLE_TIME_FINE),
            OutputConfig {
                xdi: self.orientation_xdi,
                frequency: self.output_hz,
            },
            OutputConfig {
                xdi: self.rate_xdi,
                frequency: self.output_hz,
            },
            every(xdi::STATUS_WORD),
        ]
    }

    /// What the configured stream is checked for: the packet counter, the orientation and the
    /// rate of turn. SampleTimeFine and the StatusWord are asked for, and used when they come.
    pub fn checked_outputs(&self) -> [u16; 3] {
        [xdi::PACKET_COUNTER, self.orientation_xdi, self.rate_xdi]
    }

    /// What the monitor uses of the latest sample's stamps, for the start-up line.
    fn freshness_line(&self) -> String {
        let s = self.stamp;
        [
            if s.counter.is_some() {
                "repeats and gaps from the packet counter"
            } else {
                "no packet counter: repeats and gaps are not detected"
            },
            if s.sample_time.is_some() {
                "ages from SampleTimeFine on the host clock"
            } else {
                "no SampleTimeFine: a sample's age is the time since it was read"
            },
            if s.status_word.is_some() {
                "the StatusWord's filter-valid bit honoured"
            } else {
                "no StatusWord: the filter-valid bit is not checked"
            },
        ]
        .join(", ")
    }

    fn timeout_fault(&self, what: &str) -> Fault {
        Fault::new(
            self.label.clone(),
            format!(
                "{what} within {:.0} ms (imu.startup_timeout_ms); is it the IMU's port and baud rate ({})?",
                ms(self.startup_timeout),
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
            ImuSetup::Configure => {
                Handshake::configure_checking(&outputs, &self.checked_outputs(), timing)
            }
            ImuSetup::Verify => Handshake::verify(&required, timing),
        }
        .map_err(|e| Fault::new(self.label.clone(), e.to_string()))?;
        let deadline = Instant::now() + self.startup_timeout;
        let outcome = loop {
            self.pump(Some(&mut hs))?;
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
            // samples of the configuration before do not count, nor does their clock
            self.latest = None;
            self.freshness.reset();
        }
        let invalid_before = self.freshness.stats().filter_invalid;
        while self.latest.is_none() {
            self.pump(None)?;
            if self.latest.is_some() {
                break;
            }
            if Instant::now() > deadline {
                let invalid = self.freshness.stats().filter_invalid - invalid_before;
                if invalid > 0 {
                    return Err(Fault::new(
                        self.label.clone(),
                        format!(
                            "no sample with the orientation filter valid within {:.0} ms (imu.startup_timeout_ms): {invalid} packets had StatusWord bit 1 clear",
                            ms(self.startup_timeout)
                        ),
                    ));
                }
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
                "configured (GoToConfig, SetOutputConfiguration: packet counter, SampleTimeFine, orientation {:#06x} and rate of turn {:#06x} at {} Hz, StatusWord{}, GoToMeasurement); {packets} packets checked",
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
            "{}: {what}; first sample: pitch {:+.2} deg, pitch rate {:+.2} deg/s; {}",
            self.label,
            s.pitch.to_degrees(),
            s.pitch_rate.to_degrees(),
            self.freshness_line()
        ))
    }

    /// For `check --ping`: waits for the MTData2 stream without writing anything and says what
    /// it carries; with `imu.setup = "verify"` a stream without what is mapped is a fault.
    pub fn watch(&mut self) -> Result<String, Fault> {
        let deadline = Instant::now() + self.startup_timeout;
        let required = self.required();
        loop {
            self.pump(None)?;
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
