//! One full controller step: kinematics, Jacobian, damped pseudo-inverse, quasi-static ZMP and
//! its gradient, index gradient, null-space term, limit checks, integration
//! (`Controller::step`), and the FMU's unit of work, `Controller::advance` over one 1 ms
//! communication step (the step plus the outputs).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use uvms_zmp::config::DEFAULT_Q0;
use uvms_zmp::controller::Inputs;
use uvms_zmp::{Config, Mode, TestbedController};

fn controller(mode: Mode) -> (TestbedController, Inputs<3>) {
    let mut config = Config::default();
    config.controller.mode = mode;
    let mut c = TestbedController::new(&config).unwrap();
    let inputs = Inputs::<3> {
        q_meas: DEFAULT_Q0,
        ..Inputs::default()
    };
    c.initialize(0.0, &inputs).unwrap();
    (c, inputs)
}

fn bench(crit: &mut Criterion) {
    for (name, mode) in [
        ("rr_step", Mode::RedundancyResolution),
        ("pi_step", Mode::PseudoInverse),
    ] {
        crit.bench_function(name, |b| {
            let (mut c, inputs) = controller(mode);
            let start = c.state();
            let mut k = 0u64;
            b.iter(|| {
                // Stay on the paper's trajectory: restart every 6 s of simulated time.
                if k == 6000 {
                    c.set_state(&start);
                    k = 0;
                }
                let r = c.step(
                    black_box(k as f64 * 1e-3),
                    black_box(1e-3),
                    black_box(&inputs),
                );
                k += 1;
                r
            })
        });
    }
    crit.bench_function("forward_kinematics", |b| {
        let chain = uvms_zmp::kinematics::Chain::<3>::from_config(&Config::default()).unwrap();
        let q = nalgebra::SVector::from(DEFAULT_Q0);
        b.iter(|| chain.forward(black_box(&q)))
    });
    crit.bench_function("rr_advance_1ms_with_outputs", |b| {
        let (mut c, mut inputs) = controller(Mode::RedundancyResolution);
        let start = c.state();
        let mut k = 0u64;
        b.iter(|| {
            if k == 6000 {
                c.set_state(&start);
                k = 0;
            }
            inputs.q_meas = c.last_outputs().q_cmd;
            let o = *c
                .advance(black_box(k as f64 * 1e-3), 1e-3, black_box(&inputs))
                .unwrap();
            k += 1;
            o
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
