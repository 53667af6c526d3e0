//! A new servo family and a new IMU need nothing but their trait: two in-memory devices (one
//! `impl Servos`, one `impl AttitudeSensor`, nothing else) make a `Testbed` that the loop drives
//! through `cycle::Devices` with the same start-up order, state checks, stops and log columns as
//! the rig's Dynamixel + Xsens testbed.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use uvms_hil::config::OnFault;
use uvms_hil::cycle::{Command, Devices, Fault, Reading, StopPlan};
use uvms_hil::devices::{AttitudeSensor, Report, Sample, ServoCounters, Servos, Testbed};

/// The calls of both devices, in order.
type Calls = Arc<Mutex<Vec<String>>>;

/// Two servos in memory: a goal is reached at once; limits [-1, 1] rad.
struct MemServos {
    calls: Calls,
    q: [f64; 2],
    torque: bool,
    fail_enable: bool,
    writes: u64,
    /// The joint velocities [rad/s] and currents [A] it measures, if it does.
    present: Option<([f64; 2], [f64; 2])>,
}

impl Servos for MemServos {
    fn label(&self) -> &str {
        "mem servos"
    }
    fn joints(&self) -> usize {
        2
    }
    fn probe(&mut self, report: &mut dyn FnMut(&str)) -> Result<(), Fault> {
        self.calls.lock().unwrap().push("probe".into());
        report("mem servos: 2 servos found");
        Ok(())
    }
    fn prepare(&mut self, _report: &mut dyn FnMut(&str)) -> Result<(), Fault> {
        self.calls.lock().unwrap().push("prepare".into());
        Ok(())
    }
    fn initial_positions(&mut self, q: &mut [f64]) -> Result<(), Fault> {
        self.calls.lock().unwrap().push("initial_positions".into());
        q.copy_from_slice(&self.q);
        Ok(())
    }
    fn enable(&mut self, first_goals: &[f64]) -> Result<(), Fault> {
        self.calls.lock().unwrap().push("enable".into());
        if self.fail_enable {
            return Err(Fault::new("mem servo 2", "no reply to Torque Enable"));
        }
        self.write_goals(first_goals)?;
        self.torque = true;
        Ok(())
    }
    fn read_positions(&mut self, q: &mut [f64]) -> Result<(), Fault> {
        self.calls.lock().unwrap().push("read_positions".into());
        q.copy_from_slice(&self.q);
        Ok(())
    }
    fn write_goals(&mut self, q: &[f64]) -> Result<(), Fault> {
        if let Some(i) = q.iter().position(|v| !(-1.0..=1.0).contains(v)) {
            return Err(Fault::new(
                format!("mem servo {}", i + 1),
                format!("goal {} rad outside [-1, 1]; not sent", q[i]),
            ));
        }
        self.calls
            .lock()
            .unwrap()
            .push(format!("write_goals {q:?}"));
        self.q.copy_from_slice(q);
        self.writes += 1;
        Ok(())
    }
    fn hold(&mut self) -> Result<(), Fault> {
        self.calls.lock().unwrap().push("hold".into());
        Ok(())
    }
    fn torque_off(&mut self) -> Result<(), Fault> {
        self.calls.lock().unwrap().push("torque_off".into());
        self.torque = false;
        Ok(())
    }
    fn counters(&self) -> ServoCounters {
        ServoCounters {
            missed: self.writes,
            crc_errors: 2,
            late_bytes: 3,
        }
    }
    fn velocities(&self) -> Option<&[f64]> {
        self.present.as_ref().map(|(v, _)| &v[..])
    }
    fn currents(&self) -> Option<&[f64]> {
        self.present.as_ref().map(|(_, i)| &i[..])
    }
}

/// An IMU in memory: a fresh sample on every read, its counter counting.
struct MemImu {
    calls: Calls,
    counter: u16,
}

impl AttitudeSensor for MemImu {
    fn label(&self) -> &str {
        "mem imu"
    }
    fn bring_up(&mut self) -> Result<String, Fault> {
        self.calls.lock().unwrap().push("bring_up".into());
        Ok("mem imu: verified".into())
    }
    fn watch(&mut self) -> Result<String, Fault> {
        self.calls.lock().unwrap().push("watch".into());
        Ok("mem imu: streaming".into())
    }
    fn read(&mut self) -> Result<Sample, Fault> {
        self.calls.lock().unwrap().push("imu read".into());
        self.counter += 1;
        Ok(Sample {
            pitch: 0.05,
            pitch_rate: -0.01,
            counter: Some(self.counter),
            at: Instant::now(),
        })
    }
}

fn capture() -> (Report, Arc<Mutex<Vec<String>>>) {
    let lines = Arc::new(Mutex::new(Vec::new()));
    let l = lines.clone();
    let report: Report = Box::new(move |line: &str| l.lock().unwrap().push(line.to_string()));
    (report, lines)
}

fn testbed(fail_enable: bool) -> (Testbed<MemServos, MemImu>, Calls, Arc<Mutex<Vec<String>>>) {
    let calls = Calls::default();
    let servos = MemServos {
        calls: calls.clone(),
        q: [0.1, -0.2],
        torque: false,
        fail_enable,
        writes: 0,
        present: None,
    };
    let imu = MemImu {
        calls: calls.clone(),
        counter: 0,
    };
    let (report, lines) = capture();
    (Testbed::new(servos, Some(imu), report), calls, lines)
}

fn command(q: [f64; 2]) -> Command {
    let mut c = Command::default();
    c.q[..2].copy_from_slice(&q);
    c
}

fn take(calls: &Calls) -> Vec<String> {
    std::mem::take(&mut *calls.lock().unwrap())
}

#[test]
fn a_new_family_is_driven_through_devices() {
    let (mut tb, calls, lines) = testbed(false);
    let first = tb.start().expect("start");
    assert_eq!(&first.q[..3], &[0.1, -0.2, 0.0]);
    assert_eq!((first.pitch, first.pitch_rate), (0.05, -0.01));
    assert_eq!(
        take(&calls),
        [
            "probe",
            "prepare",
            "bring_up",
            "initial_positions",
            "imu read"
        ]
    );
    assert!(tb.start().is_err(), "started twice");
    let f = tb.write(0.0, 0.01, &command([0.0, 0.0])).unwrap_err();
    assert_eq!(f.to_string(), "runner: a goal write before torque enable");
    assert!(take(&calls).is_empty(), "nothing sent before enable");

    tb.enable(&command([0.3, 0.4])).expect("enable");
    assert!(tb.enable_attempted());
    assert!(tb.servos().torque);
    assert_eq!(take(&calls), ["enable", "write_goals [0.3, 0.4]"]);

    // one cycle: one group read, the latest sample, one group write, the log's columns
    let mut r = Reading::default();
    tb.read(0.01, &mut r).expect("read");
    assert_eq!(&r.q[..2], &[0.3, 0.4]);
    assert_eq!(r.pitch, 0.05);
    tb.write(0.01, 0.01, &command([0.5, -0.5])).expect("write");
    assert_eq!(
        take(&calls),
        ["read_positions", "imu read", "write_goals [0.5, -0.5]"]
    );
    assert_eq!(
        tb.extra_names(),
        [
            "imu_age_s",
            "imu_counter",
            "bus_missed",
            "bus_crc_errors",
            "bus_late_bytes"
        ]
    );
    let mut extra = [f64::NAN; 5];
    tb.extra(&mut extra).expect("extra");
    assert!(extra[0] >= 0.0 && extra[0] < 1.0, "age {}", extra[0]);
    assert_eq!(&extra[1..], &[2.0, 2.0, 2.0, 3.0]);

    // a goal outside the limits is the family's fault, and nothing is sent
    let f = tb.write(0.02, 0.01, &command([0.0, 1.5])).unwrap_err();
    assert_eq!(f.device, "mem servo 2");
    assert!(take(&calls).is_empty());

    tb.stop(plan(OnFault::Hold)).expect("hold");
    tb.stop(plan(OnFault::TorqueOff))
        .expect("a second stop does nothing");
    assert_eq!(
        take(&calls),
        ["hold", "torque_off"],
        "a bounded hold, then off"
    );
    assert!(!tb.servos().torque, "the hold ends with the torque off");
    assert!(tb.write(0.03, 0.01, &command([0.0, 0.0])).is_err());

    let text = lines.lock().unwrap().join("\n");
    for want in [
        "mem servos: 2 servos found",
        "mem imu: verified",
        "mem servos: initial positions [+0.1000, -0.2000] rad (one group read)",
        "mem servos: torque on, the first goals sent (the controller is initialised)",
        "mem servos: stop: holding the last goals with the torque on for 0 s (safety.hold_s)",
        "mem servos: stop: torque off (confirmed by every servo)",
    ] {
        assert!(text.contains(want), "{want:?} in\n{text}");
    }
}

fn plan(how: OnFault) -> StopPlan {
    StopPlan {
        how,
        hold_s: 0.0,
        bus_usable: true,
    }
}

#[test]
fn torque_off_check_and_no_imu() {
    let (mut tb, calls, lines) = testbed(false);
    tb.start().unwrap();
    tb.enable(&command([0.0, 0.0])).unwrap();
    take(&calls);
    tb.stop(plan(OnFault::TorqueOff)).expect("torque off");
    assert_eq!(take(&calls), ["torque_off"]);
    assert!(!tb.servos().torque);
    assert!(lines
        .lock()
        .unwrap()
        .iter()
        .any(|l| l == "mem servos: stop: torque off (confirmed by every servo)"));

    // check --ping: the probe and the watch, nothing else
    let (mut tb, calls, lines) = testbed(false);
    tb.check().expect("check");
    assert_eq!(take(&calls), ["probe", "watch"]);
    assert!(lines
        .lock()
        .unwrap()
        .iter()
        .any(|l| l == "mem imu: streaming"));

    // without an IMU: pitch 0, the IMU's columns NaN
    let calls = Calls::default();
    let servos = MemServos {
        calls: calls.clone(),
        q: [0.1, -0.2],
        torque: false,
        fail_enable: false,
        writes: 0,
        present: None,
    };
    let mut tb = Testbed::<MemServos, MemImu>::new(servos, None, capture().0);
    assert!(tb.attitude().is_none());
    let r = tb.start().unwrap();
    assert_eq!(r.pitch, 0.0);
    assert_eq!(take(&calls), ["probe", "prepare", "initial_positions"]);
    tb.enable(&command([0.0, 0.0])).unwrap();
    let mut r = Reading::default();
    tb.read(0.01, &mut r).unwrap();
    let mut extra = [0.0; 5];
    tb.extra(&mut extra).unwrap();
    assert!(extra[0].is_nan() && extra[1].is_nan());
}

#[test]
fn refusals_leave_the_torque_off() {
    // a failed enable: the testbed is stopped, nothing more is sent
    let (mut tb, calls, _) = testbed(true);
    tb.start().unwrap();
    take(&calls);
    let f = tb.enable(&command([0.0, 0.0])).unwrap_err();
    assert_eq!(f.device, "mem servo 2");
    assert!(tb.enable_attempted());
    assert!(tb.write(0.0, 0.01, &command([0.0, 0.0])).is_err());
    tb.stop(plan(OnFault::TorqueOff)).unwrap();
    assert_eq!(take(&calls), ["enable"]);

    // a stop asked for during the start-up: enable refuses before the servos see it
    static STOP: AtomicBool = AtomicBool::new(false);
    let (tb, calls, _) = testbed(false);
    let mut tb = tb.with_stop_flag(&STOP);
    tb.start().unwrap();
    take(&calls);
    STOP.store(true, Ordering::Relaxed);
    let f = tb.enable(&command([0.0, 0.0])).unwrap_err();
    assert!(f.to_string().contains("the torque was not enabled"), "{f}");
    assert!(!tb.enable_attempted());
    assert!(take(&calls).is_empty());
    assert!(!tb.servos().torque);
}

#[test]
fn a_family_that_measures_velocity_and_current_gets_their_columns() {
    let calls = Calls::default();
    let servos = MemServos {
        calls: calls.clone(),
        q: [0.1, -0.2],
        torque: false,
        fail_enable: false,
        writes: 0,
        present: Some(([0.5, -0.25], [-1.5, 0.75])),
    };
    let imu = MemImu {
        calls: calls.clone(),
        counter: 0,
    };
    let mut tb = Testbed::new(servos, Some(imu), capture().0);
    // the columns are known before the start-up (the loop opens the log with them)
    let names = tb.extra_names();
    assert_eq!(
        names,
        [
            "imu_age_s",
            "imu_counter",
            "bus_missed",
            "bus_crc_errors",
            "bus_late_bytes",
            "joint_1_velocity",
            "joint_2_velocity",
            "joint_1_current",
            "joint_2_current"
        ]
    );
    tb.start().unwrap();
    tb.enable(&command([0.0, 0.0])).unwrap();
    let mut r = Reading::default();
    tb.read(0.01, &mut r).unwrap();
    let mut extra = [f64::NAN; 9];
    tb.extra(&mut extra).unwrap();
    assert_eq!(&extra[2..], &[1.0, 2.0, 3.0, 0.5, -0.25, -1.5, 0.75]);
    // a shorter buffer takes what fits
    let mut short = [f64::NAN; 6];
    tb.extra(&mut short).unwrap();
    assert_eq!(short[5], 0.5);
}
