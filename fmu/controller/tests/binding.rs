//! The controller FMU through its C ABI: the exports are `include!`d here from the layer,
//! exactly as the cdylib (`cdylib/`) does, and bound to the same model.

#[path = "../../fmi2/tests/support/logger.rs"]
mod logger;

use std::ffi::CString;
use std::ptr::{null, null_mut};

use fmi2_export::ffi::*;
use fmi2_exports::*;
use logger::Env;
use uvms_zmp::config::Config;
use uvms_zmp::controller::{Inputs, TestbedController};
use uvms_zmp::simulation::{start_configuration, PitchPlant};
use uvms_zmp_fmu::variables::*;

#[allow(non_snake_case, dead_code)]
mod fmi2_exports {
    type Model = uvms_zmp_fmu::UvmsZmp;
    include!("../../fmi2/src/exports.rs");
}

/// The GUID as the checked-in modelDescription.xml states it (what importers pass).
fn xml_guid() -> CString {
    let xml = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../modelDescription/UvmsZmpController.xml"
    ))
    .unwrap();
    let start = xml.find("guid=\"").unwrap() + 6;
    let end = start + xml[start..].find('"').unwrap();
    CString::new(&xml[start..end]).unwrap()
}

struct Fmu {
    c: fmi2Component,
    env: Box<Env>,
    t: f64,
}

impl Fmu {
    fn new() -> Fmu {
        let mut env = Env::new();
        let cb = env.callbacks();
        // SAFETY: valid arguments; NULL resource location (falls back to defaults).
        let c = unsafe {
            fmi2Instantiate(
                c"ctl".as_ptr(),
                fmi2CoSimulation,
                xml_guid().as_ptr(),
                null(),
                &cb,
                0,
                0,
            )
        };
        assert!(!c.is_null(), "{}", env.dump());
        Fmu { c, env, t: 0.0 }
    }

    fn set_reals(&self, vrs: &[u32], values: &[f64]) -> fmi2Status {
        // SAFETY: live instance, arrays of equal length.
        unsafe { fmi2SetReal(self.c, vrs.as_ptr(), vrs.len(), values.as_ptr()) }
    }

    fn reals(&self, vrs: &[u32]) -> Vec<f64> {
        let mut v = vec![0.0; vrs.len()];
        // SAFETY: live instance, arrays of equal length.
        assert_eq!(
            unsafe { fmi2GetReal(self.c, vrs.as_ptr(), vrs.len(), v.as_mut_ptr()) },
            fmi2OK
        );
        v
    }

    fn status(&self) -> i32 {
        let mut s = 0;
        // SAFETY: live instance.
        unsafe { fmi2GetInteger(self.c, &VR_CONTROLLER_STATUS, 1, &mut s) };
        s
    }

    fn init(&self) -> fmi2Status {
        // SAFETY: live instance.
        unsafe {
            assert_eq!(fmi2SetupExperiment(self.c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
            assert_eq!(fmi2EnterInitializationMode(self.c), fmi2OK);
            fmi2ExitInitializationMode(self.c)
        }
    }

    /// One step with ideal servos: q_meas = q_cmd.
    fn servo_step(&mut self, h: f64) {
        assert_eq!(self.try_servo_step(h), fmi2OK, "{}", self.env.dump());
    }

    /// One step with ideal servos; the time moves on unless the step is refused.
    fn try_servo_step(&mut self, h: f64) -> fmi2Status {
        let q = self.reals(&VR_Q_CMD);
        assert_eq!(self.set_reals(&VR_Q_MEAS, &q), fmi2OK);
        // SAFETY: live instance.
        let s = unsafe { fmi2DoStep(self.c, self.t, h, 1) };
        if s == fmi2OK || s == fmi2Warning {
            self.t += h;
        }
        s
    }

    fn set_integer(&self, vr: u32, v: i32) -> fmi2Status {
        // SAFETY: live instance, one-element arrays.
        unsafe { fmi2SetInteger(self.c, &vr, 1, &v) }
    }

    fn set_param(&self, name: &str, v: f64) {
        let i = PARAMS.iter().position(|p| p.name == name).unwrap();
        assert_eq!(self.set_reals(&[VR_PARAM_BASE + i as u32], &[v]), fmi2OK);
    }

    /// Every category on (instances are created with loggingOn = false: errors only).
    fn log_everything(&self) {
        // SAFETY: live instance; no category list.
        assert_eq!(unsafe { fmi2SetDebugLogging(self.c, 1, 0, null()) }, fmi2OK);
    }

    fn all_outputs(&self) -> Vec<f64> {
        self.reals(&(VR_Q_CMD[0]..=VR_REAL_OUTPUT_LAST).collect::<Vec<_>>())
    }
}

impl Drop for Fmu {
    fn drop(&mut self) {
        // SAFETY: live instance, freed once.
        unsafe { fmi2FreeInstance(self.c) }
    }
}

#[test]
fn fmu_follows_the_core_controller_and_hardly_depends_on_h() {
    // The core controller, stepped directly with ideal servos.
    let config = Config::default();
    let mut core = TestbedController::new(&config).unwrap();
    let mut inputs = Inputs::<3> {
        q_meas: start_configuration(&config).unwrap(),
        ee_ref: config.trajectory.start,
        ..Inputs::default()
    };
    core.initialize(0.0, &inputs).unwrap();
    let mut t = 0.0;
    for _ in 0..6000 {
        inputs.q_meas = core.last_outputs().q_cmd;
        core.advance(t, 0.001, &inputs).unwrap();
        t += 0.001;
    }
    let expected = core.last_outputs().q_cmd;

    let mut fine = Fmu::new();
    assert_eq!(fine.init(), fmi2OK);
    for _ in 0..6000 {
        fine.servo_step(0.001);
    }
    let q_fine = fine.reals(&VR_Q_CMD);
    for i in 0..3 {
        assert!(
            (q_fine[i] - expected[i]).abs() < 1e-12,
            "joint {i}: {} vs {}",
            q_fine[i],
            expected[i]
        );
    }

    // 10 ms communication steps: sub-stepped internally, so nearly the same end point.
    let mut coarse = Fmu::new();
    assert_eq!(coarse.init(), fmi2OK);
    for _ in 0..600 {
        coarse.servo_step(0.01);
    }
    let ee = |f: &Fmu| f.reals(&[VR_EE_X, VR_EE_Z, VR_EE_ERROR]);
    let (a, b) = (ee(&fine), ee(&coarse));
    assert!(
        (a[0] - b[0]).abs() < 1e-3 && (a[1] - b[1]).abs() < 1e-3,
        "{a:?} vs {b:?}"
    );
    assert!(
        (a[0] - 0.1).abs() < 1e-3,
        "the EE reached the trajectory's end: {a:?}"
    );
}

#[test]
fn q_cmd_starts_from_q_meas() {
    let f = Fmu::new();
    f.set_reals(&VR_Q_MEAS, &[0.1, 0.2, 0.3]);
    assert_eq!(f.init(), fmi2OK);
    let q = f.reals(&VR_Q_CMD);
    assert_eq!(q, vec![0.1, 0.2, 0.3]);
    // The ZMP of the commanded and of the measured joints agree while they are the same.
    let z = f.reals(&[VR_X_ZMP, VR_X_ZMP_MEAS]);
    assert_eq!(z[0], z[1]);
    assert!(z[0].abs() > 1e-3, "{z:?}");
}

#[test]
fn non_finite_input_is_refused_by_name_and_the_state_kept() {
    let mut f = Fmu::new();
    assert_eq!(f.init(), fmi2OK);
    for _ in 0..10 {
        f.servo_step(0.001);
    }
    let before = f.reals(&VR_Q_MEAS);
    assert_eq!(f.set_reals(&[VR_Q_MEAS[1]], &[f64::NAN]), fmi2Error);
    assert!(
        f.env.contains("'q_meas_2' = NaN refused"),
        "{}",
        f.env.dump()
    );
    assert_eq!(f.set_reals(&[VR_PITCH_MEAS], &[f64::INFINITY]), fmi2Error);
    assert!(f.env.contains("'pitch_meas' = inf refused"));
    assert_eq!(f.reals(&VR_Q_MEAS), before, "last valid values kept");
    assert_ne!(f.status() & 8, 0, "input-refused bit");
    // SAFETY: live instance.
    assert_eq!(unsafe { fmi2DoStep(f.c, f.t, 0.001, 1) }, fmi2OK);
    f.t += 0.001;
    assert_ne!(
        f.status() & 8,
        0,
        "still shown in the outputs of the step after the refusal"
    );
    f.servo_step(0.001);
    assert_eq!(f.status() & 8, 0, "cleared after a clean step");
}

#[test]
fn invalid_parameter_is_refused_at_exit_initialization_by_name() {
    let f = Fmu::new();
    let vr = VR_PARAM_BASE + PARAMS.iter().position(|p| p.name == "link_mass_2").unwrap() as u32;
    assert_eq!(
        f.set_reals(&[vr], &[-1.0]),
        fmi2OK,
        "checked as a whole at initialization"
    );
    assert_ne!(f.init(), fmi2OK);
    assert!(
        f.env
            .contains("parameter 'link_mass_2' (config field links[1].mass)"),
        "{}",
        f.env.dump()
    );
    // Fixed, initialization completes.
    f.set_reals(&[vr], &[2.0]);
    // SAFETY: live instance.
    assert_eq!(unsafe { fmi2ExitInitializationMode(f.c) }, fmi2OK);
}

#[test]
fn integer_parameters_are_range_checked() {
    let f = Fmu::new();
    // SAFETY: live instance.
    unsafe {
        assert_eq!(fmi2SetInteger(f.c, &VR_MODE, 1, &7), fmi2Error);
        assert!(f.env.contains("mode must be 0"));
        assert_eq!(fmi2SetInteger(f.c, &VR_MODE, 1, &0), fmi2OK);
        assert_eq!(fmi2SetInteger(f.c, &VR_TRAJECTORY_SOURCE, 1, &1), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
        let mut m = -1;
        assert_eq!(fmi2GetInteger(f.c, &VR_MODE, 1, &mut m), fmi2OK);
        assert_eq!(m, 0);
    }
}

#[test]
fn serialized_state_restored_into_a_fresh_instance_continues_identically() {
    let mut a = Fmu::new();
    assert_eq!(a.init(), fmi2OK);
    for _ in 0..500 {
        a.servo_step(0.002);
    }
    let mut b = Fmu::new();
    // SAFETY: live instances; buffer of the announced size.
    unsafe {
        let mut s: fmi2FMUstate = null_mut();
        assert_eq!(fmi2GetFMUstate(a.c, &mut s), fmi2OK);
        let mut size = 0;
        assert_eq!(fmi2SerializedFMUstateSize(a.c, s, &mut size), fmi2OK);
        let mut blob = vec![0 as fmi2Byte; size];
        assert_eq!(
            fmi2SerializeFMUstate(a.c, s, blob.as_mut_ptr(), size),
            fmi2OK
        );
        assert_eq!(fmi2FreeFMUstate(a.c, &mut s), fmi2OK);
        let mut s2: fmi2FMUstate = null_mut();
        assert_eq!(
            fmi2DeSerializeFMUstate(b.c, blob.as_ptr(), size, &mut s2),
            fmi2OK,
            "{}",
            b.env.dump()
        );
        assert_eq!(fmi2SetFMUstate(b.c, s2), fmi2OK);
        assert_eq!(fmi2FreeFMUstate(b.c, &mut s2), fmi2OK);
    }
    b.t = a.t;
    for _ in 0..500 {
        a.servo_step(0.002);
        b.servo_step(0.002);
    }
    let all: Vec<u32> = (VR_Q_CMD[0]..=VR_REAL_OUTPUT_LAST).collect();
    assert_eq!(a.reals(&all), b.reals(&all));
}

#[test]
fn every_variable_has_a_unit_or_is_an_integer_and_the_table_is_valid() {
    use fmi2_export::Model;
    let d = uvms_zmp_fmu::UvmsZmp::description();
    fmi2_export::xml::validate(&d).unwrap();
    for name in [
        "q_meas_1",
        "q_meas_2",
        "q_meas_3",
        "pitch_meas",
        "pitch_rate_meas",
        "ee_x_ref",
        "ee_z_ref",
        "pitch_ref",
        "delta_x_ref",
        "q_cmd_1",
        "q_cmd_2",
        "q_cmd_3",
        "qd_cmd_1",
        "qd_cmd_2",
        "qd_cmd_3",
        "x_zmp",
        "xi",
        "ee_x",
        "ee_z",
        "ee_x_des",
        "ee_z_des",
        "ee_error",
        "sigma_min",
        "x_zmp_meas",
        "controller_status",
        "mode",
        "trajectory_source",
        "trajectory_frame",
        "traj_return",
        "traj_return_time",
        "delta_x_end",
        "braking_share",
        "pitch_delta_x0_source",
        "pitch_delta_x0",
        "kappa",
        "w_zmp",
        "w_limit_1",
        "w_limit_2",
        "w_limit_3",
        "delta_x",
        "k_task",
    ] {
        assert!(d.variables.iter().any(|v| v.name == name), "{name} missing");
    }
    for v in &d.variables {
        if let fmi2_export::VarType::Real { unit, .. } = &v.ty {
            assert!(unit.is_some(), "{} has no unit", v.name);
        }
    }
}

#[test]
fn shipped_resource_config_is_the_default() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/testbed.toml"
    ))
    .unwrap();
    assert_eq!(
        Config::from_toml_str(&text).unwrap(),
        Config::default(),
        "XML start values assume this"
    );
}

#[test]
fn start_values_read_back_equal_the_xml() {
    use fmi2_export::{Model, VarType};
    let f = Fmu::new();
    // SAFETY: live instance.
    unsafe {
        assert_eq!(fmi2SetupExperiment(f.c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
    }
    for v in uvms_zmp_fmu::UvmsZmp::description().variables {
        match v.ty {
            VarType::Real { start: Some(s), .. } => {
                assert_eq!(f.reals(&[v.value_reference])[0], s, "{}", v.name)
            }
            VarType::Integer { start: Some(s), .. } => {
                let mut x = -1;
                // SAFETY: live instance, one-element arrays.
                unsafe { fmi2GetInteger(f.c, &v.value_reference, 1, &mut x) };
                assert_eq!(x, s, "{}", v.name);
            }
            _ => {}
        }
    }
}

#[test]
fn a_step_too_long_is_refused_promptly_naming_h_and_changes_nothing() {
    let mut a = Fmu::new();
    let mut b = Fmu::new();
    assert_eq!(a.init(), fmi2OK);
    assert_eq!(b.init(), fmi2OK);
    for _ in 0..20 {
        a.servo_step(0.001);
        b.servo_step(0.001);
    }
    let before = a.all_outputs();
    let clock = std::time::Instant::now();
    assert_eq!(a.try_servo_step(1e4), fmi2Error);
    assert!(
        clock.elapsed().as_secs_f64() < 0.5,
        "took {:?}",
        clock.elapsed()
    );
    assert!(
        a.env.contains(
            "with h = 10000 failed: step size `h` = 10000 s needs 10000000 internal steps of 0.001 s, more than the 100000 one call may take: use shorter communication steps"
        ),
        "{}",
        a.env.dump()
    );
    assert_eq!(a.all_outputs(), before, "outputs unchanged");
    assert_eq!(a.status(), b.status());
    // A normal step goes on exactly as in an instance that never saw the refused one.
    for _ in 0..20 {
        a.servo_step(0.001);
        b.servo_step(0.001);
    }
    assert_eq!(a.all_outputs(), b.all_outputs());
    // The longest step allowed (100 s at 1 ms) is taken.
    assert_eq!(a.try_servo_step(100.0), fmi2OK, "{}", a.env.dump());
}

#[test]
fn out_of_reach_warns_once_and_says_when_it_is_back_in_reach() {
    let mut f = Fmu::new();
    f.log_everything();
    assert_eq!(f.set_integer(VR_TRAJECTORY_SOURCE, 1), fmi2OK);
    assert_eq!(f.init(), fmi2OK);
    let start = f.reals(&[VR_EE_X_REF, VR_EE_Z_REF]);
    assert_eq!(start, [0.0, 0.55]);
    let mut statuses = Vec::new();
    let mut bits = Vec::new();
    for k in 0..300 {
        let x = if (100..150).contains(&k) { 1.0 } else { 0.0 };
        assert_eq!(f.set_reals(&[VR_EE_X_REF], &[x]), fmi2OK);
        statuses.push(f.try_servo_step(0.001));
        bits.push(f.status() & 32 != 0);
    }
    for (k, bit) in bits.iter().enumerate() {
        assert_eq!(*bit, (100..150).contains(&k), "status value 32 at step {k}");
    }
    let warned: Vec<usize> = (0..300).filter(|&k| statuses[k] == fmi2Warning).collect();
    assert_eq!(
        warned,
        [100],
        "fmi2Warning exactly in the first step out of reach"
    );
    assert!(statuses.iter().all(|&s| s == fmi2OK || s == fmi2Warning));
    let lines = f.env.take();
    let warnings: Vec<_> = lines.iter().filter(|l| l.status == fmi2Warning).collect();
    assert_eq!(warnings.len(), 1, "{lines:#?}");
    let w = &warnings[0];
    assert_eq!(w.category, "logStatusWarning");
    assert!(
        w.message.starts_with("t = 0.101")
            && w.message.contains(
                "the EE reference ee_x_ref = 1, ee_z_ref = 0.55 (body frame) is out of the arm's reach: it is 1.0966 m from joint 1, and the arm reaches 0.68 m from joint 1"
            )
            && w.message.contains("controller_status value 32, bit 5"),
        "{}",
        w.message
    );
    let back: Vec<_> = lines
        .iter()
        .filter(|l| l.message.contains("within the arm's reach again"))
        .collect();
    assert_eq!(back.len(), 1, "{lines:#?}");
    assert_eq!(
        (back[0].status, back[0].category.as_str()),
        (fmi2OK, "logEvents")
    );
    assert!(
        back[0].message.starts_with("t = 0.151"),
        "{}",
        back[0].message
    );
}

#[test]
fn the_external_zmp_target_is_delta_x_ref() {
    let mut f = Fmu::new();
    assert_eq!(f.set_integer(VR_TRAJECTORY_SOURCE, 1), fmi2OK);
    assert_eq!(f.set_reals(&[VR_DELTA_X_REF], &[-0.02]), fmi2OK);
    assert_eq!(f.init(), fmi2OK);
    assert_eq!(f.reals(&[VR_ZMP_TARGET]), [-0.02]);
    for _ in 0..3000 {
        f.servo_step(0.001);
    }
    let [x_zmp, target] = f.reals(&[VR_X_ZMP, VR_ZMP_TARGET])[..] else {
        unreachable!()
    };
    assert_eq!(target, -0.02);
    assert!((x_zmp - target).abs() < 2e-3, "x_zmp {x_zmp}");
}

/// The paper's Section V.2 experiment set up through the FMU's parameters runs as the core's
/// controller built from `Config::pitch_experiment()`, both closed by the core's hydrostatic
/// pitch model as the reference simulation closes it (ideal servos; the plant moved by the
/// commanded joints' ZMP). The fmpy test compares the same run with the core's CSV.
#[test]
fn the_papers_pitch_experiment_through_the_fmu_is_the_cores() {
    let config = Config::pitch_experiment();
    let q0 = start_configuration(&config).unwrap();
    let dt = config.simulation.dt;
    let steps = (config.simulation.t_end / dt).round() as usize;

    let mut core = TestbedController::new(&config).unwrap();
    let mut core_plant = PitchPlant::new(&config);
    let mut inputs = Inputs::<3> {
        q_meas: q0,
        ..Inputs::default()
    };
    core.initialize(0.0, &inputs).unwrap();

    let mut f = Fmu::new();
    let t = &config.trajectory;
    assert_eq!(f.set_integer(VR_MODE, 1), fmi2OK);
    assert_eq!(f.set_integer(VR_TRAJECTORY_FRAME, 1), fmi2OK);
    assert_eq!(f.set_integer(VR_TRAJ_RETURN, 1), fmi2OK);
    assert_eq!(f.set_integer(VR_ZMP_SCHEDULE, 1), fmi2OK);
    f.set_param("traj_return_time", t.return_time.unwrap());
    f.set_param("traj_start_x", t.start[0]);
    f.set_param("traj_start_z", t.start[1]);
    f.set_param("traj_end_x", t.end[0]);
    f.set_param("traj_end_z", t.end[1]);
    f.set_param("traj_duration", t.duration);
    f.set_param("traj_start_time", t.start_time);
    f.set_param("delta_x", config.controller.delta_x);
    f.set_param("delta_x_end", t.delta_x_end.unwrap());
    assert_eq!(f.set_reals(&VR_Q_MEAS, &q0), fmi2OK);
    assert_eq!(f.init(), fmi2OK, "{}", f.env.dump());
    let mut plant = PitchPlant::new(&config);

    let mut worst: [f64; 3] = [0.0; 3];
    let mut pitch_at_40 = f64::NAN;
    for k in 0..steps {
        inputs.q_meas = core.last_outputs().q_cmd;
        inputs.pitch_meas = core_plant.theta;
        inputs.pitch_rate_meas = core_plant.omega;
        let out = *core.advance(k as f64 * dt, dt, &inputs).unwrap();
        core_plant.step(out.x_zmp, dt);

        assert_eq!(
            f.set_reals(
                &[VR_PITCH_MEAS, VR_PITCH_RATE_MEAS],
                &[plant.theta, plant.omega]
            ),
            fmi2OK
        );
        f.servo_step(dt);
        let x_zmp = f.reals(&[VR_X_ZMP])[0];
        plant.step(x_zmp, dt);

        let q = f.reals(&VR_Q_CMD);
        for (a, b) in q.iter().zip(&out.q_cmd) {
            worst[0] = worst[0].max((a - b).abs());
        }
        worst[1] = worst[1].max((x_zmp - out.x_zmp).abs());
        worst[2] = worst[2].max((plant.theta - core_plant.theta).abs());
        if k + 1 == 40_000 {
            pitch_at_40 = plant.theta.to_degrees();
        }
    }
    // The FMU's clock adds up its steps where the loop above multiplies: rounding only.
    assert!(worst.iter().all(|w| *w < 1e-9), "{worst:?}");
    assert!(
        (pitch_at_40 + 20.0).abs() < 0.5,
        "{pitch_at_40} deg at 40 s"
    );
    assert!(plant.theta.to_degrees().abs() < 0.5, "back to level");
}

#[test]
fn the_reach_warning_names_the_depth_in_mode_2_and_the_frame_in_earth_frame() {
    for (mode, frame, input, value, expected) in [
        (
            2,
            0,
            VR_EE_Z_REF,
            0.9,
            "the EE depth reference ee_z_ref = 0.9 (earth frame) is out of the arm's reach: it is 0.8 m below joint 1, and the arm reaches 0.68 m from joint 1",
        ),
        (
            1,
            1,
            VR_EE_X_REF,
            -0.8,
            "the EE reference ee_x_ref = -0.8, ee_z_ref = 0.55 (earth frame) is out of the arm's reach: it is 0.9179 m from joint 1",
        ),
    ] {
        let mut f = Fmu::new();
        f.log_everything();
        assert_eq!(f.set_integer(VR_MODE, mode), fmi2OK);
        assert_eq!(f.set_integer(VR_TRAJECTORY_SOURCE, 1), fmi2OK);
        assert_eq!(f.set_integer(VR_TRAJECTORY_FRAME, frame), fmi2OK);
        assert_eq!(f.init(), fmi2OK, "{}", f.env.dump());
        f.servo_step(0.001);
        assert_eq!(f.set_reals(&[input], &[value]), fmi2OK);
        assert_eq!(f.try_servo_step(0.001), fmi2Warning, "{}", f.env.dump());
        assert!(f.env.contains(expected), "{}", f.env.dump());
    }
}
