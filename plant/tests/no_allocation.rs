//! A plant step allocates nothing (allocations counted on the test's own thread).

mod common;

#[path = "../../tests/support/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations_in;
use uvms_plant::params::ImuParams;
use uvms_plant::{Plant, PlantInputs, PlantParams};

#[test]
fn plant_steps_do_not_allocate() {
    let mut p = common::with_all_inertias(PlantParams::default());
    p.thruster.enabled = true;
    p.imu = ImuParams {
        pitch_noise_std: 1e-3,
        rate_noise_std: 1e-3,
        ..ImuParams::default()
    };
    for l in &mut p.links {
        l.drag_quadratic = 10.0;
        l.drag_rotational = 0.1;
    }
    let q = [-0.7, 1.3, 0.9];
    let mut plant = Plant::at_equilibrium(&p, q).unwrap();
    let ((), allocations) = allocations_in(|| {
        for k in 0..3000 {
            let mut inputs = PlantInputs::hold([q[0] + 0.3 * (k as f64 * 1e-3).sin(), q[1], q[2]]);
            inputs.disturbance = [0.1, -0.1, 0.05];
            // Single steps, a long step with sub-steps, and refused inputs and steps.
            plant.step(&inputs, 1e-3).unwrap();
            plant.step(&inputs, 3.5e-3).unwrap();
            let mut bad = inputs;
            bad.qd_cmd[0] = f64::NAN;
            assert!(plant.step(&bad, 1e-3).is_err());
            assert!(plant.step(&inputs, -1.0).is_err());
            let _ = plant.energy();
            let _ = plant.outputs();
        }
    });
    assert_eq!(allocations, 0);
}
