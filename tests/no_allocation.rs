//! A controller step allocates nothing: a counting global allocator in this test binary.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use uvms_zmp::controller::Inputs;
use uvms_zmp::{Config, Mode, TestbedController};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// The allocator only counts and forwards to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: forwarded unchanged to the system allocator, whose contract the caller meets.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: as for `alloc` and `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn controller_steps_do_not_allocate() {
    for mode in [
        Mode::PseudoInverse,
        Mode::RedundancyResolution,
        Mode::PitchControl,
    ] {
        let mut config = Config::default();
        config.controller.mode = mode;
        let mut c = TestbedController::new(&config).unwrap();
        let mut inputs = Inputs::<3> {
            q_meas: [0.1375, -1.43, 2.29],
            pitch_ref: -0.2,
            ..Inputs::default()
        };
        c.initialize(0.0, &inputs).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        for k in 0..2000 {
            inputs.q_meas = c.last_outputs().q_cmd;
            inputs.pitch_meas = -0.0001 * k as f64;
            // A long step with sub-steps, a refused input, and single steps.
            c.advance(k as f64 * 0.003, 0.003, &inputs).unwrap();
            let mut bad = inputs;
            bad.q_meas[1] = f64::NAN;
            assert!(c.advance(0.0, 0.001, &bad).is_err());
            let _ = c.step(k as f64 * 0.003, 0.001, &inputs);
            let _ = c.state();
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(
            after - before,
            0,
            "{mode:?}: {} allocations in 2000 cycles",
            after - before
        );
    }
}
