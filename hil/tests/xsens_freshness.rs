//! The freshness monitor against a simulated device: samples taken at known host times,
//! stamped as an MTi stamps them (PacketCounter, SampleTimeFine in 10 kHz ticks, StatusWord),
//! delivered after chosen latencies, repeated, dropped, held back by a stall and released in a
//! burst or at a slow line's pace. Both counters start anywhere, near their wrap included.

use proptest::prelude::*;
use uvms_hil::xsens::freshness::{
    drift_allowance_ns, Freshness, Refusal, Stamp, Taken, TimeSource, Verdict, DRIFT_PPM, TICK_NS,
};
use uvms_hil::xsens::mtdata2::{self, status, xdi, MtData2Writer};

const MS: u64 = 1_000_000;

/// One sample as the simulated device made it and the host received it.
#[derive(Clone, Copy, Debug)]
struct Packet {
    stamp: Stamp,
    /// When the sample was taken, on the host clock \[ns\].
    taken: u64,
    /// When it arrived \[ns\].
    arrival: u64,
}

/// A device whose clock starts at `base` ticks when the host clock reads `t0`, sampling every
/// `period` ns, its counter starting at `c0`, its clock running `ppm` fast (negative: slow).
#[derive(Clone, Copy, Debug)]
struct Device {
    c0: u16,
    base: u32,
    t0: u64,
    period: u64,
    ppm: i64,
}

impl Device {
    /// Sample `i`, with every stamp, the filter valid.
    fn sample(&self, i: u64) -> (Stamp, u64) {
        let taken = self.t0 + i * self.period;
        let elapsed = (taken - self.t0) as i128;
        let device_elapsed = elapsed + elapsed * i128::from(self.ppm) / 1_000_000;
        let ticks = (device_elapsed / i128::from(TICK_NS)) as u64;
        let stamp = Stamp {
            counter: Some(self.c0.wrapping_add(i as u16)),
            sample_time: Some(self.base.wrapping_add(ticks as u32)),
            status_word: Some(status::SELF_TEST | status::FILTER_VALID),
        };
        (stamp, taken)
    }

    fn packet(&self, i: u64, latency: u64) -> Packet {
        let (stamp, taken) = self.sample(i);
        Packet {
            stamp,
            taken,
            arrival: taken + latency,
        }
    }
}

/// `packets` as a serial line delivers them: in order, none before the one ahead of it.
fn in_order(packets: impl Iterator<Item = Packet>) -> Vec<Packet> {
    let mut out: Vec<Packet> = Vec::new();
    for mut p in packets {
        if let Some(q) = out.last() {
            p.arrival = p.arrival.max(q.arrival);
        }
        out.push(p);
    }
    out
}

fn device() -> impl Strategy<Value = Device> {
    let c0 = prop_oneof![any::<u16>(), (u16::MAX - 40)..=u16::MAX];
    let base = prop_oneof![any::<u32>(), (u32::MAX - 20_000)..=u32::MAX];
    (c0, base, 0u64..10_000 * MS, 1u64..=20).prop_map(|(c0, base, t0, p)| Device {
        c0,
        base,
        t0,
        period: p * MS,
        ppm: 0,
    })
}

fn taken(v: Verdict) -> Taken {
    match v {
        Verdict::Taken(t) => t,
        Verdict::Refused(r) => panic!("refused: {r}"),
    }
}

/// The most a taken sample's host time may lie after its true time: the closest any earlier
/// arrival came to its own sample, one tick of resolution, and the drift allowance since then.
fn late_bound(history: &[Packet], p: &Packet) -> u64 {
    history
        .iter()
        .chain(std::iter::once(p))
        .map(|h| h.arrival - h.taken + TICK_NS + drift_allowance_ns(p.arrival - h.arrival))
        .min()
        .unwrap()
}

/// Feeds `packets` in order; checks every taken sample's host time against its true time.
fn feed_and_check(packets: &[Packet]) -> Result<(Freshness, Vec<Taken>), TestCaseError> {
    let mut f = Freshness::new();
    let mut out = Vec::new();
    for (k, p) in packets.iter().enumerate() {
        let t = match f.on_packet(p.stamp, p.arrival) {
            Verdict::Taken(t) => t,
            Verdict::Refused(r) => return Err(TestCaseError::fail(format!("packet {k}: {r}"))),
        };
        prop_assert_eq!(t.source, TimeSource::SampleTime);
        prop_assert!(t.at_ns <= p.arrival, "packet {}: after its arrival", k);
        prop_assert!(
            t.at_ns + TICK_NS >= p.taken,
            "packet {}: {} ns before it was taken",
            k,
            p.taken - t.at_ns
        );
        let late = t.at_ns.saturating_sub(p.taken);
        let bound = late_bound(&packets[..k], p);
        prop_assert!(
            late <= bound,
            "packet {}: {} ns late, bound {}",
            k,
            late,
            bound
        );
        out.push(t);
    }
    Ok((f, out))
}

proptest! {
    /// In order, any latencies: every packet taken, no gap, each host time within a tick of
    /// the truth plus the closest arrival seen; through both counters' wrap.
    #[test]
    fn in_order_every_packet_taken_at_its_time(
        dev in device(),
        latencies in prop::collection::vec(prop_oneof![Just(0u64), 0u64..3 * MS], 1..300),
    ) {
        let packets = in_order(latencies.iter().enumerate().map(|(i, &l)| dev.packet(i as u64, l)));
        let (f, out) = feed_and_check(&packets)?;
        prop_assert!(out.iter().all(|t| t.lost == 0));
        let s = f.stats();
        prop_assert_eq!(s.taken, packets.len() as u64);
        prop_assert_eq!((s.repeats, s.older, s.gaps, s.lost, s.reanchors), (0, 0, 0, 0, 0));
    }

    /// With a zero-latency first packet and prompt ones after, the ages are right to within a
    /// tick (and the drift allowance, 1 µs per ms).
    #[test]
    fn prompt_arrivals_give_ages_within_a_tick(dev in device(), n in 1u64..200) {
        let packets: Vec<Packet> = (0..n).map(|i| dev.packet(i, 0)).collect();
        let (_, out) = feed_and_check(&packets)?;
        for (p, t) in packets.iter().zip(&out) {
            prop_assert!(t.at_ns.abs_diff(p.taken) <= TICK_NS);
        }
    }

    /// A duplicated packet (the same counter and sample time) is refused and counted; the
    /// stream around it is unaffected.
    #[test]
    fn repeats_are_refused_and_counted(
        dev in device(),
        n in 2u64..100,
        dups in prop::collection::btree_set(0u64..100, 1..10),
        delay in 0u64..5 * MS,
    ) {
        let mut f = Freshness::new();
        let mut expected = 0;
        for i in 0..n {
            let p = dev.packet(i, 0);
            let t = taken(f.on_packet(p.stamp, p.arrival));
            prop_assert_eq!(t.lost, 0);
            prop_assert!(t.at_ns.abs_diff(p.taken) <= TICK_NS);
            if dups.contains(&i) {
                expected += 1;
                prop_assert_eq!(
                    f.on_packet(p.stamp, p.arrival + delay),
                    Verdict::Refused(Refusal::Repeat)
                );
                prop_assert_eq!(f.refused_since_taken(), 1);
            }
        }
        let s = f.stats();
        prop_assert_eq!((s.taken, s.repeats, s.gaps, s.reanchors), (n, expected, 0, 0));
    }

    /// Packets dropped on the way: each run of missing counters is one gap of its length, and
    /// the packet after it is taken.
    #[test]
    fn gaps_are_counted(
        dev in device(),
        n in 2u64..300,
        dropped in prop::collection::btree_set(1u64..300, 0..40),
    ) {
        let mut f = Freshness::new();
        let (mut gaps, mut lost, mut run) = (0u64, 0u64, 0u32);
        for i in 0..n {
            if dropped.contains(&i) {
                run += 1;
                continue;
            }
            let p = dev.packet(i, 0);
            let t = taken(f.on_packet(p.stamp, p.arrival));
            prop_assert_eq!(t.lost, run);
            if run > 0 {
                gaps += 1;
                lost += u64::from(run);
            }
            run = 0;
        }
        let s = f.stats();
        prop_assert_eq!((s.gaps, s.lost), (gaps, lost));
    }

    /// A stall holds the samples back; they come in one burst or at a slow line's pace. Each
    /// is taken with its own time, so the oldest of the burst shows the stall as its age, not
    /// zero; and the stream after it is fresh again.
    #[test]
    fn a_stall_then_a_burst_shows_true_ages(
        dev in device(),
        before in 1u64..50,
        stall_ms in 20u64..500,
        pace_us in prop_oneof![Just(0u64), 10u64..5_000],
        after in 1u64..50,
    ) {
        let stall = stall_ms * MS;
        let held = stall / dev.period;
        let mut packets: Vec<Packet> = (0..before).map(|i| dev.packet(i, 0)).collect();
        let released = dev.packet(before, 0).taken + stall;
        for k in 0..held {
            let (stamp, taken) = dev.sample(before + k);
            packets.push(Packet { stamp, taken, arrival: released + k * pace_us * 1_000 });
        }
        let resume = packets.last().unwrap().arrival;
        for k in 0..after {
            let i = before + held + k;
            let (stamp, taken) = dev.sample(i);
            packets.push(Packet { stamp, taken, arrival: taken.max(resume) });
        }
        let (_, out) = feed_and_check(&packets)?;
        let first = before as usize;
        if held > 0 {
            // the oldest of the burst: its age when it arrived is the stall, give or take a tick
            let p = &packets[first];
            let age = p.arrival - out[first].at_ns;
            let allowance = TICK_NS + drift_allowance_ns(p.arrival - packets[first - 1].arrival);
            prop_assert!(age + allowance >= p.arrival - p.taken, "age {} ns", age);
            prop_assert!(age >= stall / 2, "the oldest queued sample passed as {} ns old", age);
        }
    }

    /// Device clocks within ±500 ppm of the host's: the estimate follows, so a sample's host
    /// time stays within a tick of the truth plus the closest arrival seen, that arrival's
    /// drift allowance and the device's own drift since it.
    #[test]
    fn drift_is_followed(
        dev in device(),
        ppm in -500i64..=500,
        fractions in prop::collection::vec(prop_oneof![Just(0.0f64), 0.0f64..1.0], 100..1500),
    ) {
        let dev = Device { ppm, ..dev };
        let mut f = Freshness::new();
        // latencies under a period: the packets arrive in order
        let packets: Vec<Packet> = fractions
            .iter()
            .enumerate()
            .map(|(i, &x)| dev.packet(i as u64, (x * dev.period as f64) as u64))
            .collect();
        let fast = ppm.max(0) as u64;
        for (i, p) in packets.iter().enumerate() {
            let t = taken(f.on_packet(p.stamp, p.arrival));
            prop_assert_eq!(t.source, TimeSource::SampleTime);
            prop_assert!(t.at_ns <= p.arrival);
            prop_assert!(t.at_ns + 2 * TICK_NS >= p.taken, "packet {}: early by {}", i, p.taken - t.at_ns);
            let bound = packets[..=i]
                .iter()
                .map(|q| {
                    q.arrival - q.taken
                        + 2 * TICK_NS
                        + drift_allowance_ns(p.arrival - q.arrival)
                        + (p.taken - q.taken) * fast / 1_000_000
                })
                .min()
                .unwrap();
            let late = t.at_ns.saturating_sub(p.taken);
            prop_assert!(late <= bound, "packet {}: late by {}, bound {}", i, late, bound);
        }
    }

    /// A counter or a sample time that goes backwards is refused as older; the stream then
    /// goes on from the newest packet.
    #[test]
    fn older_packets_are_refused(dev in device(), n in 3u64..100, back in 1u64..3) {
        let mut f = Freshness::new();
        for i in 0..n {
            let p = dev.packet(i, 0);
            taken(f.on_packet(p.stamp, p.arrival));
        }
        let now = dev.packet(n, 0).arrival;
        let old = dev.packet(n - 1 - back.min(n - 1), 0);
        prop_assert_eq!(f.on_packet(old.stamp, now), Verdict::Refused(Refusal::Older));
        // the counter moves on but the time goes back: refused too
        let (mut s, _) = dev.sample(n);
        s.sample_time = old.stamp.sample_time;
        prop_assert_eq!(f.on_packet(s, now), Verdict::Refused(Refusal::Older));
        let next = dev.packet(n, 0);
        prop_assert_eq!(taken(f.on_packet(next.stamp, next.arrival)).lost, 0);
        prop_assert_eq!(f.stats().older, 2);
    }

    /// Filter Valid clear: refused, the first such arrival kept until a valid packet comes;
    /// the sequence goes on through them (no false gap).
    #[test]
    fn filter_invalid_packets_are_refused(
        dev in device(),
        valid_before in 1u64..20,
        invalid in 1u64..20,
    ) {
        let mut f = Freshness::new();
        let mut i = 0;
        for _ in 0..valid_before {
            let p = dev.packet(i, 0);
            taken(f.on_packet(p.stamp, p.arrival));
            i += 1;
        }
        let first_invalid = dev.packet(i, 0).arrival;
        for _ in 0..invalid {
            let mut p = dev.packet(i, 0);
            p.stamp.status_word = Some(status::SELF_TEST);
            prop_assert_eq!(f.on_packet(p.stamp, p.arrival), Verdict::Refused(Refusal::FilterInvalid));
            prop_assert_eq!(f.invalid_since_ns(), Some(first_invalid));
            prop_assert_eq!(f.refused_since_taken(), 0);
            i += 1;
        }
        let p = dev.packet(i, 0);
        let t = taken(f.on_packet(p.stamp, p.arrival));
        prop_assert_eq!(t.lost, 0);
        prop_assert!(t.at_ns.abs_diff(p.taken) <= TICK_NS);
        prop_assert_eq!(f.invalid_since_ns(), None);
        let s = f.stats();
        prop_assert_eq!((s.filter_invalid, s.gaps), (invalid, 0));
    }

    /// The device's clock stands still while packets keep coming (the twin in lock-step, its
    /// plant waiting): those repeat a sample and are refused; when the clock moves again the
    /// offset starts afresh from that packet, with no gap counted.
    #[test]
    fn a_held_clock_is_refused_then_reanchored(
        dev in device(),
        before in 1u64..20,
        held in 1u64..100,
        hold_ms in 1u64..2_000,
    ) {
        let mut f = Freshness::new();
        for i in 0..before {
            let p = dev.packet(i, 0);
            taken(f.on_packet(p.stamp, p.arrival));
        }
        let last = dev.packet(before - 1, 0);
        for k in 1..=held {
            let stamp = Stamp {
                counter: Some(dev.c0.wrapping_add((before - 1 + k) as u16)),
                ..last.stamp
            };
            let arrival = last.arrival + k * hold_ms * MS / held;
            prop_assert_eq!(f.on_packet(stamp, arrival), Verdict::Refused(Refusal::Repeat));
        }
        // the clock moves on by one period, the counter by one, long after
        let (mut stamp, _) = dev.sample(before);
        stamp.counter = Some(dev.c0.wrapping_add((before + held) as u16));
        let arrival = last.arrival + hold_ms * MS + dev.period;
        let t = taken(f.on_packet(stamp, arrival));
        prop_assert_eq!(t.at_ns, arrival);
        prop_assert_eq!(t.lost, 0);
        let s = f.stats();
        prop_assert_eq!((s.repeats, s.gaps, s.reanchors), (held, 0, 1));
    }
}

#[test]
fn without_sample_time_a_packet_is_timed_by_its_arrival() {
    let mut f = Freshness::new();
    let stamp = |c| Stamp {
        counter: Some(c),
        ..Stamp::default()
    };
    let t = taken(f.on_packet(stamp(65_535), 5 * MS));
    assert_eq!(
        (t.at_ns, t.source, t.lost),
        (5 * MS, TimeSource::Arrival, 0)
    );
    assert_eq!(
        f.on_packet(stamp(65_535), 6 * MS),
        Verdict::Refused(Refusal::Repeat)
    );
    let t = taken(f.on_packet(stamp(2), 9 * MS));
    assert_eq!(
        (t.at_ns, t.lost),
        (9 * MS, 2),
        "65535 → 2 wraps past 0 and 1"
    );
    assert_eq!(f.offset_ns(), None);
}

#[test]
fn without_a_counter_the_sample_time_orders_the_packets() {
    let mut f = Freshness::new();
    let stamp = |t| Stamp {
        sample_time: Some(t),
        ..Stamp::default()
    };
    taken(f.on_packet(stamp(u32::MAX), 10 * MS));
    assert_eq!(
        f.on_packet(stamp(u32::MAX), 11 * MS),
        Verdict::Refused(Refusal::Repeat)
    );
    assert_eq!(
        f.on_packet(stamp(u32::MAX - 1), 11 * MS),
        Verdict::Refused(Refusal::Older)
    );
    // one tick later across the wrap, arriving 10 ms later: 100 µs later on the host clock,
    // and the drift allowance of those 10 ms
    let t = taken(f.on_packet(stamp(0), 20 * MS));
    assert_eq!(t.at_ns, 10 * MS + TICK_NS + drift_allowance_ns(10 * MS));
    assert_eq!(
        f.stats().reanchors,
        0,
        "a repeat without a counter is not a held clock"
    );
}

#[test]
fn neither_stamp_takes_every_packet_at_its_arrival() {
    let mut f = Freshness::new();
    for k in 1..5 {
        let t = taken(f.on_packet(Stamp::default(), k * MS));
        assert_eq!(t.at_ns, k * MS);
    }
}

#[test]
fn the_offset_rises_no_faster_than_the_drift_allowance() {
    let mut f = Freshness::new();
    let stamp = |c: u16, t: u32| Stamp {
        counter: Some(c),
        sample_time: Some(t),
        status_word: None,
    };
    // taken at 0, arrived at once
    taken(f.on_packet(stamp(0, 0), 0));
    // one second later by both clocks, but arriving 50 ms late: 1 ms of it is drift allowed
    let t = taken(f.on_packet(stamp(1, 10_000), 1_050 * MS));
    assert_eq!(t.at_ns, 1_000 * MS + drift_allowance_ns(1_050 * MS));
    assert_eq!(drift_allowance_ns(1_000 * MS), DRIFT_PPM * 1_000);
    // a packet that arrives sooner than the estimate allows pulls it down at once
    let t = taken(f.on_packet(stamp(2, 20_000), 1_999 * MS));
    assert_eq!(t.at_ns, 1_999 * MS);
    assert_eq!(f.offset_ns(), Some(-(MS as i64)));
}

#[test]
fn reset_forgets_the_stream_and_keeps_the_counters() {
    let mut f = Freshness::new();
    let s = Stamp {
        counter: Some(7),
        sample_time: Some(70),
        status_word: None,
    };
    taken(f.on_packet(s, MS));
    assert_eq!(f.on_packet(s, MS), Verdict::Refused(Refusal::Repeat));
    f.reset();
    assert_eq!(f.offset_ns(), None);
    taken(f.on_packet(s, 2 * MS));
    assert_eq!((f.stats().taken, f.stats().repeats), (2, 1));
}

#[test]
fn the_stamps_come_from_the_packet() {
    let mut w = MtData2Writer::new();
    w.u16(xdi::PACKET_COUNTER, 0xDFC5).unwrap();
    w.u32(xdi::SAMPLE_TIME_FINE, 24_455_074).unwrap();
    w.u32(xdi::STATUS_WORD, status::SELF_TEST).unwrap();
    let p = mtdata2::parse(w.payload()).unwrap();
    let s = Stamp::of(&p);
    assert_eq!(s.counter, Some(0xDFC5));
    assert_eq!(s.sample_time, Some(24_455_074));
    assert_eq!(s.filter_valid(), Some(false));
    assert_eq!(Stamp::default().filter_valid(), None);
    assert_eq!(
        Refusal::FilterInvalid.to_string(),
        "the orientation filter is not valid (StatusWord bit 1 clear)"
    );
}
