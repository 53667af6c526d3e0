//! How fresh an MTData2 sample is, from what the device says about it.
//!
//! The time a packet is read is not the time its sample was taken. After a stall the device (or
//! a slow line) delivers samples that waited in a queue, and each one looks new when it is read.
//! [`Freshness`] judges every packet by the device's own stamps instead:
//!
//! - **PacketCounter** (0x1020, 16 bits, wraps): the device adds one for every packet it sends.
//! - **SampleTimeFine** (0x1060, 32 bits, wraps): the time the sample was taken, in ticks of the
//!   device's 10 kHz clock ([`TICK_NS`]).
//! - **StatusWord** (0xE020): bit 1 is Filter Valid (\[UM\] §4.13 "Status byte": "if input into
//!   the filter orientation filter is reliable and / or complete").
//!
//! # What it decides
//!
//! Each packet is compared with the newest packet before it. A packet with the same counter or
//! the same sample time is a repeat and is refused. A packet whose counter or sample time is
//! behind is older and is refused. A counter that moves on by more than one is a gap: the
//! packets in between were lost; the gap is counted and the packet is taken. A packet whose
//! StatusWord has Filter Valid clear is refused, and the time since the first such packet is
//! kept for the caller's fault. Comparisons are modular: a counter difference of 1 to 32767 is
//! forward, 32768 to 65535 is backward; the same for the sample time with 2^31.
//!
//! The caller keeps only the newest packet taken. So a burst of queued samples leaves its newest
//! as the sample, and the older ones of the burst are passed over.
//!
//! # The sample's time on the host clock
//!
//! A sample taken at device time `d` reaches the host at `a = d + offset + latency`, with a
//! latency that is never negative. So every packet bounds the offset from above:
//! `offset <= a - d`. The estimate is the smallest such bound, so the earliest arrival seen sets
//! it. The sample's host time is `d + offset`, and its age is `now - (d + offset)`. The estimate
//! errs on the young side by the smallest latency seen, and by less than one tick from the
//! tick's resolution.
//!
//! The two clocks drift apart. The host's CLOCK_MONOTONIC is slewed by NTP by up to 500 ppm, and
//! the device's crystal adds tens of ppm. So the bound is allowed to rise by at most
//! [`DRIFT_PPM`] of the host time since the previous packet. A bound that falls (a packet came
//! sooner than the estimate allowed) is taken at once.
//!
//! A stall does not move the estimate: no packet arrives during it. The samples queued during
//! the stall then arrive late against their sample times, and each shows its true age.
//!
//! The device's clock can also stand still while packets keep coming: the same sample time with
//! a new counter. The digital twin does this in lock-step while its plant waits for the runner.
//! Those packets repeat a sample and are refused. When the clock moves again, the old offset no
//! longer relates the two clocks, and the estimate starts afresh from the next packet
//! (counted in [`FreshnessStats::reanchors`]).
//!
//! Without SampleTimeFine a packet's host time is its arrival.
//!
//! # Units
//!
//! Host times are nanoseconds since an epoch the caller chooses (a `std::time::Instant`, say),
//! as `u64`. The monitor is pure: no clock, no I/O, no allocation.

use super::mtdata2::{status, MtData2};
use thiserror::Error;

/// One tick of SampleTimeFine: 100 µs (the MTi's 10 kHz sample clock).
pub const TICK_NS: u64 = 100_000;

/// How fast the offset estimate may rise, in parts per million of the host time since the
/// previous packet: twice NTP's 500 ppm slew limit.
pub const DRIFT_PPM: u64 = 1_000;

/// What one packet says about itself.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stamp {
    /// PacketCounter (0x1020).
    pub counter: Option<u16>,
    /// SampleTimeFine (0x1060), in ticks of [`TICK_NS`].
    pub sample_time: Option<u32>,
    /// StatusWord (0xE020).
    pub status_word: Option<u32>,
}

impl Stamp {
    /// The stamps of a decoded packet.
    pub fn of(packet: &MtData2) -> Self {
        Self {
            counter: packet.packet_counter,
            sample_time: packet.sample_time_fine,
            status_word: packet.status_word,
        }
    }

    /// Whether the StatusWord says the orientation filter is valid; `None` without one.
    pub fn filter_valid(&self) -> Option<bool> {
        self.status_word.map(|s| s & status::FILTER_VALID != 0)
    }
}

/// Why a packet was not taken.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq, Hash)]
pub enum Refusal {
    /// The same counter or the same sample time as the newest packet before it.
    #[error("the same packet counter or sample time as the newest packet before it")]
    Repeat,
    /// A counter or sample time behind the newest packet before it.
    #[error("older than the newest packet before it")]
    Older,
    /// The StatusWord's Filter Valid bit is clear.
    #[error("the orientation filter is not valid (StatusWord bit 1 clear)")]
    FilterInvalid,
}

/// Where a taken sample's host time comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TimeSource {
    /// SampleTimeFine, mapped to the host clock through the offset estimate.
    SampleTime,
    /// The arrival: the packet had no SampleTimeFine.
    Arrival,
}

/// A packet taken as the newest sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Taken {
    /// The sample's time on the host clock \[ns since the caller's epoch\]; never after the
    /// packet's arrival.
    pub at_ns: u64,
    /// Packets lost just before this one (the counter's jump less one).
    pub lost: u32,
    /// Where `at_ns` comes from.
    pub source: TimeSource,
}

/// The monitor's judgement of one packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// The packet is the newest sample.
    Taken(Taken),
    /// The packet is not used.
    Refused(Refusal),
}

/// Counters since construction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FreshnessStats {
    /// Packets taken.
    pub taken: u64,
    /// Packets refused as repeats.
    pub repeats: u64,
    /// Packets refused as older than the newest before them.
    pub older: u64,
    /// Counter jumps of more than one.
    pub gaps: u64,
    /// Packets missing in those jumps.
    pub lost: u64,
    /// Packets refused because the orientation filter was not valid.
    pub filter_invalid: u64,
    /// Times the offset estimate started afresh after the device's clock stood still.
    pub reanchors: u64,
}

/// The newest packet in sequence: taken, or refused only for its filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Last {
    counter: Option<u16>,
    sample_time: Option<u32>,
}

/// The relation between the device's clock and the host's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Clock {
    /// The newest sample time, unwrapped \[ticks\].
    ticks: u64,
    /// The offset estimate: host ns minus device ns.
    offset_ns: i64,
    /// When the newest packet in sequence arrived \[host ns\].
    arrival_ns: u64,
}

/// The freshness monitor (see the module documentation). Fixed size, no heap.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Freshness {
    last: Option<Last>,
    clock: Option<Clock>,
    held: bool,
    invalid_since_ns: Option<u64>,
    refused_since_taken: u64,
    stats: FreshnessStats,
}

fn device_ns(ticks: u64) -> i64 {
    ticks.saturating_mul(TICK_NS).min(i64::MAX as u64) as i64
}

fn host_ns(ticks: u64, offset_ns: i64) -> u64 {
    device_ns(ticks).saturating_add(offset_ns).max(0) as u64
}

fn bound(ticks: u64, arrival_ns: u64) -> i64 {
    (arrival_ns.min(i64::MAX as u64) as i64).saturating_sub(device_ns(ticks))
}

/// The most the estimate may rise over `elapsed_ns` of host time.
pub const fn drift_allowance_ns(elapsed_ns: u64) -> u64 {
    elapsed_ns / 1_000_000 * DRIFT_PPM + elapsed_ns % 1_000_000 * DRIFT_PPM / 1_000_000
}

impl Freshness {
    /// A monitor that has seen nothing.
    pub const fn new() -> Self {
        Self {
            last: None,
            clock: None,
            held: false,
            invalid_since_ns: None,
            refused_since_taken: 0,
            stats: FreshnessStats {
                taken: 0,
                repeats: 0,
                older: 0,
                gaps: 0,
                lost: 0,
                filter_invalid: 0,
                reanchors: 0,
            },
        }
    }

    /// Forgets every packet and the offset estimate (e.g. after the device was configured); the
    /// counters stay.
    pub fn reset(&mut self) {
        *self = Self {
            stats: self.stats,
            ..Self::new()
        };
    }

    /// The counters.
    pub fn stats(&self) -> FreshnessStats {
        self.stats
    }

    /// The offset estimate (host ns minus device ns), once a packet with SampleTimeFine came.
    pub fn offset_ns(&self) -> Option<i64> {
        self.clock.map(|c| c.offset_ns)
    }

    /// When the first packet with Filter Valid clear since the last taken one arrived.
    pub fn invalid_since_ns(&self) -> Option<u64> {
        self.invalid_since_ns
    }

    /// Packets refused as repeats or as older since the last taken one.
    pub fn refused_since_taken(&self) -> u64 {
        self.refused_since_taken
    }

    fn count_gap(&mut self, lost: u32) {
        if lost > 0 {
            self.stats.gaps += 1;
            self.stats.lost += u64::from(lost);
        }
    }

    fn refuse(&mut self, why: Refusal) -> Verdict {
        match why {
            Refusal::Repeat => self.stats.repeats += 1,
            Refusal::Older => self.stats.older += 1,
            Refusal::FilterInvalid => self.stats.filter_invalid += 1,
        }
        if why != Refusal::FilterInvalid {
            self.refused_since_taken += 1;
        }
        Verdict::Refused(why)
    }

    /// Judges one packet that arrived at `arrival_ns`. Call it for every packet, in the order
    /// read.
    pub fn on_packet(&mut self, stamp: Stamp, arrival_ns: u64) -> Verdict {
        let (dc, dt) = match self.last {
            Some(l) => (
                stamp.counter.zip(l.counter).map(|(c, p)| c.wrapping_sub(p)),
                stamp
                    .sample_time
                    .zip(l.sample_time)
                    .map(|(t, p)| t.wrapping_sub(p)),
            ),
            None => (None, None),
        };
        if dc.is_some_and(|d| d >= 0x8000) || dt.is_some_and(|d| d >= 0x8000_0000) {
            return self.refuse(Refusal::Older);
        }
        let lost = dc.map_or(0, |d| u32::from(d).saturating_sub(1));
        if dc == Some(0) || dt == Some(0) {
            if let (Some(0), Some(1..), Some(l)) = (dt, dc, self.last.as_mut()) {
                // the same sample under a new counter: the device's clock stood still
                l.counter = stamp.counter;
                self.held = true;
                self.count_gap(lost);
            }
            return self.refuse(Refusal::Repeat);
        }
        self.count_gap(lost);
        let (at_ns, source) = match stamp.sample_time {
            Some(t) => (self.clock_on(t, dt, arrival_ns), TimeSource::SampleTime),
            None => {
                self.clock = None;
                (arrival_ns, TimeSource::Arrival)
            }
        };
        self.last = Some(Last {
            counter: stamp.counter,
            sample_time: stamp.sample_time,
        });
        if stamp.filter_valid() == Some(false) {
            self.invalid_since_ns.get_or_insert(arrival_ns);
            return self.refuse(Refusal::FilterInvalid);
        }
        self.invalid_since_ns = None;
        self.refused_since_taken = 0;
        self.stats.taken += 1;
        Verdict::Taken(Taken {
            at_ns,
            lost,
            source,
        })
    }

    /// Moves the clock to sample time `t` (`dt` ticks after the previous one, if known) that
    /// arrived at `arrival_ns`; returns the sample's host time.
    fn clock_on(&mut self, t: u32, dt: Option<u32>, arrival_ns: u64) -> u64 {
        let next = match (self.clock, dt) {
            (Some(c), Some(d)) => {
                let ticks = c.ticks + u64::from(d);
                let b = bound(ticks, arrival_ns);
                if self.held {
                    self.held = false;
                    self.stats.reanchors += 1;
                    Clock {
                        ticks,
                        offset_ns: b,
                        arrival_ns,
                    }
                } else {
                    let rise = drift_allowance_ns(arrival_ns.saturating_sub(c.arrival_ns));
                    let allowed = c.offset_ns.saturating_add(rise.min(i64::MAX as u64) as i64);
                    Clock {
                        ticks,
                        offset_ns: b.min(allowed),
                        arrival_ns,
                    }
                }
            }
            // the first sample time, or the first after packets without one
            _ => {
                self.held = false;
                let ticks = u64::from(t);
                Clock {
                    ticks,
                    offset_ns: bound(ticks, arrival_ns),
                    arrival_ns,
                }
            }
        };
        self.clock = Some(next);
        host_ns(next.ticks, next.offset_ns)
    }
}
