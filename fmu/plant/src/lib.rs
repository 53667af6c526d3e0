//! The `uvms_plant` floater plant as an FMI 2.0 Co-Simulation FMU (`UvmsFloaterPlant`).
//!
//! This crate only binds the plant crate to the generic layer `fmi2_export`: the variable table
//! ([`mod@variables`]) and the mapping of FMI calls onto [`uvms_plant::Plant`] ([`FloaterPlant`]).
//! The 34 C exports are not here but in the cdylib crate of `cdylib/` (`UvmsFloaterPlant.so`),
//! so that one program may link the model crates of both FMUs.
//!
//! - Parameters are collected in [`Parameters`] (a [`PlantParams`] and the initial joints
//!   `q_init_1..3`) and applied at fmi2ExitInitializationMode, where they are validated; an
//!   invalid value is refused naming the FMI parameter and the plant field. The plant then
//!   starts at rest in its static equilibrium with the joints at `q_init` ([`Plant::at_equilibrium`]:
//!   surge 0, the heave and pitch at which weight, buoyancy and the thruster loop balance).
//!   A `q_cmd_i` the importer has not set by then takes `q_init_i`, so the servos hold.
//!   In initialization mode the outputs are already those of that start (computed from the
//!   parameters set so far), so an importer's initial transfer gives the controller the start
//!   pitch, not zero.
//! - `qd_cmd_1..3` are the servos' velocity feed-forward inputs (zero until set; used with a
//!   non-zero `servo_velocity_feedforward_i`). `pitch_true` and `x_zmp_true` are the truth
//!   behind the IMU and the encoders, for judging a run rather than for feedback.
//! - Inputs are checked when they are set: a non-finite value is refused (fmi2Error, logged by
//!   the layer with the variable's name) and the last valid value stays.
//! - fmi2DoStep calls [`Plant::step`], which integrates in equal RK4 sub-steps of at most
//!   `internal_step`, at most [`MAX_SUBSTEPS`] per call; a longer step is refused before anything
//!   is computed (fmi2Error naming `h`), and changes nothing.
//! - The IMU (bias, noise) is applied here, with the plant crate's own [`Imu`], to the plant's
//!   true pitch and rate (the plant is run with its IMU off). That keeps the IMU's generator
//!   state reproducible for serialized FMU states: a blob stores the number of IMU samples
//!   drawn, and restoring it replays that many (nothing is drawn when both noise levels are 0).
//!   The published outputs are the plant's, with the IMU's pitch and rate and the `x_zmp` at
//!   the IMU's pitch, exactly what the plant's own IMU would give.

pub mod variables;

use fmi2_export::{
    DefaultExperiment, InstantiateContext, Logger, Model, ModelDescription, ModelResult,
    StateError, StateReader, StateWriter, StepEnd,
};
use uvms_plant::dynamics::{quasi_static_zmp, Vec6};
use uvms_plant::imu::Imu;
use uvms_plant::params::{ImuParams, N_JOINTS};
use uvms_plant::{Plant, PlantError, PlantInputs, PlantOutputs, PlantParams, PlantState};

pub use uvms_plant::MAX_SUBSTEPS;
use variables::*;

/// Restoring a serialized state replays the IMU's samples; a blob claiming more than this many
/// is refused (2^40: 35 years of 1 kHz steps).
pub const MAX_IMU_SAMPLES: u64 = 1 << 40;

/// The running plant, from fmi2ExitInitializationMode on.
#[derive(Clone, Debug)]
struct Running {
    /// The plant, its own IMU off (it reports the true pitch and rate).
    plant: Plant,
    /// The IMU applied to the plant's true pitch and rate.
    imu: Imu,
    /// Samples the IMU has drawn since it was built (one per published output set).
    imu_samples: u64,
    /// What the FMU's outputs show: the plant's outputs with the IMU's pitch, rate and x_zmp.
    outputs: PlantOutputs,
}

impl Running {
    /// The plant at rest in its equilibrium for `p.q_init`.
    fn start(p: &Parameters) -> ModelResult<Running> {
        p.plant.validate().map_err(|e| describe(&e))?;
        for (i, q) in p.q_init.iter().enumerate() {
            if !q.is_finite() {
                return Err(format!(
                    "parameter 'q_init_{}' must be finite, got {q}",
                    i + 1
                ));
            }
        }
        let plant = Plant::at_equilibrium(&without_imu(&p.plant), p.q_init).map_err(|e| {
            format!(
                "the plant has no equilibrium with the joints at q_init = {:?}: {}",
                p.q_init,
                describe(&e)
            )
        })?;
        let mut r = Running {
            plant,
            imu: Imu::new(&p.plant.imu),
            imu_samples: 0,
            outputs: PlantOutputs::default(),
        };
        r.publish();
        Ok(r)
    }

    /// Applies the IMU to the plant's last outputs.
    fn publish(&mut self) {
        let raw = *self.plant.outputs();
        let (pitch, pitch_rate) = self.imu.measure(raw.pitch, raw.pitch_rate);
        self.imu_samples += 1;
        self.outputs = PlantOutputs {
            pitch,
            pitch_rate,
            x_zmp: quasi_static_zmp(self.plant.model(), &raw.q, pitch),
            ..raw
        };
    }
}

/// The plant's parameters with its IMU off: the binding applies the IMU itself.
fn without_imu(p: &PlantParams) -> PlantParams {
    PlantParams {
        imu: ImuParams::default(),
        ..p.clone()
    }
}

/// A plant error in FMI terms: the parameter's name when a parameter sets the field.
fn describe(e: &PlantError) -> String {
    match e {
        PlantError::Invalid { field, reason } => match parameter_for_path(field) {
            Some(name) => format!("parameter '{name}' (plant field {field}): {reason}"),
            None => format!("plant field {field}: {reason}"),
        },
        other => other.to_string(),
    }
}

/// One floater plant instance as the FMU sees it.
#[derive(Clone, Debug)]
pub struct FloaterPlant {
    params: Parameters,
    /// The servo commands (inputs).
    q_cmd: [f64; N_JOINTS],
    /// Which `q_cmd_i` the importer has set (before initialization ends, an unset one takes
    /// `q_init_i`).
    q_cmd_set: [bool; N_JOINTS],
    /// The servo velocity commands (inputs, feed-forward), zero until set.
    qd_cmd: [f64; N_JOINTS],
    running: Option<Running>,
}

impl FloaterPlant {
    /// An output by value reference (the caller checked the range).
    fn output(&self, vr: u32) -> f64 {
        match &self.running {
            Some(r) => Self::output_of(r, vr),
            // In initialization mode: the outputs of the start the parameters set now (the
            // equilibrium for q_init), so that an importer's initial transfer gives the
            // controller the start pitch. Parameters without an equilibrium: the joints at
            // q_init, the rest zero (exitInitializationMode then reports why).
            None => match Running::start(&self.params) {
                Ok(r) => Self::output_of(&r, vr),
                Err(_) => match vr {
                    100..=102 => self.params.q_init[(vr - 100) as usize],
                    _ => 0.0,
                },
            },
        }
    }

    fn output_of(r: &Running, vr: u32) -> f64 {
        let o = &r.outputs;
        match vr {
            100..=102 => o.q[(vr - 100) as usize],
            103..=105 => o.qd[(vr - 103) as usize],
            VR_PITCH => o.pitch,
            VR_PITCH_RATE => o.pitch_rate,
            VR_SURGE_X => o.surge_x,
            VR_HEAVE_Z => o.heave_z,
            VR_EE_X_EARTH => o.ee_x_earth,
            VR_EE_Z_EARTH => o.ee_z_earth,
            VR_MANIPULATOR_PITCH_MOMENT => o.manipulator_pitch_moment,
            VR_THRUSTER_PITCH_MOMENT => o.thruster_pitch_moment,
            VR_X_ZMP => o.x_zmp,
            VR_PITCH_TRUE => r.plant.state().position[uvms_plant::dynamics::PITCH],
            VR_X_ZMP_TRUE => r.plant.true_x_zmp(),
            117..=119 => o.joint_torque[(vr - 117) as usize],
            _ => f64::NAN,
        }
    }
}

fn put_outputs(w: &mut StateWriter, o: &PlantOutputs) {
    w.put_f64(o.time);
    w.put_f64s(&o.q);
    w.put_f64s(&o.qd);
    w.put_f64s(&[
        o.pitch,
        o.pitch_rate,
        o.surge_x,
        o.heave_z,
        o.ee_x_earth,
        o.ee_z_earth,
        o.manipulator_pitch_moment,
        o.thruster_pitch_moment,
        o.x_zmp,
    ]);
    w.put_f64s(&o.joint_torque);
}

fn get_outputs(r: &mut StateReader<'_>) -> Result<PlantOutputs, StateError> {
    let mut o = PlantOutputs {
        time: r.get_f64()?,
        ..PlantOutputs::default()
    };
    r.get_f64s(&mut o.q)?;
    r.get_f64s(&mut o.qd)?;
    let mut rest = [0.0; 9];
    r.get_f64s(&mut rest)?;
    [
        o.pitch,
        o.pitch_rate,
        o.surge_x,
        o.heave_z,
        o.ee_x_earth,
        o.ee_z_earth,
        o.manipulator_pitch_moment,
        o.thruster_pitch_moment,
        o.x_zmp,
    ] = rest;
    r.get_f64s(&mut o.joint_torque)?;
    Ok(o)
}

impl Model for FloaterPlant {
    fn description() -> ModelDescription {
        let defaults = Parameters::defaults();
        ModelDescription {
            model_name: "UvmsFloaterPlant",
            model_identifier: "UvmsFloaterPlant",
            description: "Plant of the Kang et al. (2017) testbed: a floater that surges, heaves and pitches, carrying a \
                          3-link arm driven by position-controlled servos, with hydrostatics, added mass, damping, \
                          an IMU and an optional thruster pitch-hold loop",
            author: "uvms-zmp team",
            version: env!("CARGO_PKG_VERSION"),
            copyright: "uvms-zmp contributors",
            license: "MIT OR Apache-2.0",
            units: units(),
            variables: variables(&defaults),
            default_experiment: Some(DefaultExperiment {
                start_time: 0.0,
                stop_time: 6.0,
                step_size: defaults.plant.internal_step,
                tolerance: None,
            }),
        }
    }

    fn instantiate(_ctx: &InstantiateContext<'_>) -> ModelResult<Self> {
        let params = Parameters::defaults();
        Ok(FloaterPlant {
            q_cmd: params.q_init,
            q_cmd_set: [false; N_JOINTS],
            qd_cmd: [0.0; N_JOINTS],
            params,
            running: None,
        })
    }

    fn exit_initialization_mode(&mut self, start_time: f64, log: &Logger) -> ModelResult {
        let running = Running::start(&self.params)?;
        for i in 0..N_JOINTS {
            if !self.q_cmd_set[i] {
                self.q_cmd[i] = self.params.q_init[i];
            }
        }
        let s = running.plant.state();
        log.event(format_args!(
            "t = {start_time}: the plant starts at rest in its equilibrium for q_init = {:?}: heave {} m, pitch {} rad",
            self.params.q_init,
            s.position[uvms_plant::dynamics::HEAVE],
            s.position[uvms_plant::dynamics::PITCH]
        ));
        self.running = Some(running);
        Ok(())
    }

    fn do_step(&mut self, _t: f64, h: f64, _log: &Logger) -> ModelResult<StepEnd> {
        let Some(r) = self.running.as_mut() else {
            return Err("the plant was not initialized".into());
        };
        let inputs = PlantInputs {
            q_cmd: self.q_cmd,
            qd_cmd: self.qd_cmd,
            ..PlantInputs::default()
        };
        // The plant is unchanged when it refuses a step (too long: the message says what to do)
        // or diverges in it.
        r.plant.step(&inputs, h).map_err(|e| describe(&e))?;
        r.publish();
        Ok(StepEnd::Continue)
    }

    fn get_real(&self, vr: u32) -> f64 {
        if (VR_Q[0]..=VR_REAL_OUTPUT_LAST).contains(&vr) {
            return self.output(vr);
        }
        if let Some(i) = VR_Q_CMD.iter().position(|&v| v == vr) {
            return self.q_cmd[i];
        }
        if let Some(i) = VR_QD_CMD.iter().position(|&v| v == vr) {
            return self.qd_cmd[i];
        }
        match param(vr) {
            Some(p) => (p.get)(&self.params),
            None => f64::NAN,
        }
    }

    fn set_real(&mut self, vr: u32, value: f64) -> ModelResult {
        if !value.is_finite() {
            return Err("not a finite number; the last valid value is kept".into());
        }
        if let Some(i) = VR_Q_CMD.iter().position(|&v| v == vr) {
            self.q_cmd[i] = value;
            self.q_cmd_set[i] = true;
            return Ok(());
        }
        if let Some(i) = VR_QD_CMD.iter().position(|&v| v == vr) {
            self.qd_cmd[i] = value;
            return Ok(());
        }
        match param(vr) {
            Some(p) => {
                (p.set)(&mut self.params, value);
                Ok(())
            }
            None => Err("not a settable Real".into()),
        }
    }

    fn get_integer(&self, vr: u32) -> i32 {
        int_param(vr).map_or(0, |p| (p.get)(&self.params))
    }

    fn set_integer(&mut self, vr: u32, value: i32) -> ModelResult {
        let p = int_param(vr).ok_or("not a settable Integer")?;
        if p.try_set(&mut self.params, value) {
            Ok(())
        } else {
            Err(format!("{} must be in {}..={}", p.name, p.min, p.max))
        }
    }

    const STATE_VERSION: u32 = 2;

    fn save_state(&self, w: &mut StateWriter) {
        for p in PARAMS {
            w.put_f64((p.get)(&self.params));
        }
        for p in INT_PARAMS {
            w.put_i32((p.get)(&self.params));
        }
        w.put_f64s(&self.q_cmd);
        for set in self.q_cmd_set {
            w.put_bool(set);
        }
        w.put_f64s(&self.qd_cmd);
        match &self.running {
            None => w.put_bool(false),
            Some(r) => {
                w.put_bool(true);
                let s = r.plant.state();
                w.put_f64s(s.position.as_slice());
                w.put_f64s(s.velocity.as_slice());
                w.put_u64(r.imu_samples);
                put_outputs(w, &r.outputs);
            }
        }
    }

    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), StateError> {
        let invalid = StateError::Invalid;
        for p in PARAMS {
            (p.set)(&mut self.params, r.get_f64()?);
        }
        for p in INT_PARAMS {
            let v = r.get_i32()?;
            if !p.try_set(&mut self.params, v) {
                return Err(invalid(format!("{} = {v}", p.name)));
            }
        }
        r.get_f64s(&mut self.q_cmd)?;
        for set in &mut self.q_cmd_set {
            *set = r.get_bool()?;
        }
        r.get_f64s(&mut self.qd_cmd)?;
        if !r.get_bool()? {
            self.running = None;
            return Ok(());
        }
        let (mut pos, mut vel) = ([0.0; 6], [0.0; 6]);
        r.get_f64s(&mut pos)?;
        r.get_f64s(&mut vel)?;
        let samples = r.get_u64()?;
        let outputs = get_outputs(r)?;
        if samples > MAX_IMU_SAMPLES {
            return Err(invalid(format!("{samples} IMU samples")));
        }
        let state = PlantState {
            position: Vec6::from(pos),
            velocity: Vec6::from(vel),
        };
        let plant = Plant::with_state(&without_imu(&self.params.plant), state)
            .map_err(|e| invalid(describe(&e)))?;
        // The generator's state after `samples` draws: replay them (none are drawn without noise).
        let imu_params = &self.params.plant.imu;
        let mut imu = Imu::new(imu_params);
        if imu_params.pitch_noise_std != 0.0 || imu_params.rate_noise_std != 0.0 {
            for _ in 0..samples {
                imu.measure(0.0, 0.0);
            }
        }
        self.running = Some(Running {
            plant,
            imu,
            imu_samples: samples,
            outputs,
        });
        Ok(())
    }
}

/// modelDescription.xml of this FMU (used by xtask and the staleness test).
pub fn model_description_xml() -> String {
    fmi2_export::xml::model_description_xml(&FloaterPlant::description())
}
