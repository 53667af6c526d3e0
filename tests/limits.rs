//! The limits mean what they say, in every step of every mode: the total joint speed within
//! `qd_max`, the total joint acceleration (the change of the commanded rate over a step, over
//! the step) within `qdd_max`, the joints within their position limits; where the task alone
//! would need more, it is slowed and status value 16 says so. Random starts, references, gains,
//! limits and step sizes, not only the default run.

use proptest::prelude::*;
use uvms_zmp::config::{Frame, TrajectorySource};
use uvms_zmp::controller::Inputs;
use uvms_zmp::redundancy::Flags;
use uvms_zmp::{Config, Mode, TestbedController};

#[derive(Debug, Clone)]
struct Case {
    mode: Mode,
    source: TrajectorySource,
    frame: Frame,
    q0: [f64; 3],
    target: [f64; 2],
    delta_x: f64,
    kappa: f64,
    k_task: f64,
    qd_max: f64,
    qdd_max: f64,
    h: f64,
    pitch_amplitude: f64,
    jumps: bool,
}

fn case() -> impl Strategy<Value = Case> {
    (
        prop_oneof![
            Just(Mode::PseudoInverse),
            Just(Mode::RedundancyResolution),
            Just(Mode::PitchControl)
        ],
        prop_oneof![
            Just(TrajectorySource::Internal),
            Just(TrajectorySource::External)
        ],
        prop_oneof![Just(Frame::Body), Just(Frame::Earth)],
        prop::array::uniform3(-1.4f64..1.4),
        (-0.3f64..0.3, 0.3f64..0.62),
        -0.08f64..0.08,
        (0.5f64..60.0, 1.0f64..40.0),
        (0.3f64..3.0, 0.5f64..10.0),
        prop_oneof![Just(1e-3), Just(2e-3), Just(5e-3)],
        (0.0f64..0.4, any::<bool>()),
    )
        .prop_map(
            |(
                mode,
                source,
                frame,
                q0,
                target,
                delta_x,
                (kappa, k_task),
                (qd_max, qdd_max),
                h,
                (pitch_amplitude, jumps),
            )| Case {
                mode,
                source,
                frame,
                q0,
                target: [target.0, target.1],
                delta_x,
                kappa,
                k_task,
                qd_max,
                qdd_max,
                h,
                pitch_amplitude,
                jumps,
            },
        )
}

fn run_case(c: &Case) -> Result<(), TestCaseError> {
    let mut config = Config::default();
    config.controller.mode = c.mode;
    config.controller.kappa = c.kappa;
    config.controller.k_task = c.k_task;
    config.controller.delta_x = c.delta_x;
    config.trajectory.source = c.source;
    config.trajectory.frame = c.frame;
    config.trajectory.end = c.target;
    config.trajectory.duration = 2.0;
    for l in &mut config.links {
        l.qd_max = c.qd_max;
        l.qdd_max = c.qdd_max;
    }
    let mut ctrl = TestbedController::new(&config).unwrap();
    let mut inputs = Inputs::<3> {
        q_meas: c.q0,
        ee_ref: c.target,
        delta_x_ref: c.delta_x,
        ..Inputs::default()
    };
    ctrl.initialize(0.0, &inputs).unwrap();
    let mut qd_prev = [0.0; 3];
    let mut q_prev = ctrl.last_outputs().q_cmd;
    let steps = (3.0 / c.h) as usize;
    for k in 0..steps {
        let t = k as f64 * c.h;
        // A pitching floater (a sine), and for the external source a reference that jumps.
        let w = 1.3;
        inputs.pitch_meas = c.pitch_amplitude * (w * t).sin();
        inputs.pitch_rate_meas = c.pitch_amplitude * w * (w * t).cos();
        inputs.pitch_ref = -0.2;
        if c.jumps && k % 700 == 350 {
            inputs.ee_ref = [-inputs.ee_ref[0], inputs.ee_ref[1] - 0.05];
            inputs.delta_x_ref = -inputs.delta_x_ref;
        }
        inputs.q_meas = ctrl.last_outputs().q_cmd;
        let o = *ctrl.advance(t, c.h, &inputs).unwrap();
        for i in 0..3 {
            let l = &config.links[i];
            prop_assert!(o.q_cmd[i].is_finite() && o.qd_cmd[i].is_finite());
            prop_assert!(
                o.q_cmd[i] >= l.q_min && o.q_cmd[i] <= l.q_max,
                "t {t}: q {:?}",
                o.q_cmd
            );
            prop_assert!(
                o.qd_cmd[i].abs() <= l.qd_max + 1e-12,
                "t {t}: qd {:?}",
                o.qd_cmd
            );
            // Over a communication step of n internal steps the rate changes by at most
            // qdd_max h.
            let accel = (o.qd_cmd[i] - qd_prev[i]) / c.h;
            prop_assert!(
                accel.abs() <= l.qdd_max * (1.0 + 1e-9) + 1e-9,
                "t {t}: joint {} accelerates at {accel} (limit {}), status {}",
                i + 1,
                l.qdd_max,
                o.status
            );
            // The position moved by the rates (no clamping needed to stay inside).
            let moved = o.q_cmd[i] - q_prev[i];
            prop_assert!(moved.abs() <= l.qd_max * c.h + 1e-12);
        }
        qd_prev = o.qd_cmd;
        q_prev = o.q_cmd;
        let _ = Flags(o.status);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn every_step_of_every_mode_keeps_the_limits(c in case()) {
        run_case(&c)?;
    }
}

/// Where the task alone needs more acceleration than the joints have, it is slowed and value 16
/// says so; where it does not, value 16 stays clear.
#[test]
fn a_task_that_asks_too_much_is_slowed_and_reported_and_only_then() {
    let mut config = Config::default();
    config.trajectory.source = TrajectorySource::External;
    config.controller.mode = Mode::PseudoInverse;
    let mut ctrl = TestbedController::new(&config).unwrap();
    let mut inputs = Inputs::<3> {
        q_meas: uvms_zmp::config::DEFAULT_Q0,
        ee_ref: [0.0, 0.55],
        ..Inputs::default()
    };
    ctrl.initialize(0.0, &inputs).unwrap();
    let mut bits = Vec::new();
    for k in 0..4000 {
        // A 5 cm step of the reference at 1 s: the feedback asks for a jump in EE speed.
        if k == 1000 {
            inputs.ee_ref = [0.05, 0.55];
        }
        inputs.q_meas = ctrl.last_outputs().q_cmd;
        let o = *ctrl.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
        bits.push(o.status);
    }
    assert!(bits[..1000].iter().all(|b| b & 16 == 0 && b & 4 == 0));
    assert!(
        bits[1000] & 16 != 0 && bits[1000] & 4 != 0,
        "{}",
        bits[1000]
    );
    // Settled again by the end: the bits clear.
    assert!(
        bits[3900..].iter().all(|b| b & 16 == 0 && b & 4 == 0),
        "{:?}",
        &bits[3900..3910]
    );
    assert!(ctrl.last_outputs().ee_error < 1e-4);
}
