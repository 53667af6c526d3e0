//! The `uvms_zmp` controller as an FMI 2.0 Co-Simulation FMU (`UvmsZmpController`).
//!
//! This crate only binds the core controller to the generic layer `fmi2_export`: the variable
//! table ([`mod@variables`]), the mapping of FMI calls onto [`uvms_zmp::controller::Controller`]
//! ([`UvmsZmp`]). The 34 C exports are not here but in the cdylib crate of `cdylib/`
//! (`UvmsZmpController.so`), so that one program may link the model crates of both FMUs.
//!
//! - Parameters are collected in [`Parameters`] (a [`Config`]) and applied at
//!   fmi2ExitInitializationMode, where the config is validated; an invalid value is refused
//!   naming the FMI parameter and the config field.
//! - Inputs are checked when they are set: a non-finite value is refused (fmi2Error, logged with
//!   the variable's name), the last valid value stays, and `controller_status` shows value 8
//!   (bit 3, input refused) until the next step has completed.
//! - fmi2DoStep calls `Controller::advance`, which cuts a long communication step into internal
//!   sub-steps of at most `internal_step`. A step it refuses (one that would need more than
//!   `MAX_SUBSTEPS` internal steps) is fmi2Error with the core's message, and changes nothing.
//!   No allocation, no locking, no I/O on that path (a log line is formatted only when a status
//!   bit changes).
//! - When the EE reference goes out of the arm's reach (status value 32, bit 5), the step logs
//!   one warning naming the reference and the reach and returns fmi2Warning; when it is back in
//!   reach, an event line says so.

pub mod variables;

use std::fmt;
use std::path::Path;

use fmi2_export::{
    Category, DefaultExperiment, InstantiateContext, Logger, Model, ModelDescription, ModelResult,
    StateError, StateReader, StateWriter, StepEnd,
};
use uvms_zmp::config::{Config, ConfigError, Frame, Mode, TrajectorySource};
use uvms_zmp::controller::{ControllerState, Inputs, Outputs, TestbedController};
use uvms_zmp::redundancy::Flags;

use variables::*;

/// The name of the shipped configuration file inside the FMU's `resources/`.
pub const RESOURCE_CONFIG: &str = "testbed.toml";

/// One controller instance as the FMU sees it.
#[derive(Clone, Debug)]
pub struct UvmsZmp {
    /// Parameters (and the fields not exposed as parameters, from `resources/testbed.toml`).
    params: Parameters,
    /// Built at fmi2ExitInitializationMode from `params`.
    controller: Option<TestbedController>,
    inputs: Inputs<3>,
    /// An input was refused since the last completed step.
    input_refused: bool,
    /// `INPUT_REFUSED` carried into the outputs of the step after a refusal.
    status_extra: u32,
    /// Status flags of the previous step, to log changes.
    last_flags: u32,
}

impl UvmsZmp {
    fn outputs(&self) -> Option<&Outputs<3>> {
        self.controller.as_ref().map(|c| c.last_outputs())
    }

    fn status(&self) -> u32 {
        let base = self.outputs().map_or(0, |o| o.status);
        base | self.status_extra
            | if self.input_refused {
                Flags::INPUT_REFUSED
            } else {
                0
            }
    }

    /// The input behind a value reference.
    fn input_mut(&mut self, vr: u32) -> Option<&mut f64> {
        let i = &mut self.inputs;
        Some(match vr {
            0..=2 => &mut i.q_meas[vr as usize],
            VR_PITCH_MEAS => &mut i.pitch_meas,
            VR_PITCH_RATE_MEAS => &mut i.pitch_rate_meas,
            VR_EE_X_REF => &mut i.ee_ref[0],
            VR_EE_Z_REF => &mut i.ee_ref[1],
            VR_PITCH_REF => &mut i.pitch_ref,
            VR_DELTA_X_REF => &mut i.delta_x_ref,
            _ => return None,
        })
    }

    fn input(&self, vr: u32) -> Option<f64> {
        let i = &self.inputs;
        Some(match vr {
            0..=2 => i.q_meas[vr as usize],
            VR_PITCH_MEAS => i.pitch_meas,
            VR_PITCH_RATE_MEAS => i.pitch_rate_meas,
            VR_EE_X_REF => i.ee_ref[0],
            VR_EE_Z_REF => i.ee_ref[1],
            VR_PITCH_REF => i.pitch_ref,
            VR_DELTA_X_REF => i.delta_x_ref,
            _ => return None,
        })
    }

    /// An output by value reference (the caller checked the range).
    fn output(&self, vr: u32) -> f64 {
        let Some(o) = self.outputs() else {
            // Before initialization ends: commands and estimates follow the measurements, the
            // rest is zero.
            return match vr {
                100..=102 => self.inputs.q_meas[(vr - 100) as usize],
                VR_PITCH_EST => self.inputs.pitch_meas,
                VR_PITCH_RATE_EST => self.inputs.pitch_rate_meas,
                _ => 0.0,
            };
        };
        match vr {
            100..=102 => o.q_cmd[(vr - 100) as usize],
            103..=105 => o.qd_cmd[(vr - 103) as usize],
            VR_X_ZMP => o.x_zmp,
            VR_XI => o.xi,
            VR_EE_X => o.ee[0],
            VR_EE_Z => o.ee[1],
            VR_EE_X_DES => o.ee_des[0],
            VR_EE_Z_DES => o.ee_des[1],
            VR_EE_ERROR => o.ee_error,
            VR_SIGMA_MIN => o.sigma_min,
            VR_ZMP_TARGET => o.delta_x,
            VR_X_ZMP_MEAS => o.x_zmp_meas,
            VR_PITCH_EST => o.pitch_est,
            VR_PITCH_RATE_EST => o.pitch_rate_est,
            _ => f64::NAN,
        }
    }

    /// Logs the status bits that changed in the step that ended at `t`: an event line per bit
    /// (category logEvents), except the out-of-reach bit, which logs a warning when it becomes
    /// set and an event when it clears. Returns whether a warning was logged.
    fn log_flag_changes(&mut self, t: f64, log: &Logger) -> bool {
        let flags = self.status();
        let changed = flags ^ self.last_flags;
        self.last_flags = flags;
        if changed == 0 {
            return false;
        }
        if log.enabled(Category::Events) {
            for b in STATUS_BITS {
                if changed & b.value != 0 && b.value != Flags::OUT_OF_REACH {
                    let now = if flags & b.value != 0 {
                        "active"
                    } else {
                        "inactive"
                    };
                    log.event(format_args!(
                        "t = {t}: {} {now} (controller_status value {}, bit {})",
                        b.name,
                        b.value,
                        b.bit()
                    ));
                }
            }
        }
        if changed & Flags::OUT_OF_REACH == 0 {
            return false;
        }
        if flags & Flags::OUT_OF_REACH != 0 {
            log.warning(format_args!("t = {t}: {}", ReachWarning(self)));
            true
        } else {
            log.event(format_args!(
                "t = {t}: the EE reference is within the arm's reach again (controller_status value {}, bit {}, cleared)",
                Flags::OUT_OF_REACH,
                Flags::OUT_OF_REACH.trailing_zeros()
            ));
            false
        }
    }
}

/// A length for a message: at most 4 decimals, no trailing zeros (`0.68`, `1.0966`).
struct Metres(f64);

impl fmt::Display for Metres {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let text = format!("{:.4}", self.0);
        let text = text.trim_end_matches('0').trim_end_matches('.');
        f.write_str(if text == "-0" { "0" } else { text })
    }
}

/// The text of the out-of-reach warning: the reference (by input name for the external source),
/// its distance from joint 1, and the arm's reach.
struct ReachWarning<'a>(&'a UvmsZmp);

impl fmt::Display for ReachWarning<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let m = self.0;
        let (Some(ctrl), Some(o)) = (m.controller.as_ref(), m.outputs()) else {
            return f.write_str("the EE reference is out of the arm's reach");
        };
        let config = &m.params.config;
        let external = config.trajectory.source == TrajectorySource::External;
        let (x, z) = if external {
            (m.inputs.ee_ref[0], m.inputs.ee_ref[1])
        } else {
            (o.ee_des[0], o.ee_des[1])
        };
        let (s, c) = m.inputs.pitch_meas.sin_cos();
        let (mx, mz) = (config.mount.x, config.mount.z);
        let (inner, outer) = ctrl.reach();
        let bit = Flags::OUT_OF_REACH;
        let tail = format_args!(
            "the EE cannot follow it (controller_status value {bit}, bit {}, is set while this lasts)",
            bit.trailing_zeros()
        );
        if config.controller.mode == Mode::PitchControl {
            // The depth task: the reference is an earth-frame depth.
            let what = if external {
                format!("the EE depth reference ee_z_ref = {z}")
            } else {
                format!("the internal EE depth reference {z} m")
            };
            let mount_depth = -s * mx + c * mz;
            let d = z - mount_depth;
            let side = if d >= 0.0 { "below" } else { "above" };
            return write!(
                f,
                "{what} (earth frame) is out of the arm's reach: it is {} m {side} joint 1, and the arm reaches {} m from joint 1; {tail}",
                Metres(d.abs()),
                Metres(outer)
            );
        }
        let frame = config.trajectory.frame;
        let (bx, bz) = match frame {
            Frame::Body => (x, z),
            Frame::Earth => (c * x - s * z, s * x + c * z),
        };
        let d = ((bx - mx).powi(2) + (bz - mz).powi(2)).sqrt();
        let frame = match frame {
            Frame::Body => "body frame",
            Frame::Earth => "earth frame",
        };
        if external {
            write!(
                f,
                "the EE reference ee_x_ref = {x}, ee_z_ref = {z} ({frame})"
            )?;
        } else {
            write!(f, "the internal EE path's point ({x}, {z}) m ({frame})")?;
        }
        if d < inner {
            write!(
                f,
                " is out of the arm's reach: it is {} m from joint 1, and the arm reaches no closer than {} m to joint 1; {tail}",
                Metres(d),
                Metres(inner)
            )
        } else {
            write!(
                f,
                " is out of the arm's reach: it is {} m from joint 1, and the arm reaches {} m from joint 1; {tail}",
                Metres(d),
                Metres(outer)
            )
        }
    }
}

/// A config error in FMI terms: the parameters' names when the field is set by parameters.
fn describe(e: &ConfigError) -> String {
    match e {
        ConfigError::Invalid { field, reason } => match parameters_for_path(field).as_slice() {
            [] => format!("config field {field} (from resources/{RESOURCE_CONFIG}): {reason}"),
            [name] => format!("parameter '{name}' (config field {field}): {reason}"),
            names => format!(
                "parameters '{}' (config field {field}): {reason}",
                names.join("', '")
            ),
        },
        other => other.to_string(),
    }
}

/// The configuration an instance starts from.
///
/// The FMU's parameters are the one source of truth for everything they cover: they always
/// start at their modelDescription start values (the core's defaults), whatever the shipped
/// file says. `resources/testbed.toml` supplies only the fields that are not FMU parameters
/// (the reference simulation's settings, link centres of mass and inertias); it equals the
/// core's defaults as shipped (`tests/binding.rs` pins that). A missing file means the
/// defaults; an unreadable or invalid one is an error naming the file.
fn load_config(resource_dir: Option<&Path>) -> ModelResult<Parameters> {
    let defaults = Parameters::defaults();
    let Some(dir) = resource_dir else {
        return Ok(defaults);
    };
    let path = dir.join(RESOURCE_CONFIG);
    let config = match std::fs::read_to_string(&path) {
        Ok(text) => Config::from_toml_str(&text)
            .map_err(|e| format!("{}: {}", path.display(), describe(&e)))?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(defaults),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    if config.links.len() != defaults.config.links.len() {
        return Err(format!(
            "{}: the FMU's controller has {} joints, the file has {}",
            path.display(),
            defaults.config.links.len(),
            config.links.len()
        ));
    }
    let mut params = Parameters::new(config);
    for p in PARAMS {
        (p.set)(&mut params, (p.get)(&defaults));
    }
    for p in INT_PARAMS {
        let ok = (p.set)(&mut params, (p.get)(&defaults));
        debug_assert!(ok, "a default code is valid");
    }
    Ok(params)
}

impl Model for UvmsZmp {
    fn description() -> ModelDescription {
        let defaults = Parameters::defaults();
        ModelDescription {
            model_name: "UvmsZmpController",
            model_identifier: "UvmsZmpController",
            description: "ZMP-based redundancy resolution for an underwater vehicle-manipulator system (Kang et al. 2017): \
                          joint commands for a 3-joint planar arm on a pitching floater",
            author: "uvms-zmp team",
            version: env!("CARGO_PKG_VERSION"),
            copyright: "uvms-zmp contributors",
            license: "MIT OR Apache-2.0",
            units: units(),
            variables: variables(&defaults),
            default_experiment: Some(DefaultExperiment {
                start_time: 0.0,
                stop_time: defaults.config.simulation.t_end,
                step_size: defaults.config.controller.internal_step,
                tolerance: None,
            }),
        }
    }

    fn instantiate(ctx: &InstantiateContext<'_>) -> ModelResult<Self> {
        let params = load_config(ctx.resource_dir)?;
        // Every input at its modelDescription start value (the core's defaults).
        let defaults = Parameters::defaults();
        let inputs = Inputs::<3> {
            q_meas: q_meas_start(&defaults.config),
            ee_ref: defaults.config.trajectory.start,
            delta_x_ref: defaults.config.controller.delta_x,
            ..Inputs::default()
        };
        Ok(UvmsZmp {
            params,
            controller: None,
            inputs,
            input_refused: false,
            status_extra: 0,
            last_flags: 0,
        })
    }

    fn exit_initialization_mode(&mut self, start_time: f64, log: &Logger) -> ModelResult {
        let mut controller =
            TestbedController::new(&self.params.config).map_err(|e| describe(&e))?;
        controller
            .initialize(start_time, &self.inputs)
            .map_err(|e| e.to_string())?;
        self.controller = Some(controller);
        self.input_refused = false;
        self.status_extra = 0;
        self.last_flags = 0;
        self.log_flag_changes(start_time, log);
        Ok(())
    }

    fn do_step(&mut self, t: f64, h: f64, log: &Logger) -> ModelResult<StepEnd> {
        let Some(controller) = self.controller.as_mut() else {
            return Err("the controller was not initialized".into());
        };
        // `advance` changes nothing when it refuses a step (a step too long for its sub-step
        // bound: the core's message names `h`); the snapshot guards against a non-finite
        // command, which the core's property tests say cannot happen.
        let backup = controller.state();
        match controller.advance(t, h, &self.inputs) {
            Ok(out) => {
                let finite = out.q_cmd.iter().chain(&out.qd_cmd).all(|v| v.is_finite());
                if !finite {
                    controller.set_state(&backup);
                    return Err("the controller produced a non-finite command; the last valid state is kept".into());
                }
            }
            Err(e) => return Err(e.to_string()),
        }
        self.status_extra = if self.input_refused {
            Flags::INPUT_REFUSED
        } else {
            0
        };
        self.input_refused = false;
        if self.log_flag_changes(t + h, log) {
            return Ok(StepEnd::Warning);
        }
        Ok(StepEnd::Continue)
    }

    fn get_real(&self, vr: u32) -> f64 {
        // Outputs first: they are what a co-simulation reads every step.
        if (VR_Q_CMD[0]..=VR_REAL_OUTPUT_LAST).contains(&vr) {
            return self.output(vr);
        }
        if let Some(v) = self.input(vr) {
            return v;
        }
        match param(vr) {
            Some(p) => (p.get)(&self.params),
            None => f64::NAN,
        }
    }

    fn set_real(&mut self, vr: u32, value: f64) -> ModelResult {
        if !value.is_finite() {
            if self.input(vr).is_some() {
                self.input_refused = true;
            }
            return Err("not a finite number; the last valid value is kept".into());
        }
        if let Some(slot) = self.input_mut(vr) {
            *slot = value;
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
        match (vr, int_param(vr)) {
            (VR_CONTROLLER_STATUS, _) | (_, None) => self.status() as i32,
            (_, Some(p)) => (p.get)(&self.params),
        }
    }

    fn set_integer(&mut self, vr: u32, value: i32) -> ModelResult {
        let p = int_param(vr).ok_or("not a settable Integer")?;
        if (p.set)(&mut self.params, value) {
            Ok(())
        } else {
            Err(format!("{} must be {}", p.name, p.values))
        }
    }

    /// 2: the parameters of the Section V.2 experiment, `delta_x_ref`, and the core's new
    /// controller state layout.
    const STATE_VERSION: u32 = 2;

    fn save_state(&self, w: &mut StateWriter) {
        for p in PARAMS {
            w.put_f64((p.get)(&self.params));
        }
        for p in INT_PARAMS {
            w.put_i32((p.get)(&self.params));
        }
        let i = &self.inputs;
        w.put_f64s(&i.q_meas);
        w.put_f64s(&[
            i.pitch_meas,
            i.pitch_rate_meas,
            i.ee_ref[0],
            i.ee_ref[1],
            i.pitch_ref,
            i.delta_x_ref,
        ]);
        w.put_bool(self.input_refused);
        w.put_u32(self.status_extra);
        w.put_u32(self.last_flags);
        match &self.controller {
            None => w.put_bool(false),
            Some(c) => {
                w.put_bool(true);
                c.state().to_words(|x| w.put_f64(x));
            }
        }
    }

    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), StateError> {
        let invalid = |m: String| StateError::Invalid(m);
        // Reals first: the Integer switches take the values they switch on from them.
        for p in PARAMS {
            (p.set)(&mut self.params, r.get_f64()?);
        }
        for p in INT_PARAMS {
            let code = r.get_i32()?;
            if !(p.set)(&mut self.params, code) {
                return Err(invalid(format!("{} = {code}", p.name)));
            }
        }
        let i = &mut self.inputs;
        r.get_f64s(&mut i.q_meas)?;
        let mut rest = [0.0; 6];
        r.get_f64s(&mut rest)?;
        [
            i.pitch_meas,
            i.pitch_rate_meas,
            i.ee_ref[0],
            i.ee_ref[1],
            i.pitch_ref,
            i.delta_x_ref,
        ] = rest;
        self.input_refused = r.get_bool()?;
        self.status_extra = r.get_u32()?;
        self.last_flags = r.get_u32()?;
        if !r.get_bool()? {
            self.controller = None;
            return Ok(());
        }
        let mut c =
            TestbedController::new(&self.params.config).map_err(|e| invalid(describe(&e)))?;
        let mut read_error = None;
        let s = ControllerState::from_words(|| match r.get_f64() {
            Ok(x) => Some(x),
            Err(e) => {
                read_error = Some(e);
                None
            }
        });
        let s = match (s, read_error) {
            (Some(s), _) => s,
            (None, Some(e)) => return Err(e),
            (None, None) => {
                return Err(invalid(
                    "controller state: a flag or the status is out of range".into(),
                ))
            }
        };
        c.set_state(&s);
        self.controller = Some(c);
        Ok(())
    }
}

/// modelDescription.xml of this FMU (used by xtask and the staleness test).
pub fn model_description_xml() -> String {
    fmi2_export::xml::model_description_xml(&UvmsZmp::description())
}

#[cfg(test)]
mod resource_config_tests {
    use super::*;

    fn dir_with(text: &str, tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("uvms-zmp-res-{}-{tag}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(RESOURCE_CONFIG), text).unwrap();
        dir
    }

    #[test]
    fn parameters_keep_their_start_values_whatever_the_file_says() {
        let dir = dir_with(
            "[controller]\nkappa = 99.0\nmode = \"pseudo_inverse\"\n[simulation]\ndt = 0.002\n",
            "override",
        );
        let config = load_config(Some(&dir)).unwrap().config;
        let defaults = Config::default();
        assert_eq!(config.controller.kappa, defaults.controller.kappa);
        assert_eq!(config.controller.mode, defaults.controller.mode);
        // A field that is not an FMU parameter comes from the file.
        assert_eq!(config.simulation.dt, 0.002);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_bad_file_is_an_error_naming_file_and_field() {
        let dir = dir_with("[floater]\nmass = -1.0\n", "bad");
        let err = load_config(Some(&dir)).unwrap_err();
        assert!(
            err.contains(RESOURCE_CONFIG) && err.contains("floater"),
            "{err}"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_missing_file_means_the_defaults() {
        let dir = std::env::temp_dir().join(format!("uvms-zmp-res-{}-none", std::process::id()));
        assert_eq!(load_config(Some(&dir)).unwrap(), Parameters::defaults());
        assert_eq!(load_config(None).unwrap(), Parameters::defaults());
    }
}
