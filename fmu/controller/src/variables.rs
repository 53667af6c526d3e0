//! The controller's FMI variables: names, value references, units and descriptions, fixed by
//! issue 3 section 2 (external tools and the HIL configuration refer to these names).
//!
//! Parameters are one table ([`PARAMS`]) of accessors into [`Config`], so a parameter's start
//! value, its getter, its setter and the config path used in error messages cannot disagree.

use fmi2_export::{Dependencies, Unit, Variable};
use uvms_zmp::config::Config;

/// Real inputs, value references 0..8.
pub const VR_Q_MEAS: [u32; 3] = [0, 1, 2];
pub const VR_PITCH_MEAS: u32 = 3;
pub const VR_PITCH_RATE_MEAS: u32 = 4;
pub const VR_EE_X_REF: u32 = 5;
pub const VR_EE_Z_REF: u32 = 6;
pub const VR_PITCH_REF: u32 = 7;

/// Real outputs, value references 100..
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

/// Integer variables.
pub const VR_MODE: u32 = 0;
pub const VR_TRAJECTORY_SOURCE: u32 = 1;
pub const VR_CONTROLLER_STATUS: u32 = 100;

/// Real parameters start here; `PARAMS\[i\]` has value reference `VR_PARAM_BASE + i`.
pub const VR_PARAM_BASE: u32 = 200;

/// One Real parameter: an accessor pair into [`Config`].
pub struct Param {
    pub name: &'static str,
    pub unit: &'static str,
    /// The config path, as [`uvms_zmp::config::ConfigError`] names it.
    pub path: &'static str,
    pub description: &'static str,
    pub get: fn(&Config) -> f64,
    pub set: fn(&mut Config, f64),
}

macro_rules! param {
    ($name:literal, $unit:literal, $path:literal, $desc:literal, |$c:ident| $field:expr) => {
        Param {
            name: $name,
            unit: $unit,
            path: $path,
            description: $desc,
            get: |$c: &Config| $field,
            set: |$c: &mut Config, v: f64| $field = v,
        }
    };
}

/// Every Real parameter, in value-reference order.
pub const PARAMS: &[Param] = &[
    param!(
        "kappa",
        "rad2/s",
        "controller.kappa",
        "Gradient gain kappa of the null-space term, eq. (16)",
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
        "ZMP target Delta_x of eq. (13), from the floater's CG (modes 0 and 1)",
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
        "Internal integration step; a longer communication step is cut into sub-steps",
        |c| c.controller.internal_step
    ),
    param!(
        "traj_start_x",
        "m",
        "trajectory.start[0]",
        "Start point x of the internal EE trajectory, body frame",
        |c| c.trajectory.start[0]
    ),
    param!(
        "traj_start_z",
        "m",
        "trajectory.start[1]",
        "Start point z of the internal EE trajectory, body frame (z down)",
        |c| c.trajectory.start[1]
    ),
    param!(
        "traj_end_x",
        "m",
        "trajectory.end[0]",
        "End point x of the internal EE trajectory, body frame",
        |c| c.trajectory.end[0]
    ),
    param!(
        "traj_end_z",
        "m",
        "trajectory.end[1]",
        "End point z of the internal EE trajectory, body frame (z down)",
        |c| c.trajectory.end[1]
    ),
    param!(
        "traj_duration",
        "s",
        "trajectory.duration",
        "Duration of the cubic EE motion, eqs. (18)-(20)",
        |c| c.trajectory.duration
    ),
    param!(
        "traj_start_time",
        "s",
        "trajectory.start_time",
        "Time at which the EE motion starts; the start point is held before",
        |c| c.trajectory.start_time
    ),
    param!(
        "pitch_delta_x0",
        "m",
        "pitch_control.delta_x0",
        "Pitch control (mode 2): ZMP target at zero pitch",
        |c| c.pitch_control.delta_x0
    ),
    param!(
        "pitch_k_ff",
        "m/rad",
        "pitch_control.k_ff",
        "Pitch control: ZMP target per radian of pitch setpoint (feed-forward)",
        |c| c.pitch_control.k_ff
    ),
    param!(
        "pitch_k_p",
        "m/rad",
        "pitch_control.k_p",
        "Pitch control: proportional gain on the pitch error",
        |c| c.pitch_control.k_p
    ),
    param!(
        "pitch_k_i",
        "m/(rad.s)",
        "pitch_control.k_i",
        "Pitch control: integral gain on the pitch error",
        |c| c.pitch_control.k_i
    ),
    param!(
        "pitch_k_d",
        "m.s/rad",
        "pitch_control.k_d",
        "Pitch control: damping gain on the measured pitch rate",
        |c| c.pitch_control.k_d
    ),
    param!(
        "pitch_delta_min",
        "m",
        "pitch_control.delta_min",
        "Pitch control: lower bound of the ZMP target",
        |c| c.pitch_control.delta_min
    ),
    param!(
        "pitch_delta_max",
        "m",
        "pitch_control.delta_max",
        "Pitch control: upper bound of the ZMP target",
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
];

/// The parameter a config path belongs to (for error messages in FMI terms).
pub fn param_for_path(path: &str) -> Option<&'static Param> {
    PARAMS.iter().find(|p| p.path == path)
}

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
        Unit::mechanical("s", 0, 0, 1, 0),
        Unit::mechanical("m/s2", 0, 1, -2, 0),
        Unit::mechanical("kg", 1, 0, 0, 0),
        Unit::mechanical("kg.m2", 1, 2, 0, 0),
        Unit::mechanical("m/rad", 0, 1, 0, -1),
        Unit::mechanical("m/(rad.s)", 0, 1, -1, -1),
        Unit::mechanical("m.s/rad", 0, 1, 1, -1),
    ]
}

/// The variable table, with start values from `defaults` (the shipped configuration).
pub fn variables(defaults: &Config) -> Vec<Variable> {
    let mut v = Vec::new();
    let q_desc = [
        "Measured angle of joint 1 (from the servo)",
        "Measured angle of joint 2 (from the servo)",
        "Measured angle of joint 3 (from the servo)",
    ];
    let q0 = &defaults.simulation.q0;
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
        "Measured floater pitch rate (IMU)",
    ));
    let t = &defaults.trajectory;
    v.push(Variable::real_input(
        "ee_x_ref",
        VR_EE_X_REF,
        "m",
        t.start[0],
        "External EE reference x, body frame (used when trajectory_source = 1)",
    ));
    v.push(Variable::real_input(
        "ee_z_ref",
        VR_EE_Z_REF,
        "m",
        t.start[1],
        "External EE reference z, body frame, z down (used when trajectory_source = 1)",
    ));
    v.push(Variable::real_input(
        "pitch_ref",
        VR_PITCH_REF,
        "rad",
        0.0,
        "Pitch setpoint (mode 2, pitch control)",
    ));

    let out = |name, vr, unit, desc| Variable::real_output(name, vr, unit, desc);
    for i in 0..3 {
        v.push(out(
            ["q_cmd_1", "q_cmd_2", "q_cmd_3"][i],
            VR_Q_CMD[i],
            "rad",
            [
                "Commanded angle of joint 1",
                "Commanded angle of joint 2",
                "Commanded angle of joint 3",
            ][i],
        ));
    }
    for i in 0..3 {
        v.push(out(
            ["qd_cmd_1", "qd_cmd_2", "qd_cmd_3"][i],
            VR_QD_CMD[i],
            "rad/s",
            [
                "Commanded rate of joint 1",
                "Commanded rate of joint 2",
                "Commanded rate of joint 3",
            ][i],
        ));
    }
    v.push(out(
        "x_zmp",
        VR_X_ZMP,
        "m",
        "ZMP x from the floater's CG, quasi-static eq. (11), earth frame",
    ));
    v.push(out("xi", VR_XI, "1", "The performance index (15)"));
    // ee_x/ee_z come from the measured joints only.
    let measured = Dependencies::On(vec!["q_meas_1", "q_meas_2", "q_meas_3"]);
    v.push(
        out(
            "ee_x",
            VR_EE_X,
            "m",
            "EE x from the measured joints, body frame",
        )
        .with_dependencies(measured.clone()),
    );
    v.push(
        out(
            "ee_z",
            VR_EE_Z,
            "m",
            "EE z from the measured joints, body frame (z down)",
        )
        .with_dependencies(measured),
    );
    v.push(out(
        "ee_x_des",
        VR_EE_X_DES,
        "m",
        "EE reference x in force, body frame",
    ));
    v.push(out(
        "ee_z_des",
        VR_EE_Z_DES,
        "m",
        "EE reference z in force, body frame (z down)",
    ));
    v.push(out(
        "ee_error",
        VR_EE_ERROR,
        "m",
        "Distance between EE reference and measured EE over the task coordinates",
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
        "ZMP target in force: delta_x, or the pitch law's output in mode 2",
    ));
    v.push(Variable::integer_output(
        "controller_status",
        VR_CONTROLLER_STATUS,
        "Bit flags: 1 damping active, 2 joint limit active, 4 velocity saturated, 8 input refused, 16 task infeasible",
    ));

    v.push(Variable::integer_parameter(
        "mode",
        VR_MODE,
        defaults.controller.mode.code(),
        0,
        2,
        "Control law: 0 = pseudo-inverse (17), 1 = redundancy resolution (8, 9, 16), 2 = pitch control",
    ));
    v.push(Variable::integer_parameter(
        "trajectory_source",
        VR_TRAJECTORY_SOURCE,
        defaults.trajectory.source.code(),
        0,
        1,
        "EE reference: 0 = internal cubic line (traj_* parameters), 1 = external inputs ee_x_ref, ee_z_ref",
    ));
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
