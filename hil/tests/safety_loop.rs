//! The loop's own safety monitors, through `cycle::run` with the controller FMU and in-memory
//! devices that misbehave on cue: a panic in a device call, cycles that end late (overruns), a
//! stall longer than `safety.max_late_periods`, a stop that fails. Each test fails when its
//! monitor is removed: the loop would run on (or report a stop that did not happen).

mod devices_support;

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use uvms_hil::config::{Config, OnFault};
use uvms_hil::cycle::{
    self, Command, ControllerIo, Devices, Ending, Fault, Live, LoopSpec, Reading, StopPlan,
};
use uvms_hil::fmu_host::Fmu;
use uvms_hil::safety::Source;

/// What the devices do wrong, from which cycle on.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Trouble {
    None,
    /// `read` panics.
    Panic,
    /// `read` takes this long every cycle.
    Slow(Duration),
    /// `read` takes this long once.
    StallOnce(Duration),
    /// `stop` cannot confirm the torque off.
    StopFails,
}

/// Three joints at rest at the Section IV start, answering at once.
struct Mem {
    q: [f64; 3],
    from_cycle: u64,
    cycles: u64,
    trouble: Trouble,
    stops: Vec<StopPlan>,
    stalled: bool,
}

impl Mem {
    fn new(trouble: Trouble, from_cycle: u64) -> Mem {
        Mem {
            q: [0.1375, -1.429283110697596, 2.2885074460962604],
            from_cycle,
            cycles: 0,
            trouble,
            stops: Vec::new(),
            stalled: false,
        }
    }
}

impl Devices for Mem {
    fn start(&mut self) -> Result<Reading, Fault> {
        let mut r = Reading::default();
        r.q[..3].copy_from_slice(&self.q);
        Ok(r)
    }
    fn enable(&mut self, _first: &Command) -> Result<(), Fault> {
        Ok(())
    }
    fn read(&mut self, _t: f64, out: &mut Reading) -> Result<(), Fault> {
        self.cycles += 1;
        if self.cycles > self.from_cycle {
            match self.trouble {
                Trouble::Panic => panic!("a device bug"),
                Trouble::Slow(d) => std::thread::sleep(d),
                Trouble::StallOnce(d) if !self.stalled => {
                    self.stalled = true;
                    std::thread::sleep(d);
                }
                _ => {}
            }
        }
        out.q[..3].copy_from_slice(&self.q);
        Ok(())
    }
    fn write(&mut self, _t: f64, _h: f64, cmd: &Command) -> Result<(), Fault> {
        self.q.copy_from_slice(&cmd.q[..3]);
        Ok(())
    }
    fn stop(&mut self, plan: StopPlan) -> Result<(), Fault> {
        self.stops.push(plan);
        if self.trouble == Trouble::StopFails {
            return Err(Fault::new(
                "servo 2 (id 2)",
                "no reply to a Write of Torque Enable",
            ));
        }
        Ok(())
    }
}

fn config(rate_hz: f64, duration: f64) -> Config {
    let root = devices_support::workspace_root();
    let mut c = Config::load(&root.join("hil/config/sil.toml")).expect("sil.toml");
    c.controller.fmu = devices_support::controller_fmu();
    c.cycle.rate_hz = rate_hz;
    c.cycle.duration_s = Some(duration);
    c.safety.hold_s = 0.0.try_into().unwrap();
    // the testbed's bounds, not sil.toml's tolerant ones
    c.safety.max_late_periods = 3i64.try_into().unwrap();
    c.safety.max_overruns = 5i64.try_into().unwrap();
    c
}

fn run(c: &Config, realtime: bool, devices: &mut Mem) -> cycle::Summary {
    let fmu = Fmu::load(&c.controller.fmu).expect("the controller FMU");
    let mut controller = ControllerIo::new(&fmu, c).expect("mapped");
    let stop = AtomicBool::new(false);
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("log.csv");
    cycle::run(
        LoopSpec {
            config: c,
            realtime,
            stop: &stop,
            live: Arc::new(Live::default()),
            x_zmp_index: None,
            heartbeat: None,
        },
        &fmu,
        &mut controller,
        devices,
        Path::new(&log),
    )
    .expect("the run starts")
}

fn fault(s: &cycle::Summary) -> &Fault {
    match &s.ending {
        Ending::Fault(f) => f,
        other => panic!("not a fault: {other:?}\n{}", s.report()),
    }
}

#[test]
fn a_panic_in_the_loop_ends_in_the_stop_of_a_fault() {
    let c = config(1000.0, 1.0);
    let mut d = Mem::new(Trouble::Panic, 100);
    let s = run(&c, false, &mut d);
    let f = fault(&s);
    assert_eq!(f.source, Source::Runner);
    assert!(f.what.contains("panic in the loop: a device bug"), "{f}");
    assert_eq!(s.cycles, 100);
    assert_eq!(d.stops.len(), 1, "the stop ran");
    assert_eq!(d.stops[0].how, OnFault::Hold, "safety.on_fault");
}

#[test]
fn overruns_in_a_row_are_a_fault() {
    // 200 Hz; from cycle 20 every read takes 6 ms: each cycle ends after the next deadline
    let c = config(200.0, 2.0);
    let mut d = Mem::new(Trouble::Slow(Duration::from_millis(6)), 20);
    let s = run(&c, true, &mut d);
    let f = fault(&s);
    assert_eq!(f.source, Source::Timing);
    assert!(
        f.what
            .contains("5 cycles in a row ended after the next deadline"),
        "{f}"
    );
    assert!(s.overruns >= 5, "{}", s.report());
    assert!(s.cycles < 40, "{}", s.report());
}

#[test]
fn a_stall_longer_than_max_late_periods_is_never_stepped() {
    // one read of 30 ms at 200 Hz: the next step would cover 7 periods, more than 3
    let c = config(200.0, 2.0);
    let mut d = Mem::new(Trouble::StallOnce(Duration::from_millis(30)), 20);
    let s = run(&c, true, &mut d);
    let f = fault(&s);
    assert_eq!(f.source, Source::Timing);
    assert!(
        f.what
            .contains("more than safety.max_late_periods = 3; the FMU was not stepped"),
        "{f}"
    );
    // the cycle that stalled was the last stepped
    assert_eq!(s.cycles, 21, "{}", s.report());
}

#[test]
fn the_orderly_end_stops_as_on_exit_says_and_a_failed_stop_is_said() {
    let mut c = config(1000.0, 0.2);
    c.safety.on_exit = OnFault::TorqueOff;
    let mut d = Mem::new(Trouble::None, 0);
    let s = run(&c, false, &mut d);
    assert_eq!(s.ending, Ending::Finished);
    assert_eq!(d.stops[0].how, OnFault::TorqueOff);
    assert!(s.stop_error.is_none());
    assert!(
        s.report()
            .ends_with("ending: finished; stop: torque off (done)"),
        "{}",
        s.report()
    );

    let mut d = Mem::new(Trouble::StopFails, 0);
    let s = run(&c, false, &mut d);
    assert_eq!(s.ending, Ending::Finished);
    let e = s.stop_error.as_ref().expect("the failed stop is kept");
    assert!(e.what.contains("no reply"), "{e}");
    assert!(
        s.report().ends_with(
            "stop: torque off FAILED: servo 2 (id 2): no reply to a Write of Torque Enable"
        ),
        "{}",
        s.report()
    );
}
