//! The IMU's freshness against a fake streaming MTi on a pseudo-terminal (tests/imu_support):
//! `Imu` configured as the runner configures it, then read every millisecond as the loop
//! reads it. A stall followed by a burst, a repeated packet, a gap in the counter, a filter
//! that is not valid, a sample clock that stands still, a stream without SampleTimeFine. The
//! fake records when it took every sample, so each reported `Sample::at` is checked against the
//! truth. And the reads allocate nothing through all of that (a counting allocator, counting on
//! the reading thread only).

#[path = "../../tests/support/counting_alloc.rs"]
mod alloc_support;
mod devices_support;
mod imu_support;

use std::cell::Cell;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use imu_support::{FakeImu, Made, Release, FIRST_COUNTER};
use uvms_hil::config::ImuConfig;
use uvms_hil::cycle::Fault;
use uvms_hil::devices::{Imu, Port, Sample};
use uvms_hil::xsens::mtdata2::xdi;

use alloc_support::{COUNT, ON};

/// One test at a time: each is a fake thread and a reader polling every millisecond, on what
/// may be a loaded two-core machine.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The fake's sample period (100 Hz, the default output rate).
const PERIOD: Duration = Duration::from_millis(10);

/// How far a reported sample time may be from the truth: one tick of SampleTimeFine, and the
/// closest a read came to an arrival (the reader polls every millisecond).
const CLOSE: Duration = Duration::from_micros(100 + 3_000);

fn config(setup: &str, max_age_ms: f64, startup_timeout_ms: f64) -> ImuConfig {
    toml::from_str(&format!(
        "setup = \"{setup}\"\noutput_hz = 100\nmax_age_ms = {max_age_ms:?}\nstartup_timeout_ms = {startup_timeout_ms:?}\n"
    ))
    .unwrap()
}

fn imu(fake: &FakeImu, setup: &str, max_age_ms: f64, startup_timeout_ms: f64) -> Imu {
    let port = Port::open("imu", fake.path(), 115_200).unwrap();
    Imu::new(
        port,
        &config(setup, max_age_ms, startup_timeout_ms),
        true,
        true,
    )
}

/// One read as the loop makes it: when it started and ended, what it returned.
struct Read {
    before: Instant,
    after: Instant,
    result: Result<Sample, Fault>,
}

impl Read {
    fn sample(&self) -> Sample {
        match &self.result {
            Ok(s) => *s,
            Err(f) => panic!("{f}"),
        }
    }

    /// The sample's age when the read returned.
    fn age(&self) -> Duration {
        self.after.saturating_duration_since(self.sample().at)
    }
}

/// Reads every millisecond for `d`, at least once.
fn read_for(imu: &mut Imu, d: Duration) -> Vec<Read> {
    let end = Instant::now() + d;
    let mut out = Vec::new();
    loop {
        let before = Instant::now();
        let result = imu.read();
        out.push(Read {
            before,
            after: Instant::now(),
            result,
        });
        if Instant::now() >= end {
            return out;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// `at` against the time the fake took the sample.
fn error(s: &Sample, m: &Made) -> Duration {
    s.at.max(m.taken) - s.at.min(m.taken)
}

fn made(fake: &FakeImu, s: &Sample) -> Made {
    let c = s.counter.expect("a counter");
    fake.get(|st| st.made_with(c)).expect("made by the fake")
}

/// Checks that the read's sample time is close to the truth.
fn assert_close(fake: &FakeImu, r: &Read) {
    let s = r.sample();
    let e = error(&s, &made(fake, &s));
    assert!(e <= CLOSE, "sample {:?}: at is {e:?} off", s.counter);
}

/// Reads until the sample is younger than 20 ms (at most 2 s), each read's time checked.
fn fresh_again(fake: &FakeImu, imu: &mut Imu) {
    let end = Instant::now() + Duration::from_secs(2);
    loop {
        let r = read_for(imu, Duration::from_micros(1)).remove(0);
        assert_close(fake, &r);
        if r.age() < Duration::from_millis(20) {
            return;
        }
        assert!(Instant::now() < end, "never fresh again: {:?}", r.age());
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// A fake and its IMU brought up, read for 300 ms so that the offset has many arrivals (the
/// last 100 ms of them checked).
fn started(max_age_ms: f64) -> (FakeImu, Imu, String) {
    let fake = FakeImu::start(PERIOD);
    let mut imu = imu(&fake, "configure", max_age_ms, 2000.0);
    let line = imu.bring_up().expect("bring-up");
    read_for(&mut imu, Duration::from_millis(200));
    for r in read_for(&mut imu, Duration::from_millis(100)) {
        assert_close(&fake, &r);
    }
    (fake, imu, line)
}

#[test]
fn configure_asks_for_the_stamps_and_the_start_up_line_says_what_is_used() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (fake, imu, line) = started(50.0);
    assert_eq!(
        fake.get(|st| st.config.clone()),
        [
            (xdi::PACKET_COUNTER, 0xFFFF),
            (xdi::SAMPLE_TIME_FINE, 0xFFFF),
            (xdi::EULER_ANGLES, 100),
            (xdi::RATE_OF_TURN, 100),
            (xdi::STATUS_WORD, 0xFFFF)
        ]
    );
    assert!(
        line.contains(": configured (GoToConfig, SetOutputConfiguration: packet counter, SampleTimeFine, orientation 0x2030 and rate of turn 0x8020 at 100 Hz, StatusWord, GoToMeasurement)"),
        "{line}"
    );
    assert!(
        line.ends_with("; repeats and gaps from the packet counter, ages from SampleTimeFine on the host clock, the StatusWord's filter-valid bit honoured"),
        "{line}"
    );
    // the counter and SampleTimeFine both wrapped in those 300 ms, unnoticed
    let s = imu.stats();
    assert!(s.samples >= 20, "{s:?}");
    assert_eq!((s.repeats, s.older, s.gaps, s.lost), (0, 0, 0, 0), "{s:?}");
    assert!(imu.latest().unwrap().counter.unwrap() < FIRST_COUNTER);
    assert!(imu.freshness().offset_ns().is_some(), "no offset estimated");
}

/// The stall of the safety issue: 200 ms without a packet, then the queued samples at a slow
/// line's pace. The next read reports the newest sample that has arrived, with the age it has:
/// about 200 ms, not 0; and so for every sample of the queue until the stream has caught up.
#[test]
fn after_a_stall_the_queued_samples_show_their_true_age() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (fake, mut imu, _) = started(1000.0);
    fake.set(|st| {
        st.stalled = true;
        st.release = Release::Paced(Duration::from_millis(3));
    });
    let during = read_for(&mut imu, Duration::from_millis(200));
    let last = during.last().unwrap();
    assert!(last.age() >= Duration::from_millis(180), "{:?}", last.age());
    let stalled_counter = last.sample().counter;
    fake.set(|st| st.stalled = false);

    let after = read_for(&mut imu, Duration::from_millis(300));
    let first = after
        .iter()
        .find(|r| r.sample().counter != stalled_counter)
        .expect("a sample after the stall");
    let s = first.sample();
    let m = made(&fake, &s);
    assert!(error(&s, &m) <= CLOSE, "at is {:?} off", error(&s, &m));
    let truth = first.after - m.taken;
    assert!(
        truth >= Duration::from_millis(100),
        "the fake queued for {truth:?} only"
    );
    assert!(
        first.age() + CLOSE >= truth,
        "the oldest queued sample passed as {:?} old, it is {truth:?} old",
        first.age()
    );
    // the newest that had arrived when the read began, or a newer one
    let idx = fake.get(|st| st.made.iter().position(|x| *x == m)).unwrap();
    let newest = fake
        .get(|st| st.newest_written_before(first.before))
        .unwrap();
    assert!(idx >= newest, "sample {idx}, {newest} had arrived");
    for r in &after {
        assert_close(&fake, r);
    }
    fresh_again(&fake, &mut imu);
    let st = imu.stats();
    assert_eq!((st.repeats, st.gaps, st.lost), (0, 0, 0), "{st:?}");
}

/// The same with `imu.max_age_ms` = 50: the queued samples are too old, so the reads after
/// the stall are faults until the stream has caught up.
#[test]
fn the_queued_samples_of_a_stall_are_too_old() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (fake, mut imu, _) = started(50.0);
    fake.set(|st| {
        st.stalled = true;
        st.release = Release::Paced(Duration::from_millis(3));
    });
    std::thread::sleep(Duration::from_millis(200));
    let before = fake.get(|st| st.written.len());
    fake.set(|st| st.stalled = false);
    // wait for the first queued packets to be on their way
    while fake.get(|st| st.written.len()) < before + 2 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let r = imu.read();
    let f = r.expect_err("a 200 ms old sample is no fresh sample");
    let label = format!("imu {}", fake.path().display());
    assert_eq!(f.device, label);
    assert!(f.what.starts_with("no sample for "), "{f}");
    assert!(f.what.ends_with(" ms (limit imu.max_age_ms = 50)"), "{f}");
    let age: f64 = f.what["no sample for ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(age >= 100.0, "{f}");
    // caught up: fresh again
    let end = Instant::now() + Duration::from_secs(2);
    while imu.read().is_err() {
        assert!(Instant::now() < end, "never fresh again");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// A stall whose queue leaves in one write, half a period after its newest sample: the next
/// read has the newest of the burst (the others passed over), with its age.
#[test]
fn a_burst_gives_its_newest_sample_with_its_age() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (fake, mut imu, _) = started(1000.0);
    fake.set(|st| {
        st.stalled = true;
        st.release = Release::AtOnce;
    });
    std::thread::sleep(Duration::from_millis(200));
    let superseded = imu.stats().superseded;
    // release 5 ms after the newest sample made (the next comes 10 ms after it)
    let newest = loop {
        let m = fake.get(|st| *st.made.last().unwrap());
        if m.taken.elapsed() < Duration::from_millis(2) {
            break m;
        }
        std::thread::sleep(Duration::from_micros(200));
    };
    std::thread::sleep(Duration::from_millis(5).saturating_sub(newest.taken.elapsed()));
    let held = fake.get(|st| st.made.len() - st.written.len()) as u64;
    let idx = fake
        .get(|st| st.made.iter().position(|x| *x == newest))
        .unwrap();
    fake.set(|st| st.stalled = false);
    while !fake.get(|st| st.written.iter().any(|w| w.0 == idx)) {
        std::thread::sleep(Duration::from_micros(200));
    }
    // the pty hands the bytes on a little later: the first read that has them
    let stalled_counter = imu.latest().unwrap().counter;
    let end = Instant::now() + Duration::from_millis(50);
    let r = loop {
        let r = read_for(&mut imu, Duration::from_micros(1)).remove(0);
        if r.sample().counter != stalled_counter {
            break r;
        }
        assert!(Instant::now() < end, "the burst never came");
    };
    let s = r.sample();
    let m = made(&fake, &s);
    // the burst's newest (or, on a slow machine, a sample made after it)
    let got = fake.get(|st| st.made.iter().position(|x| *x == m)).unwrap();
    assert!(got >= idx, "sample {got}, the burst's newest is {idx}");
    assert!(error(&s, &m) <= CLOSE, "at is {:?} off", error(&s, &m));
    if got == idx {
        assert!(r.age() >= Duration::from_millis(5), "{:?}", r.age());
    }
    assert!(
        imu.stats().superseded >= superseded + held - 1,
        "{:?}, {held} held",
        imu.stats()
    );
}

#[test]
fn a_repeated_packet_is_refused() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (fake, mut imu, _) = started(50.0);
    let before = imu.stats();
    fake.set(|st| st.repeat_next = 1);
    let reads = read_for(&mut imu, Duration::from_millis(100));
    let after = imu.stats();
    assert_eq!(after.repeats, before.repeats + 1, "{after:?}");
    assert_eq!(fake.get(|st| st.repeat_next), 0, "the fake sent it");
    // every packet but the copy is a sample, and every read is fresh
    assert_eq!(
        (after.packets - before.packets) - (after.samples - before.samples),
        1,
        "{after:?}"
    );
    for r in &reads {
        assert_close(&fake, r);
    }
}

#[test]
fn a_gap_is_counted() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (fake, mut imu, _) = started(50.0);
    let c0 = imu.latest().unwrap().counter.unwrap();
    fake.set(|st| st.skip_next = 3);
    let reads = read_for(&mut imu, Duration::from_millis(100));
    let st = imu.stats();
    assert_eq!((st.gaps, st.lost, st.repeats), (1, 3, 0), "{st:?}");
    // the stream goes on after the gap, every read fresh
    for r in &reads {
        assert_close(&fake, r);
    }
    let c = imu.latest().unwrap().counter.unwrap();
    assert!(c.wrapping_sub(c0) >= 5, "{c0} then {c}");
}

/// The filter not valid for less than `imu.max_age_ms`: the latest valid sample serves. For
/// longer: a fault that names the IMU and says the filter is not valid.
#[test]
fn filter_invalid_for_longer_than_max_age_is_a_fault() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (fake, mut imu, _) = started(100.0);
    fake.set(|st| st.filter_valid = false);
    let short = read_for(&mut imu, Duration::from_millis(40));
    fake.set(|st| st.filter_valid = true);
    let valid = read_for(&mut imu, Duration::from_millis(60));
    for r in short.iter().chain(&valid) {
        let s = r.sample();
        assert!(made(&fake, &s).filter_valid, "an invalid sample was used");
    }
    assert!(valid.last().unwrap().age() < Duration::from_millis(40));
    let refused = imu.stats().filter_invalid;
    assert!(refused >= 2, "{:?}", imu.stats());

    fake.set(|st| st.filter_valid = false);
    let end = Instant::now() + Duration::from_millis(1000);
    let fault = loop {
        match imu.read() {
            Ok(s) => assert!(made(&fake, &s).filter_valid),
            Err(f) => break f,
        }
        assert!(Instant::now() < end, "no fault");
        std::thread::sleep(Duration::from_millis(1));
    };
    let at = Instant::now();
    let latest_valid = fake.get(|st| st.made.iter().rev().find(|m| m.filter_valid).unwrap().taken);
    assert_eq!(fault.device, format!("imu {}", fake.path().display()));
    assert!(
        fault
            .what
            .starts_with("the orientation filter is not valid (StatusWord bit 1 clear) for "),
        "{fault}"
    );
    assert!(
        fault.what.ends_with(" ms old (limit imu.max_age_ms = 100)"),
        "{fault}"
    );
    // when the latest valid sample became older than max_age
    let age = at - latest_valid;
    assert!(age + CLOSE >= Duration::from_millis(100), "{age:?}");
    assert!(age <= Duration::from_millis(150), "{age:?}");
}

#[test]
fn start_up_waits_for_the_filter() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let fake = FakeImu::start(PERIOD);
    fake.set(|st| st.filter_valid = false);
    let mut imu = imu(&fake, "configure", 50.0, 2000.0);
    let t0 = Instant::now();
    let valid_at = std::thread::scope(|s| {
        let h = s.spawn(|| {
            std::thread::sleep(Duration::from_millis(300));
            fake.set(|st| st.filter_valid = true);
            Instant::now()
        });
        let line = imu.bring_up().expect("bring-up");
        assert!(line.contains("filter-valid bit honoured"), "{line}");
        h.join().unwrap()
    });
    assert!(t0.elapsed() >= Duration::from_millis(300));
    let first = imu.latest().unwrap();
    let m = made(&fake, &first);
    assert!(m.filter_valid && m.taken >= valid_at - PERIOD, "{m:?}");
    assert!(imu.stats().filter_invalid >= 5, "{:?}", imu.stats());
    imu.read().expect("fresh");
}

#[test]
fn start_up_refuses_a_filter_that_never_becomes_valid() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let fake = FakeImu::start(PERIOD);
    fake.set(|st| st.filter_valid = false);
    let mut imu = imu(&fake, "configure", 50.0, 500.0);
    let f = imu.bring_up().expect_err("never valid");
    assert_eq!(f.device, format!("imu {}", fake.path().display()));
    assert!(
        f.what.starts_with(
            "no sample with the orientation filter valid within 500 ms (imu.startup_timeout_ms): "
        ),
        "{f}"
    );
    assert!(
        f.what.ends_with(" packets had StatusWord bit 1 clear"),
        "{f}"
    );
}

/// The sample clock stands still while packets keep coming (the twin in lock-step, its plant
/// waiting): the packets repeat a sample and are refused, the sample ages; when the clock runs
/// again the offset starts afresh and the samples are fresh at once.
#[test]
fn a_clock_that_stands_still_then_runs_again() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (fake, mut imu, _) = started(1000.0);
    let before = imu.stats();
    fake.set(|st| st.clock_held = true);
    let held = read_for(&mut imu, Duration::from_millis(150));
    assert!(held.last().unwrap().age() >= Duration::from_millis(130));
    fake.set(|st| st.clock_held = false);
    fresh_again(&fake, &mut imu);
    let st = imu.stats();
    assert!(st.repeats >= before.repeats + 12, "{st:?}");
    assert_eq!((st.gaps, st.lost, st.reanchors), (0, 0, 1), "{st:?}");
}

/// Without SampleTimeFine a sample's time is when it was read, and the start-up line says so;
/// the packet counter still finds repeats.
#[test]
fn without_sample_time_the_age_is_the_time_of_reading() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let fake = FakeImu::start(PERIOD);
    fake.set(|st| {
        st.send_sample_time = false;
        st.send_status = false;
    });
    let mut imu = imu(&fake, "verify", 1000.0, 2000.0);
    let line = imu.bring_up().expect("bring-up");
    assert!(
        line.ends_with("; repeats and gaps from the packet counter, no SampleTimeFine: a sample's age is the time since it was read, no StatusWord: the filter-valid bit is not checked"),
        "{line}"
    );
    fake.set(|st| {
        st.stalled = true;
        st.release = Release::Paced(Duration::from_millis(3));
    });
    let stalled_counter = read_for(&mut imu, Duration::from_millis(200))
        .last()
        .unwrap()
        .sample()
        .counter;
    fake.set(|st| st.stalled = false);
    let reads = read_for(&mut imu, Duration::from_millis(100));
    let r = reads
        .iter()
        .find(|r| r.sample().counter != stalled_counter)
        .expect("a sample after the stall");
    // the oldest queued sample, read now: it passes as new (what SampleTimeFine is for)
    let truth = r.after - made(&fake, &r.sample()).taken;
    assert!(
        truth >= Duration::from_millis(100),
        "the fake queued for {truth:?} only"
    );
    assert!(r.age() <= Duration::from_millis(20), "{:?}", r.age());
    // the packet counter alone still finds a repeat
    fake.set(|st| st.repeat_next = 1);
    read_for(&mut imu, Duration::from_millis(50));
    assert_eq!(imu.stats().repeats, 1, "{:?}", imu.stats());
    assert_eq!(imu.freshness().offset_ns(), None);
}

/// Reads through a repeat, a gap, a short spell of filter-invalid packets, a clock that stands
/// still, a stall and its burst: no allocation (a fault's message would allocate; there is none).
#[test]
fn the_reads_allocate_nothing() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (fake, mut imu, _) = started(1000.0);
    let before = imu.stats();
    let mut reads = 0u64;
    let mut phase = |imu: &mut Imu, ms: u64| {
        let end = Instant::now() + Duration::from_millis(ms);
        ON.with(|o| o.set(true));
        while Instant::now() < end {
            let ok = imu.read().is_ok();
            reads += u64::from(ok);
            std::thread::sleep(Duration::from_millis(1));
        }
        ON.with(|o| o.set(false));
    };
    // the counter counts
    ON.with(|o| o.set(true));
    drop(std::hint::black_box(vec![1u8; 10]));
    ON.with(|o| o.set(false));
    assert!(COUNT.with(Cell::get) > 0);
    COUNT.with(|c| c.set(0));
    fake.set(|st| {
        st.repeat_next = 1;
        st.skip_next = 2;
    });
    phase(&mut imu, 60);
    fake.set(|st| st.filter_valid = false);
    phase(&mut imu, 40);
    fake.set(|st| {
        st.filter_valid = true;
        st.clock_held = true;
    });
    phase(&mut imu, 40);
    fake.set(|st| {
        st.clock_held = false;
        st.stalled = true;
    });
    phase(&mut imu, 100);
    fake.set(|st| st.stalled = false);
    phase(&mut imu, 60);
    assert_eq!(COUNT.with(Cell::get), 0, "allocations in {reads} reads");
    let st = imu.stats();
    assert!(
        st.repeats > before.repeats && st.gaps > before.gaps,
        "{st:?}"
    );
    assert!(st.filter_invalid > before.filter_invalid && st.reanchors > before.reanchors);
    assert!(st.superseded > before.superseded, "{st:?}");
    assert!(reads > 200, "{reads} reads");
}
