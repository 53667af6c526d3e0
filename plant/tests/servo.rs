//! The servo model as the plant runs it: the step response's shape (no overshoot beyond what the
//! configured damping gives), the speed and acceleration limits, quantisation, feed-forward.

use uvms_plant::dynamics::JOINT;
use uvms_plant::params::ServoParams;
use uvms_plant::{Plant, PlantInputs, PlantParams};

const H: f64 = 1e-3;

fn params(servo: ServoParams) -> PlantParams {
    PlantParams {
        servos: [servo; 3],
        ..PlantParams::default()
    }
}

/// Joint 3's response to a step of `step` rad from `q0`: (time, q, qd, qdd) every millisecond.
fn response(p: &PlantParams, step: f64, seconds: f64) -> Vec<(f64, f64, f64, f64)> {
    let q0 = [-0.7, 1.3, 0.9];
    let mut plant = Plant::at_equilibrium(p, q0).unwrap();
    let inputs = PlantInputs::hold([q0[0], q0[1], q0[2] + step]);
    (0..(seconds / H) as usize)
        .map(|_| {
            let o = *plant.step(&inputs, H).unwrap();
            let s = plant.state();
            (
                o.time,
                s.position[JOINT + 2] - q0[2],
                s.velocity[JOINT + 2],
                plant.acceleration()[JOINT + 2],
            )
        })
        .collect()
}

/// Small steps (no limit reached): critically damped or over-damped servos do not overshoot;
/// under-damped ones overshoot by the second-order figure exp(-pi zeta / sqrt(1 - zeta^2)).
#[test]
fn small_step_overshoot_is_the_damping_ratios() {
    let step = 0.01;
    for zeta in [0.3, 0.5, 0.7, 1.0, 1.5] {
        let p = params(ServoParams {
            damping_ratio: zeta,
            ..ServoParams::default()
        });
        let r = response(&p, step, 3.0);
        let peak = r.iter().map(|x| x.1).fold(f64::MIN, f64::max);
        let overshoot = (peak - step) / step;
        let expected = if zeta < 1.0 {
            (-core::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp()
        } else {
            0.0
        };
        assert!(
            (overshoot.max(0.0) - expected).abs() < 0.005,
            "zeta {zeta}: overshoot {overshoot} vs {expected}"
        );
        // Settled at the command.
        assert!((r.last().unwrap().1 - step).abs() < 1e-6 * step.max(1.0));
        // The limits were not reached: this is the linear response.
        assert!(r
            .iter()
            .all(|x| x.2.abs() < 0.5 * p.servos[2].velocity_limit));
    }
    // The natural frequency: the critically damped response is 1 - (1 + w t) e^(-w t).
    let p = params(ServoParams::default());
    let w = p.servos[2].natural_frequency;
    for (t, q, _, _) in response(&p, step, 0.5) {
        let expected = step * (1.0 - (1.0 + w * t) * (-w * t).exp());
        assert!(
            (q - expected).abs() < 1e-6 * step,
            "t {t}: {q} vs {expected}"
        );
    }
}

/// A large step: the speed limit is reached and held, the acceleration stays within its
/// limit, and the critically damped servo still does not overshoot (it brakes in time).
#[test]
fn large_step_holds_the_limits_without_overshoot() {
    for (omega, zeta) in [(20.0, 1.0), (40.0, 1.0), (10.0, 1.5), (20.0, 1.2)] {
        let servo = ServoParams {
            natural_frequency: omega,
            damping_ratio: zeta,
            ..ServoParams::default()
        };
        let p = params(servo);
        for step in [1.5, -2.0, 0.6] {
            let r = response(&p, step, 4.0);
            let vmax = r.iter().map(|x| x.2.abs()).fold(0.0, f64::max);
            let amax = r.iter().map(|x| x.3.abs()).fold(0.0, f64::max);
            assert!(vmax <= servo.velocity_limit * (1.0 + 1e-9), "speed {vmax}");
            assert!(
                amax <= servo.acceleration_limit * (1.0 + 1e-12),
                "acceleration {amax}"
            );
            if servo == ServoParams::default() {
                // The limits shaped the motion (the test is not vacuous).
                if step.abs() > 1.0 {
                    assert!(
                        vmax > 0.99 * servo.velocity_limit,
                        "speed limit reached: {vmax}"
                    );
                }
                assert!(
                    amax > 0.99 * servo.acceleration_limit,
                    "acceleration limit reached"
                );
            }
            let beyond = r
                .iter()
                .map(|x| (x.1 - step) * step.signum())
                .fold(f64::MIN, f64::max);
            assert!(
                beyond < 1e-6,
                "{omega} {zeta}: overshoot {beyond} rad on a {step} rad step"
            );
            assert!((r.last().unwrap().1 - step).abs() < 1e-6, "settled");
            // Monotone: the servo never moves backwards on the way.
            assert!(r.iter().all(|x| x.2 * step >= -1e-9));
        }
    }
}

/// The reported joints are quantised to 4096 ticks per turn (or not, when switched off).
#[test]
fn measured_joints_are_quantised() {
    let tick = core::f64::consts::TAU / 4096.0;
    let q0 = [0.123, -0.456, 0.789];
    let plant = Plant::new(&PlantParams::default(), q0).unwrap();
    for (i, q) in plant.outputs().q.iter().enumerate() {
        let ticks = q / tick;
        assert!((ticks - ticks.round()).abs() < 1e-9);
        assert!((q - q0[i]).abs() <= 0.5 * tick);
    }
    let p = params(ServoParams {
        quantise: false,
        ..ServoParams::default()
    });
    assert_eq!(Plant::new(&p, q0).unwrap().outputs().q, q0);
}

/// Velocity feed-forward: following a ramp, the lag falls from `2 zeta v / omega` without it to
/// none with full feed-forward.
#[test]
fn velocity_feedforward_removes_the_ramp_lag() {
    let v = 0.2;
    let lag = |kff: f64| {
        let p = params(ServoParams {
            velocity_feedforward: kff,
            ..ServoParams::default()
        });
        let mut plant = Plant::new(&p, [0.0; 3]).unwrap();
        let mut inputs = PlantInputs::default();
        for k in 0..2000 {
            let t = (k + 1) as f64 * H;
            inputs.q_cmd = [0.0, 0.0, v * t];
            inputs.qd_cmd = [0.0, 0.0, v];
            plant.step(&inputs, H).unwrap();
        }
        inputs.q_cmd[2] - plant.state().position[JOINT + 2]
    };
    let s = ServoParams::default();
    let expected = 2.0 * s.damping_ratio * v / s.natural_frequency;
    // Each step holds the ramp's value at its end: half a step ahead of it on average.
    assert!(
        (lag(0.0) - (expected - 0.5 * v * H)).abs() < 1e-6,
        "{} vs {expected}",
        lag(0.0)
    );
    assert!((lag(1.0) + 0.5 * v * H).abs() < 1e-6, "{}", lag(1.0));
}
