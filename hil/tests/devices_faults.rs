//! Faults and refusals of the testbed over pseudo-terminals: replies missed (N in a row is a
//! fault naming the servo), a hardware error (named), a stale IMU, CRC errors in the window, a
//! goal outside the limits (never sent), the latency timer (refused, warned, fine, absent), a
//! port that does not exist or is busy, and the start-up refusals (firmware, operating mode,
//! position limits, Return Delay Time with the torque on, the bus budget).

mod devices_support;

use std::time::Duration;

use devices_support::{capture, Event, FakeBus, Rig, Setup};
use uvms_hil::cycle::{Command, Devices, Reading};
use uvms_hil::devices::Testbed;

const SETTLE: Duration = Duration::from_millis(100);

fn command(q: [f64; 3]) -> Command {
    let mut c = Command::default();
    c.q[..3].copy_from_slice(&q);
    c
}

fn started(rig: &Rig, setup: &Setup) -> Testbed {
    let config = rig.config(setup);
    let mut tb = Testbed::open(&config, capture().0).expect("open");
    tb.start().expect("start");
    tb.enable(&command([0.0; 3])).expect("enable");
    tb
}

/// The fault a start-up of `config`'s testbed is refused with.
fn refused_at_start(config: &uvms_hil::config::Config) -> String {
    Testbed::open(config, capture().0)
        .unwrap()
        .start()
        .unwrap_err()
        .to_string()
}

/// Nothing was written to the servos (a refusal reads only).
fn assert_nothing_written(rig: &Rig) {
    let log = rig.bus.log_after(SETTLE);
    assert!(
        !log.iter()
            .any(|e| matches!(e, Event::Write { .. } | Event::SyncWrite { .. })),
        "{log:?}"
    );
}

/// Cycles until a fault; returns it and the cycle it came in.
fn cycle_until_fault(tb: &mut Testbed, max: usize) -> (usize, String) {
    let mut r = Reading::default();
    for k in 0..max {
        if let Err(f) = tb.read(0.0, &mut r) {
            return (k, f.to_string());
        }
        tb.write(0.0, 0.05, &command([0.0; 3])).expect("write");
    }
    panic!("no fault in {max} cycles");
}

fn missed_replies(read: &'static str) {
    let rig = Rig::new();
    let mut tb = started(
        &rig,
        &Setup {
            read,
            max_missed: 3,
            ..Setup::default()
        },
    );
    rig.bus.state.lock().unwrap().silent.push(2);
    let (k, f) = cycle_until_fault(&mut tb, 10);
    assert_eq!(k, 2, "the third cycle: {f}");
    assert_eq!(f, "servo 2 (id 2): 3 replies missed or stale in a row");
    assert_eq!(tb.bus().stats().sync_reads, 1 + 3);
    // Sync Read: servo 3 still answers after the silent servo 2; Fast Sync Read: the combined
    // reply stops at servo 2, servo 1's block is salvaged, servo 3's is lost with it
    // (at least: a reply late on a loaded machine is missed too)
    let missed = if read == "sync" { 3 } else { 6 };
    assert!(tb.bus().stats().missed >= missed);
    if read == "fast_sync" {
        assert!(
            tb.bus().stats().missed < 9,
            "servo 1's blocks were salvaged"
        );
    }
}

#[test]
fn three_replies_missed_in_a_row_is_a_fault_naming_the_servo() {
    missed_replies("sync");
}

#[test]
fn the_same_with_fast_sync_read() {
    missed_replies("fast_sync");
}

#[test]
fn a_reply_now_and_then_resets_the_count() {
    let rig = Rig::new();
    // 6, not 3: an answer late on a loaded machine must not make the count reach the limit;
    // without the reset, 10 misses in 15 cycles would
    let mut tb = started(
        &rig,
        &Setup {
            max_missed: 6,
            ..Setup::default()
        },
    );
    let mut r = Reading::default();
    for k in 0..15 {
        // two missed, one answered, ...
        {
            let mut st = rig.bus.state.lock().unwrap();
            st.silent.clear();
            if k % 3 != 2 {
                st.silent.push(3);
            }
        }
        tb.read(0.0, &mut r)
            .unwrap_or_else(|f| panic!("cycle {k}: {f}"));
        tb.write(0.0, 0.05, &command([0.0; 3])).unwrap();
    }
    // (more, if the fake was late now and then on a loaded machine)
    assert!(tb.bus().stats().missed >= 10);
}

#[test]
fn a_hardware_error_is_a_fault_naming_it() {
    let rig = Rig::new();
    let mut tb = started(&rig, &Setup::default());
    rig.bus.state.lock().unwrap().hardware_error(1, 0x20);
    let (k, f) = cycle_until_fault(&mut tb, 5);
    assert_eq!(k, 0);
    assert_eq!(f, "servo 1 (id 1): hardware error: Overload Error");
}

#[test]
fn a_hardware_error_at_start_up_is_refused() {
    let rig = Rig::new();
    rig.bus.state.lock().unwrap().hardware_error(2, 0x24);
    let config = rig.config(&Setup::default());
    let mut tb = Testbed::open(&config, capture().0).unwrap();
    let f = tb.start().unwrap_err().to_string();
    assert!(
        f.starts_with("servo 2 (id 2): hardware error: Overheating Error, Overload Error"),
        "{f}"
    );
    assert_nothing_written(&rig);
}

#[test]
fn a_stale_imu_is_a_fault() {
    let rig = Rig::new();
    let mut tb = started(
        &rig,
        &Setup {
            max_age_ms: 60.0,
            ..Setup::default()
        },
    );
    let mut r = Reading::default();
    tb.read(0.0, &mut r).expect("fresh");
    rig.imu.state.lock().unwrap().stalled = true;
    std::thread::sleep(Duration::from_millis(100));
    let f = tb.read(0.0, &mut r).unwrap_err().to_string();
    let want = format!("imu {}: no sample for ", rig.imu.path().display());
    assert!(f.starts_with(&want), "{f}");
    assert!(f.ends_with("ms (limit imu.max_age_ms = 60)"), "{f}");
}

#[test]
fn crc_errors_in_the_window_are_a_fault() {
    let rig = Rig::new();
    let mut tb = started(
        &rig,
        &Setup {
            max_crc_errors: 2,
            max_missed: 10,
            ..Setup::default()
        },
    );
    rig.bus.state.lock().unwrap().corrupt.push(3);
    let (k, f) = cycle_until_fault(&mut tb, 10);
    assert_eq!(k, 1, "{f}");
    let want = format!(
        "servo bus {}: 2 CRC errors in the last 100 cycles (limit servos.max_crc_errors = 2; the last in a frame from id 3)",
        rig.bus.path().display()
    );
    assert_eq!(f, want);
}

#[test]
fn replies_with_a_bad_crc_are_missed_replies() {
    let rig = Rig::new();
    let mut tb = started(
        &rig,
        &Setup {
            max_crc_errors: 50,
            max_missed: 2,
            ..Setup::default()
        },
    );
    rig.bus.state.lock().unwrap().corrupt.push(3);
    let (k, f) = cycle_until_fault(&mut tb, 10);
    assert_eq!(k, 1);
    assert_eq!(
        f,
        "servo 3 (id 3): 2 replies missed or stale in a row (the last one arrived with a bad CRC)"
    );
}

#[test]
fn a_goal_outside_the_limits_is_never_sent() {
    let rig = Rig::new();
    let mut tb = started(&rig, &Setup::default());
    let before = rig.bus.goals().len();
    for q in [
        [0.0, 2.6, 0.0],
        [f64::NAN, 0.0, 0.0],
        [0.0, 0.0, -f64::INFINITY],
        [-1.6, 0.0, 0.0],
    ] {
        let f = tb.write(0.0, 0.05, &command(q)).unwrap_err().to_string();
        assert!(f.contains("; not sent"), "{f}");
    }
    let f = tb
        .write(0.0, 0.05, &command([0.0, 2.6, 0.0]))
        .unwrap_err()
        .to_string();
    assert_eq!(
        f,
        "servo 2 (id 2): goal 2.6 rad is outside the joint's limits [-2.5, 2.5]; not sent"
    );
    std::thread::sleep(SETTLE);
    assert_eq!(rig.bus.goals().len(), before, "nothing sent");
    // the limits themselves are fine
    tb.write(0.0, 0.05, &command([1.5, -2.5, 2.5])).unwrap();
}

#[test]
fn the_latency_timer_is_refused_above_1_ms_and_named() {
    let rig = Rig::new();
    let file = rig.latency_file("16\n");
    let config = rig.config(&Setup::default());
    let f = Testbed::open(&config, capture().0).unwrap_err().to_string();
    assert!(
        f.starts_with(&format!("servo bus {}: ", rig.bus.path().display())),
        "{f}"
    );
    assert!(f.contains("latency timer is 16 ms"), "{f}");
    assert!(
        f.contains(&format!("echo 1 | sudo tee {}", file.display())),
        "{f}"
    );
    assert!(f.contains("udev rule"), "{f}");
    assert!(f.contains("servos.latency_timer = \"warn\""), "{f}");
    assert!(!f.contains('\n'), "one line: {f}");
    assert!(rig.bus.log_after(SETTLE).is_empty(), "nothing sent");
}

#[test]
fn the_latency_timer_is_warned_with_warn() {
    let rig = Rig::new();
    rig.latency_file("16");
    let config = rig.config(&Setup {
        latency: "warn",
        ..Setup::default()
    });
    let (report, lines) = capture();
    let mut tb = Testbed::open(&config, report).expect("warn only");
    let text = lines.lock().unwrap().join("\n");
    assert!(
        text.contains("warning: the USB-serial latency timer is 16 ms"),
        "{text}"
    );
    // the budget charges the 16 ms: 20 Hz has room for it
    tb.start().expect("start at 20 Hz");
    let text = lines.lock().unwrap().join("\n");
    assert!(text.contains("16000 us host turnaround"), "{text}");
}

#[test]
fn a_latency_timer_of_1_ms_is_fine() {
    let rig = Rig::new();
    let file = rig.latency_file("1");
    let config = rig.config(&Setup::default());
    let (report, lines) = capture();
    Testbed::open(&config, report).expect("1 ms");
    let text = lines.lock().unwrap().join("\n");
    assert!(
        text.contains(&format!("latency timer 1 ms ({})", file.display())),
        "{text}"
    );
}

#[test]
fn a_port_that_does_not_exist_is_named() {
    let rig = Rig::new();
    let mut config = rig.config(&Setup::default());
    config.servos.as_mut().unwrap().port = Some("/dev/ttyNOPE0".into());
    let f = Testbed::open(&config, capture().0).unwrap_err().to_string();
    assert!(
        f.starts_with("servo bus: cannot open /dev/ttyNOPE0: no such port"),
        "{f}"
    );
    let mut config = rig.config(&Setup::default());
    config.imu.as_mut().unwrap().port = Some("/dev/ttyNOPE1".into());
    let f = Testbed::open(&config, capture().0).unwrap_err().to_string();
    assert!(
        f.starts_with("imu: cannot open /dev/ttyNOPE1: no such port"),
        "{f}"
    );
}

#[test]
fn a_busy_port_is_named() {
    let rig = Rig::new();
    let config = rig.config(&Setup::default());
    let _first = Testbed::open(&config, capture().0).unwrap();
    let f = Testbed::open(&config, capture().0).unwrap_err().to_string();
    let want = format!("servo bus: cannot open {}: busy", rig.bus.path().display());
    assert!(f.starts_with(&want), "{f}");
}

#[test]
fn fast_sync_read_on_old_firmware_is_refused() {
    let rig = Rig::new();
    rig.bus.state.lock().unwrap().servo(3).table[6] = 44;
    let config = rig.config(&Setup {
        read: "fast_sync",
        ..Setup::default()
    });
    let f = refused_at_start(&config);
    assert!(
        f.starts_with("servo 3 (id 3): firmware v44 has no Fast Sync Read"),
        "{f}"
    );
    assert!(f.contains("servos.read = \"sync\""), "{f}");
}

#[test]
fn firmware_without_bus_watchdog_is_refused() {
    let rig = Rig::new();
    rig.bus.state.lock().unwrap().servo(2).table[6] = 37;
    let config = rig.config(&Setup::default());
    let f = refused_at_start(&config);
    assert!(
        f.starts_with("servo 2 (id 2): firmware v37 has no Bus Watchdog (98; v38+)"),
        "{f}"
    );
    assert_nothing_written(&rig);
}

#[test]
fn a_model_outside_servos_models_is_refused() {
    let rig = Rig::new();
    rig.bus.state.lock().unwrap().servo(1).table[0..2].copy_from_slice(&350u16.to_le_bytes());
    let config = rig.config(&Setup::default());
    let f = refused_at_start(&config);
    assert!(
        f.starts_with("servo 1 (id 1): Model Number 350 is not one the runner drives"),
        "{f}"
    );
    // listed, it is driven
    let rig = Rig::new();
    rig.bus.state.lock().unwrap().servo(1).table[0..2].copy_from_slice(&1190u16.to_le_bytes());
    let mut config = rig.config(&Setup::default());
    config.servos.as_mut().unwrap().models.push(1190);
    Testbed::open(&config, capture().0)
        .unwrap()
        .start()
        .expect("an X330 when servos.models lists it");
}

#[test]
fn multi_turn_modes_are_refused_unless_homed() {
    for mode in [4u8, 5] {
        let rig = Rig::new();
        rig.bus.state.lock().unwrap().servo(3).table[11] = mode;
        let config = rig.config(&Setup::default());
        let f = refused_at_start(&config);
        assert!(
            f.starts_with(&format!(
                "servo 3 (id 3): Operating Mode is {mode} (multi-turn)"
            )),
            "{f}"
        );
        assert!(f.contains("servos.joint[2].homed = true"), "{f}");
        // homed: accepted, and its multi-turn positions taken as read
        let rig = Rig::new();
        rig.bus.state.lock().unwrap().servo(3).table[11] = mode;
        let mut config = rig.config(&Setup::default());
        config.servos.as_mut().unwrap().joint[2].homed = true;
        let mut tb = Testbed::open(&config, capture().0).unwrap();
        tb.start().expect("a homed multi-turn servo");
    }
}

#[test]
fn a_tripped_bus_watchdog_is_cleared_and_the_watchdog_armed_after_torque_enable() {
    let rig = Rig::new();
    rig.bus.state.lock().unwrap().servo(2).table[98] = 0xFF;
    let config = rig.config(&Setup::default());
    let (report, lines) = capture();
    let mut tb = Testbed::open(&config, report).unwrap();
    tb.start().expect("start");
    assert_eq!(rig.bus.state.lock().unwrap().servo(2).table[98], 0);
    let text = lines.lock().unwrap().join("\n");
    assert!(text.contains("servo 2 (id 2): Bus Watchdog was -1 (expired in an earlier session: goals were read-only), cleared"), "{text}");
    tb.enable(&command([0.0; 3])).expect("enable");
    let log = rig.bus.log_after(SETTLE);
    let on = log.iter().position(Event::is_torque_on).expect("torque on");
    let armed = log
        .iter()
        .position(|e| matches!(e, Event::Write { addr: 98, data, .. } if data[..] == [5]))
        .expect("Bus Watchdog = 5 (100 ms)");
    assert!(on < armed, "armed after Torque Enable: {log:?}");
    assert!(rig.bus.every_servo(|s| s.table[98] == 5));
    // a watchdog found expired in a cycle is a fault naming the servo
    rig.bus.state.lock().unwrap().servo(3).table[98] = 0xFF;
    let (_, f) = cycle_until_fault(&mut tb, 20);
    assert!(
        f.starts_with("servo 3 (id 3): its Bus Watchdog expired"),
        "{f}"
    );
}

#[test]
fn torque_found_off_is_a_fault_naming_the_servo() {
    let rig = Rig::new();
    let config = rig.config(&Setup::default());
    let mut tb = Testbed::open(&config, capture().0).unwrap();
    tb.start().unwrap();
    tb.enable(&command([0.0; 3])).unwrap();
    rig.bus.state.lock().unwrap().servo(1).table[64] = 0;
    let (_, f) = cycle_until_fault(&mut tb, 20);
    assert!(f.starts_with("servo 1 (id 1): torque found off"), "{f}");
}

#[test]
fn no_position_control_is_refused() {
    let rig = Rig::new();
    rig.bus.state.lock().unwrap().servo(1).table[11] = 1;
    let config = rig.config(&Setup::default());
    let f = refused_at_start(&config);
    assert!(f.starts_with("servo 1 (id 1): Operating Mode is 1"), "{f}");
}

#[test]
fn joint_limits_outside_the_servos_position_limits_are_refused() {
    let rig = Rig::new();
    rig.bus.state.lock().unwrap().servo(2).table[48..52].copy_from_slice(&3000i32.to_le_bytes());
    let config = rig.config(&Setup::default());
    let f = refused_at_start(&config);
    assert!(
        f.starts_with("servo 2 (id 2): joints[1]'s limits [-2.5, 2.5] rad are ticks [418, 3678], outside the servo's Min/Max Position Limit [0, 3000]"),
        "{f}"
    );
}

#[test]
fn return_delay_time_with_the_torque_on_is_refused() {
    let rig = Rig::new();
    rig.bus.state.lock().unwrap().servo(1).table[64] = 1;
    let config = rig.config(&Setup::default());
    let f = refused_at_start(&config);
    assert!(
        f.starts_with("servo 1 (id 1): Return Delay Time is 250 and cannot be set to 0 while the torque is on"),
        "{f}"
    );
}

#[test]
fn a_rate_the_bus_cannot_carry_is_refused() {
    let rig = Rig::new();
    let mut config = rig.config(&Setup {
        rate_hz: 100.0,
        timeout_ms: 5.0,
        ..Setup::default()
    });
    config.servos.as_mut().unwrap().baud = 57_600;
    let (report, lines) = capture();
    let f = Testbed::open(&config, report)
        .unwrap()
        .start()
        .unwrap_err()
        .to_string();
    assert!(f.contains("the servo bus cannot carry 100 Hz"), "{f}");
    let text = lines.lock().unwrap().join("\n");
    assert!(
        text.contains(
            "bus budget: 3 servos, Sync Read of the cycle block (9 bytes at 224: health, Realtime Tick, Present Position) + Sync Write: 106 bytes per cycle at 57600 bps"
        ),
        "{text}"
    );
    assert_nothing_written(&rig);
}

#[test]
fn a_servo_that_does_not_answer_pings_is_named() {
    let bus = FakeBus::start(&[1, 3], 2048);
    let imu = devices_support::FakeImu::start(Duration::from_millis(5));
    let sysfs = tempfile::tempdir().unwrap();
    let config = Setup::default().config(bus.path(), imu.path(), sysfs.path());
    let f = refused_at_start(&config);
    assert_eq!(
        f,
        format!(
            "servo 2 (id 2): no reply to ping on {} (check the power, the ID and the baud rate)",
            bus.path().display()
        )
    );
}

#[test]
fn an_enable_that_fails_switches_the_torque_off_again() {
    let rig = Rig::new();
    let config = rig.config(&Setup::default());
    let mut tb = Testbed::open(&config, capture().0).unwrap();
    tb.start().unwrap();
    rig.bus.state.lock().unwrap().servo(3).table[70] = 0x20;
    let f = tb.enable(&command([0.0; 3])).unwrap_err().to_string();
    assert!(
        f.starts_with("servo 3 (id 3): Write of Torque Enable (64) = [1]: result fail"),
        "{f}"
    );
    assert!(rig.bus.every_servo(|s| s.table[64] == 0));
}

/// A reply that comes after the timeout is dropped at the next group read (the drain before
/// every Sync Read), not taken for that cycle's reply.
#[test]
fn a_reply_after_the_timeout_does_not_pass_for_the_next_cycles() {
    let rig = Rig::new();
    let setup = Setup {
        read: "sync",
        max_missed: 3,
        ..Setup::default()
    };
    let timeout = Duration::from_secs_f64(setup.timeout_ms * 1e-3);
    let mut tb = started(&rig, &setup);
    let set_ticks = |ticks: i32| {
        let mut st = rig.bus.state.lock().unwrap();
        st.servo(2).table[132..136].copy_from_slice(&ticks.to_le_bytes());
    };
    let mut r = Reading::default();
    set_ticks(2048 + 300);
    tb.read(0.0, &mut r).expect("a complete cycle");
    tb.write(0.0, 0.05, &command([0.0; 3])).expect("write");
    let at_a = r.q[1];
    let before = tb.bus().stats();
    // (the fake servo takes the goal as its position once the bus thread has the Sync Write:
    // back to A after that) servo 2's next reply, at A, comes two timeouts late: the cycle
    // misses it
    let _ = rig.bus.log_after(Duration::from_millis(20));
    set_ticks(2048 + 300);
    rig.bus.state.lock().unwrap().late_once = Some((2, timeout * 2));
    tb.read(0.0, &mut r)
        .expect("one missed reply is not a fault");
    tb.write(0.0, 0.05, &command([0.0; 3])).expect("write");
    assert_eq!(tb.bus().stats().missed, before.missed + 1);
    assert_eq!(r.q[1], at_a, "a missed reply keeps the last position");
    // the stale reply (at A) is queued by now; the servo has moved on to B
    std::thread::sleep(timeout * 3);
    set_ticks(2048 - 300);
    tb.read(0.0, &mut r).expect("a complete cycle");
    let at_b = r.q[1];
    assert_ne!(at_b, at_a, "the stale reply was taken for this cycle's");
    assert!(tb.bus().stats().late_bytes > before.late_bytes);
    tb.write(0.0, 0.05, &command([0.0; 3])).expect("write");
    // and the cycle after reads B again
    let _ = rig.bus.log_after(Duration::from_millis(20));
    set_ticks(2048 - 300);
    tb.read(0.0, &mut r).expect("a complete cycle");
    assert_eq!(r.q[1], at_b);
}

/// At 1 kHz the Realtime Tick alone cannot tell a reply one cycle old (it counts whole
/// milliseconds): the read rotates through four request lengths, so a reply that comes in the
/// next cycle's window has the wrong length and is refused, never taken for that cycle's.
#[test]
fn at_1_khz_a_reply_of_the_cycle_before_is_refused_by_its_length() {
    let rig = Rig::new();
    let setup = Setup {
        read: "sync",
        rate_hz: 1000.0,
        timeout_ms: 0.9,
        max_missed: 1000,
        ..Setup::default()
    };
    let mut config = rig.config(&setup);
    config.servos.as_mut().unwrap().baud = 4_000_000;
    let mut tb = Testbed::open(&config, capture().0).expect("open");
    tb.start().expect("start");
    tb.enable(&command([0.0; 3])).expect("enable");
    let mut r = Reading::default();
    let before = tb.bus().stats();
    let mut lens = std::collections::BTreeSet::new();
    for _ in 0..10 {
        rig.bus.state.lock().unwrap().late_once = Some((2, Duration::from_micros(1200)));
        let _ = tb.read(0.0, &mut r);
        // at once: the late reply comes 0.3 ms into this cycle's window
        let _ = tb.read(0.0, &mut r);
        let _ = rig.bus.log_after(Duration::from_millis(5));
    }
    for e in rig.bus.log_after(SETTLE) {
        if let Event::SyncRead { len, .. } = e {
            lens.insert(len);
        }
    }
    assert_eq!(
        lens.into_iter().collect::<Vec<_>>(),
        [9, 10, 11, 12],
        "four lengths in turn"
    );
    let s = tb.bus().stats();
    assert!(
        s.stray_packets > before.stray_packets,
        "a late reply was refused for its length: {s:?}"
    );
}
