//! The testbed's start-up and cycle over pseudo-terminals, against a fake servo bus and a fake
//! IMU that log every packet they receive: the order (nothing moves before `enable`: no Torque
//! Enable, no Goal Position), exactly one Sync Read and one Sync Write per cycle, the stops, the
//! IMU configured or verified, and the same through the loop with the controller FMU.

mod devices_support;

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use devices_support::{capture, Event, Rig, Setup};
use uvms_hil::config::OnFault;
use uvms_hil::cycle::{
    self, Command, ControllerIo, Devices, Ending, Live, LoopSpec, Reading, StopPlan,
};
use uvms_hil::devices::Testbed;
use uvms_hil::fmu_host::Fmu;

const SETTLE: Duration = Duration::from_millis(100);

fn command(q: [f64; 3]) -> Command {
    let mut c = Command::default();
    c.q[..3].copy_from_slice(&q);
    c
}

fn counts(log: &[Event]) -> (usize, usize) {
    let reads = log
        .iter()
        .filter(|e| matches!(e, Event::SyncRead { addr: 224, .. }))
        .count();
    let writes = log.iter().filter(|e| e.is_goal_write()).count();
    (reads, writes)
}

fn start_up_then_cycles(read: &'static str) {
    let rig = Rig::new();
    let setup = Setup {
        read,
        ..Setup::default()
    };
    let config = rig.config(&setup);
    let (report, lines) = capture();
    let mut tb = Testbed::open(&config, report).expect("open");
    assert!(
        rig.bus.log_after(SETTLE).is_empty(),
        "open sends nothing on the bus"
    );

    let first = tb.start().expect("start");
    let log = rig.bus.log_after(SETTLE);
    // every servo pinged, Return Delay Time 250 -> 0 written (EEPROM, torque off), one read
    for id in 1..=3u8 {
        assert!(log.contains(&Event::Ping(id)), "{log:?}");
        assert!(
            log.contains(&Event::Read {
                id,
                addr: 70,
                len: 1
            }),
            "Hardware Error Status read: {log:?}"
        );
        assert!(log.contains(&Event::Write {
            id,
            addr: 9,
            data: vec![0]
        }));
    }
    let (reads, writes) = counts(&log);
    assert_eq!((reads, writes), (1, 0), "one Sync Read, no goal: {log:?}");
    assert!(
        !log.iter().any(|e| e.is_torque_on()),
        "no torque before enable: {log:?}"
    );
    let fast = read == "fast_sync";
    assert!(log
        .iter()
        .any(|e| matches!(e, Event::SyncRead { fast: f, .. } if *f == fast)));
    // the first reading: 2048 ticks is 0 rad; the IMU's pitch mapped nose-up positive
    assert_eq!(&first.q[..3], &[0.0; 3]);
    assert!((first.pitch - 0.05).abs() < 1e-6, "{}", first.pitch);
    assert!(
        (first.pitch_rate + 0.01).abs() < 1e-6,
        "{}",
        first.pitch_rate
    );
    {
        let imu = rig.imu.state.lock().unwrap();
        assert_eq!(
            imu.received[..],
            [0x30, 0xC0, 0x10],
            "GoToConfig, SetOutputConfiguration, GoToMeasurement"
        );
        // the packet counter, SampleTimeFine, orientation, rate of turn, StatusWord
        assert_eq!(
            imu.config,
            [
                (0x1020, 0xFFFF),
                (0x1060, 0xFFFF),
                (0x2030, 100),
                (0x8020, 100),
                (0xE020, 0xFFFF)
            ]
        );
    }
    let text = lines.lock().unwrap().join("\n");
    assert!(text.contains("not a USB-serial adapter"), "{text}");
    assert!(text.contains("bus budget"), "{text}");
    assert!(text.contains(": configured ("), "{text}");

    // enable: the first goals, then torque on, and nothing else
    let n0 = log.len();
    tb.enable(&command([0.1, -0.2, 0.3])).expect("enable");
    let log = rig.bus.log_after(SETTLE);
    let after = &log[n0..];
    let goal_at = after.iter().position(Event::is_goal_write).expect("goal");
    let torque_at = after.iter().position(Event::is_torque_on).expect("torque");
    assert!(goal_at < torque_at, "the goal before the torque: {after:?}");
    assert_eq!(after.iter().filter(|e| e.is_torque_on()).count(), 3);
    assert_eq!(
        rig.bus.goals(),
        [(1, 2048 + 65), (2, 2048 - 130), (3, 2048 + 196)],
        "0.1 rad = 65 ticks"
    );

    // cycles: exactly one Sync Read and one Sync Write each, nothing else
    let n1 = log.len();
    let mut r = Reading::default();
    for k in 0..20 {
        let missed = tb.bus().stats().missed;
        tb.read(k as f64 * 0.05, &mut r).expect("read");
        // (a reply late on a loaded machine keeps the last position: check the fresh ones)
        if tb.bus().stats().missed == missed {
            assert!((r.q[0] - 0.1).abs() < 2e-3, "{:?}", r.q);
        }
        tb.write(
            k as f64 * 0.05,
            0.05,
            &command([0.1, -0.2, 0.3 + 0.01 * k as f64]),
        )
        .expect("write");
    }
    let log = rig.bus.log_after(SETTLE);
    let cycles = &log[n1..];
    assert_eq!(cycles.len(), 40, "{cycles:?}");
    for pair in cycles.chunks(2) {
        assert!(
            matches!(
                pair[0],
                Event::SyncRead {
                    addr: 224,
                    len: 9,
                    ..
                }
            ),
            "{pair:?}"
        );
        assert!(pair[1].is_goal_write(), "{pair:?}");
    }
    let stats = tb.bus().stats();
    assert_eq!((stats.sync_reads, stats.sync_writes), (21, 21));
    assert!(stats.missed < 3 * 20, "{stats:?}");

    // the safe stop, torque off
    tb.stop(plan(OnFault::TorqueOff)).expect("stop");
    let log = rig.bus.log_after(SETTLE);
    let off = log[n1 + 40..].iter().filter(|e| e.is_torque_off()).count();
    assert_eq!(
        off,
        4,
        "one Sync Write and three Writes: {:?}",
        &log[n1 + 40..]
    );
    assert!(rig.bus.every_servo(|s| s.table[64] == 0));
}

#[test]
fn start_up_order_and_one_sync_read_and_write_per_cycle() {
    start_up_then_cycles("sync");
}

#[test]
fn the_same_with_fast_sync_read() {
    start_up_then_cycles("fast_sync");
}

fn plan(how: OnFault) -> StopPlan {
    StopPlan {
        how,
        hold_s: 0.2,
        bus_usable: true,
    }
}

#[test]
fn hold_resends_the_last_goals_then_the_torque_goes_off() {
    let rig = Rig::new();
    let config = rig.config(&Setup::default());
    let mut tb = Testbed::open(&config, capture().0).unwrap();
    tb.start().unwrap();
    tb.enable(&command([0.0, 0.5, -0.5])).unwrap();
    let n = rig.bus.log_after(SETTLE).len();
    let t0 = std::time::Instant::now();
    tb.stop(plan(OnFault::Hold)).unwrap();
    assert!(
        t0.elapsed() >= Duration::from_millis(200),
        "held for safety.hold_s"
    );
    let log = rig.bus.log_after(SETTLE);
    let goal = log[n..]
        .iter()
        .position(|e| e.is_goal_write())
        .expect("the hold");
    let off = log[n..]
        .iter()
        .position(|e| e.is_torque_off())
        .expect("then off");
    assert!(goal < off, "{log:?}");
    assert_eq!(log[n..].iter().filter(|e| e.is_goal_write()).count(), 1);
    assert!(rig
        .bus
        .every_servo(|s| s.table[64] == 0 && s.table[98] == 0));
}

#[test]
fn a_stop_before_enable_sends_nothing() {
    let rig = Rig::new();
    let config = rig.config(&Setup::default());
    let mut tb = Testbed::open(&config, capture().0).unwrap();
    tb.start().unwrap();
    let n = rig.bus.log_after(SETTLE).len();
    tb.stop(plan(OnFault::TorqueOff)).unwrap();
    assert_eq!(rig.bus.log_after(SETTLE).len(), n);
}

#[test]
fn verify_writes_nothing_to_the_imu() {
    let rig = Rig::new();
    let config = rig.config(&Setup {
        imu_setup: "verify",
        return_delay: "\"keep\"",
        ..Setup::default()
    });
    let (report, lines) = capture();
    let mut tb = Testbed::open(&config, report).unwrap();
    tb.start().unwrap();
    assert!(rig.imu.state.lock().unwrap().received.is_empty());
    let text = lines.lock().unwrap().join("\n");
    assert!(
        text.contains("verified, nothing written: the stream carries 0x2030, 0x8020"),
        "{text}"
    );
    // "keep": Return Delay Time left at 250, and the budget charges it
    let log = rig.bus.log_after(SETTLE);
    assert!(
        !log.iter()
            .any(|e| matches!(e, Event::Write { addr: 9, .. })),
        "{log:?}"
    );
    assert!(text.contains("1500 us Return Delay Time"), "{text}");
}

#[test]
fn check_reads_only() {
    let rig = Rig::new();
    let config = rig.config(&Setup::default());
    let (report, lines) = capture();
    let mut tb = Testbed::open(&config, report).unwrap();
    tb.check().expect("check");
    let log = rig.bus.log_after(SETTLE);
    assert!(
        log.iter()
            .all(|e| matches!(e, Event::Ping(_) | Event::Read { .. })),
        "reads only: {log:?}"
    );
    assert!(rig.imu.state.lock().unwrap().received.is_empty());
    let text = lines.lock().unwrap().join("\n");
    assert!(text.contains("every mapped output is there"), "{text}");
}

/// The devices' calls as the loop makes them, with what the fake bus had seen at each.
struct Recorder<'a> {
    inner: Testbed,
    rig: &'a Rig,
    calls: Vec<(&'static str, Vec<Event>)>,
}

impl Recorder<'_> {
    fn note(&mut self, what: &'static str) {
        let log = self.rig.bus.log_after(Duration::from_millis(5));
        self.calls.push((what, log));
    }
}

impl Devices for Recorder<'_> {
    fn start(&mut self) -> Result<Reading, cycle::Fault> {
        let r = self.inner.start();
        self.note("start");
        r
    }
    fn enable(&mut self, first: &Command) -> Result<(), cycle::Fault> {
        self.note("enable");
        self.inner.enable(first)
    }
    fn read(&mut self, t: f64, out: &mut Reading) -> Result<(), cycle::Fault> {
        self.inner.read(t, out)
    }
    fn write(&mut self, t: f64, h: f64, cmd: &Command) -> Result<(), cycle::Fault> {
        self.inner.write(t, h, cmd)
    }
    fn confirm_start(&mut self, out: &mut Reading) -> Result<(), cycle::Fault> {
        self.inner.confirm_start(out)
    }
    fn stop(&mut self, plan: StopPlan) -> Result<(), cycle::Fault> {
        self.inner.stop(plan)
    }
    fn extra_names(&self) -> Vec<String> {
        self.inner.extra_names()
    }
    fn extra(&mut self, out: &mut [f64]) -> Result<(), cycle::Fault> {
        self.inner.extra(out)
    }
}

#[test]
fn through_the_loop_with_the_controller_fmu() {
    let rig = Rig::new();
    let mut config = rig.config(&Setup { ..Setup::default() });
    config.cycle.duration_s = Some(1.0);
    config.safety.hold_s = 0.05.try_into().unwrap();
    let fmu = Fmu::load(devices_support::controller_fmu()).expect("the controller FMU");
    let mut controller = ControllerIo::new(&fmu, &config).expect("mapped");
    let tb = Testbed::open(&config, capture().0).unwrap();
    let mut rec = Recorder {
        inner: tb,
        rig: &rig,
        calls: Vec::new(),
    };
    let stop = AtomicBool::new(false);
    let log_file = tempfile::NamedTempFile::new().unwrap();
    let summary = cycle::run(
        LoopSpec {
            config: &config,
            realtime: true,
            stop: &stop,
            live: Arc::new(Live::default()),
            x_zmp_index: None,
            heartbeat: None,
        },
        &fmu,
        &mut controller,
        &mut rec,
        log_file.path(),
    )
    .expect("run");
    assert_eq!(summary.ending, Ending::Finished, "{}", summary.report());
    // real time: a cycle late on a loaded machine is an overrun, its deadline skipped
    let n = summary.cycles as usize;
    assert!(
        n <= 20 && n as u64 + summary.overruns >= 20,
        "{}",
        summary.report()
    );
    // at `enable` (after the FMU's initialisation) nothing had moved
    let (what, at_enable) = &rec.calls[1];
    assert_eq!(*what, "enable");
    assert!(!at_enable
        .iter()
        .any(|e| e.is_torque_on() || e.is_goal_write()));
    let log = rig.bus.log_after(SETTLE);
    let (reads, writes) = counts(&log);
    // two Sync Reads at start-up (the second just before Torque Enable) and one per cycle; one
    // Sync Write at enable, one per cycle, one for the hold at the end (then the torque off)
    assert_eq!((reads, writes), (2 + n, 1 + n + 1), "{log:?}");
    assert!(
        log.iter().rev().take(8).any(|e| e.is_torque_off()),
        "{log:?}"
    );
    let rows = std::fs::read_to_string(log_file.path()).unwrap();
    assert_eq!(rows.lines().count(), 1 + n);
    assert!(rows
        .lines()
        .next()
        .unwrap()
        .ends_with("imu_age_s,imu_counter,bus_missed,bus_crc_errors,bus_late_bytes"));
}

#[test]
fn status_return_level_1_writes_are_read_back() {
    let rig = Rig::new();
    for id in 1..=3 {
        rig.bus.state.lock().unwrap().servo(id).table[68] = 1;
    }
    let config = rig.config(&Setup::default());
    let mut tb = Testbed::open(&config, capture().0).unwrap();
    tb.start().expect("start without write replies");
    tb.enable(&command([0.0; 3])).expect("enable");
    let log = rig.bus.log_after(SETTLE);
    for id in 1..=3u8 {
        assert!(log.contains(&Event::Read {
            id,
            addr: 64,
            len: 1
        }));
    }
    assert!(rig.bus.every_servo(|s| s.table[64] == 1 && s.table[9] == 0));
}
