//! Instruction counts of the other units of work, beside `step_instructions` (the RR step):
//! run `n` steps so that `valgrind --tool=callgrind` can count one (the difference of two runs).
//!
//! Usage: `step_modes [n] [rr|rr_raw|pi|advance]`: `n` (default 1000) steps of the RR controller
//! (`Controller::step`), of the same with the pitch estimator off, of the PI one, or RR
//! communication steps of 1 ms with the outputs (`Controller::advance`, the FMU's unit of work). Its RR figure differs from
//! `step_instructions`' by how the compiler lays out the calling loop; compare each example's
//! figures with its own.

use uvms_zmp::config::DEFAULT_Q0;
use uvms_zmp::controller::Inputs;
use uvms_zmp::{Config, Mode, TestbedController};

fn main() {
    let mut args = std::env::args().skip(1);
    let n: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1000);
    let (mode, advance, estimator) = match args.next().as_deref() {
        None | Some("rr") => (Mode::RedundancyResolution, false, true),
        Some("rr_raw") => (Mode::RedundancyResolution, false, false),
        Some("pi") => (Mode::PseudoInverse, false, true),
        Some("advance") => (Mode::RedundancyResolution, true, true),
        Some(other) => {
            eprintln!("unknown mode `{other}`: rr, rr_raw, pi or advance");
            std::process::exit(2);
        }
    };
    let mut config = Config::default();
    config.controller.mode = mode;
    config.pitch_estimator.enabled = estimator;
    let mut c = TestbedController::new(&config).expect("default config is valid");
    let mut inputs = Inputs::<3> {
        q_meas: DEFAULT_Q0,
        ..Inputs::default()
    };
    c.initialize(0.0, &inputs).expect("finite inputs");
    let mut checksum = 0.0;
    if advance {
        for k in 0..n {
            // As in the bench: the servos follow the commands exactly.
            inputs.q_meas = c.last_outputs().q_cmd;
            let o = c
                .advance(std::hint::black_box(k as f64 * 1e-3), 1e-3, &inputs)
                .expect("a valid step");
            checksum += o.qd_cmd[0];
        }
    } else {
        for k in 0..n {
            let r = c
                .step(std::hint::black_box(k as f64 * 1e-3), 1e-3, &inputs)
                .expect("a valid step");
            checksum += r.qd[0];
        }
    }
    println!("{n} steps, checksum {checksum}");
}
