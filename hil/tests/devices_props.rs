//! Property: over random sequences of commands (inside, on and outside the limits, NaN,
//! infinite) and device faults (servos going silent, replies corrupted, a hardware error, the
//! IMU stalling), with random tick offsets and directions, no Goal Position outside the joints'
//! limits is ever written: every Sync Write the fake bus receives is checked. And `write`
//! refuses exactly the commands that are not finite or outside the limits.

mod devices_support;

use std::f64::consts::TAU;
use std::time::Duration;

use devices_support::{capture, Rig, Setup, LIMITS};
use proptest::prelude::*;
use uvms_hil::config::OnFault;
use uvms_hil::cycle::{Command, Devices, Reading};
use uvms_hil::devices::Testbed;

#[derive(Clone, Debug)]
enum Step {
    Cycle([f64; 3]),
    Silence(u8),
    Corrupt(u8),
    Heal,
    HardwareError(u8),
    ImuStall(bool),
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -2.6..2.6f64,
        1 => -10.0..10.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => prop::sample::select(vec![1.5, -1.5, 2.5, -2.5, 1.5 + 1e-12, -2.5 - 1e-12, 2.5000001]),
    ]
}

fn step() -> impl Strategy<Value = Step> {
    prop_oneof![
        8 => [value(), value(), value()].prop_map(Step::Cycle),
        1 => (1u8..=3).prop_map(Step::Silence),
        1 => (1u8..=3).prop_map(Step::Corrupt),
        1 => Just(Step::Heal),
        1 => (1u8..=3).prop_map(Step::HardwareError),
        1 => any::<bool>().prop_map(Step::ImuStall),
    ]
}

fn inside(q: &[f64; 3]) -> bool {
    q.iter()
        .zip(LIMITS)
        .all(|(v, (lo, hi))| v.is_finite() && *v >= lo && *v <= hi)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn no_goal_outside_the_limits_is_ever_written(
        offsets in [1700i64..2400, 1700i64..2400, 1700i64..2400],
        directions in [prop::sample::select(vec![1i64, -1]), prop::sample::select(vec![1i64, -1]), prop::sample::select(vec![1i64, -1])],
        steps in prop::collection::vec(step(), 1..30),
        torque_off in any::<bool>(),
    ) {
        let rig = Rig::new();
        let setup = Setup {
            timeout_ms: 5.0,
            max_missed: 1000,
            max_crc_errors: 1000,
            offsets,
            directions,
            on_fault: if torque_off { "torque_off" } else { "hold" },
            ..Setup::default()
        };
        let config = rig.config(&setup);
        let mut tb = Testbed::open(&config, capture().0).unwrap();
        tb.start().unwrap();
        let mut c = Command::default();
        tb.enable(&c).unwrap();
        let mut r = Reading::default();
        for s in &steps {
            match s {
                Step::Cycle(q) => {
                    let _ = tb.read(0.0, &mut r);
                    c.q[..3].copy_from_slice(q);
                    let sent = tb.write(0.0, 0.05, &c);
                    prop_assert_eq!(sent.is_ok(), inside(q), "{:?}: {:?}", q, sent);
                }
                Step::Silence(id) => rig.bus.state.lock().unwrap().silent.push(*id),
                Step::Corrupt(id) => rig.bus.state.lock().unwrap().corrupt.push(*id),
                Step::Heal => {
                    let mut st = rig.bus.state.lock().unwrap();
                    st.silent.clear();
                    st.corrupt.clear();
                }
                Step::HardwareError(id) => rig.bus.state.lock().unwrap().hardware_error(*id, 0x20),
                Step::ImuStall(on) => rig.imu.state.lock().unwrap().stalled = *on,
            }
        }
        let _ = tb.stop(uvms_hil::cycle::StopPlan { how: if torque_off { OnFault::TorqueOff } else { OnFault::Hold }, hold_s: 0.0, bus_usable: true });
        std::thread::sleep(Duration::from_millis(60));
        let goals = rig.bus.goals();
        prop_assert!(!goals.is_empty());
        for (id, ticks) in goals {
            let j = usize::from(id - 1);
            let (lo, hi) = LIMITS[j];
            let to_ticks = |rad: f64| offsets[j] + directions[j] * (rad * 4096.0 / TAU).round() as i64;
            let (a, b) = (to_ticks(lo), to_ticks(hi));
            prop_assert!(
                ticks >= a.min(b) && ticks <= a.max(b),
                "servo {} got {} ticks, outside [{}, {}]", id, ticks, a.min(b), a.max(b)
            );
            // and as an angle, within half a tick of the limits
            let rad = (directions[j] * (ticks - offsets[j])) as f64 * TAU / 4096.0;
            prop_assert!(rad >= lo - TAU / 8192.0 && rad <= hi + TAU / 8192.0);
        }
    }
}
