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
    /// This project's extension of Section V.2 (pitch feedback): EE depth task; the ZMP target
    /// is moved by a feedback law on the measured pitch to reach a commanded pitch. (The paper's
    /// own Section V.2 experiment is [`Mode::RedundancyResolution`] with a scheduled ZMP target
    /// and an earth-frame EE trajectory.)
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
    /// Internal integration step \[s\]; a longer communication step is cut into sub-steps (at
    /// most [`crate::controller::MAX_SUBSTEPS`] per call).
    pub internal_step: f64,
    /// Share of the joints' acceleration limits that the self-motion plans its braking with when
    /// it approaches the ZMP target (`redundancy::Approach`) \[1\], in (0, 1]. The rest of the
    /// acceleration budget is left to the task and to changes of direction.
    pub braking_share: f64,
    /// The servos' velocity lag per joint \[s\]: each `q_cmd_i` output is sent ahead of the
    /// internal model by `servo_lead_i qd_cmd_i` (clamped into the joint's limits). A position
    /// servo of natural frequency omega and damping ratio zeta follows a ramp `2 zeta / omega`
    /// behind; the lead adds the command's transport delay to that. Default 0: servos that
    /// follow their command (the ideal plant, servos with velocity feed-forward).
    /// [`DYNAMIXEL_SERVO_LEAD`] is the plant FMU's Dynamixel-like servo; the HIL configs set
    /// it. `docs/closed-loop.md` says how to measure it on a rig.
    pub servo_lead: Vec<f64>,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            mode: Mode::RedundancyResolution,
            kappa: 20.0,
            w_zmp: 2000.0,
            w_limit: vec![0.05, 0.05, 0.05],
            delta_x: 0.0,
            k_task: 20.0,
            task_accel: 0.2,
            sigma_threshold: 0.04,
            lambda_max: 0.04,
            internal_step: 0.001,
            braking_share: 0.5,
            servo_lead: vec![0.0; 3],
        }
    }
}

/// The servo lead of the plant FMU's default, Dynamixel-like servo \[s\]: its ramp lag
/// `2 zeta / omega` (20 rad/s, zeta = 1: 0.1 s) and one 1 ms control step of transport delay.
pub const DYNAMIXEL_SERVO_LEAD: f64 = 0.101;

/// The pitch estimator (see `pitch_estimator`): a complementary filter of the IMU's pitch and
/// rate whose output the controller uses in place of the raw measurements.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PitchEstimatorConfig {
    /// On (the default) or off (the raw IMU values are used).
    pub enabled: bool,
    /// Crossover frequency `k_p` \[rad/s\]: below it the estimate follows the IMU's pitch,
    /// above it the integrated rate. Positive.
    pub crossover: f64,
    /// Gain `k_i` of the gyro-bias integrator \[1/s^2\]; 0 switches the bias estimate off.
    pub bias_gain: f64,
    /// Cut-off of the low-pass on the bias-corrected rate \[rad/s\]. Positive.
    pub rate_cutoff: f64,
}

impl Default for PitchEstimatorConfig {
    fn default() -> Self {
        PitchEstimatorConfig {
            enabled: true,
            crossover: 2.0,
            bias_gain: 0.5,
            rate_cutoff: 20.0,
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

/// The frame the EE reference is given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Frame {
    /// The floater's body frame (Section IV: the line is drawn on the floater).
    #[default]
    Body,
    /// The earth frame with its origin at the floater's centre of gravity, turned by the measured
    /// pitch (Section V.2: the EE depth is held while the floater pitches).
    Earth,
}

impl Frame {
    /// The FMU's integer code: 0 = body, 1 = earth.
    pub fn code(self) -> i32 {
        match self {
            Frame::Body => 0,
            Frame::Earth => 1,
        }
    }

    /// Inverse of [`Frame::code`].
    pub fn from_code(code: i32) -> Option<Frame> {
        match code {
            0 => Some(Frame::Body),
            1 => Some(Frame::Earth),
            _ => None,
        }
    }
}

/// The internal references: the EE on a rest-to-rest cubic line from `start` to `end` (and
/// back, if `return_time` is given), and the ZMP target on a cubic from `controller.delta_x` to
/// `delta_x_end` with the same timing (constant if `delta_x_end` is not given).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Internal cubic, or external inputs.
    pub source: TrajectorySource,
    /// The frame of `start` and `end` (and of the external EE reference).
    pub frame: Frame,
    /// Start point (x, z) \[m\]. Paper, Section IV: (0, 0.55) in the body frame.
    pub start: [f64; 2],
    /// End point (x, z) \[m\]. Paper, Section IV: (0.1, 0.55) in the body frame.
    pub end: [f64; 2],
    /// Duration of the motion \[s\]. Paper: 6 s.
    pub duration: f64,
    /// Time at which the motion starts \[s\]; the start point is held before it.
    pub start_time: f64,
    /// Time at which the same motion is run backwards, end to start \[s\]; none if not given.
    /// Paper, Section V.2: 48 s. Not before `start_time + duration`.
    pub return_time: Option<f64>,
    /// The ZMP target at the end of the motion \[m\]; it moves from `controller.delta_x` on
    /// the same cubic timing (and back). Not given: `controller.delta_x` throughout. Paper,
    /// Section V.2: from -0.110 to -0.010 m.
    pub delta_x_end: Option<f64>,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        TrajectoryConfig {
            source: TrajectorySource::Internal,
            frame: Frame::Body,
            start: [0.0, 0.55],
            end: [0.1, 0.55],
            duration: 6.0,
            start_time: 0.0,
            return_time: None,
            delta_x_end: None,
        }
    }
}

/// The pitch-feedback law, this project's extension of Section V.2 (see `pitch_control`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PitchControlConfig {
    /// ZMP target at zero pitch \[m\]: where the floater's balance point is. Not given (the
    /// default): taken from the measured state at initialization, `x_zmp + k_ff pitch`, i.e.
    /// the floater is assumed to float in equilibrium when the controller starts (the paper
    /// starts level at x_zmp = -110 mm, and -20 deg then needs -10 mm).
    pub delta_x0: Option<f64>,
    /// Feed-forward: metres of ZMP target per radian of pitch setpoint (moving the ZMP aft,
    /// negative x, raises the nose) \[m/rad\].
    pub k_ff: f64,
    /// Proportional gain on the pitch error \[m/rad\].
    pub k_p: f64,
    /// Integral gain on the pitch error \[m/(rad s)\].
    pub k_i: f64,
    /// Damping gain on the pitch rate \[m s/rad\]. Default 0: the floater's own pitch mode is
    /// damped (ζ 0.72), and the term only fed back the arm's reaction and the IMU's noise
    /// (`docs/closed-loop.md`).
    pub k_d: f64,
    /// Lower bound of the ZMP target \[m\].
    pub delta_min: f64,
    /// Upper bound of the ZMP target \[m\].
    pub delta_max: f64,
    /// The joint-limit term of eq. (15) in this mode: its weights are `controller.w_limit`
    /// times this \[1\]. Default 0. The depth task leaves a two-dimensional null space, and
    /// along the direction that does not move x_zmp the quadratic term (14) pulls the joints
    /// towards mid-range with a time constant of about 7 s, so the arm keeps creeping while the
    /// pitch is held. The position limits still hold (the rate bounds brake for them).
    pub limit_weight_scale: f64,
}

impl Default for PitchControlConfig {
    fn default() -> Self {
        PitchControlConfig {
            delta_x0: None,
            k_ff: 0.29,
            k_p: 0.2,
            k_i: 0.2,
            k_d: 0.0,
            delta_min: -0.2,
            delta_max: 0.2,
            limit_weight_scale: 0.0,
        }
    }
}

/// Which branch of the inverse kinematics of joints 2 and 3: the sign of `q_3`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Elbow {
    /// `q_3 > 0` (the default start: the forearm folded forward).
    #[default]
    Positive,
    /// `q_3 < 0`.
    Negative,
}

impl Elbow {
    /// +1 or -1.
    pub fn sign(self) -> f64 {
        match self {
            Elbow::Positive => 1.0,
            Elbow::Negative => -1.0,
        }
    }
}

/// How the simulation moves the floater's pitch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PitchModel {
    /// Held at `simulation.pitch` (the paper's Section IV simulation plots no pitch motion).
    #[default]
    Fixed,
    /// The hydrostatic pitch model of `[simulation.hydrostatic]`.
    Hydrostatic,
}

/// A one-degree-of-freedom pitch model of the floater for the simulation:
/// `I theta'' = -k_r theta - c theta' - g M (x_zmp - x_b)`, the hydrostatic restoring moment
/// about the centre of buoyancy `x_b` (earth x from the floater's CG), with the whole system's
/// quasi-static ZMP. A stand-in until the full plant model; it has no added mass, heave or
/// surge.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HydrostaticConfig {
    /// Pitch inertia of the whole system about the CG, added mass included \[kg m^2\].
    pub inertia: f64,
    /// Linear pitch damping \[N m s/rad\].
    pub damping: f64,
    /// Restoring stiffness `k_r` \[N m/rad\]. Not given: `g M k_ff`, the stiffness that the
    /// pitch-feedback law's feed-forward assumes (20 deg per 100 mm of ZMP, the paper's V.2).
    pub stiffness: Option<f64>,
    /// Centre of buoyancy `x_b` \[m\]. Not given: the ZMP target at the start,
    /// `controller.delta_x` (the floater floats level once the ZMP is on its target, as in the
    /// paper's V.2 at -110 mm).
    pub buoyancy_x: Option<f64>,
}

impl Default for HydrostaticConfig {
    fn default() -> Self {
        HydrostaticConfig {
            inertia: 1.5,
            damping: 25.0,
            stiffness: None,
            buoyancy_x: None,
        }
    }
}

/// The reference simulation (Section IV; with the hydrostatic pitch model, Section V.2): ideal
/// servos, a fixed step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulationConfig {
    /// Start configuration q(0) \[rad\]; its EE must sit on the trajectory's start point. Not
    /// given: solved from the trajectory's start with `q1` on the `elbow` branch.
    pub q0: Option<Vec<f64>>,
    /// Joint 1's start angle when `q0` is not given \[rad\]. Default 0.1375 rad: chosen so that
    /// PI's x_zmp crosses zero at 3.0 s as in the paper's Fig. 10, a calibrated input (see
    /// `docs/reproduction.md`).
    pub q1: f64,
    /// The inverse-kinematics branch when `q0` is not given.
    pub elbow: Elbow,
    /// Fixed step \[s\] (1 kHz).
    pub dt: f64,
    /// End time \[s\].
    pub t_end: f64,
    /// Floater pitch at the start (held there by the fixed model) \[rad\].
    pub pitch: f64,
    /// Fixed pitch or the hydrostatic model.
    pub pitch_model: PitchModel,
    /// The hydrostatic model's parameters.
    pub hydrostatic: HydrostaticConfig,
    /// The pitch setpoint of the pitch-feedback mode after the motion starts \[rad\]; it moves
    /// from 0 with the trajectory's timing (and back). Paper, Section V.2: -20 deg.
    pub pitch_ref: f64,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        SimulationConfig {
            q0: None,
            q1: DEFAULT_Q1,
            elbow: Elbow::Positive,
            dt: 0.001,
            t_end: 6.0,
            pitch: 0.0,
            pitch_model: PitchModel::Fixed,
            hydrostatic: HydrostaticConfig::default(),
            pitch_ref: -20.0 * std::f64::consts::PI / 180.0,
        }
    }
}

/// Joint 1's angle of the default start configuration (see [`SimulationConfig::q1`]).
pub const DEFAULT_Q1: f64 = 0.1375;

/// The default start configuration: the solution for the EE start point (0, 0.55) m with
/// `q_1` = [`DEFAULT_Q1`] on the positive-elbow branch (a test pins it).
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
    /// Pitch estimator.
    pub pitch_estimator: PitchEstimatorConfig,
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
            pitch_estimator: PitchEstimatorConfig::default(),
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
        per_link_non_negative("controller.w_limit", "weight", &c.w_limit, self.links.len())?;
        finite("controller.delta_x", c.delta_x)?;
        non_negative("controller.k_task", c.k_task)?;
        positive("controller.task_accel", c.task_accel)?;
        positive("controller.sigma_threshold", c.sigma_threshold)?;
        non_negative("controller.lambda_max", c.lambda_max)?;
        positive("controller.internal_step", c.internal_step)?;
        positive("controller.braking_share", c.braking_share)?;
        if c.braking_share > 1.0 {
            return Err(ConfigError::invalid(
                "controller.braking_share",
                format!("must be at most 1, got {}", c.braking_share),
            ));
        }
        per_link_non_negative(
            "controller.servo_lead",
            "lead",
            &c.servo_lead,
            self.links.len(),
        )?;
        let e = &self.pitch_estimator;
        positive("pitch_estimator.crossover", e.crossover)?;
        non_negative("pitch_estimator.bias_gain", e.bias_gain)?;
        positive("pitch_estimator.rate_cutoff", e.rate_cutoff)?;

        let t = &self.trajectory;
        for (k, v) in t.start.iter().enumerate() {
            finite(&format!("trajectory.start[{k}]"), *v)?;
        }
        for (k, v) in t.end.iter().enumerate() {
            finite(&format!("trajectory.end[{k}]"), *v)?;
        }
        positive("trajectory.duration", t.duration)?;
        finite("trajectory.start_time", t.start_time)?;
        if let Some(r) = t.return_time {
            finite("trajectory.return_time", r)?;
            if r < t.start_time + t.duration {
                return Err(ConfigError::invalid(
                    "trajectory.return_time",
                    format!(
                        "{r} s is before the outward motion ends at start_time + duration = {} s",
                        t.start_time + t.duration
                    ),
                ));
            }
        }
        if let Some(d) = t.delta_x_end {
            finite("trajectory.delta_x_end", d)?;
        }
        if t.source == TrajectorySource::Internal {
            self.check_reach()?;
        }

        let p = &self.pitch_control;
        if let Some(d) = p.delta_x0 {
            finite("pitch_control.delta_x0", d)?;
        }
        finite("pitch_control.k_ff", p.k_ff)?;
        non_negative("pitch_control.k_p", p.k_p)?;
        non_negative("pitch_control.k_i", p.k_i)?;
        non_negative("pitch_control.k_d", p.k_d)?;
        non_negative("pitch_control.limit_weight_scale", p.limit_weight_scale)?;
        finite("pitch_control.delta_min", p.delta_min)?;
        finite("pitch_control.delta_max", p.delta_max)?;
        if p.delta_min >= p.delta_max {
            return Err(ConfigError::invalid(
                "pitch_control.delta_min",
                "must be below pitch_control.delta_max",
            ));
        }

        let s = &self.simulation;
        let q0 = s.q0.as_deref().unwrap_or(&[]);
        if s.q0.is_some() && q0.len() != self.links.len() {
            return Err(ConfigError::invalid(
                "simulation.q0",
                format!(
                    "needs one angle per link ({}), got {}",
                    self.links.len(),
                    q0.len()
                ),
            ));
        }
        finite("simulation.q1", s.q1)?;
        for (i, q) in q0.iter().enumerate() {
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
        finite("simulation.pitch_ref", s.pitch_ref)?;
        let h = &s.hydrostatic;
        positive("simulation.hydrostatic.inertia", h.inertia)?;
        non_negative("simulation.hydrostatic.damping", h.damping)?;
        if let Some(k) = h.stiffness {
            positive("simulation.hydrostatic.stiffness", k)?;
        }
        if let Some(x) = h.buoyancy_x {
            finite("simulation.hydrostatic.buoyancy_x", x)?;
        }
        Ok(())
    }

    /// The reach of the arm from joint 1: the annulus `[inner, outer]` of distances the links
    /// can span (joint limits not counted) \[m\].
    pub fn reach(&self) -> (f64, f64) {
        let outer: f64 = self.links.iter().map(|l| l.length).sum();
        let longest = self.links.iter().map(|l| l.length).fold(0.0, f64::max);
        (f64::max(0.0, 2.0 * longest - outer), outer)
    }

    /// The internal EE path (the line from `start` to `end`, and back) within the arm's reach
    /// from joint 1; an earth-frame path is checked with the floater level. The error names the
    /// point at fault and gives the distances.
    fn check_reach(&self) -> Result<(), ConfigError> {
        let t = &self.trajectory;
        let (inner, outer) = self.reach();
        let (mx, mz) = (self.mount.x, self.mount.z);
        let dist = |p: [f64; 2]| ((p[0] - mx).powi(2) + (p[1] - mz).powi(2)).sqrt();
        let slack = 1e-9;
        for (name, p) in [("trajectory.start", t.start), ("trajectory.end", t.end)] {
            let d = dist(p);
            if d > outer + slack {
                return Err(ConfigError::invalid(
                    name,
                    format!(
                        "({}, {}) m is {d:.4} m from joint 1 at ({mx}, {mz}) m, beyond the arm's reach of {outer:.4} m",
                        p[0], p[1]
                    ),
                ));
            }
        }
        // The point of the line nearest to joint 1 (the farthest is an end).
        let (a, b) = (t.start, t.end);
        let (ux, uz) = (b[0] - a[0], b[1] - a[1]);
        let len2 = ux * ux + uz * uz;
        let f = if len2 > 0.0 {
            (((mx - a[0]) * ux + (mz - a[1]) * uz) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let nearest = [a[0] + f * ux, a[1] + f * uz];
        let d = dist(nearest);
        if d < inner - slack {
            return Err(ConfigError::invalid(
                "trajectory",
                format!(
                    "the line passes ({:.4}, {:.4}) m, {d:.4} m from joint 1, inside the arm's inner reach of {inner:.4} m",
                    nearest[0], nearest[1]
                ),
            ));
        }
        Ok(())
    }

    /// The paper's Section V.2 experiment (Fig. 13): the floater pitched from 0 to -20 deg by
    /// moving the ZMP target from -110 to -10 mm and the EE from (-210, 650) to (-60, 650) mm in
    /// the earth frame, and back at 48 s, on the hydrostatic pitch model. The same file as
    /// `config/pitch_experiment.toml` (a test pins it). Timings other than the 48 s are this
    /// project's choice.
    pub fn pitch_experiment() -> Config {
        let mut c = Config::default();
        c.controller.delta_x = -0.110;
        c.trajectory = TrajectoryConfig {
            source: TrajectorySource::Internal,
            frame: Frame::Earth,
            start: [-0.21, 0.65],
            end: [-0.06, 0.65],
            duration: 8.0,
            start_time: 2.0,
            return_time: Some(48.0),
            delta_x_end: Some(-0.010),
        };
        c.simulation.q0 = None;
        c.simulation.q1 = -0.7422;
        c.simulation.t_end = 70.0;
        c.simulation.pitch_model = PitchModel::Hydrostatic;
        c
    }
}

/// The shipped Section V.2 scenario (identical to [`Config::pitch_experiment`], a test pins it).
pub const PITCH_EXPERIMENT_TOML: &str = include_str!("../config/pitch_experiment.toml");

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

/// One value per link (`n` of them), none negative; the error names the field or the element.
fn per_link_non_negative(
    field: &str,
    what: &str,
    values: &[f64],
    n: usize,
) -> Result<(), ConfigError> {
    if values.len() != n {
        return Err(ConfigError::invalid(
            field,
            format!("needs one {what} per link ({n}), got {}", values.len()),
        ));
    }
    for (i, v) in values.iter().enumerate() {
        non_negative(&format!("{field}[{i}]"), *v)?;
    }
    Ok(())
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
        c.simulation.q0 = Some(vec![3.0, 0.0, 0.0]);
        assert_eq!(field_of(&c.to_toml_string()), "simulation.q0[0]");
        let mut c = Config::default();
        c.trajectory.return_time = Some(1.0);
        assert_eq!(field_of(&c.to_toml_string()), "trajectory.return_time");
        let mut c = Config::default();
        c.controller.braking_share = 1.5;
        assert_eq!(field_of(&c.to_toml_string()), "controller.braking_share");
    }

    #[test]
    fn an_unreachable_path_is_refused_with_the_distances() {
        let mut c = Config::default();
        c.trajectory.end = [1.0, 0.55];
        let err = c.validate().unwrap_err();
        let text = err.to_string();
        assert!(text.contains("trajectory.end"), "{text}");
        assert!(text.contains("1.0966 m"), "{text}");
        assert!(text.contains("0.6800 m"), "{text}");
        // An external source is checked at run time instead (status value 32).
        c.trajectory.source = TrajectorySource::External;
        c.validate().unwrap();
        // A line whose ends are in reach but that passes inside the inner reach.
        let mut c = Config::default();
        c.links[0].length = 0.6;
        c.trajectory.start = [-0.05, 0.15];
        c.trajectory.end = [0.05, 0.15];
        let text = c.validate().unwrap_err().to_string();
        assert!(text.contains("inner reach"), "{text}");
    }

    #[test]
    fn shipped_pitch_experiment_equals_the_preset() {
        let parsed = Config::from_toml_str(PITCH_EXPERIMENT_TOML).unwrap();
        assert_eq!(parsed, Config::pitch_experiment());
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
        for f in [Frame::Body, Frame::Earth] {
            assert_eq!(Frame::from_code(f.code()), Some(f));
        }
        assert_eq!(Frame::from_code(2), None);
        assert_eq!(TrajectorySource::from_code(2), None);
    }
}
