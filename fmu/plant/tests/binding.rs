//! The plant binding through the layer's `Model` trait (the FMI boundary itself is tested by the
//! C host and fmpy): the variable table against the plant crate, the equilibrium start, the IMU
//! applied by the binding, and serialized states.

use fmi2_export::{InstantiateContext, Logger, Model, StateReader, StateWriter};
use uvms_floater_plant_fmu::variables::*;
use uvms_floater_plant_fmu::FloaterPlant;
use uvms_plant::{Plant, PlantError, PlantInputs, PlantParams};

fn vr_of(name: &str) -> u32 {
    let i = PARAMS.iter().position(|p| p.name == name).unwrap();
    VR_PARAM_BASE + i as u32
}

fn new_plant(reals: &[(&str, f64)]) -> FloaterPlant {
    let ctx = InstantiateContext {
        instance_name: "test",
        resource_dir: None,
    };
    let mut m = FloaterPlant::instantiate(&ctx).unwrap();
    for &(name, v) in reals {
        m.set_real(vr_of(name), v).unwrap();
    }
    m
}

fn outputs(m: &FloaterPlant) -> Vec<f64> {
    (VR_Q[0]..=VR_REAL_OUTPUT_LAST)
        .map(|vr| m.get_real(vr))
        .collect()
}

/// Steps `k0..k1` with a moving command; returns the outputs after each step.
fn run(m: &mut FloaterPlant, k0: usize, k1: usize) -> Vec<Vec<f64>> {
    let log = Logger::silent();
    (k0..k1)
        .map(|k| {
            let t = k as f64 * 1e-3;
            for (i, vr) in VR_Q_CMD.iter().enumerate() {
                m.set_real(*vr, Q_INIT_DEFAULT[i] + 0.2 * (3.0 * t + i as f64).sin())
                    .unwrap();
            }
            m.do_step(t, 1e-3, &log).unwrap();
            outputs(m)
        })
        .collect()
}

#[test]
fn q_init_starts_at_the_controllers_start_configuration() {
    let q = uvms_zmp::simulation::start_configuration(&uvms_zmp::Config::default()).unwrap();
    assert_eq!(q, Q_INIT_DEFAULT);
}

#[test]
fn every_parameter_path_is_the_field_the_plant_names() {
    let defaults = Parameters::defaults();
    assert_eq!(defaults.plant, PlantParams::default());
    for p in PARAMS.iter().filter(|p| !p.path.starts_with("q_init")) {
        let mut params = defaults.clone();
        (p.set)(&mut params, f64::NAN);
        match params.plant.validate() {
            Err(PlantError::Invalid { field, .. }) => assert_eq!(field, p.path, "{}", p.name),
            other => panic!("{}: NaN not refused: {other:?}", p.name),
        }
        assert_eq!(parameter_for_path(p.path), Some(p.name));
    }
    assert_eq!(
        parameter_for_path("servos[2].ticks_per_turn"),
        Some("ticks_per_turn")
    );
}

#[test]
fn an_invalid_parameter_is_refused_naming_it() {
    let mut m = new_plant(&[("link_mass_2", -1.0)]);
    let err = m
        .exit_initialization_mode(0.0, &Logger::silent())
        .unwrap_err();
    assert!(
        err.contains("parameter 'link_mass_2' (plant field links[1].mass)"),
        "{err}"
    );
    assert!(m.set_real(VR_Q_CMD[0], f64::INFINITY).is_err());
}

#[test]
fn the_plant_starts_at_rest_in_its_equilibrium_and_holds_q_init() {
    let q = [0.3, 1.0, -0.8];
    let mut m = new_plant(&[
        ("q_init_1", q[0]),
        ("q_init_2", q[1]),
        ("q_init_3", q[2]),
        ("buoyancy_x", 0.0),
    ]);
    m.set_integer(VR_QUANTISE, 0).unwrap();
    let log = Logger::silent();
    m.exit_initialization_mode(0.0, &log).unwrap();
    let start = outputs(&m);
    for k in 0..500 {
        m.do_step(k as f64 * 1e-3, 1e-3, &log).unwrap();
    }
    let end = outputs(&m);
    for (a, b) in start.iter().zip(&end) {
        assert!((a - b).abs() < 1e-9, "{start:?} -> {end:?}");
    }
    assert_eq!(&end[..3], &q, "q_cmd not set: the servos hold q_init");
    let eq = Plant::equilibrium(&PlantParams::section_iv(), q).unwrap();
    assert!((m.get_real(VR_PITCH) - eq.position[2]).abs() < 1e-9);
}

#[test]
fn outputs_equal_the_plant_with_its_own_imu() {
    let noise = [
        ("imu_pitch_noise_std", 0.01),
        ("imu_rate_noise_std", 0.02),
        ("imu_pitch_bias_std", 0.005),
    ];
    let mut m = new_plant(&noise);
    m.exit_initialization_mode(0.0, &Logger::silent()).unwrap();
    let mut params = PlantParams::default();
    params.imu.pitch_noise_std = 0.01;
    params.imu.rate_noise_std = 0.02;
    params.imu.pitch_bias_std = 0.005;
    let mut plant = Plant::at_equilibrium(&params, Q_INIT_DEFAULT).unwrap();
    let trace = run(&mut m, 0, 200);
    for (k, fmu) in trace.iter().enumerate() {
        let t = k as f64 * 1e-3;
        let q_cmd = core::array::from_fn(|i| Q_INIT_DEFAULT[i] + 0.2 * (3.0 * t + i as f64).sin());
        let o = *plant.step(&PlantInputs::hold(q_cmd), 1e-3).unwrap();
        let direct = [
            o.q[0],
            o.q[1],
            o.q[2],
            o.qd[0],
            o.qd[1],
            o.qd[2],
            o.pitch,
            o.pitch_rate,
            o.surge_x,
            o.heave_z,
            o.ee_x_earth,
            o.ee_z_earth,
            o.manipulator_pitch_moment,
            o.thruster_pitch_moment,
            o.x_zmp,
            plant.state().position[uvms_plant::dynamics::PITCH],
            plant.true_x_zmp(),
            o.joint_torque[0],
            o.joint_torque[1],
            o.joint_torque[2],
        ];
        assert_eq!(fmu.as_slice(), &direct, "step {k}");
    }
}

#[test]
fn a_serialized_state_continues_identically_with_noise() {
    let reals = [
        ("imu_pitch_noise_std", 0.01),
        ("imu_rate_noise_std", 0.02),
        ("buoyancy_x", 0.0),
        ("servo_natural_frequency_2", 15.0),
    ];
    let mut a = new_plant(&reals);
    a.set_integer(VR_THRUSTER_ENABLED, 1).unwrap();
    a.exit_initialization_mode(0.0, &Logger::silent()).unwrap();
    run(&mut a, 0, 100);
    let mut w = StateWriter::new();
    a.save_state(&mut w);
    let blob = w.into_bytes();
    let expected = run(&mut a, 100, 300);

    let mut b = new_plant(&[]);
    let mut r = StateReader::new(&blob);
    b.load_state(&mut r).unwrap();
    r.finish().unwrap();
    assert_eq!(b.get_real(vr_of("buoyancy_x")), 0.0);
    assert_eq!(b.get_integer(VR_THRUSTER_ENABLED), 1);
    assert_eq!(run(&mut b, 100, 300), expected);
    assert_ne!(expected[0][6], expected[1][6], "the noise is on");
}

#[test]
fn in_initialization_mode_the_outputs_are_the_start_equilibriums() {
    let m = new_plant(&[("buoyancy_x", 0.0), ("q_init_1", 0.3)]);
    let before = outputs(&m);
    let mut params = PlantParams::default();
    params.floater.buoyancy_x = 0.0;
    let q0 = [0.3, Q_INIT_DEFAULT[1], Q_INIT_DEFAULT[2]];
    let plant = Plant::at_equilibrium(&params, q0).unwrap();
    let pitch = plant.state().position[uvms_plant::dynamics::PITCH];
    assert!(
        pitch.abs() > 1e-3,
        "this start pitches the floater: {pitch}"
    );
    let mut m = m;
    m.exit_initialization_mode(0.0, &Logger::silent()).unwrap();
    assert_eq!(
        before,
        outputs(&m),
        "the same outputs before and after initialization ends"
    );
    assert_eq!(before[6], pitch);
}

#[test]
fn the_velocity_commands_are_fed_forward_only_when_asked() {
    let log = Logger::silent();
    let step = |ff: f64, qd: f64| {
        let mut m = new_plant(&[("servo_velocity_feedforward_1", ff)]);
        m.exit_initialization_mode(0.0, &log).unwrap();
        m.set_real(VR_QD_CMD[0], qd).unwrap();
        for k in 0..20 {
            m.do_step(k as f64 * 1e-3, 1e-3, &log).unwrap();
        }
        m.get_real(VR_QD[0])
    };
    assert_eq!(step(0.0, 0.0), 0.0);
    assert_eq!(
        step(0.0, 1.0),
        0.0,
        "feed-forward share 0: qd_cmd is ignored"
    );
    assert!(
        step(1.0, 1.0) > 0.1,
        "feed-forward share 1: the joint starts to move"
    );
    assert_eq!(step(1.0, 0.0), 0.0);
}

/// The descriptions say what the code does: the feed-forward acts on the qd_cmd inputs (which
/// exist and are connected), and the plant's x_zmp is the controller's only when the masses agree.
#[test]
fn descriptions_of_the_feed_forward_and_of_x_zmp_are_true() {
    let d = FloaterPlant::description();
    let var = |name: &str| {
        d.variables
            .iter()
            .find(|v| v.name == name)
            .unwrap_or_else(|| panic!("{name} missing"))
    };
    for i in 1..=3 {
        let ff = var(&format!("servo_velocity_feedforward_{i}"));
        assert!(
            ff.description.contains("qd_cmd_i"),
            "{}: {}",
            ff.name,
            ff.description
        );
        assert!(!ff.description.contains("no velocity command input"));
        var(&format!("qd_cmd_{i}"));
    }
    let x = var("x_zmp");
    assert!(x.description.contains("only when"), "{}", x.description);
}

/// The links' added mass and drag are parameters that reach the dynamics: each, set on link 3,
/// changes joint 3's torque on the same motion; all at 0 leave it as the default.
#[test]
fn link_added_mass_and_drag_parameters_reach_the_dynamics() {
    let tau_after = |reals: &[(&str, f64)]| {
        let mut m = new_plant(reals);
        m.exit_initialization_mode(0.0, &Logger::silent()).unwrap();
        let rows = run(&mut m, 0, 300);
        rows.last().unwrap()[(VR_TAU[2] - VR_Q[0]) as usize]
    };
    let base = tau_after(&[]);
    assert_eq!(tau_after(&[("link_drag_linear_3", 0.0)]), base);
    for (name, v) in [
        ("link_added_mass_transverse_3", 1.2),
        ("link_added_mass_axial_3", 0.5),
        ("link_added_inertia_3", 0.01),
        ("link_drag_linear_3", 5.0),
        ("link_drag_quadratic_3", 12.0),
        ("link_drag_rotational_3", 0.5),
    ] {
        let tau = tau_after(&[(name, v)]);
        assert!(
            (tau - base).abs() > 1e-6,
            "{name} = {v}: tau_3 {tau} against {base}"
        );
    }
}
