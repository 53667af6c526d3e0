//! A deterministic speed figure for noisy machines: run `n` RR controller steps, so that
//! `valgrind --tool=callgrind` can count the instructions of one step
//! (`scripts/instructions.sh` runs it for two values of `n` and prints the difference per step).
//! Wall-clock figures come from `cargo bench`; this one does not depend on the neighbours.

use uvms_zmp::config::DEFAULT_Q0;
use uvms_zmp::controller::Inputs;
use uvms_zmp::{Config, TestbedController};

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1000);
    let mut c = TestbedController::new(&Config::default()).expect("default config is valid");
    let inputs = Inputs::<3> {
        q_meas: DEFAULT_Q0,
        ..Inputs::default()
    };
    c.initialize(0.0, &inputs).expect("finite inputs");
    let mut checksum = 0.0;
    for k in 0..n {
        let r = c
            .step(std::hint::black_box(k as f64 * 1e-3), 1e-3, &inputs)
            .expect("a valid step");
        checksum += r.qd[0];
    }
    println!("{n} steps, checksum {checksum}");
}
