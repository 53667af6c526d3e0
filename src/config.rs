//! Testbed and controller parameters, loaded with serde from TOML.
//!
//! Every field has a default: the paper's Table 1 where the paper gives a value, and a documented
//! choice where it does not (see `docs/conventions.md` and `config/testbed.toml`). A TOML file only
//! needs the keys it changes. Unknown keys are refused by serde; values are checked by
//! [`Config::validate`], whose error names the field (`links\[1\].mass`).
//!
//! Units are SI throughout: metres, kilograms, radians, seconds.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A configuration that cannot be used, with the field that is at fault.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    /// The TOML text does not parse, or has an unknown key or a wrong type.
    #[error("config does not parse: {0}")]
    Parse(String),
    /// A value is out of its domain.
    #[error("config field `{field}`: {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `links\[1\].mass`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl ConfigError {
    fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        ConfigError::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// The floater (the vehicle body). Its centre of gravity is the body-frame origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Floater {
    /// Length along body x \[m\] (Table 1: 1 m).
    pub length: f64,
    /// Height along body z \[m\] (Table 1: 0.2 m).
    pub height: f64,
    /// Width along body y \[m\] (Table 1: 0.3 m).
    pub width: f64,
    /// Mass \[kg\] (Table 1: 5 kg).
    pub mass: f64,
}

impl Default for Floater {
    fn default() -> Self {
        Floater {
            length: 1.0,
            height: 0.2,
            width: 0.3,
            mass: 5.0,
        }
    }
}

/// Where the first joint sits on the floater, in the body frame (x forward, z down) \[m\].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Mount {
    /// Body x of joint 1 \[m\]. Default 0: under the floater's centre of gravity.
    pub x: f64,
    /// Body z of joint 1 \[m\]. Default 0.1: the bottom face of the 0.2 m high floater.
    pub z: f64,
}

impl Default for Mount {
    fn default() -> Self {
        Mount { x: 0.0, z: 0.1 }
    }
}

/// One link of the manipulator and the joint that drives it (joint i drives link i).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// Joint axis to next joint axis (or to the EE for the last link) \[m\].
    pub length: f64,
    /// Mass \[kg\].
    pub mass: f64,
    /// Distance of the link's centre of mass from its proximal joint along the link \[m\].
    /// `None`: half the length (a uniform rod).
    pub com: Option<f64>,
    /// Moment of inertia about the link's centre of mass, axis = body y \[kg m^2\].
    /// `None`: a uniform rod, `mass * length^2 / 12`.
    pub inertia: Option<f64>,
    /// Lower joint limit \[rad\].
    pub q_min: f64,
    /// Upper joint limit \[rad\].
    pub q_max: f64,
    /// Joint speed limit, symmetric \[rad/s\].
    pub qd_max: f64,
    /// Joint acceleration limit, symmetric \[rad/s^2\] (the paper has none: without it the
    /// null-space motion starts with a step in joint speed).
    pub qdd_max: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            length: 0.2,
            mass: 1.0,
            com: None,
            inertia: None,
            q_min: -std::f64::consts::FRAC_PI_2,
            q_max: std::f64::consts::FRAC_PI_2,
            qd_max: 2.0,
            qdd_max: 2.0,
        }
    }
}

impl LinkConfig {
    /// Centre-of-mass distance with the uniform-rod default applied.
    pub fn com_distance(&self) -> f64 {
        self.com.unwrap_or(0.5 * self.length)
    }

    /// Inertia about the centre of mass with the uniform-rod default applied.
    pub fn com_inertia(&self) -> f64 {
        self.inertia
            .unwrap_or(self.mass * self.length * self.length / 12.0)
    }
}

/// A payload held at the end-effector (the paper: picking up objects changes mass and inertia).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Payload {
    /// Mass \[kg\], lumped at the EE point. Default 0 (the paper's tests carry none).
    pub mass: f64,
    /// Inertia about its own centre of mass, axis = body y \[kg m^2\]. Default 0.
    pub inertia: f64,
}

/// Which law the controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The paper's baseline, eq. (17): EE task only, no null-space term.
    PseudoInverse,
    /// The paper's redundancy resolution, eqs. (8), (9), (16): EE task plus the gradient of (15).
    #[default]
    RedundancyResolution,
    /// Section V.2: EE depth task; the ZMP target is moved to reach a commanded pitch.
    PitchControl,
}

impl Mode {
    /// The FMU's integer code: 0 = PI, 1 = RR, 2 = pitch control.
    pub fn code(self) -> i32 {
        match self {
            Mode::PseudoInverse => 0,
            Mode::RedundancyResolution => 1,
            Mode::PitchControl => 2,
        }
    }

    /// Inverse of [`Mode::code`].
    pub fn from_code(code: i32) -> Option<Mode> {
        match code {
            0 => Some(Mode::PseudoInverse),
            1 => Some(Mode::RedundancyResolution),
            2 => Some(Mode::PitchControl),
            _ => None,
        }
    }
}

/// Redundancy-resolution gains and safeguards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Control law.
    pub mode: Mode,
    /// Gradient gain kappa of eq. (16) [1/s per unit of index gradient].
    pub kappa: f64,
    /// Weight W_p1 of the ZMP term, eqs. (13), (15) \[1/m^2\].
    pub w_zmp: f64,
    /// Weights W_p2,i of the joint-limit term, eqs. (14), (15) \[1\].
    pub w_limit: Vec<f64>,
    /// ZMP target Delta_x of eq. (13), measured from the floater's CG \[m\].
    pub delta_x: f64,
    /// Task-space feedback gain K of xdot_d + K e \[1/s\].
    pub k_task: f64,
    /// Deceleration the task feedback plans with \[m/s^2\]: the feedback speed is capped at
    /// `sqrt(2 task_accel |e|)`, so a large error is closed without overshoot by joints with
    /// acceleration limits. Below `2 task_accel / K^2` (1 mm by default) the feedback is linear.
    pub task_accel: f64,
    /// Damped least squares switches on below this smallest singular value of J \[m\].
    pub sigma_threshold: f64,
    /// Damping factor lambda reached at an exact singularity \[m\].
    pub lambda_max: f64,
    /// Internal integration step \[s\]; a longer communication step is cut into sub-steps.
    pub internal_step: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            mode: Mode::RedundancyResolution,
            kappa: 5.0,
            w_zmp: 2000.0,
            w_limit: vec![0.05, 0.05, 0.05],
            delta_x: 0.0,
            k_task: 20.0,
            task_accel: 0.2,
            sigma_threshold: 0.04,
            lambda_max: 0.04,
            internal_step: 0.001,
        }
    }
}

/// Where the EE reference comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TrajectorySource {
    /// The cubic line below, eqs. (18)-(20).
    #[default]
    Internal,
    /// The inputs `ee_x_ref`, `ee_z_ref`.
    External,
}

impl TrajectorySource {
    /// The FMU's integer code: 0 = internal, 1 = external.
    pub fn code(self) -> i32 {
        match self {
            TrajectorySource::Internal => 0,
            TrajectorySource::External => 1,
        }
    }

    /// Inverse of [`TrajectorySource::code`].
    pub fn from_code(code: i32) -> Option<TrajectorySource> {
        match code {
            0 => Some(TrajectorySource::Internal),
            1 => Some(TrajectorySource::External),
            _ => None,
        }
    }
}

/// The EE reference: a cubic line from `start` to `end` (zero end velocities), or waypoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Internal cubic, or external inputs.
    pub source: TrajectorySource,
    /// Start point (x, z) in the body frame \[m\]. Paper: (0, 0.55).
    pub start: [f64; 2],
    /// End point (x, z) in the body frame \[m\]. Paper: (0.1, 0.55).
    pub end: [f64; 2],
    /// Duration of the motion \[s\]. Paper: 6 s.
    pub duration: f64,
    /// Time at which the motion starts \[s\]; the start point is held before it.
    pub start_time: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        TrajectoryConfig {
            source: TrajectorySource::Internal,
            start: [0.0, 0.55],
            end: [0.1, 0.55],
            duration: 6.0,
            start_time: 0.0,
        }
    }
}

/// The pitch-control law of section V.2 (see `pitch_control`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PitchControlConfig {
    /// ZMP target at zero pitch \[m\].
    pub delta_x0: f64,
    /// Feed-forward: metres of ZMP target per radian of pitch setpoint (moving the ZMP aft,
    /// negative x, raises the nose) \[m/rad\].
    pub k_ff: f64,
    /// Proportional gain on the pitch error \[m/rad\].
    pub k_p: f64,
    /// Integral gain on the pitch error \[m/(rad s)\].
    pub k_i: f64,
    /// Damping gain on the measured pitch rate \[m s/rad\].
    pub k_d: f64,
    /// Lower bound of the ZMP target \[m\].
    pub delta_min: f64,
    /// Upper bound of the ZMP target \[m\].
    pub delta_max: f64,
}

impl Default for PitchControlConfig {
    fn default() -> Self {
        PitchControlConfig {
            delta_x0: 0.0,
            k_ff: 0.29,
            k_p: 0.2,
            k_i: 0.1,
            k_d: 0.05,
            delta_min: -0.2,
            delta_max: 0.2,
        }
    }
}

/// The kinematic reference simulation of section IV.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulationConfig {
    /// Start configuration q(0) \[rad\]; its EE must sit on the trajectory's start point.
    pub q0: Vec<f64>,
    /// Fixed step \[s\] (1 kHz).
    pub dt: f64,
    /// End time \[s\].
    pub t_end: f64,
    /// Floater pitch, held constant \[rad\].
    pub pitch: f64,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        SimulationConfig {
            q0: DEFAULT_Q0.to_vec(),
            dt: 0.001,
            t_end: 6.0,
            pitch: 0.0,
        }
    }
}

/// The documented start configuration of the reproduction (see `docs/reproduction.md`): on the
/// self-motion manifold of the EE start point (0, 0.55) m, chosen so that PI's x_zmp crosses zero
/// near t = 3 s as in the paper's Fig. 10.
pub const DEFAULT_Q0: [f64; 3] = [0.1375, -1.429283110697596, 2.2885074460962604];

/// Everything the controller and the reference simulation need.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Gravitational acceleration \[m/s^2\].
    pub gravity: f64,
    /// The floater.
    pub floater: Floater,
    /// The first joint's place on the floater.
    pub mount: Mount,
    /// Links from the floater outwards (the testbed has three).
    pub links: Vec<LinkConfig>,
    /// EE payload.
    pub payload: Payload,
    /// Gains and safeguards.
    pub controller: ControllerConfig,
    /// EE reference.
    pub trajectory: TrajectoryConfig,
    /// Pitch-control law.
    pub pitch_control: PitchControlConfig,
    /// Reference simulation.
    pub simulation: SimulationConfig,
}

impl Default for Config {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        let link = |length: f64, mass: f64, q_min: f64, q_max: f64| LinkConfig {
            length,
            mass,
            com: None,
            inertia: None,
            q_min: q_min * deg,
            q_max: q_max * deg,
            qd_max: 1.5,
            qdd_max: 2.0,
        };
        Config {
            gravity: 9.81,
            floater: Floater::default(),
            mount: Mount::default(),
            // Table 1 lengths and masses; limits are this project's choice (docs/conventions.md).
            links: vec![
                link(0.3, 3.0, -90.0, 90.0),
                link(0.2, 2.0, -150.0, 150.0),
                link(0.18, 2.0, -150.0, 150.0),
            ],
            payload: Payload::default(),
            controller: ControllerConfig::default(),
            trajectory: TrajectoryConfig::default(),
            pitch_control: PitchControlConfig::default(),
            simulation: SimulationConfig::default(),
        }
    }
}

/// The default config file shipped with the project (identical to `Config::default()`, a test
/// pins that).
pub const DEFAULT_CONFIG_TOML: &str = include_str!("../config/testbed.toml");

impl Config {
    /// Parses TOML (keys not given keep their defaults) and validates the result.
    pub fn from_toml_str(text: &str) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Serializes to TOML (for writing a config a user can edit).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a Config always serializes")
    }

    /// Checks every value; the error names the first bad field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("gravity", self.gravity)?;
        positive("floater.length", self.floater.length)?;
        positive("floater.height", self.floater.height)?;
        positive("floater.width", self.floater.width)?;
        positive("floater.mass", self.floater.mass)?;
        finite("mount.x", self.mount.x)?;
        finite("mount.z", self.mount.z)?;
        if self.links.is_empty() {
            return Err(ConfigError::invalid("links", "at least one link is needed"));
        }
        for (i, link) in self.links.iter().enumerate() {
            let f = |name: &str| format!("links[{i}].{name}");
            positive(&f("length"), link.length)?;
            positive(&f("mass"), link.mass)?;
            if let Some(com) = link.com {
                non_negative(&f("com"), com)?;
            }
            if let Some(inertia) = link.inertia {
                non_negative(&f("inertia"), inertia)?;
            }
            finite(&f("q_min"), link.q_min)?;
            finite(&f("q_max"), link.q_max)?;
            if link.q_min >= link.q_max {
                return Err(ConfigError::invalid(
                    f("q_min"),
                    format!(
                        "must be below q_max, got q_min = {} >= q_max = {}",
                        link.q_min, link.q_max
                    ),
                ));
            }
            positive(&f("qd_max"), link.qd_max)?;
            positive(&f("qdd_max"), link.qdd_max)?;
        }
        non_negative("payload.mass", self.payload.mass)?;
        non_negative("payload.inertia", self.payload.inertia)?;

        let c = &self.controller;
        non_negative("controller.kappa", c.kappa)?;
        non_negative("controller.w_zmp", c.w_zmp)?;
        if c.w_limit.len() != self.links.len() {
            return Err(ConfigError::invalid(
                "controller.w_limit",
                format!(
                    "needs one weight per link ({}), got {}",
                    self.links.len(),
                    c.w_limit.len()
                ),
            ));
        }
        for (i, w) in c.w_limit.iter().enumerate() {
            non_negative(&format!("controller.w_limit[{i}]"), *w)?;
        }
        finite("controller.delta_x", c.delta_x)?;
        non_negative("controller.k_task", c.k_task)?;
        positive("controller.task_accel", c.task_accel)?;
        positive("controller.sigma_threshold", c.sigma_threshold)?;
        non_negative("controller.lambda_max", c.lambda_max)?;
        positive("controller.internal_step", c.internal_step)?;

        let t = &self.trajectory;
        for (k, v) in t.start.iter().enumerate() {
            finite(&format!("trajectory.start[{k}]"), *v)?;
        }
        for (k, v) in t.end.iter().enumerate() {
            finite(&format!("trajectory.end[{k}]"), *v)?;
        }
        positive("trajectory.duration", t.duration)?;
        finite("trajectory.start_time", t.start_time)?;

        let p = &self.pitch_control;
        finite("pitch_control.delta_x0", p.delta_x0)?;
        finite("pitch_control.k_ff", p.k_ff)?;
        non_negative("pitch_control.k_p", p.k_p)?;
        non_negative("pitch_control.k_i", p.k_i)?;
        non_negative("pitch_control.k_d", p.k_d)?;
        finite("pitch_control.delta_min", p.delta_min)?;
        finite("pitch_control.delta_max", p.delta_max)?;
        if p.delta_min >= p.delta_max {
            return Err(ConfigError::invalid(
                "pitch_control.delta_min",
                "must be below pitch_control.delta_max",
            ));
        }

        let s = &self.simulation;
        if s.q0.len() != self.links.len() {
            return Err(ConfigError::invalid(
                "simulation.q0",
                format!(
                    "needs one angle per link ({}), got {}",
                    self.links.len(),
                    s.q0.len()
                ),
            ));
        }
        for (i, q) in s.q0.iter().enumerate() {
            let field = format!("simulation.q0[{i}]");
            finite(&field, *q)?;
            let link = &self.links[i];
            if *q < link.q_min || *q > link.q_max {
                return Err(ConfigError::invalid(
                    field,
                    format!(
                        "{q} is outside the joint limits [{}, {}]",
                        link.q_min, link.q_max
                    ),
                ));
            }
        }
        positive("simulation.dt", s.dt)?;
        positive("simulation.t_end", s.t_end)?;
        finite("simulation.pitch", s.pitch)?;
        Ok(())
    }
}

fn finite(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            field,
            format!("must be finite, got {v}"),
        ))
    }
}

fn positive(field: &str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            field,
            format!("must be positive, got {v}"),
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            field,
            format!("must not be negative, got {v}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_equals_defaults() {
        let parsed = Config::from_toml_str(DEFAULT_CONFIG_TOML).unwrap();
        assert_eq!(parsed, Config::default());
    }

    #[test]
    fn defaults_are_the_papers_table_1() {
        let c = Config::default();
        assert_eq!(
            (c.floater.length, c.floater.height, c.floater.width),
            (1.0, 0.2, 0.3)
        );
        assert_eq!(c.floater.mass, 5.0);
        let lengths: Vec<f64> = c.links.iter().map(|l| l.length).collect();
        let masses: Vec<f64> = c.links.iter().map(|l| l.mass).collect();
        assert_eq!(lengths, vec![0.3, 0.2, 0.18]);
        assert_eq!(masses, vec![3.0, 2.0, 2.0]);
        c.validate().unwrap();
    }

    #[test]
    fn empty_file_gives_defaults() {
        assert_eq!(Config::from_toml_str("").unwrap(), Config::default());
    }

    fn field_of(text: &str) -> String {
        match Config::from_toml_str(text) {
            Err(ConfigError::Invalid { field, .. }) => field,
            other => panic!("expected an Invalid error, got {other:?}"),
        }
    }

    #[test]
    fn bad_values_name_the_field() {
        let base = Config::default().to_toml_string();
        assert_eq!(
            field_of(&base.replace("mass = 5.0", "mass = -5.0")),
            "floater.mass"
        );
        assert_eq!(field_of("gravity = nan"), "gravity");
        let mut c = Config::default();
        c.links[1].mass = -2.0;
        assert_eq!(field_of(&c.to_toml_string()), "links[1].mass");
        let mut c = Config::default();
        c.links[2].q_min = c.links[2].q_max;
        assert_eq!(field_of(&c.to_toml_string()), "links[2].q_min");
        let mut c = Config::default();
        c.links[0].qd_max = f64::INFINITY;
        assert_eq!(field_of(&c.to_toml_string()), "links[0].qd_max");
        let mut c = Config::default();
        c.controller.w_limit.pop();
        assert_eq!(field_of(&c.to_toml_string()), "controller.w_limit");
        let mut c = Config::default();
        c.simulation.q0[0] = 3.0;
        assert_eq!(field_of(&c.to_toml_string()), "simulation.q0[0]");
    }

    #[test]
    fn unknown_key_is_refused_with_its_name() {
        let err = Config::from_toml_str("[floater]\nmas = 5.0\n").unwrap_err();
        let text = err.to_string();
        assert!(text.contains("mas"), "{text}");
        let err = Config::from_toml_str("colour = 3\n").unwrap_err();
        assert!(err.to_string().contains("colour"), "{err}");
    }

    #[test]
    fn mode_codes_round_trip() {
        for m in [
            Mode::PseudoInverse,
            Mode::RedundancyResolution,
            Mode::PitchControl,
        ] {
            assert_eq!(Mode::from_code(m.code()), Some(m));
        }
        assert_eq!(Mode::from_code(3), None);
        for t in [TrajectorySource::Internal, TrajectorySource::External] {
            assert_eq!(TrajectorySource::from_code(t.code()), Some(t));
        }
        assert_eq!(TrajectorySource::from_code(2), None);
    }
}
