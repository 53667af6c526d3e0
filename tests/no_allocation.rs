//! A controller step allocates nothing (allocations counted on the test's own thread).

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations_in;
use uvms_zmp::controller::Inputs;
use uvms_zmp::{Config, Mode, TestbedController};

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
        let ((), allocations) = allocations_in(|| {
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
        });
        assert_eq!(
            allocations, 0,
            "{mode:?}: {allocations} allocations in 2000 cycles"
        );
    }
}

#[test]
fn the_counter_sees_an_allocation() {
    let (v, allocations) = allocations_in(|| Vec::<u8>::with_capacity(16));
    assert_eq!(allocations, 1);
    drop(v);
}
