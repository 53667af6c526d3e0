//! Cost of one 1 ms step of the default plant (four RK4 stages of the full 6-DOF equations, the
//! outputs). Not a test: wall-clock on a shared machine is noisy, so this prints the median of
//! several timed batches. Run: `cargo bench -p uvms_plant`.

use std::hint::black_box;
use std::time::Instant;

use uvms_plant::{Plant, PlantInputs, PlantParams};

fn main() {
    let params = PlantParams::default();
    let q0 = [-0.7422, 1.2, 0.9];
    let mut plant = Plant::at_equilibrium(&params, q0).expect("default equilibrium");
    let batch = 20_000;
    let mut medians = Vec::new();
    for _ in 0..15 {
        let start = Instant::now();
        for k in 0..batch {
            // A slow joint-1 oscillation keeps the servos, the floater and the damping busy.
            let t = plant.time();
            let inputs = PlantInputs::hold([q0[0] + 0.2 * (0.5 * t).sin(), q0[1], q0[2]]);
            let out = plant.step(black_box(&inputs), 1e-3).expect("step");
            black_box(out.pitch + k as f64);
        }
        medians.push(start.elapsed().as_secs_f64() / batch as f64);
    }
    medians.sort_by(f64::total_cmp);
    println!(
        "plant step (h = 1 ms, default model): median {:.0} ns, range {:.0}-{:.0} ns over {} batches of {}",
        medians[medians.len() / 2] * 1e9,
        medians[0] * 1e9,
        medians[medians.len() - 1] * 1e9,
        medians.len(),
        batch
    );
}
