//! The controller's FMI variables: names, value references, units and descriptions, declared
//! once (external tools and the HIL configuration refer to these names; value references of
//! existing variables never change, new ones are appended).
//!
//! Parameters are tables of accessors into [`Parameters`] (the core's [`Config`] plus the values
//! of its optional fields while they are switched off): [`PARAMS`] for the Reals,
//! [`INT_PARAMS`] for the Integers, so a parameter's start value, its getter, its setter and the
//! config path used in error messages cannot disagree.

use fmi2_export::{Dependencies, Unit, Variable};
use uvms_zmp::config::{Config, Frame, Mode, TrajectorySource, DEFAULT_Q0};
use uvms_zmp::redundancy::Flags;
use uvms_zmp::simulation::start_configuration;

/// Real inputs, value references 0..=8.
pub const VR_Q_MEAS: [u32; 3] = [0, 1, 2];
pub const VR_PITCH_MEAS: u32 = 3;
pub const VR_PITCH_RATE_MEAS: u32 = 4;
pub const VR_EE_X_REF: u32 = 5;
pub const VR_EE_Z_REF: u32 = 6;
pub const VR_PITCH_REF: u32 = 7;
pub const VR_DELTA_X_REF: u32 = 8;

/// Real outputs, value references 100..=117.
pub const VR_Q_CMD: [u32; 3] = [100, 101, 102];
pub const VR_QD_CMD: [u32; 3] = [103, 104, 105];
pub const VR_X_ZMP: u32 = 106;
pub const VR_XI: u32 = 107;
pub const VR_EE_X: u32 = 108;
pub const VR_EE_Z: u32 = 109;
pub const VR_EE_X_DES: u32 = 110;
pub const VR_EE_Z_DES: u32 = 111;
pub const VR_EE_ERROR: u32 = 112;
pub const VR_SIGMA_MIN: u32 = 113;
pub const VR_ZMP_TARGET: u32 = 114;
pub const VR_X_ZMP_MEAS: u32 = 115;
pub const VR_PITCH_EST: u32 = 116;
pub const VR_PITCH_RATE_EST: u32 = 117;
/// The Real outputs are exactly `VR_Q_CMD[0]..=VR_REAL_OUTPUT_LAST`.
pub const VR_REAL_OUTPUT_LAST: u32 = VR_PITCH_RATE_EST;

/// Integer parameters: `INT_PARAMS\[i\]` has value reference `i`.
pub const VR_MODE: u32 = 0;
pub const VR_TRAJECTORY_SOURCE: u32 = 1;
pub const VR_TRAJECTORY_FRAME: u32 = 2;
pub const VR_TRAJ_RETURN: u32 = 3;
pub const VR_PITCH_DELTA_X0_SOURCE: u32 = 4;
pub const VR_ZMP_SCHEDULE: u32 = 5;
pub const VR_PITCH_ESTIMATOR: u32 = 6;
/// The Integer output.
pub const VR_CONTROLLER_STATUS: u32 = 100;

/// Real parameters start here; `PARAMS\[i\]` has value reference `VR_PARAM_BASE + i`.
pub const VR_PARAM_BASE: u32 = 200;

/// `traj_return_time`'s start value: the paper's Section V.2 return at 48 s (the core's
/// `Config::pitch_experiment()`, a test pins it).
pub const PAPER_RETURN_TIME: f64 = 48.0;

/// What the FMU's parameters set: the core's config, and the values of the optional config fields
/// that an Integer switch turns off (`traj_return_time` while `traj_return = 0`,
/// `pitch_delta_x0` while `pitch_delta_x0_source = 0`, `delta_x_end` while `zmp_schedule = 0`),
/// so that switching them on again, or reading them back, gives the value that was set.
/// Invariant: `config.trajectory.return_time` is `None` or `Some(return_time)`,
/// `config.pitch_control.delta_x0` is `None` or `Some(pitch_delta_x0)`, and
/// `config.trajectory.delta_x_end` is `None` or `Some(delta_x_end)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameters {
    /// The configuration the controller is built from.
    pub config: Config,
    /// `traj_return_time` \[s\].
    pub return_time: f64,
    /// `pitch_delta_x0` \[m\].
    pub pitch_delta_x0: f64,
    /// `delta_x_end` \[m\].
    pub delta_x_end: f64,
}

impl Parameters {
    /// The parameters of `config` (its `None` fields at the FMU's start values).
    pub fn new(config: Config) -> Self {
        let return_time = config.trajectory.return_time.unwrap_or(PAPER_RETURN_TIME);
        let pitch_delta_x0 = config.pitch_control.delta_x0.unwrap_or(0.0);
        let delta_x_end = config
            .trajectory
            .delta_x_end
            .unwrap_or(config.controller.delta_x);
        Parameters {
            config,
            return_time,
            pitch_delta_x0,
            delta_x_end,
        }
    }

    /// The start values: the core's defaults.
    pub fn defaults() -> Self {
        Parameters::new(Config::default())
    }
}

/// The start value of `q_meas_1..3`: the start configuration of the core's reference simulation
/// for `config` (its EE on the trajectory's start point).
pub fn q_meas_start(config: &Config) -> [f64; 3] {
    start_configuration(config).unwrap_or(DEFAULT_Q0)
}

/// One Real parameter: an accessor pair into [`Parameters`]; its `path` is the config path, as
/// [`uvms_zmp::config::ConfigError`] names it.
pub type Param = fmi2_export::RealParam<Parameters>;

/// A parameter that is a plain `f64` field of [`Config`].
macro_rules! param {
    ($name:literal, $unit:literal, $path:literal, $desc:literal, |$c:ident| $field:expr) => {
        Param {
            name: $name,
            unit: $unit,
            path: $path,
            description: $desc,
            get: |p: &Parameters| {
                let $c = &p.config;
                $field
            },
            set: |p: &mut Parameters, v: f64| {
                let $c = &mut p.config;
                $field = v;
            },
        }
    };
}

/// Every Real parameter, in value-reference order.
pub const PARAMS: &[Param] = &[
    param!(
        "kappa",
        "rad2/s",
        "controller.kappa",
        "Gradient gain kappa of the null-space term, eq. (16) (modes 1 and 2)",
        |c| c.controller.kappa
    ),
    param!(
        "w_zmp",
        "1/m2",
        "controller.w_zmp",
        "Weight W_p1 of the ZMP term of the index, eqs. (13), (15)",
        |c| c.controller.w_zmp
    ),
    param!(
        "w_limit_1",
        "1",
        "controller.w_limit[0]",
        "Weight W_p2 of joint 1's limit term, eqs. (14), (15)",
        |c| c.controller.w_limit[0]
    ),
    param!(
        "w_limit_2",
        "1",
        "controller.w_limit[1]",
        "Weight W_p2 of joint 2's limit term, eqs. (14), (15)",
        |c| c.controller.w_limit[1]
    ),
    param!(
        "w_limit_3",
        "1",
        "controller.w_limit[2]",
        "Weight W_p2 of joint 3's limit term, eqs. (14), (15)",
        |c| c.controller.w_limit[2]
    ),
    param!(
        "delta_x",
        "m",
        "controller.delta_x",
        "ZMP target Delta_x of eq. (13), earth-frame x from the floater's CG (modes 0 and 1, trajectory_source = 0); the start value of the schedule to delta_x_end",
        |c| c.controller.delta_x
    ),
    param!(
        "k_task",
        "1/s",
        "controller.k_task",
        "Task-space feedback gain K of xdot_d + K e",
        |c| c.controller.k_task
    ),
    param!(
        "sigma_threshold",
        "m",
        "controller.sigma_threshold",
        "Damped least squares switches on below this smallest singular value of J",
        |c| c.controller.sigma_threshold
    ),
    param!(
        "lambda_max",
        "m",
        "controller.lambda_max",
        "Damping factor reached at an exact singularity",
        |c| c.controller.lambda_max
    ),
    param!(
        "internal_step",
        "s",
        "controller.internal_step",
        "Internal integration step; a longer communication step is cut into equal sub-steps, at most 100000 per fmi2DoStep",
        |c| c.controller.internal_step
    ),
    param!(
        "traj_start_x",
        "m",
        "trajectory.start[0]",
        "Start point x of the internal EE line, in the trajectory_frame",
        |c| c.trajectory.start[0]
    ),
    param!(
        "traj_start_z",
        "m",
        "trajectory.start[1]",
        "Start point z (down) of the internal EE line, in the trajectory_frame (mode 2: the start depth)",
        |c| c.trajectory.start[1]
    ),
    param!(
        "traj_end_x",
        "m",
        "trajectory.end[0]",
        "End point x of the internal EE line, in the trajectory_frame",
        |c| c.trajectory.end[0]
    ),
    param!(
        "traj_end_z",
        "m",
        "trajectory.end[1]",
        "End point z (down) of the internal EE line, in the trajectory_frame (mode 2: the end depth)",
        |c| c.trajectory.end[1]
    ),
    param!(
        "traj_duration",
        "s",
        "trajectory.duration",
        "Duration of the cubic EE motion, eqs. (18)-(20) (and of the return, and of the delta_x schedule)",
        |c| c.trajectory.duration
    ),
    param!(
        "traj_start_time",
        "s",
        "trajectory.start_time",
        "Time at which the EE motion (and the delta_x schedule) starts; the start point is held before",
        |c| c.trajectory.start_time
    ),
    Param {
        name: "pitch_delta_x0",
        unit: "m",
        path: "pitch_control.delta_x0",
        description: "Pitch feedback (mode 2): ZMP target at zero pitch, used when pitch_delta_x0_source = 1",
        get: |p| p.pitch_delta_x0,
        set: |p, v| {
            p.pitch_delta_x0 = v;
            if p.config.pitch_control.delta_x0.is_some() {
                p.config.pitch_control.delta_x0 = Some(v);
            }
        },
    },
    param!(
        "pitch_k_ff",
        "m/rad",
        "pitch_control.k_ff",
        "Pitch feedback (mode 2): ZMP target per radian of pitch setpoint (feed-forward)",
        |c| c.pitch_control.k_ff
    ),
    param!(
        "pitch_k_p",
        "m/rad",
        "pitch_control.k_p",
        "Pitch feedback (mode 2): proportional gain on the pitch error",
        |c| c.pitch_control.k_p
    ),
    param!(
        "pitch_k_i",
        "m/(rad.s)",
        "pitch_control.k_i",
        "Pitch feedback (mode 2): integral gain on the pitch error",
        |c| c.pitch_control.k_i
    ),
    param!(
        "pitch_k_d",
        "m.s/rad",
        "pitch_control.k_d",
        "Pitch feedback (mode 2): damping gain on the pitch rate (pitch_rate_est); default 0",
        |c| c.pitch_control.k_d
    ),
    param!(
        "pitch_delta_min",
        "m",
        "pitch_control.delta_min",
        "Pitch feedback (mode 2): lower bound of the ZMP target",
        |c| c.pitch_control.delta_min
    ),
    param!(
        "pitch_delta_max",
        "m",
        "pitch_control.delta_max",
        "Pitch feedback (mode 2): upper bound of the ZMP target",
        |c| c.pitch_control.delta_max
    ),
    param!(
        "gravity",
        "m/s2",
        "gravity",
        "Gravitational acceleration",
        |c| c.gravity
    ),
    param!(
        "floater_length",
        "m",
        "floater.length",
        "Floater length along body x (Table 1)",
        |c| c.floater.length
    ),
    param!(
        "floater_height",
        "m",
        "floater.height",
        "Floater height along body z (Table 1)",
        |c| c.floater.height
    ),
    param!(
        "floater_width",
        "m",
        "floater.width",
        "Floater width along body y (Table 1)",
        |c| c.floater.width
    ),
    param!(
        "floater_mass",
        "kg",
        "floater.mass",
        "Floater mass (Table 1)",
        |c| c.floater.mass
    ),
    param!(
        "mount_x",
        "m",
        "mount.x",
        "Body x of joint 1 on the floater",
        |c| c.mount.x
    ),
    param!(
        "mount_z",
        "m",
        "mount.z",
        "Body z of joint 1 on the floater (z down)",
        |c| c.mount.z
    ),
    param!(
        "link_length_1",
        "m",
        "links[0].length",
        "Length of link 1 (Table 1)",
        |c| c.links[0].length
    ),
    param!(
        "link_length_2",
        "m",
        "links[1].length",
        "Length of link 2 (Table 1)",
        |c| c.links[1].length
    ),
    param!(
        "link_length_3",
        "m",
        "links[2].length",
        "Length of link 3 (Table 1)",
        |c| c.links[2].length
    ),
    param!(
        "link_mass_1",
        "kg",
        "links[0].mass",
        "Mass of link 1 (Table 1)",
        |c| c.links[0].mass
    ),
    param!(
        "link_mass_2",
        "kg",
        "links[1].mass",
        "Mass of link 2 (Table 1)",
        |c| c.links[1].mass
    ),
    param!(
        "link_mass_3",
        "kg",
        "links[2].mass",
        "Mass of link 3 (Table 1)",
        |c| c.links[2].mass
    ),
    param!(
        "q_min_1",
        "rad",
        "links[0].q_min",
        "Lower limit of joint 1",
        |c| c.links[0].q_min
    ),
    param!(
        "q_min_2",
        "rad",
        "links[1].q_min",
        "Lower limit of joint 2",
        |c| c.links[1].q_min
    ),
    param!(
        "q_min_3",
        "rad",
        "links[2].q_min",
        "Lower limit of joint 3",
        |c| c.links[2].q_min
    ),
    param!(
        "q_max_1",
        "rad",
        "links[0].q_max",
        "Upper limit of joint 1",
        |c| c.links[0].q_max
    ),
    param!(
        "q_max_2",
        "rad",
        "links[1].q_max",
        "Upper limit of joint 2",
        |c| c.links[1].q_max
    ),
    param!(
        "q_max_3",
        "rad",
        "links[2].q_max",
        "Upper limit of joint 3",
        |c| c.links[2].q_max
    ),
    param!(
        "qd_max_1",
        "rad/s",
        "links[0].qd_max",
        "Speed limit of joint 1 (symmetric)",
        |c| c.links[0].qd_max
    ),
    param!(
        "qd_max_2",
        "rad/s",
        "links[1].qd_max",
        "Speed limit of joint 2 (symmetric)",
        |c| c.links[1].qd_max
    ),
    param!(
        "qd_max_3",
        "rad/s",
        "links[2].qd_max",
        "Speed limit of joint 3 (symmetric)",
        |c| c.links[2].qd_max
    ),
    param!(
        "payload_mass",
        "kg",
        "payload.mass",
        "Payload mass held at the end-effector",
        |c| c.payload.mass
    ),
    param!(
        "payload_inertia",
        "kg.m2",
        "payload.inertia",
        "Payload inertia about its own centre of mass, axis body y",
        |c| c.payload.inertia
    ),
    param!(
        "qdd_max_1",
        "rad/s2",
        "links[0].qdd_max",
        "Acceleration limit of joint 1 (symmetric)",
        |c| c.links[0].qdd_max
    ),
    param!(
        "qdd_max_2",
        "rad/s2",
        "links[1].qdd_max",
        "Acceleration limit of joint 2 (symmetric)",
        |c| c.links[1].qdd_max
    ),
    param!(
        "qdd_max_3",
        "rad/s2",
        "links[2].qdd_max",
        "Acceleration limit of joint 3 (symmetric)",
        |c| c.links[2].qdd_max
    ),
    param!(
        "task_accel",
        "m/s2",
        "controller.task_accel",
        "Deceleration the task feedback plans with: feedback speed capped at sqrt(2 task_accel |e|)",
        |c| c.controller.task_accel
    ),
    param!(
        "braking_share",
        "1",
        "controller.braking_share",
        "Share of the joints' acceleration limits the self-motion plans its braking with when it approaches the ZMP target, in (0, 1]",
        |c| c.controller.braking_share
    ),
    Param {
        name: "traj_return_time",
        unit: "s",
        path: "trajectory.return_time",
        description: "Time at which the internal line is run back, end to start (and the ZMP target from delta_x_end back to delta_x), used when traj_return = 1; not before traj_start_time + traj_duration",
        get: |p| p.return_time,
        set: |p, v| {
            p.return_time = v;
            if p.config.trajectory.return_time.is_some() {
                p.config.trajectory.return_time = Some(v);
            }
        },
    },
    Param {
        name: "delta_x_end",
        unit: "m",
        path: "trajectory.delta_x_end",
        description: "ZMP target at the end of the internal motion, used when zmp_schedule = 1: the target moves from delta_x to it on the line's cubic timing (modes 0 and 1, trajectory_source = 0)",
        get: |p| p.delta_x_end,
        set: |p, v| {
            p.delta_x_end = v;
            if p.config.trajectory.delta_x_end.is_some() {
                p.config.trajectory.delta_x_end = Some(v);
            }
        },
    },
    param!(
        "servo_lead_1",
        "s",
        "controller.servo_lead[0]",
        "Servo lead of joint 1: q_cmd_1 is sent ahead of the internal model by servo_lead_1 * qd_cmd_1 (the servo's ramp lag 2 zeta / omega plus the transport delay; 0 for a servo with velocity feed-forward)",
        |c| c.controller.servo_lead[0]
    ),
    param!(
        "servo_lead_2",
        "s",
        "controller.servo_lead[1]",
        "Servo lead of joint 2 (as servo_lead_1)",
        |c| c.controller.servo_lead[1]
    ),
    param!(
        "servo_lead_3",
        "s",
        "controller.servo_lead[2]",
        "Servo lead of joint 3 (as servo_lead_1)",
        |c| c.controller.servo_lead[2]
    ),
    param!(
        "pitch_est_crossover",
        "rad/s",
        "pitch_estimator.crossover",
        "Pitch estimator: crossover frequency k_p; the estimate follows pitch_meas below it and the integrated pitch_rate_meas above",
        |c| c.pitch_estimator.crossover
    ),
    param!(
        "pitch_est_bias_gain",
        "1/s2",
        "pitch_estimator.bias_gain",
        "Pitch estimator: gain k_i of the gyro-bias integrator; 0 switches the bias estimate off",
        |c| c.pitch_estimator.bias_gain
    ),
    param!(
        "pitch_est_rate_cutoff",
        "rad/s",
        "pitch_estimator.rate_cutoff",
        "Pitch estimator: cut-off frequency of the low-pass on the bias-corrected pitch rate",
        |c| c.pitch_estimator.rate_cutoff
    ),
    param!(
        "pitch_limit_weight_scale",
        "1",
        "pitch_control.limit_weight_scale",
        "Pitch feedback (mode 2): the joint-limit term of eq. (15) has the weights w_limit_i times this (default 0: off, the position limits still hold; on, the arm creeps along the free null-space direction while the pitch is held)",
        |c| c.pitch_control.limit_weight_scale
    ),
];

/// One Integer parameter (a code in `0..=max`): an accessor pair into [`Parameters`].
pub struct IntParam {
    pub name: &'static str,
    /// The config path, as [`uvms_zmp::config::ConfigError`] names it.
    pub path: &'static str,
    pub max: i32,
    pub description: &'static str,
    /// The accepted codes, for the error message of a bad one.
    pub values: &'static str,
    pub get: fn(&Parameters) -> i32,
    /// Sets a code; `false` (and nothing changed) if it is not one of `values`.
    pub set: fn(&mut Parameters, i32) -> bool,
}

/// An Integer 0/1 switch over an optional config field: 1 = `Some` of the kept value, 0 = `None`
/// (the kept value stays, for switching on again).
macro_rules! switch {
    ($name:literal, $path:literal, $desc:literal, $values:literal, |$p:ident| $field:expr, $kept:expr) => {
        IntParam {
            name: $name,
            path: $path,
            max: 1,
            description: $desc,
            values: $values,
            get: |$p: &Parameters| i32::from($field.is_some()),
            set: |$p: &mut Parameters, v: i32| match v {
                0 => {
                    $field = None;
                    true
                }
                1 => {
                    $field = Some($kept);
                    true
                }
                _ => false,
            },
        }
    };
}

/// Every Integer parameter, in value-reference order (`INT_PARAMS\[i\]` has value reference `i`).
pub const INT_PARAMS: &[IntParam] = &[
    IntParam {
        name: "mode",
        path: "controller.mode",
        max: 2,
        description: "Control law: 0 = pseudo-inverse, eq. (17) (the paper's baseline); 1 = redundancy resolution, eqs. (8), (9), (16) (the paper's method); 2 = pitch feedback, this project's extension of the paper's Section V.2 (EE depth task, ZMP target from a law on the measured pitch)",
        values: "0 (pseudo-inverse), 1 (redundancy resolution) or 2 (pitch feedback)",
        get: |p| p.config.controller.mode.code(),
        set: |p, v| {
            Mode::from_code(v)
                .map(|m| p.config.controller.mode = m)
                .is_some()
        },
    },
    IntParam {
        name: "trajectory_source",
        path: "trajectory.source",
        max: 1,
        description: "EE reference and ZMP target: 0 = internal (the cubic line traj_start_* to traj_end_*, the ZMP target from delta_x to delta_x_end), 1 = external (the inputs ee_x_ref, ee_z_ref and delta_x_ref)",
        values: "0 (internal) or 1 (external)",
        get: |p| p.config.trajectory.source.code(),
        set: |p, v| {
            TrajectorySource::from_code(v)
                .map(|s| p.config.trajectory.source = s)
                .is_some()
        },
    },
    IntParam {
        name: "trajectory_frame",
        path: "trajectory.frame",
        max: 1,
        description: "Frame of the EE reference (traj_* parameters, ee_x_ref, ee_z_ref) and of ee_x, ee_z, ee_x_des, ee_z_des in modes 0 and 1: 0 = body (x forward, z down, on the floater), 1 = earth (origin at the floater's CG, x horizontal, z down along gravity: the body frame turned by pitch_meas). Mode 2 always works in depth, earth frame",
        values: "0 (body) or 1 (earth)",
        get: |p| p.config.trajectory.frame.code(),
        set: |p, v| {
            Frame::from_code(v)
                .map(|f| p.config.trajectory.frame = f)
                .is_some()
        },
    },
    switch!(
        "traj_return",
        "trajectory.return_time",
        "0 = the internal line is run once and its end held; 1 = it is run back, end to start, at traj_return_time (and the ZMP target from delta_x_end back to delta_x)",
        "0 (no return) or 1 (return at traj_return_time)",
        |p| p.config.trajectory.return_time,
        p.return_time
    ),
    switch!(
        "pitch_delta_x0_source",
        "pitch_control.delta_x0",
        "Pitch feedback (mode 2): the ZMP target at zero pitch is 0 = taken from the measured state at initialization, x_zmp_meas + pitch_k_ff * pitch_meas (the floater assumed floating in balance then), or 1 = the parameter pitch_delta_x0",
        "0 (from the measured state) or 1 (the parameter pitch_delta_x0)",
        |p| p.config.pitch_control.delta_x0,
        p.pitch_delta_x0
    ),
    switch!(
        "zmp_schedule",
        "trajectory.delta_x_end",
        "ZMP target of modes 0 and 1 with the internal source: 0 = the constant delta_x; 1 = scheduled from delta_x to delta_x_end on the line's cubic timing (and back with traj_return), as in the paper's Section V.2",
        "0 (constant delta_x) or 1 (delta_x to delta_x_end)",
        |p| p.config.trajectory.delta_x_end,
        p.delta_x_end
    ),
    IntParam {
        name: "pitch_estimator",
        path: "pitch_estimator.enabled",
        max: 1,
        description: "1 = the law uses the pitch estimator's pitch and rate (a complementary filter of pitch_meas and pitch_rate_meas, parameters pitch_est_*), 0 = the raw inputs",
        values: "0 (raw IMU values) or 1 (the estimator)",
        get: |p| i32::from(p.config.pitch_estimator.enabled),
        set: |p, v| match v {
            0 | 1 => {
                p.config.pitch_estimator.enabled = v == 1;
                true
            }
            _ => false,
        },
    },
];

/// The Integer parameter behind a value reference.
pub fn int_param(vr: u32) -> Option<&'static IntParam> {
    INT_PARAMS.get(usize::try_from(vr).ok()?)
}

/// The Real parameter behind a value reference.
pub fn param(vr: u32) -> Option<&'static Param> {
    vr.checked_sub(VR_PARAM_BASE)
        .and_then(|i| PARAMS.get(i as usize))
}

/// The names of the FMU parameters that set a config path (for error messages in FMI terms):
/// the one parameter of a field, or those of an array's elements (`trajectory.start`: `traj_start_x`,
/// `traj_start_z`; `trajectory`, the line as a whole: its start and end points).
pub fn parameters_for_path(path: &str) -> Vec<&'static str> {
    if let Some(p) = PARAMS.iter().find(|p| p.path == path) {
        return vec![p.name];
    }
    if let Some(p) = INT_PARAMS.iter().find(|p| p.path == path) {
        return vec![p.name];
    }
    let prefixes: &[&str] = match path {
        "trajectory" => &["trajectory.start", "trajectory.end"],
        _ => &[path],
    };
    PARAMS
        .iter()
        .filter(|p| {
            prefixes.iter().any(|f| {
                p.path
                    .strip_prefix(f)
                    .is_some_and(|rest| rest.starts_with('['))
            })
        })
        .map(|p| p.name)
        .collect()
}

/// One bit of `controller_status`.
pub struct StatusBit {
    /// Its value (`1 << bit`).
    pub value: u32,
    /// A short name, for the event log.
    pub name: &'static str,
    /// What it means.
    pub meaning: &'static str,
}

impl StatusBit {
    /// Its bit index.
    pub const fn bit(&self) -> u32 {
        self.value.trailing_zeros()
    }
}

/// The bits of `controller_status`, from the core's [`Flags`].
pub const STATUS_BITS: &[StatusBit] = &[
    StatusBit {
        value: Flags::DAMPING_ACTIVE,
        name: "damping",
        meaning: "damped least squares active: the smallest singular value of the Jacobian at q_cmd (sigma_min) is below sigma_threshold",
    },
    StatusBit {
        value: Flags::JOINT_LIMIT_ACTIVE,
        name: "position limit",
        meaning: "a position limit (or braking in time for one) changed the result",
    },
    StatusBit {
        value: Flags::VELOCITY_SATURATED,
        name: "speed or acceleration bound",
        meaning: "a speed or acceleration bound changed the result: a joint held at one, the self-motion scaled down to fit, or the task slowed",
    },
    StatusBit {
        value: Flags::INPUT_REFUSED,
        name: "input refused",
        meaning: "an input was refused (not finite): the last valid value is kept; shown until a clean step has completed",
    },
    StatusBit {
        value: Flags::TASK_INFEASIBLE,
        name: "task slowed",
        meaning: "the task could not be kept within the limits: the task velocity was scaled down along its direction",
    },
    StatusBit {
        value: Flags::OUT_OF_REACH,
        name: "out of reach",
        meaning: "the EE reference is out of the arm's reach from joint 1 (beyond the sum of the link lengths, or inside the inner reach); logged as a warning when it becomes set",
    },
];

/// Every unit the variables use, with SI base-unit exponents (kg, m, s, rad).
pub fn units() -> Vec<Unit> {
    vec![
        Unit::mechanical("1", 0, 0, 0, 0),
        Unit::mechanical("rad", 0, 0, 0, 1),
        Unit::mechanical("rad/s", 0, 0, -1, 1),
        Unit::mechanical("rad/s2", 0, 0, -2, 1),
        Unit::mechanical("rad2/s", 0, 0, -1, 2),
        Unit::mechanical("m", 0, 1, 0, 0),
        Unit::mechanical("1/m2", 0, -2, 0, 0),
        Unit::mechanical("1/s", 0, 0, -1, 0),
        Unit::mechanical("1/s2", 0, 0, -2, 0),
        Unit::mechanical("s", 0, 0, 1, 0),
        Unit::mechanical("m/s2", 0, 1, -2, 0),
        Unit::mechanical("kg", 1, 0, 0, 0),
        Unit::mechanical("kg.m2", 1, 2, 0, 0),
        Unit::mechanical("m/rad", 0, 1, 0, -1),
        Unit::mechanical("m/(rad.s)", 0, 1, -1, -1),
        Unit::mechanical("m.s/rad", 0, 1, 1, -1),
    ]
}

/// The variable table, with start values from `defaults` (the core's defaults).
pub fn variables(defaults: &Parameters) -> Vec<Variable> {
    let mut v = Vec::new();
    let q_desc = [
        "Measured angle of joint 1 (from the servo; zero hanging down, positive swinging forward)",
        "Measured angle of joint 2 (from the servo), relative to link 1",
        "Measured angle of joint 3 (from the servo), relative to link 2",
    ];
    let q0 = q_meas_start(&defaults.config);
    for i in 0..3 {
        v.push(Variable::real_input(
            ["q_meas_1", "q_meas_2", "q_meas_3"][i],
            VR_Q_MEAS[i],
            "rad",
            q0[i],
            q_desc[i],
        ));
    }
    v.push(Variable::real_input(
        "pitch_meas",
        VR_PITCH_MEAS,
        "rad",
        0.0,
        "Measured floater pitch, positive nose-up (IMU)",
    ));
    v.push(Variable::real_input(
        "pitch_rate_meas",
        VR_PITCH_RATE_MEAS,
        "rad/s",
        0.0,
        "Measured floater pitch rate, positive nose-up (IMU)",
    ));
    let t = &defaults.config.trajectory;
    v.push(Variable::real_input(
        "ee_x_ref",
        VR_EE_X_REF,
        "m",
        t.start[0],
        "External EE reference x, in the trajectory_frame (used when trajectory_source = 1; not in mode 2)",
    ));
    v.push(Variable::real_input(
        "ee_z_ref",
        VR_EE_Z_REF,
        "m",
        t.start[1],
        "External EE reference z (down), in the trajectory_frame (used when trajectory_source = 1; mode 2: the EE depth, earth frame)",
    ));
    v.push(Variable::real_input(
        "pitch_ref",
        VR_PITCH_REF,
        "rad",
        0.0,
        "Pitch setpoint, positive nose-up (mode 2, pitch feedback)",
    ));
    v.push(Variable::real_input(
        "delta_x_ref",
        VR_DELTA_X_REF,
        "m",
        defaults.config.controller.delta_x,
        "External ZMP target, earth-frame x from the floater's CG (used when trajectory_source = 1, modes 0 and 1)",
    ));

    let out = |name, vr, unit, desc| Variable::real_output(name, vr, unit, desc);
    for i in 0..3 {
        v.push(out(
            ["q_cmd_1", "q_cmd_2", "q_cmd_3"][i],
            VR_Q_CMD[i],
            "rad",
            [
                "Angle sent to joint 1's servo: the internal model's angle plus servo_lead_1 * qd_cmd_1, within the joint limits",
                "Angle sent to joint 2's servo (as q_cmd_1)",
                "Angle sent to joint 3's servo (as q_cmd_1)",
            ][i],
        ));
    }
    for i in 0..3 {
        v.push(out(
            ["qd_cmd_1", "qd_cmd_2", "qd_cmd_3"][i],
            VR_QD_CMD[i],
            "rad/s",
            [
                "Commanded rate of joint 1: the internal model's rate over the last internal step",
                "Commanded rate of joint 2 (as qd_cmd_1)",
                "Commanded rate of joint 3 (as qd_cmd_1)",
            ][i],
        ));
    }
    v.push(out(
        "x_zmp",
        VR_X_ZMP,
        "m",
        "ZMP x of the internal model's joints at the estimated pitch (pitch_est), quasi-static eq. (11), earth-frame x from the floater's CG: what the controller drives to zmp_target",
    ));
    v.push(out("xi", VR_XI, "1", "The performance index (15)"));
    // What depends on the measured joints and pitch only.
    let measured = Dependencies::On(vec!["q_meas_1", "q_meas_2", "q_meas_3", "pitch_meas"]);
    v.push(
        out(
            "ee_x",
            VR_EE_X,
            "m",
            "EE x from the measured joints, in the trajectory_frame (mode 2: earth frame)",
        )
        .with_dependencies(measured.clone()),
    );
    v.push(
        out(
            "ee_z",
            VR_EE_Z,
            "m",
            "EE z (down) from the measured joints, in the trajectory_frame (mode 2: the depth, earth frame)",
        )
        .with_dependencies(measured.clone()),
    );
    v.push(out(
        "ee_x_des",
        VR_EE_X_DES,
        "m",
        "EE reference x in force, in the trajectory_frame (mode 2, where x is free: the commanded EE x, earth frame)",
    ));
    v.push(out(
        "ee_z_des",
        VR_EE_Z_DES,
        "m",
        "EE reference z (down) in force, in the trajectory_frame (mode 2: the depth reference, earth frame)",
    ));
    v.push(out(
        "ee_error",
        VR_EE_ERROR,
        "m",
        "Distance between the EE reference and the measured EE over the task coordinates (mode 2: the depth error)",
    ));
    v.push(out(
        "sigma_min",
        VR_SIGMA_MIN,
        "m",
        "Smallest singular value of the 2 x 3 position Jacobian at q_cmd",
    ));
    v.push(out(
        "zmp_target",
        VR_ZMP_TARGET,
        "m",
        "ZMP target in force: delta_x (scheduled to delta_x_end), delta_x_ref (trajectory_source = 1), or the pitch law's output in mode 2",
    ));
    v.push(
        out(
            "x_zmp_meas",
            VR_X_ZMP_MEAS,
            "m",
            "ZMP x of the measured joints q_meas at the estimated pitch (as x_zmp): what the rig does",
        )
        .with_dependencies(measured),
    );
    v.push(out(
        "pitch_est",
        VR_PITCH_EST,
        "rad",
        "The pitch the law used: the pitch estimator's output (pitch_estimator = 1) or pitch_meas",
    ));
    v.push(out(
        "pitch_rate_est",
        VR_PITCH_RATE_EST,
        "rad/s",
        "The pitch rate the law used: the estimator's low-passed, bias-corrected rate or pitch_rate_meas",
    ));
    v.push(Variable::integer_output(
        "controller_status",
        VR_CONTROLLER_STATUS,
        "Status bits, OR-ed over the internal sub-steps of a step, by value (bit index): 1 (bit 0) damped least squares active; 2 (bit 1) a position limit changed the result; 4 (bit 2) a speed or acceleration bound changed the result; 8 (bit 3) an input was refused; 16 (bit 4) the task was slowed; 32 (bit 5) the EE reference is out of the arm's reach",
    ));

    for (i, p) in INT_PARAMS.iter().enumerate() {
        v.push(Variable::integer_parameter(
            p.name,
            i as u32,
            (p.get)(defaults),
            0,
            p.max,
            p.description,
        ));
    }
    for (i, p) in PARAMS.iter().enumerate() {
        v.push(Variable::real_parameter(
            p.name,
            VR_PARAM_BASE + i as u32,
            p.unit,
            (p.get)(defaults),
            p.description,
        ));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_parameters_have_their_documented_value_references() {
        let vrs: Vec<(&str, u32)> = INT_PARAMS
            .iter()
            .enumerate()
            .map(|(i, p)| (p.name, i as u32))
            .collect();
        assert_eq!(
            vrs,
            [
                ("mode", VR_MODE),
                ("trajectory_source", VR_TRAJECTORY_SOURCE),
                ("trajectory_frame", VR_TRAJECTORY_FRAME),
                ("traj_return", VR_TRAJ_RETURN),
                ("pitch_delta_x0_source", VR_PITCH_DELTA_X0_SOURCE),
                ("zmp_schedule", VR_ZMP_SCHEDULE),
                ("pitch_estimator", VR_PITCH_ESTIMATOR),
            ]
        );
    }

    #[test]
    fn the_status_description_gives_every_bit_by_value_and_index() {
        let d = variables(&Parameters::defaults());
        let status = d.iter().find(|v| v.name == "controller_status").unwrap();
        let mut all = 0;
        for b in STATUS_BITS {
            assert_eq!(b.value, 1 << b.bit());
            let text = format!("{} (bit {})", b.value, b.bit());
            assert!(status.description.contains(&text), "{text} missing");
            all |= b.value;
        }
        assert_eq!(all, 63, "the core's six flags");
    }

    #[test]
    fn the_paper_return_time_and_the_substep_bound_are_the_cores() {
        assert_eq!(
            uvms_zmp::Config::pitch_experiment().trajectory.return_time,
            Some(PAPER_RETURN_TIME)
        );
        let internal = PARAMS.iter().find(|p| p.name == "internal_step").unwrap();
        let bound = uvms_zmp::controller::MAX_SUBSTEPS.to_string();
        assert!(internal.description.contains(&format!("at most {bound} ")));
    }

    #[test]
    fn switched_off_values_are_kept_and_switched_on_again() {
        let mut p = Parameters::defaults();
        let ret = INT_PARAMS.iter().find(|q| q.name == "traj_return").unwrap();
        let time = PARAMS
            .iter()
            .find(|q| q.name == "traj_return_time")
            .unwrap();
        assert_eq!((ret.get)(&p), 0);
        assert_eq!((time.get)(&p), PAPER_RETURN_TIME);
        (time.set)(&mut p, 30.0);
        assert_eq!(p.config.trajectory.return_time, None, "still switched off");
        assert!((ret.set)(&mut p, 1));
        assert_eq!(p.config.trajectory.return_time, Some(30.0));
        (time.set)(&mut p, 31.0);
        assert_eq!(p.config.trajectory.return_time, Some(31.0));
        assert!(!(ret.set)(&mut p, 2));
        assert_eq!(p.config.trajectory.return_time, Some(31.0), "unchanged");
        assert!((ret.set)(&mut p, 0));
        assert_eq!((time.get)(&p), 31.0);

        let src = INT_PARAMS
            .iter()
            .find(|q| q.name == "pitch_delta_x0_source")
            .unwrap();
        let x0 = PARAMS.iter().find(|q| q.name == "pitch_delta_x0").unwrap();
        assert_eq!(((src.get)(&p), (x0.get)(&p)), (0, 0.0));
        (x0.set)(&mut p, -0.1);
        assert_eq!(p.config.pitch_control.delta_x0, None);
        assert!((src.set)(&mut p, 1));
        assert_eq!(p.config.pitch_control.delta_x0, Some(-0.1));

        let sched = INT_PARAMS
            .iter()
            .find(|q| q.name == "zmp_schedule")
            .unwrap();
        let end = PARAMS.iter().find(|q| q.name == "delta_x_end").unwrap();
        assert_eq!(
            ((sched.get)(&p), p.config.trajectory.delta_x_end),
            (0, None)
        );
        (end.set)(&mut p, -0.01);
        assert_eq!(p.config.trajectory.delta_x_end, None, "still switched off");
        assert!((sched.set)(&mut p, 1));
        assert_eq!(p.config.trajectory.delta_x_end, Some(-0.01));
    }

    #[test]
    fn every_config_path_names_its_parameters() {
        for p in PARAMS {
            assert_eq!(parameters_for_path(p.path), [p.name]);
        }
        for p in INT_PARAMS {
            if !matches!(
                p.name,
                "traj_return" | "pitch_delta_x0_source" | "zmp_schedule"
            ) {
                assert_eq!(parameters_for_path(p.path), [p.name]);
            }
        }
        assert_eq!(
            parameters_for_path("trajectory.end"),
            ["traj_end_x", "traj_end_z"]
        );
        assert_eq!(
            parameters_for_path("trajectory"),
            ["traj_start_x", "traj_start_z", "traj_end_x", "traj_end_z"]
        );
        assert!(parameters_for_path("links[0].com").is_empty());
    }
}
