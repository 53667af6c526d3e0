//! The controller as the FMU and the HIL runner use it: refusal of bad inputs, state save and
//! restore, sub-stepping, external references, refusals of bad steps, reach. The Section V.2
//! experiment and the pitch-feedback mode on a pitch model: tests/pitch_experiment.rs.

use uvms_zmp::config::TrajectorySource;
use uvms_zmp::controller::{InputName, Inputs, StepError, MAX_SUBSTEPS};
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
        let err = match c.advance(0.1, 1e-3, &bad).unwrap_err() {
            StepError::Input(e) => e,
            other => panic!("{other:?}"),
        };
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
    let flag_at = 1 + 3 + 3 + 3 + 1 + 1 + 2 + 2;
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

#[test]
fn bad_times_and_steps_are_refused_by_name_and_change_nothing() {
    let (mut c, mut inputs) = started(Mode::RedundancyResolution);
    for k in 0..50 {
        inputs.q_meas = c.last_outputs().q_cmd;
        c.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
    }
    let before = c.state();
    let cases: [(f64, f64, &str); 7] = [
        (0.05, 0.0, "`h`"),
        (0.05, -1e-3, "`h`"),
        (0.05, f64::NAN, "`h`"),
        (0.05, f64::INFINITY, "`h`"),
        (f64::NAN, 1e-3, "`t`"),
        (f64::NEG_INFINITY, 1e-3, "`t`"),
        (0.05, 1e4, "100000"),
    ];
    for (t, h, needle) in cases {
        let err = c.advance(t, h, &inputs).unwrap_err();
        assert!(err.to_string().contains(needle), "t = {t}, h = {h}: {err}");
        assert_eq!(c.state(), before, "t = {t}, h = {h} changed the state");
    }
    // The sub-step cap is the documented one: just below it is taken, just above refused.
    let internal = 1e-3;
    let mut d = c;
    assert!(d
        .advance(0.05, internal * MAX_SUBSTEPS as f64, &inputs)
        .is_ok());
    assert!(matches!(
        c.advance(0.05, internal * (MAX_SUBSTEPS as f64 + 1.0), &inputs),
        Err(StepError::TooManySubsteps { .. })
    ));
    // The real-time step refuses the same.
    for (t, dt) in [
        (0.05, 0.0),
        (0.05, f64::NAN),
        (0.05, -1.0),
        (f64::NAN, 1e-3),
    ] {
        assert!(c.step(t, dt, &inputs).is_err(), "step({t}, {dt})");
        assert_eq!(c.state(), before);
    }
    let err = c.initialize(f64::NAN, &inputs).unwrap_err();
    assert!(err.to_string().contains("`t0`"), "{err}");
}

#[test]
fn an_external_reference_out_of_reach_is_flagged_while_it_is() {
    let mut config = Config::default();
    config.trajectory.source = TrajectorySource::External;
    let mut c = TestbedController::new(&config).unwrap();
    let mut inputs = Inputs::<3> {
        q_meas: Q0,
        ee_ref: [0.0, 0.55],
        ..Inputs::default()
    };
    c.initialize(0.0, &inputs).unwrap();
    let (_, outer) = c.reach();
    assert!((outer - 0.68).abs() < 1e-12);
    let mut seen = Vec::new();
    for k in 0..3000 {
        // In reach, then 1.1 m from joint 1 for a second, then back.
        inputs.ee_ref = if (1000..2000).contains(&k) {
            [1.0, 0.55]
        } else {
            [0.0, 0.55]
        };
        inputs.q_meas = c.last_outputs().q_cmd;
        let o = *c.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
        seen.push(o.status & Flags::OUT_OF_REACH != 0);
        // The limits hold all the same.
        assert!(o.qd_cmd.iter().all(|v| v.abs() <= 1.5 + 1e-12));
    }
    assert!(seen[..1000].iter().all(|b| !b), "set before");
    assert!(
        seen[1000..2000].iter().all(|b| *b),
        "not set while out of reach"
    );
    assert!(seen[2000..].iter().all(|b| !b), "not cleared after");
}

/// The servo lead moves only what is sent: `q_cmd = q + lead qd_cmd` within the limits, the
/// internal model (the state, x_zmp, the rates) the same as without it.
#[test]
fn the_servo_lead_moves_the_sent_command_only() {
    let run = |lead: f64| {
        let mut config = Config::default();
        config.controller.servo_lead = vec![lead; 3];
        let mut c = TestbedController::new(&config).unwrap();
        let mut inputs = Inputs::<3> {
            q_meas: Q0,
            ..Inputs::default()
        };
        c.initialize(0.0, &inputs).unwrap();
        let mut out = Vec::new();
        for k in 0..3000 {
            let o = *c.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
            inputs.q_meas = c.state().q_cmd; // servos that follow the internal model
            out.push((o, c.state()));
        }
        out
    };
    let (plain, led) = (run(0.0), run(0.1));
    let config = Config::default();
    let mut moved = 0.0f64;
    for ((a, sa), (b, sb)) in plain.iter().zip(&led) {
        assert_eq!(sa.q_cmd, sb.q_cmd);
        assert_eq!(a.qd_cmd, b.qd_cmd);
        assert_eq!(a.x_zmp, b.x_zmp);
        for i in 0..3 {
            let l = &config.links[i];
            let want = (sa.q_cmd[i] + 0.1 * a.qd_cmd[i]).clamp(l.q_min, l.q_max);
            assert_eq!(b.q_cmd[i], want);
            assert_eq!(a.q_cmd[i], sa.q_cmd[i]);
            moved = moved.max((b.q_cmd[i] - a.q_cmd[i]).abs());
        }
    }
    assert!(
        moved > 1e-3,
        "the lead moved the command by {moved} rad at most"
    );
}

/// At a joint limit the lead does not push the command past it.
#[test]
fn the_servo_lead_stays_within_the_joint_limits() {
    let mut config = Config::default();
    config.controller.servo_lead = vec![10.0; 3];
    let mut c = TestbedController::new(&config).unwrap();
    let mut inputs = Inputs::<3> {
        q_meas: Q0,
        ..Inputs::default()
    };
    c.initialize(0.0, &inputs).unwrap();
    let mut at_a_limit = 0;
    for k in 0..6000 {
        let o = *c.advance(k as f64 * 1e-3, 1e-3, &inputs).unwrap();
        inputs.q_meas = c.state().q_cmd;
        for (i, l) in config.links.iter().enumerate() {
            assert!(
                o.q_cmd[i] >= l.q_min && o.q_cmd[i] <= l.q_max,
                "step {k}, joint {i}"
            );
            if o.q_cmd[i] == l.q_min || o.q_cmd[i] == l.q_max {
                at_a_limit += 1;
            }
        }
    }
    assert!(
        at_a_limit > 0,
        "a 10 s lead never met a limit: the test shows nothing"
    );
}
