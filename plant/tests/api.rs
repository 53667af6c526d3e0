//! The stepping interface: refusals, sub-steps, the IMU and the thruster loop as outputs.

mod common;

use uvms_plant::dynamics::PITCH;
use uvms_plant::params::ImuParams;
use uvms_plant::{Plant, PlantError, PlantInputs, PlantParams, MAX_SUBSTEPS};

fn plant() -> (Plant, [f64; 3]) {
    let p = PlantParams::default();
    let q = common::v2_start(&p);
    (Plant::at_equilibrium(&p, q).unwrap(), q)
}

#[test]
fn bad_inputs_and_steps_are_refused_with_the_plant_unchanged() {
    let (mut plant, q) = plant();
    let mut inputs = PlantInputs::hold([q[0] + 0.1, q[1], q[2]]);
    plant.step(&inputs, 1e-3).unwrap();
    let before = plant.clone();
    inputs.q_cmd[1] = f64::NAN;
    assert_eq!(
        plant.step(&inputs, 1e-3),
        Err(PlantError::NonFinite("q_cmd_2"))
    );
    inputs.q_cmd[1] = q[1];
    inputs.disturbance[2] = f64::INFINITY;
    assert_eq!(
        plant.step(&inputs, 1e-3),
        Err(PlantError::NonFinite("disturbance_pitch"))
    );
    inputs.disturbance[2] = 0.0;
    for h in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            plant.step(&inputs, h),
            Err(PlantError::BadStep(_))
        ));
    }
    let too_long = 1e-3 * (MAX_SUBSTEPS as f64 + 1.0);
    let err = plant.step(&inputs, too_long).unwrap_err();
    assert!(
        matches!(err, PlantError::TooManySubsteps { h, .. } if h == too_long),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("use shorter communication steps"),
        "{err}"
    );
    assert_eq!(plant.state(), before.state());
    assert_eq!(plant.outputs(), before.outputs());
    assert_eq!(plant.time(), before.time());
    // A bad parameter is refused by name.
    let mut p = PlantParams::default();
    p.links[2].volume = -1.0;
    match Plant::new(&p, q) {
        Err(PlantError::Invalid { field, .. }) => assert_eq!(field, "links[2].volume"),
        other => panic!("{other:?}"),
    }
}

/// One step of 3 h is three sub-steps of h: the same numbers as three steps of h.
#[test]
fn a_long_step_is_cut_into_equal_sub_steps() {
    let mut p = PlantParams::default();
    let h = 1.0 / 512.0; // exact in binary, so 3 h / 3 == h
    p.internal_step = h;
    let q = common::v2_start(&p);
    let inputs = PlantInputs::hold([q[0] + 0.3, q[1] - 0.2, q[2]]);
    let mut a = Plant::at_equilibrium(&p, q).unwrap();
    let mut b = a.clone();
    for _ in 0..20 {
        a.step(&inputs, 3.0 * h).unwrap();
        for _ in 0..3 {
            b.step(&inputs, h).unwrap();
        }
    }
    assert_eq!(a.state(), b.state());
    // A step shorter than internal_step is one sub-step of its own length.
    let mut c = b.clone();
    c.step(&inputs, 0.25 * h).unwrap();
    assert!(c.time() > b.time());
}

#[test]
fn imu_noise_and_bias_are_seeded_and_of_their_size() {
    let mut p = PlantParams {
        imu: ImuParams {
            pitch_noise_std: 0.002,
            rate_noise_std: 0.01,
            pitch_bias: 0.001,
            seed: 42,
            ..ImuParams::default()
        },
        ..PlantParams::default()
    };
    let q = common::v2_start(&p);
    let run = |p: &PlantParams| {
        let mut plant = Plant::at_equilibrium(p, q).unwrap();
        let inputs = PlantInputs::hold(q);
        (0..20_000)
            .map(|_| {
                let o = *plant.step(&inputs, 1e-3).unwrap();
                (o.pitch - plant.state().position[PITCH], o.pitch_rate)
            })
            .collect::<Vec<_>>()
    };
    let a = run(&p);
    assert_eq!(a, run(&p), "same seed, same noise");
    p.imu.seed = 43;
    assert_ne!(a, run(&p));
    let n = a.len() as f64;
    let mean = a.iter().map(|x| x.0).sum::<f64>() / n;
    let std = (a.iter().map(|x| (x.0 - mean).powi(2)).sum::<f64>() / n).sqrt();
    let rate_std = (a.iter().map(|x| x.1 * x.1).sum::<f64>() / n).sqrt();
    assert!((mean - 0.001).abs() < 1e-4, "{mean}");
    assert!((std - 0.002).abs() < 1e-4, "{std}");
    assert!((rate_std - 0.01).abs() < 5e-4, "{rate_std}");
    // Off by default: the IMU reports the truth.
    let (mut plant, q) = plant();
    let o = *plant.step(&PlantInputs::hold(q), 1e-3).unwrap();
    assert_eq!(o.pitch, plant.state().position[PITCH]);
}

/// The thruster loop: its moment is the saturated PD on the pitch, it is an output, and it
/// holds the floater nearer level when the arm moves to the -20 deg configuration.
#[test]
fn thruster_pitch_hold() {
    let mut p = PlantParams::default();
    p.thruster.enabled = true;
    p.thruster.max_moment = 100.0;
    let q_end = common::v2_end(&p);
    let mut plant = Plant::at_equilibrium(&p, common::v2_start(&p)).unwrap();
    for _ in 0..40_000 {
        plant.step(&PlantInputs::hold(q_end), 1e-3).unwrap();
    }
    let o = plant.outputs();
    let th = plant.state().position[PITCH];
    let expected = -p.thruster.kp * th - p.thruster.kd * plant.state().velocity[PITCH];
    assert!((o.thruster_pitch_moment - expected).abs() < 1e-12);
    // The equilibrium with the loop's stiffness kp = 20 N m/rad next to the hydrostatic one
    // (16.1 N m/rad and the locked arm's pendulum, about 30 in all): -12 deg instead of -20.
    let eq = Plant::equilibrium(&p, q_end).unwrap().position[PITCH];
    assert!(
        (th - eq).abs() < 1e-6,
        "{} vs {}",
        th.to_degrees(),
        eq.to_degrees()
    );
    assert!(
        th < -10f64.to_radians() && th > -14f64.to_radians(),
        "{}",
        th.to_degrees()
    );
    // Saturated: at most max_moment.
    p.thruster.max_moment = 1.0;
    let mut plant = Plant::at_equilibrium(&p, common::v2_start(&p)).unwrap();
    for _ in 0..40_000 {
        let o = plant.step(&PlantInputs::hold(q_end), 1e-3).unwrap();
        assert!(o.thruster_pitch_moment.abs() <= 1.0);
    }
    assert_eq!(plant.outputs().thruster_pitch_moment, 1.0);
    // Off by default.
    let (mut plant, q) = self::plant();
    assert_eq!(
        plant
            .step(&PlantInputs::hold(q), 1e-3)
            .unwrap()
            .thruster_pitch_moment,
        0.0
    );
}

/// A disturbance on the floater: a pitch moment tips it by moment / stiffness (small), and
/// shows in the reaction only through the arm's own dynamics, not as a load of the arm.
#[test]
fn a_disturbance_moment_tips_the_floater() {
    let (mut plant, q) = plant();
    let mut inputs = PlantInputs::hold(q);
    inputs.disturbance[2] = 0.5;
    for _ in 0..60_000 {
        plant.step(&inputs, 1e-3).unwrap();
    }
    let th = plant.state().position[PITCH];
    assert!(th > 0.0, "a positive moment raises the bow");
    // Level: stiffness 16.07 N m/rad from the floater plus the locked arm's pendulum.
    assert!(th < 0.5 / 16.07, "{th}");
    let eq = Plant::at_equilibrium(&PlantParams::default(), q).unwrap();
    assert!(
        (plant.outputs().manipulator_pitch_moment - eq.outputs().manipulator_pitch_moment).abs()
            > 1e-3
    );
}
