//! One full controller step: the pitch estimator, kinematics, Jacobian, damped pseudo-inverse,
//! quasi-static ZMP and its gradient, index gradient, null-space term, limit checks, integration
//! (`Controller::step`; also with the estimator off, for its cost in the same run), and the FMU's unit of work, `Controller::advance` over one 1 ms
//! communication step (the step plus the outputs).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use uvms_zmp::config::DEFAULT_Q0;
use uvms_zmp::controller::Inputs;
use uvms_zmp::{Config, Mode, TestbedController};

fn controller(mode: Mode) -> (TestbedController, Inputs<3>) {
    controller_with(mode, true)
}

fn controller_with(mode: Mode, estimator: bool) -> (TestbedController, Inputs<3>) {
    let mut config = Config::default();
    config.controller.mode = mode;
    config.pitch_estimator.enabled = estimator;
    let mut c = TestbedController::new(&config).unwrap();
    let inputs = Inputs::<3> {
        q_meas: DEFAULT_Q0,
        ..Inputs::default()
    };
    c.initialize(0.0, &inputs).unwrap();
    (c, inputs)
}

fn bench(crit: &mut Criterion) {
    for (name, mode, estimator) in [
        ("rr_step", Mode::RedundancyResolution, true),
        ("rr_step_estimator_off", Mode::RedundancyResolution, false),
        ("pi_step", Mode::PseudoInverse, true),
    ] {
        crit.bench_function(name, |b| {
            let (mut c, inputs) = controller_with(mode, estimator);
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
    crit.bench_function("resolve_2x3", |b| {
        use uvms_zmp::redundancy::{resolve, Damping, JointBounds, JointState, NullSpaceTerm};
        let config = Config::default();
        let chain = uvms_zmp::kinematics::Chain::<3>::from_config(&config).unwrap();
        let q = nalgebra::SVector::from(DEFAULT_Q0);
        let jac = chain.ee_jacobian(&chain.forward(&q));
        let bounds = JointBounds {
            q_min: nalgebra::SVector::from_fn(|i, _| config.links[i].q_min),
            q_max: nalgebra::SVector::from_fn(|i, _| config.links[i].q_max),
            qd_max: nalgebra::SVector::from_fn(|i, _| config.links[i].qd_max),
            qdd_max: nalgebra::SVector::from_fn(|i, _| config.links[i].qdd_max),
        };
        let damping = Damping {
            sigma_threshold: 0.04,
            lambda_max: 0.04,
        };
        let v = nalgebra::Vector2::new(0.02, 0.0);
        let term = NullSpaceTerm {
            gamma: nalgebra::SVector::from([0.3, -0.2, 0.1]),
            approach: None,
        };
        let joints = JointState {
            q,
            dt: 1e-3,
            qd_prev: nalgebra::SVector::from([0.3, -0.2, 0.1]),
            null_prev: nalgebra::SVector::from([0.3, -0.2, 0.1]),
        };
        b.iter(|| {
            resolve(
                black_box(&jac),
                black_box(&v),
                Some(black_box(&term)),
                black_box(&joints),
                &bounds,
                &damping,
            )
        })
    });
    crit.bench_function("mass_moment", |b| {
        let chain = uvms_zmp::kinematics::Chain::<3>::from_config(&Config::default()).unwrap();
        let pose = chain.forward(&nalgebra::SVector::from(DEFAULT_Q0));
        b.iter(|| chain.mass_moment(black_box(&pose)))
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
