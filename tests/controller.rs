//! The controller as the FMU and the HIL runner use it: refusal of bad inputs, state save and
//! restore, sub-stepping, external references, and the pitch-control mode on a pitch plant.

use uvms_zmp::config::TrajectorySource;
use uvms_zmp::controller::{InputName, Inputs};
use uvms_zmp::redundancy::Flags;
use uvms_zmp::{Config, Mode, TestbedController};

const Q0: [f64; 3] = uvms_zmp::config::DEFAULT_Q0;

fn started(mode: Mode) -> (TestbedController, Inputs<3>) {
    let mut config = Config::default();
    config.controller.mode = mode;
    let mut c = TestbedController::new(&config).unwrap();
    let inputs = Inputs::<3> {
        q_meas: Q0,
        ..Inputs::default()
    };
    c.initialize(0.0, &inputs).unwrap();
    (c, inputs)
}

#[test]
fn non_finite_input_is_refused_by_name_and_changes_nothing_but_the_flag() {
    let (mut c, mut inputs) = started(Mode::RedundancyResolution);
    for k in 0..100 {
        inputs.q_meas = c.last_outputs().q_cmd;
        c.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
    }
    let before = c.state();
    type Spoil = fn(&mut Inputs<3>);
    let cases: [(Spoil, &str); 6] = [
        (|i| i.q_meas[1] = f64::NAN, "q_meas_2"),
        (|i| i.pitch_meas = f64::INFINITY, "pitch_meas"),
        (|i| i.pitch_rate_meas = f64::NEG_INFINITY, "pitch_rate_meas"),
        (|i| i.ee_ref[0] = f64::NAN, "ee_x_ref"),
        (|i| i.ee_ref[1] = f64::NAN, "ee_z_ref"),
        (|i| i.pitch_ref = f64::NAN, "pitch_ref"),
    ];
    for (spoil, name) in cases {
        let mut bad = inputs;
        spoil(&mut bad);
        let err = c.advance(0.1, 1e-3, &bad).unwrap_err();
        assert_eq!(err.name.to_string(), name);
        assert!(err.to_string().contains(name));
        let after = c.state();
        assert_eq!(after.q_cmd, before.q_cmd);
        assert_eq!(after.time, before.time);
        assert!(Flags(after.outputs.status).has(Flags::INPUT_REFUSED));
        let mut o = after.outputs;
        o.status = before.outputs.status;
        assert_eq!(o, before.outputs);
    }
    assert_eq!(InputName::QMeas(2).to_string(), "q_meas_3");
    // The next good step clears the flag.
    inputs.q_meas = c.last_outputs().q_cmd;
    let out = c.advance(0.1, 1e-3, &inputs).unwrap();
    assert!(!Flags(out.status).has(Flags::INPUT_REFUSED));
}

#[test]
fn restored_state_continues_identically() {
    let (mut a, mut inputs) = started(Mode::RedundancyResolution);
    for k in 0..500 {
        inputs.q_meas = a.last_outputs().q_cmd;
        a.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
    }
    let saved = a.state();
    let (mut b, _) = started(Mode::RedundancyResolution);
    b.set_state(&saved);
    for k in 500..1500 {
        inputs.q_meas = a.last_outputs().q_cmd;
        let oa = *a.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
        let ob = *b.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
        assert_eq!(oa, ob);
    }
}

#[test]
fn results_hardly_depend_on_the_communication_step() {
    // Ideal servos fed back once per communication step h; internal sub-steps of 1 ms.
    let final_state = |h: f64| {
        let (mut c, mut inputs) = started(Mode::RedundancyResolution);
        let n = (6.0 / h).round() as usize;
        for k in 0..n {
            inputs.q_meas = c.last_outputs().q_cmd;
            c.advance(k as f64 * h, h, &inputs).unwrap();
        }
        *c.last_outputs()
    };
    let fine = final_state(0.001);
    for h in [0.002, 0.005, 0.01] {
        let coarse = final_state(h);
        assert!(
            (coarse.x_zmp - fine.x_zmp).abs() < 1e-4,
            "h = {h}: {} vs {}",
            coarse.x_zmp,
            fine.x_zmp
        );
        for i in 0..3 {
            assert!(
                (coarse.q_cmd[i] - fine.q_cmd[i]).abs() < 5e-3,
                "h = {h}, joint {i}"
            );
        }
        assert!(coarse.ee_error < 1e-3);
    }
}

#[test]
fn external_reference_is_followed() {
    let mut config = Config::default();
    config.trajectory.source = TrajectorySource::External;
    let mut c = TestbedController::new(&config).unwrap();
    let mut inputs = Inputs::<3> {
        q_meas: Q0,
        ee_ref: [0.0, 0.55],
        ..Inputs::default()
    };
    c.initialize(0.0, &inputs).unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..4000 {
        let t = k as f64 * 1e-3;
        // A slow line 3 cm forward over 3 s, then held.
        inputs.ee_ref = [0.03 * (t / 3.0).min(1.0), 0.55];
        inputs.q_meas = c.last_outputs().q_cmd;
        let o = c.advance(t, 1e-3, &inputs).unwrap();
        worst = worst.max(o.ee_error);
    }
    assert!(worst < 1e-3, "worst error {worst}");
    let o = c.last_outputs();
    assert!((o.ee[0] - 0.03).abs() < 1e-4 && (o.ee[1] - 0.55).abs() < 1e-4);
}

#[test]
fn an_exactly_singular_start_stays_finite() {
    // Arm straight down: the EE Jacobian loses rank in z. Damped least squares has no
    // component along the lost direction there, so the EE stays put, but nothing blows up.
    let mut config = Config::default();
    config.trajectory.start = [0.0, 0.6];
    config.trajectory.end = [0.0, 0.6];
    let mut c = TestbedController::new(&config).unwrap();
    let mut inputs = Inputs::<3>::default();
    c.initialize(0.0, &inputs).unwrap();
    for k in 0..500 {
        inputs.q_meas = c.last_outputs().q_cmd;
        let o = c.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
        assert!(o.q_cmd.iter().chain(o.qd_cmd.iter()).all(|x| x.is_finite()));
        assert!(o.x_zmp.is_finite() && o.xi.is_finite() && o.sigma_min.is_finite());
        assert!(Flags(o.status).has(Flags::DAMPING_ACTIVE));
    }
}

#[test]
fn a_near_singular_start_is_left_without_nan() {
    // Arm almost straight down; the reference pulls the EE up, through the damped region.
    let mut config = Config::default();
    config.trajectory.start = [0.0, 0.6];
    config.trajectory.end = [0.0, 0.6];
    let mut c = TestbedController::new(&config).unwrap();
    let mut inputs = Inputs::<3> {
        q_meas: [0.02, 0.0, 0.0],
        ..Inputs::default()
    };
    c.initialize(0.0, &inputs).unwrap();
    let mut damped = false;
    for k in 0..3000 {
        inputs.q_meas = c.last_outputs().q_cmd;
        let o = c.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
        assert!(o.q_cmd.iter().chain(o.qd_cmd.iter()).all(|x| x.is_finite()));
        damped |= Flags(o.status).has(Flags::DAMPING_ACTIVE);
    }
    assert!(damped);
    assert!(
        c.last_outputs().ee_error < 1e-3,
        "left the singularity and reached the reference: {:?}",
        c.last_outputs()
    );
}

/// The paper's Section V.2 experiment on a pitch plant for the floater:
/// `I theta'' = -k_r theta - c theta' - g M (x_zmp - x_b)`: hydrostatic stiffness `k_r`, damping
/// `c`, and a centre of buoyancy at `x_b` from the floater's CG, where the floater floats level
/// before the experiment (`x_b` = the start configuration's ZMP, as the paper's -110 mm). With
/// `k_r = g M k_ff` the default feed-forward is exact; the PID part has to do the rest.
fn pitch_experiment(k_r_error: f64) -> (f64, f64, f64, f64) {
    let mut config = Config::default();
    config.controller.mode = Mode::PitchControl;
    // EE held at 650 mm depth, starting 210 mm aft, as in the paper.
    config.trajectory.start = [-0.21, 0.65];
    config.trajectory.end = [-0.21, 0.65];
    let chain = uvms_zmp::kinematics::Chain::<3>::from_config(&config).unwrap();
    let q_start = chain
        .configuration_with_q1(&nalgebra::Vector2::new(-0.21, 0.65), -0.6, 1.0)
        .unwrap();
    let mut c = TestbedController::new(&config).unwrap();
    let inputs0 = Inputs::<3> {
        q_meas: q_start,
        ..Inputs::default()
    };
    let x_b = c.initialize(0.0, &inputs0).unwrap().x_zmp;
    config.pitch_control.delta_x0 = x_b;
    let mut c = TestbedController::new(&config).unwrap();
    c.initialize(0.0, &inputs0).unwrap();
    let mut inputs = inputs0;
    let (total_mass, g) = (12.0, 9.81);
    let k_r = g * total_mass * config.pitch_control.k_ff * k_r_error;
    let (inertia, damping) = (1.5, 25.0);
    let (mut theta, mut omega) = (0.0f64, 0.0f64);
    let target = -20f64.to_radians();
    let dt = 1e-3;
    let (mut max_depth_error, mut at_20_s, mut delta_at_20_s) = (0.0f64, 0.0, 0.0);
    for k in 0..40_000 {
        inputs.q_meas = c.last_outputs().q_cmd;
        inputs.pitch_meas = theta;
        inputs.pitch_rate_meas = omega;
        // -20 deg at t = 0, back to level at t = 20 s.
        inputs.pitch_ref = if k < 20_000 { target } else { 0.0 };
        let o = *c.advance(k as f64 * dt, dt, &inputs).unwrap();
        let alpha = (-k_r * theta - damping * omega - g * total_mass * (o.x_zmp - x_b)) / inertia;
        omega += alpha * dt;
        theta += omega * dt;
        max_depth_error = max_depth_error.max(o.ee_error);
        if k == 19_999 {
            at_20_s = theta;
            delta_at_20_s = o.delta_x - x_b;
        }
    }
    (at_20_s, theta, max_depth_error, delta_at_20_s)
}

#[test]
fn pitch_control_reaches_the_commanded_pitch_and_holds_the_depth() {
    // An exact feed-forward, and plants 30 % stiffer and softer than it assumes.
    for k_r_error in [1.0, 1.3, 0.7] {
        let (at_20_s, end, depth_error, delta) = pitch_experiment(k_r_error);
        let deg = |x: f64| x.to_degrees();
        assert!(
            (deg(at_20_s) + 20.0).abs() < 0.5,
            "k_r x{k_r_error}: pitch {} deg after 20 s",
            deg(at_20_s)
        );
        // Nose-down needs the ZMP forward of the centre of buoyancy (the paper: +100 mm).
        assert!(delta > 0.05, "k_r x{k_r_error}: ZMP shift {delta} m");
        assert!(
            deg(end).abs() < 0.5,
            "k_r x{k_r_error}: back to level: {} deg",
            deg(end)
        );
        // The paper holds the depth within 5 mm on hardware.
        assert!(
            depth_error < 5e-3,
            "k_r x{k_r_error}: depth held within {depth_error} m"
        );
    }
}

#[test]
fn state_words_round_trip_and_refuse_garbage() {
    let (mut c, mut inputs) = started(Mode::RedundancyResolution);
    inputs.pitch_ref = 0.1;
    for k in 0..700 {
        inputs.q_meas = c.last_outputs().q_cmd;
        c.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
    }
    let state = c.state();
    let mut words = Vec::new();
    state.to_words(|x| words.push(x));
    let mut it = words.iter().copied();
    assert_eq!(
        uvms_zmp::controller::ControllerState::<3>::from_words(|| it.next()),
        Some(state)
    );
    // Truncated.
    let mut it = words[..words.len() - 1].iter().copied();
    assert_eq!(
        uvms_zmp::controller::ControllerState::<3>::from_words(|| it.next()),
        None
    );
    // A flag that is not 0 or 1, and a status that is not an integer.
    let flag_at = 1 + 3 + 3 + 1 + 2 + 2;
    for (index, value) in [
        (flag_at, 0.5),
        (words.len() - 1, 1.5),
        (words.len() - 1, -1.0),
    ] {
        let mut bad = words.clone();
        bad[index] = value;
        let mut it = bad.iter().copied();
        assert_eq!(
            uvms_zmp::controller::ControllerState::<3>::from_words(|| it.next()),
            None
        );
    }
}
