//! `servos.present`: the testbed's one read per cycle covers Present Velocity and Present
//! Current when configured, over a pseudo-terminal against the fake bus (which logs every
//! packet): the request's address and length follow the configuration (the cycle block at 224: 9, 13 or 15 bytes),
//! still exactly one Sync Read (or Fast Sync Read) and one Sync Write a cycle; the values are
//! converted at the joints (direction applied, negative raw values included) and logged as
//! `joint_<i>_velocity` [rad/s] and `joint_<i>_current` [A]; the bus budget counts the longer
//! replies and refuses a rate they do not fit.

mod devices_support;

use std::f64::consts::TAU;
use std::time::Duration;

use devices_support::{capture, Event, Rig, Setup};
use uvms_hil::cycle::{Command, Devices, Reading};
use uvms_hil::devices::{Servos, Testbed};

const SETTLE: Duration = Duration::from_millis(100);
const ALL: &str = r#"["position", "velocity", "current"]"#;

fn command(q: [f64; 3]) -> Command {
    let mut c = Command::default();
    c.q[..3].copy_from_slice(&q);
    c
}

/// The Sync Reads (address, length) in `log`.
fn reads(log: &[Event]) -> Vec<(u16, u16)> {
    log.iter()
        .filter_map(|e| match e {
            Event::SyncRead { addr, len, .. } => Some((*addr, *len)),
            _ => None,
        })
        .collect()
}

const BASE: [&str; 5] = [
    "imu_age_s",
    "imu_counter",
    "bus_missed",
    "bus_crc_errors",
    "bus_late_bytes",
];

fn rad_s(raw: i32) -> f64 {
    f64::from(raw) * 0.229 * TAU / 60.0
}

fn one_read_of_126_10_per_cycle(read: &'static str) {
    let rig = Rig::new();
    // raw values as the servos report them; joint 2 turns the other way
    let raw = [(-300, -12i16), (-300, -12), (150, 400)];
    {
        let mut st = rig.bus.state.lock().unwrap();
        for (id, (v, c)) in (1u8..).zip(raw) {
            st.servo(id).set_velocity_current(v, c);
        }
    }
    let config = rig.config(&Setup {
        read,
        present: ALL,
        current_unit_ma: 2.69,
        directions: [1, -1, 1],
        ..Setup::default()
    });
    let (report, lines) = capture();
    let mut tb = Testbed::open(&config, report).expect("open");
    let names = tb.extra_names();
    let mut want_names: Vec<String> = BASE.map(String::from).to_vec();
    want_names.extend((1..=3).map(|i| format!("joint_{i}_velocity")));
    want_names.extend((1..=3).map(|i| format!("joint_{i}_current")));
    assert_eq!(names, want_names);

    tb.start().expect("start");
    let text = lines.lock().unwrap().join("\n");
    let kind = if read == "fast_sync" {
        "Fast Sync Read"
    } else {
        "Sync Read"
    };
    // Sync Write 29 + request 17 + replies 78 (Sync Read) or 65 (Fast Sync Read): the cycle
    // block is 5 bytes of health and Realtime Tick, then the 10 of 126..136
    let bytes = if read == "fast_sync" { 111 } else { 124 };
    let line = format!(
        "bus budget: 3 servos, {kind} of the cycle block (15 bytes at 224: health, Realtime Tick, Present Current..Present Position) + Sync Write: {bytes} bytes per cycle"
    );
    assert!(text.contains(&line), "{line}\n{text}");
    let log = rig.bus.log_after(SETTLE);
    assert_eq!(reads(&log), [(224, 15)], "the initial read: {log:?}");
    // the initial read already has them (and the velocities of joint 2 turned)
    let want_v = [rad_s(-300), -rad_s(-300), rad_s(150)];
    let want_i = [-12.0 * 2.69e-3, 12.0 * 2.69e-3, 400.0 * 2.69e-3];
    let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
    assert!(close(tb.servos().velocities().unwrap(), &want_v));
    assert!(close(tb.servos().currents().unwrap(), &want_i));
    assert!(want_v[0] < 0.0 && want_i[0] < 0.0 && want_v[1] > 0.0 && want_i[1] > 0.0);

    tb.enable(&command([0.1, -0.2, 0.3])).expect("enable");
    let n0 = rig.bus.log_after(SETTLE).len();
    let mut r = Reading::default();
    let mut extra = vec![f64::NAN; names.len()];
    let mut fresh = 0;
    for k in 0..10 {
        let missed = tb.bus().stats().missed;
        tb.read(0.0, &mut r).expect("read");
        tb.write(0.0, 0.05, &command([0.1, -0.2, 0.3 + 0.01 * f64::from(k)]))
            .expect("write");
        tb.extra(&mut extra).expect("extra");
        assert!(close(&extra[5..8], &want_v), "{extra:?}");
        assert!(close(&extra[8..11], &want_i), "{extra:?}");
        if tb.bus().stats().missed == missed {
            fresh += 1;
            // the positions come from the same reply (the fake's goal is its position)
            assert!((r.q[0] - 0.1).abs() < 2e-3, "{:?}", r.q);
            assert!((r.q[1] + 0.2).abs() < 2e-3, "{:?}", r.q);
        }
    }
    assert!(fresh > 0, "no reply arrived in time");
    // exactly one read of the block and one Sync Write of Goal Position a cycle, nothing else
    let log = rig.bus.log_after(SETTLE);
    let cycles = &log[n0..];
    assert_eq!(cycles.len(), 20, "{cycles:?}");
    for pair in cycles.chunks(2) {
        assert!(
            matches!(&pair[0], Event::SyncRead { addr: 224, len: 15, fast, ids }
                if *fast == (read == "fast_sync") && ids[..] == [1, 2, 3]),
            "{pair:?}"
        );
        assert!(pair[1].is_goal_write(), "{pair:?}");
    }
    // a change shows in the next cycle's values: the sign of the servo's raw value at the joint
    rig.bus
        .state
        .lock()
        .unwrap()
        .servo(2)
        .set_velocity_current(77, -2000);
    for _ in 0..20 {
        let missed = tb.bus().stats().missed;
        tb.read(0.0, &mut r).expect("read");
        if tb.bus().stats().missed == missed {
            break;
        }
    }
    tb.extra(&mut extra).unwrap();
    assert!((extra[6] + rad_s(77)).abs() < 1e-12, "{extra:?}");
    assert!((extra[9] - 2000.0 * 2.69e-3).abs() < 1e-12, "{extra:?}");
}

#[test]
fn one_sync_read_of_126_10_per_cycle_decoded_at_the_joints() {
    one_read_of_126_10_per_cycle("sync");
}

#[test]
fn the_same_with_fast_sync_read() {
    one_read_of_126_10_per_cycle("fast_sync");
}

#[test]
fn the_read_follows_the_configuration() {
    for (present, want, velocity, current, first) in [
        (r#"["position"]"#, (224, 9), false, false, 132u16),
        (r#"["position", "velocity"]"#, (224, 13), true, false, 128),
        (r#"["current", "position"]"#, (224, 15), false, true, 126),
    ] {
        let rig = Rig::new();
        rig.bus
            .state
            .lock()
            .unwrap()
            .servo(3)
            .set_velocity_current(-41, -7);
        let config = rig.config(&Setup {
            present,
            current_unit_ma: 1.0,
            ..Setup::default()
        });
        let mut tb = Testbed::open(&config, capture().0).unwrap();
        let names = tb.extra_names();
        let n_vel = names.iter().filter(|n| n.ends_with("_velocity")).count();
        let n_cur = names.iter().filter(|n| n.ends_with("_current")).count();
        assert_eq!(
            (n_vel, n_cur),
            (3 * usize::from(velocity), 3 * usize::from(current)),
            "{present}: {names:?}"
        );
        assert_eq!(names[..5], BASE);
        tb.start().unwrap();
        tb.enable(&command([0.0; 3])).unwrap();
        let mut r = Reading::default();
        for _ in 0..3 {
            tb.read(0.0, &mut r).unwrap();
            tb.write(0.0, 0.05, &command([0.0; 3])).unwrap();
        }
        let log = rig.bus.log_after(SETTLE);
        assert_eq!(reads(&log), [want; 4], "{present}");
        // the block mapped through Indirect Address: Torque Enable, Hardware Error Status, Bus
        // Watchdog, Realtime Tick, then the present values from `first` to 135
        let table = rig.bus.state.lock().unwrap().servo(3).table;
        let map: Vec<u16> = (0..usize::from(want.1))
            .map(|k| u16::from_le_bytes([table[168 + 2 * k], table[169 + 2 * k]]))
            .collect();
        let mut expect = vec![64u16, 70, 98, 120, 121];
        expect.extend(first..136);
        assert_eq!(map, expect, "{present}");
        assert_eq!(tb.servos().velocities().is_some(), velocity);
        assert_eq!(tb.servos().currents().is_some(), current);
        if velocity {
            assert!((tb.servos().velocities().unwrap()[2] - rad_s(-41)).abs() < 1e-12);
        }
        if current {
            assert!((tb.servos().currents().unwrap()[2] + 7e-3).abs() < 1e-12);
        }
        let mut extra = vec![f64::NAN; names.len()];
        tb.extra(&mut extra).unwrap();
        assert!(extra[2..].iter().all(|v| v.is_finite()), "{extra:?}");
    }
}

#[test]
fn the_budget_refuses_a_rate_only_the_longer_read_does_not_fit() {
    // 57 600 bps, 3 servos, Sync Read: 106 bytes = 18.4 ms with position only, 124 bytes =
    // 21.5 ms with current, velocity and position; 40 Hz at 80 % allows 20 ms
    let rig = Rig::new();
    let setup = |present| Setup {
        rate_hz: 40.0,
        timeout_ms: 20.0,
        present,
        ..Setup::default()
    };
    let probe = |present| {
        let mut config = rig.config(&setup(present));
        config.servos.as_mut().unwrap().baud = 57_600;
        let (report, lines) = capture();
        let r = Testbed::open(&config, report).unwrap().probe();
        let text = lines.lock().unwrap().join("\n");
        (r, text)
    };
    let (ok, text) = probe(r#"["position"]"#);
    assert!(ok.is_ok(), "{ok:?}\n{text}");
    assert!(
        text.contains(
            "bus budget: 3 servos, Sync Read of the cycle block (9 bytes at 224: health, Realtime Tick, Present Position) + Sync Write: 106 bytes per cycle at 57600 bps"
        ),
        "{text}"
    );
    let (refused, text) = probe(ALL);
    let f = refused.unwrap_err().to_string();
    assert!(f.contains("the servo bus cannot carry 40 Hz"), "{f}");
    assert!(f.ends_with("or read less (servos.present)"), "{f}");
    assert!(
        text.contains("Sync Read of the cycle block (15 bytes at 224: health, Realtime Tick, Present Current..Present Position) + Sync Write: 124 bytes per cycle at 57600 bps"),
        "{text}"
    );
    // the probe reads only: nothing was written
    let log = rig.bus.log_after(SETTLE);
    assert!(!log
        .iter()
        .any(|e| matches!(e, Event::Write { .. } | Event::SyncWrite { .. })));
}
