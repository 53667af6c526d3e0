//! The controller FMU through its C ABI (the rlib holds the same exports as the .so).

#[path = "../../fmi2/tests/support/logger.rs"]
mod logger;

use std::ffi::CString;
use std::ptr::{null, null_mut};

use fmi2_export::ffi::*;
use logger::Env;
use uvms_zmp::config::Config;
use uvms_zmp::controller::{Inputs, TestbedController};
use UvmsZmpController::fmi2_exports::*;
use UvmsZmpController::variables::*;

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
        let q = self.reals(&VR_Q_CMD);
        assert_eq!(self.set_reals(&VR_Q_MEAS, &q), fmi2OK);
        // SAFETY: live instance.
        assert_eq!(
            unsafe { fmi2DoStep(self.c, self.t, h, 1) },
            fmi2OK,
            "{}",
            self.env.dump()
        );
        self.t += h;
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
    let mut inputs = Inputs::<3>::default();
    inputs.q_meas.copy_from_slice(&config.simulation.q0);
    inputs.ee_ref = config.trajectory.start;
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
    let all: Vec<u32> = (100..=114).collect();
    assert_eq!(a.reals(&all), b.reals(&all));
}

#[test]
fn every_variable_has_a_unit_or_is_an_integer_and_the_table_is_valid() {
    use fmi2_export::Model;
    let d = UvmsZmpController::UvmsZmp::description();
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
        "controller_status",
        "mode",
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
