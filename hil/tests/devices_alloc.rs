//! The testbed's cycle allocates nothing: a counting global allocator, counting on this thread
//! only, sees no allocation in 50 cycles of `read` (one Sync Read or Fast Sync Read and the IMU
//! drain) and `write` (one Sync Write) against the fakes, nor in 10 more with a servo silent
//! (the reply timeout, a partial Fast Sync Read reply salvaged); with Present Position only and
//! with Present Current, Velocity and Position (`servos.present`, the 10-byte read and its log
//! columns). And the whole loop (`cycle::run` with the controller FMU against the fakes: the
//! FMU's binding and step, the monitors, the write, the heartbeat, the log record) allocates
//! nothing from one cycle to the next.

#[path = "../../tests/support/counting_alloc.rs"]
mod alloc_support;
mod devices_support;

use std::cell::Cell;

use devices_support::{capture, Rig, Setup};
use uvms_hil::cycle::{Command, Devices, Reading};
use uvms_hil::devices::Testbed;

use alloc_support::{COUNT, ON};

fn cycles_allocate_nothing(read: &'static str, present: &'static str) {
    let rig = Rig::new();
    let config = rig.config(&Setup {
        read,
        timeout_ms: 10.0,
        max_missed: 1000,
        present,
        ..Setup::default()
    });
    let mut tb = Testbed::open(&config, capture().0).unwrap();
    tb.start().unwrap();
    let mut c = Command::default();
    tb.enable(&c).unwrap();
    let mut r = Reading::default();
    let mut out = vec![0.0; tb.extra_names().len()];
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    for k in 0..50 {
        tb.read(0.0, &mut r).unwrap();
        c.q[0] = 0.001 * f64::from(k);
        tb.write(0.0, 0.05, &c).unwrap();
        tb.extra(&mut out).unwrap();
    }
    ON.with(|o| o.set(false));
    assert_eq!(COUNT.with(Cell::get), 0, "allocations in 50 cycles");
    rig.bus.state.lock().unwrap().silent.push(2);
    let missed = tb.bus().stats().missed;
    ON.with(|o| o.set(true));
    for _ in 0..10 {
        tb.read(0.0, &mut r).unwrap();
        tb.write(0.0, 0.05, &c).unwrap();
        tb.extra(&mut out).unwrap();
    }
    ON.with(|o| o.set(false));
    assert_eq!(COUNT.with(Cell::get), 0, "allocations with a servo silent");
    assert!(tb.bus().stats().missed >= missed + 10);
}

#[test]
fn the_counter_counts() {
    ON.with(|o| o.set(true));
    let v = std::hint::black_box(vec![1u8; 10]);
    ON.with(|o| o.set(false));
    drop(v);
    assert!(COUNT.with(Cell::get) > 0);
    COUNT.with(|c| c.set(0));
}

#[test]
fn the_cycle_allocates_nothing() {
    for present in [r#"["position"]"#, r#"["position", "velocity", "current"]"#] {
        cycles_allocate_nothing("sync", present);
        cycles_allocate_nothing("fast_sync", present);
    }
}

/// The testbed, counting allocations from the read of cycle `from` to the read of cycle `to`:
/// everything the loop does in between (the controller FMU's binding and step, the checks, the
/// speed and acceleration limits, the tracking monitor, the write, the heartbeat, the log
/// record) is inside the window.
struct Window {
    inner: Testbed,
    reads: u64,
    from: u64,
    to: u64,
    counted: u64,
}

impl Devices for Window {
    fn start(&mut self) -> Result<Reading, uvms_hil::cycle::Fault> {
        self.inner.start()
    }
    fn confirm_start(&mut self, out: &mut Reading) -> Result<(), uvms_hil::cycle::Fault> {
        self.inner.confirm_start(out)
    }
    fn enable(&mut self, first: &Command) -> Result<(), uvms_hil::cycle::Fault> {
        self.inner.enable(first)
    }
    fn read(&mut self, t: f64, out: &mut Reading) -> Result<(), uvms_hil::cycle::Fault> {
        self.reads += 1;
        if self.reads == self.from {
            COUNT.with(|c| c.set(0));
            ON.with(|on| on.set(true));
        }
        if self.reads == self.to {
            ON.with(|on| on.set(false));
            self.counted = COUNT.with(Cell::get);
        }
        self.inner.read(t, out)
    }
    fn write(&mut self, t: f64, h: f64, cmd: &Command) -> Result<(), uvms_hil::cycle::Fault> {
        self.inner.write(t, h, cmd)
    }
    fn stop(&mut self, plan: uvms_hil::cycle::StopPlan) -> Result<(), uvms_hil::cycle::Fault> {
        self.inner.stop(plan)
    }
    fn extra_names(&self) -> Vec<String> {
        self.inner.extra_names()
    }
    fn extra(&mut self, out: &mut [f64]) -> Result<(), uvms_hil::cycle::Fault> {
        self.inner.extra(out)
    }
}

#[test]
fn the_whole_loop_allocates_nothing() {
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    use uvms_hil::cycle::{self, ControllerIo, Live, LoopSpec};
    use uvms_hil::fmu_host::Fmu;
    use uvms_hil::safety::guardian::SharedPage;

    let rig = Rig::new();
    let mut config = rig.config(&Setup {
        max_missed: 1000,
        ..Setup::default()
    });
    config.cycle.duration_s = Some(2.0);
    config.safety.hold_s = 0.0.try_into().unwrap();
    let fmu = Fmu::load(devices_support::controller_fmu()).expect("the controller FMU");
    let mut controller = ControllerIo::new(&fmu, &config).expect("mapped");
    let mut devices = Window {
        inner: Testbed::open(&config, capture().0).unwrap(),
        reads: 0,
        from: 5,
        to: 35,
        counted: u64::MAX,
    };
    let page = SharedPage::create().unwrap();
    let stop = AtomicBool::new(false);
    let dir = tempfile::tempdir().unwrap();
    let summary = cycle::run(
        LoopSpec {
            config: &config,
            realtime: true,
            stop: &stop,
            live: Arc::new(Live::default()),
            x_zmp_index: Some(0),
            heartbeat: Some(page.get()),
        },
        &fmu,
        &mut controller,
        &mut devices,
        &dir.path().join("log.csv"),
    )
    .expect("run");
    assert!(summary.cycles >= 35, "{}", summary.report());
    assert_eq!(devices.counted, 0, "allocations in 30 cycles of the loop");
}
