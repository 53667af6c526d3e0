//! The floater plant's FMI variables: names, value references, units and descriptions, declared
//! once. Value references of existing variables never change; new ones are appended (Real
//! inputs from 0, Real outputs from 100, Integer parameters from 0, Real parameters from 200).
//!
//! Parameters are tables of accessors into [`Parameters`] (the plant crate's [`PlantParams`]
//! plus the initial joint angles): [`PARAMS`] for the Reals, [`INT_PARAMS`] for the Integers, so
//! a parameter's start value, its getter, its setter and the field path the plant's validation
//! names cannot disagree.

use fmi2_export::{Unit, Variable};
use uvms_plant::params::N_JOINTS;
use uvms_plant::PlantParams;

/// Real inputs, value references 0..=5. The servo position commands `q_cmd_1..3`, 0..=2.
pub const VR_Q_CMD: [u32; N_JOINTS] = [0, 1, 2];
/// The servo velocity commands `qd_cmd_1..3` (fed forward with servo_velocity_feedforward_i),
/// 3..=5.
pub const VR_QD_CMD: [u32; N_JOINTS] = [3, 4, 5];

/// Real outputs, value references 100..=119.
pub const VR_Q: [u32; N_JOINTS] = [100, 101, 102];
pub const VR_QD: [u32; N_JOINTS] = [103, 104, 105];
pub const VR_PITCH: u32 = 106;
pub const VR_PITCH_RATE: u32 = 107;
pub const VR_SURGE_X: u32 = 108;
pub const VR_HEAVE_Z: u32 = 109;
pub const VR_EE_X_EARTH: u32 = 110;
pub const VR_EE_Z_EARTH: u32 = 111;
pub const VR_MANIPULATOR_PITCH_MOMENT: u32 = 112;
pub const VR_THRUSTER_PITCH_MOMENT: u32 = 113;
pub const VR_X_ZMP: u32 = 114;
pub const VR_PITCH_TRUE: u32 = 115;
pub const VR_X_ZMP_TRUE: u32 = 116;
/// Value references of the joint torques `tau_1..3`.
pub const VR_TAU: [u32; N_JOINTS] = [117, 118, 119];
/// The Real outputs are exactly `VR_Q[0]..=VR_REAL_OUTPUT_LAST`.
pub const VR_REAL_OUTPUT_LAST: u32 = VR_TAU[N_JOINTS - 1];

/// Integer parameters: `INT_PARAMS\[i\]` has value reference `i`.
pub const VR_QUANTISE: u32 = 0;
pub const VR_TICKS_PER_TURN: u32 = 1;
pub const VR_THRUSTER_ENABLED: u32 = 2;
pub const VR_IMU_SEED: u32 = 3;

/// Real parameters start here; `PARAMS\[i\]` has value reference `VR_PARAM_BASE + i`.
pub const VR_PARAM_BASE: u32 = 200;

/// The start values of `q_init_1..3` (and of `q_cmd_1..3`) \[rad\]: the start configuration of
/// the controller's Section IV run (`UvmsZmpController`'s `q_meas` start values; a test pins
/// them), so that the two FMUs connect at rest without setting anything.
pub const Q_INIT_DEFAULT: [f64; N_JOINTS] = uvms_zmp::config::DEFAULT_Q0;

/// What the FMU's parameters set: the plant's parameters and the initial joint angles.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameters {
    /// The plant is built from these at fmi2ExitInitializationMode.
    pub plant: PlantParams,
    /// The joints at the start \[rad\]; the plant starts at rest in its equilibrium for them.
    pub q_init: [f64; N_JOINTS],
}

impl Parameters {
    /// The start values: the plant crate's defaults (the Section V.2 trim) and
    /// [`Q_INIT_DEFAULT`].
    pub fn defaults() -> Self {
        Parameters {
            plant: PlantParams::default(),
            q_init: Q_INIT_DEFAULT,
        }
    }
}

/// One Real parameter: an accessor pair into [`Parameters`]; its `path` is the field path, as
/// [`uvms_plant::PlantError::Invalid`] names it (`q_init[i]` for the initial joints, which are
/// not a plant parameter).
pub type Param = fmi2_export::RealParam<Parameters>;

/// A parameter that is a plain `f64` field of [`Parameters`].
macro_rules! param {
    ($name:expr, $unit:literal, $path:expr, $desc:expr, |$p:ident| $field:expr) => {
        Param {
            name: $name,
            unit: $unit,
            path: $path,
            description: $desc,
            get: |$p: &Parameters| $field,
            set: |$p: &mut Parameters, v: f64| $field = v,
        }
    };
}

/// One parameter per joint (`<name>_1..3`, paths `<array>[0..2].<field>`).
macro_rules! per_joint {
    ($name:literal, $unit:literal, $array:literal, $field:ident, $desc:literal, |$p:ident| $arr:expr) => {
        [
            param!(
                concat!($name, "_1"),
                $unit,
                concat!($array, "[0].", stringify!($field)),
                concat!($desc, " (joint 1)"),
                |$p| $arr[0].$field
            ),
            param!(
                concat!($name, "_2"),
                $unit,
                concat!($array, "[1].", stringify!($field)),
                concat!($desc, " (joint 2)"),
                |$p| $arr[1].$field
            ),
            param!(
                concat!($name, "_3"),
                $unit,
                concat!($array, "[2].", stringify!($field)),
                concat!($desc, " (joint 3)"),
                |$p| $arr[2].$field
            ),
        ]
    };
}

const LINK_LENGTH: [Param; 3] = per_joint!(
    "link_length",
    "m",
    "links",
    length,
    "Link length, joint axis to the next joint axis (to the EE for link 3); Table 1: 0.3 / 0.2 / 0.18 m",
    |p| p.plant.links
);
const LINK_MASS: [Param; 3] = per_joint!(
    "link_mass",
    "kg",
    "links",
    mass,
    "Link mass in air; Table 1: 3 / 2 / 2 kg",
    |p| p.plant.links
);
const LINK_VOLUME: [Param; 3] = per_joint!(
    "link_volume",
    "m3",
    "links",
    volume,
    "Displaced volume of the link (default: the link at 2000 kg/m3, half its weight in water)",
    |p| p.plant.links
);
const SERVO_FREQUENCY: [Param; 3] = per_joint!(
    "servo_natural_frequency",
    "rad/s",
    "servos",
    natural_frequency,
    "Natural frequency of the servo's position loop (default 20 rad/s, a 3 Hz loop)",
    |p| p.plant.servos
);
const SERVO_DAMPING: [Param; 3] = per_joint!(
    "servo_damping_ratio",
    "1",
    "servos",
    damping_ratio,
    "Damping ratio of the servo's position loop (default 1: critically damped)",
    |p| p.plant.servos
);
const SERVO_VELOCITY: [Param; 3] = per_joint!(
    "servo_velocity_limit",
    "rad/s",
    "servos",
    velocity_limit,
    "Speed limit of the servo (default 4 rad/s)",
    |p| p.plant.servos
);
const SERVO_ACCELERATION: [Param; 3] = per_joint!(
    "servo_acceleration_limit",
    "rad/s2",
    "servos",
    acceleration_limit,
    "Acceleration limit of the servo (default 20 rad/s2)",
    |p| p.plant.servos
);
const SERVO_FEEDFORWARD: [Param; 3] = per_joint!(
    "servo_velocity_feedforward",
    "1",
    "servos",
    velocity_feedforward,
    "Share of the velocity command qd_cmd_i fed forward into the servo's velocity reference, in [0, 1] (default 0: the command is ignored, as a Dynamixel in position mode ignores it)",
    |p| p.plant.servos
);

const LINK_ADDED_MASS_TRANSVERSE: [Param; 3] = per_joint!(
    "link_added_mass_transverse",
    "kg",
    "links",
    added_mass_transverse,
    "Added mass of the link across it, in the plane, at its centre of mass (default 0; a 70 mm cylinder of 0.3 m: about 1.2 kg)",
    |p| p.plant.links
);
const LINK_ADDED_MASS_AXIAL: [Param; 3] = per_joint!(
    "link_added_mass_axial",
    "kg",
    "links",
    added_mass_axial,
    "Added mass of the link along it, at its centre of mass (default 0)",
    |p| p.plant.links
);
const LINK_ADDED_INERTIA: [Param; 3] = per_joint!(
    "link_added_inertia",
    "kg.m2",
    "links",
    added_inertia,
    "Added inertia of the link about its centre of mass (default 0)",
    |p| p.plant.links
);
const LINK_DRAG_LINEAR: [Param; 3] = per_joint!(
    "link_drag_linear",
    "N.s/m",
    "links",
    drag_linear,
    "Linear drag on the link's transverse velocity, spread evenly along it (default 0; a translating link gets this times its speed)",
    |p| p.plant.links
);
const LINK_DRAG_QUADRATIC: [Param; 3] = per_joint!(
    "link_drag_quadratic",
    "N.s2/m2",
    "links",
    drag_quadratic,
    "Quadratic drag on the link's transverse velocity, spread evenly along it and integrated (default 0; 0.5 rho C_d d l, about 12 for a 70 mm x 0.3 m cylinder; docs/plant.md)",
    |p| p.plant.links
);
const LINK_DRAG_ROTATIONAL: [Param; 3] = per_joint!(
    "link_drag_rotational",
    "N.m.s/rad",
    "links",
    drag_rotational,
    "Linear drag moment on the link's absolute angular velocity (default 0)",
    |p| p.plant.links
);

/// Every Real parameter, in value-reference order (value reference `VR_PARAM_BASE + index`).
pub const PARAMS: &[Param] = &[
    param!(
        "gravity",
        "m/s2",
        "gravity",
        "Gravitational acceleration; 0 switches off weight and every hydrostatic force",
        |p| p.plant.gravity
    ),
    param!(
        "water_density",
        "kg/m3",
        "water_density",
        "Water density (default: a fresh-water tank)",
        |p| p.plant.water_density
    ),
    param!(
        "floater_length",
        "m",
        "floater.length",
        "Floater length along body x (Table 1: 1 m); with floater_height it gives the pitch inertia of a uniform box",
        |p| p.plant.floater.length
    ),
    param!(
        "floater_height",
        "m",
        "floater.height",
        "Floater height along body z (Table 1: 0.2 m)",
        |p| p.plant.floater.height
    ),
    param!(
        "floater_width",
        "m",
        "floater.width",
        "Floater width along body y (Table 1: 0.3 m)",
        |p| p.plant.floater.width
    ),
    param!(
        "floater_mass",
        "kg",
        "floater.mass",
        "Floater mass in air (Table 1: 5 kg); its pitch inertia is that of a uniform box, m (L^2 + H^2) / 12",
        |p| p.plant.floater.mass
    ),
    param!(
        "floater_displacement",
        "m3",
        "floater.displacement",
        "Floater's displaced volume at the design waterline (heave 0, level); default: the system floats at heave 0",
        |p| p.plant.floater.displacement
    ),
    param!(
        "buoyancy_x",
        "m",
        "floater.buoyancy_x",
        "Body x of the floater's centre of buoyancy at the design waterline: the trim. Default -0.077647: the Section V.2 trim, level at x_zmp = -110 mm; 0 is the Section IV trim, level at x_zmp = 0",
        |p| p.plant.floater.buoyancy_x
    ),
    param!(
        "buoyancy_z",
        "m",
        "floater.buoyancy_z",
        "Body z (down) of the floater's centre of buoyancy at the design waterline, positive below the CG",
        |p| p.plant.floater.buoyancy_z
    ),
    param!(
        "metacentric_radius",
        "m",
        "floater.metacentric_radius",
        "Longitudinal metacentric radius BM = I_wp / V of the floater (0: fully submerged); the metacentre is BM - buoyancy_z above the CG",
        |p| p.plant.floater.metacentric_radius
    ),
    param!(
        "waterplane_area",
        "m2",
        "floater.waterplane_area",
        "Waterplane area of the floater: heave stiffness rho g A_wp (0: fully submerged)",
        |p| p.plant.floater.waterplane_area
    ),
    param!(
        "added_mass_surge",
        "kg",
        "floater.added_mass.surge",
        "Floater's added mass in surge, body frame (estimate)",
        |p| p.plant.floater.added_mass.surge
    ),
    param!(
        "added_mass_heave",
        "kg",
        "floater.added_mass.heave",
        "Floater's added mass in heave, body frame (estimate)",
        |p| p.plant.floater.added_mass.heave
    ),
    param!(
        "added_inertia_pitch",
        "kg.m2",
        "floater.added_mass.pitch",
        "Floater's added pitch inertia about the CG (estimate)",
        |p| p.plant.floater.added_mass.pitch
    ),
    param!(
        "linear_damping_surge",
        "N.s/m",
        "floater.linear_damping.surge",
        "Floater's linear damping in surge, body frame (estimate)",
        |p| p.plant.floater.linear_damping.surge
    ),
    param!(
        "linear_damping_heave",
        "N.s/m",
        "floater.linear_damping.heave",
        "Floater's linear damping in heave, body frame (estimate)",
        |p| p.plant.floater.linear_damping.heave
    ),
    param!(
        "linear_damping_pitch",
        "N.m.s/rad",
        "floater.linear_damping.pitch",
        "Floater's linear damping in pitch (estimate)",
        |p| p.plant.floater.linear_damping.pitch
    ),
    param!(
        "quadratic_damping_surge",
        "N.s2/m2",
        "floater.quadratic_damping.surge",
        "Floater's quadratic damping in surge, body frame (estimate)",
        |p| p.plant.floater.quadratic_damping.surge
    ),
    param!(
        "quadratic_damping_heave",
        "N.s2/m2",
        "floater.quadratic_damping.heave",
        "Floater's quadratic damping in heave, body frame (estimate)",
        |p| p.plant.floater.quadratic_damping.heave
    ),
    param!(
        "quadratic_damping_pitch",
        "N.m.s2/rad2",
        "floater.quadratic_damping.pitch",
        "Floater's quadratic damping in pitch (estimate)",
        |p| p.plant.floater.quadratic_damping.pitch
    ),
    param!(
        "mount_x",
        "m",
        "mount.x",
        "Body x of joint 1 on the floater (default: under the CG)",
        |p| p.plant.mount.x
    ),
    param!(
        "mount_z",
        "m",
        "mount.z",
        "Body z (down) of joint 1 on the floater (default: the bottom face of the 0.2 m high floater)",
        |p| p.plant.mount.z
    ),
    LINK_LENGTH[0],
    LINK_LENGTH[1],
    LINK_LENGTH[2],
    LINK_MASS[0],
    LINK_MASS[1],
    LINK_MASS[2],
    LINK_VOLUME[0],
    LINK_VOLUME[1],
    LINK_VOLUME[2],
    param!(
        "payload_mass",
        "kg",
        "payload.mass",
        "Mass of a payload lumped at the EE",
        |p| p.plant.payload.mass
    ),
    param!(
        "payload_inertia",
        "kg.m2",
        "payload.inertia",
        "Inertia of the payload about its centre",
        |p| p.plant.payload.inertia
    ),
    param!(
        "payload_volume",
        "m3",
        "payload.volume",
        "Displaced volume of the payload, its buoyancy acting at the EE",
        |p| p.plant.payload.volume
    ),
    SERVO_FREQUENCY[0],
    SERVO_FREQUENCY[1],
    SERVO_FREQUENCY[2],
    SERVO_DAMPING[0],
    SERVO_DAMPING[1],
    SERVO_DAMPING[2],
    SERVO_VELOCITY[0],
    SERVO_VELOCITY[1],
    SERVO_VELOCITY[2],
    SERVO_ACCELERATION[0],
    SERVO_ACCELERATION[1],
    SERVO_ACCELERATION[2],
    SERVO_FEEDFORWARD[0],
    SERVO_FEEDFORWARD[1],
    SERVO_FEEDFORWARD[2],
    param!(
        "imu_pitch_noise_std",
        "rad",
        "imu.pitch_noise_std",
        "Standard deviation of the IMU's white pitch noise, per output sample (0: none)",
        |p| p.plant.imu.pitch_noise_std
    ),
    param!(
        "imu_rate_noise_std",
        "rad/s",
        "imu.rate_noise_std",
        "Standard deviation of the IMU's white pitch-rate noise, per output sample (0: none)",
        |p| p.plant.imu.rate_noise_std
    ),
    param!(
        "imu_pitch_bias",
        "rad",
        "imu.pitch_bias",
        "Fixed bias of the IMU's pitch",
        |p| p.plant.imu.pitch_bias
    ),
    param!(
        "imu_rate_bias",
        "rad/s",
        "imu.rate_bias",
        "Fixed bias of the IMU's pitch rate",
        |p| p.plant.imu.rate_bias
    ),
    param!(
        "imu_pitch_bias_std",
        "rad",
        "imu.pitch_bias_std",
        "Standard deviation of a random turn-on pitch bias, drawn once from imu_seed",
        |p| p.plant.imu.pitch_bias_std
    ),
    param!(
        "imu_rate_bias_std",
        "rad/s",
        "imu.rate_bias_std",
        "Standard deviation of a random turn-on pitch-rate bias, drawn once from imu_seed",
        |p| p.plant.imu.rate_bias_std
    ),
    param!(
        "thruster_kp",
        "N.m/rad",
        "thruster.kp",
        "Proportional gain of the thruster pitch-hold loop (used when thruster_enabled = 1)",
        |p| p.plant.thruster.kp
    ),
    param!(
        "thruster_kd",
        "N.m.s/rad",
        "thruster.kd",
        "Derivative gain of the thruster pitch-hold loop",
        |p| p.plant.thruster.kd
    ),
    param!(
        "thruster_max_moment",
        "N.m",
        "thruster.max_moment",
        "Saturation of the thruster loop's pitch moment",
        |p| p.plant.thruster.max_moment
    ),
    param!(
        "thruster_setpoint",
        "rad",
        "thruster.setpoint",
        "Pitch setpoint of the thruster loop, positive nose-up",
        |p| p.plant.thruster.setpoint
    ),
    param!(
        "internal_step",
        "s",
        "internal_step",
        "Longest internal RK4 step: a communication step is cut into equal sub-steps no longer than this, at most 100000 of them per fmi2DoStep",
        |p| p.plant.internal_step
    ),
    param!(
        "q_init_1",
        "rad",
        "q_init[0]",
        "Initial angle of joint 1 (zero hanging down, positive swinging forward); the plant starts at rest in its static equilibrium for the initial joints",
        |p| p.q_init[0]
    ),
    param!(
        "q_init_2",
        "rad",
        "q_init[1]",
        "Initial angle of joint 2, relative to link 1",
        |p| p.q_init[1]
    ),
    param!(
        "q_init_3",
        "rad",
        "q_init[2]",
        "Initial angle of joint 3, relative to link 2",
        |p| p.q_init[2]
    ),
    LINK_ADDED_MASS_TRANSVERSE[0],
    LINK_ADDED_MASS_TRANSVERSE[1],
    LINK_ADDED_MASS_TRANSVERSE[2],
    LINK_ADDED_MASS_AXIAL[0],
    LINK_ADDED_MASS_AXIAL[1],
    LINK_ADDED_MASS_AXIAL[2],
    LINK_ADDED_INERTIA[0],
    LINK_ADDED_INERTIA[1],
    LINK_ADDED_INERTIA[2],
    LINK_DRAG_LINEAR[0],
    LINK_DRAG_LINEAR[1],
    LINK_DRAG_LINEAR[2],
    LINK_DRAG_QUADRATIC[0],
    LINK_DRAG_QUADRATIC[1],
    LINK_DRAG_QUADRATIC[2],
    LINK_DRAG_ROTATIONAL[0],
    LINK_DRAG_ROTATIONAL[1],
    LINK_DRAG_ROTATIONAL[2],
];

/// One Integer parameter: an accessor pair into [`Parameters`]; `set` refuses a value outside
/// `min..=max` by returning false.
pub struct IntParam {
    pub name: &'static str,
    /// The field path, as the plant's validation names it.
    pub path: &'static str,
    pub description: &'static str,
    pub min: i32,
    pub max: i32,
    pub get: fn(&Parameters) -> i32,
    pub set: fn(&mut Parameters, i32),
}

impl IntParam {
    /// Sets `v` if it is within `min..=max`.
    pub fn try_set(&self, p: &mut Parameters, v: i32) -> bool {
        if (self.min..=self.max).contains(&v) {
            (self.set)(p, v);
            true
        } else {
            false
        }
    }
}

/// Every Integer parameter, in value-reference order.
pub const INT_PARAMS: &[IntParam] = &[
    IntParam {
        name: "quantise",
        path: "servos[0].quantise",
        description: "Servo encoders: 1 = the measured joints q_i are quantised to ticks_per_turn (default), 0 = exact",
        min: 0,
        max: 1,
        get: |p| i32::from(p.plant.servos[0].quantise),
        set: |p, v| {
            for s in &mut p.plant.servos {
                s.quantise = v != 0;
            }
        },
    },
    IntParam {
        name: "ticks_per_turn",
        path: "servos[0].ticks_per_turn",
        description: "Encoder resolution of every servo, ticks per turn (default 4096: Dynamixel X and MX series)",
        min: 1,
        max: i32::MAX,
        get: |p| p.plant.servos[0].ticks_per_turn as i32,
        set: |p, v| {
            for s in &mut p.plant.servos {
                s.ticks_per_turn = v as u32;
            }
        },
    },
    IntParam {
        name: "thruster_enabled",
        path: "thruster.enabled",
        description: "Thruster pitch-hold loop (a saturated PD moment on the true pitch): 0 = off (default), 1 = on",
        min: 0,
        max: 1,
        get: |p| i32::from(p.plant.thruster.enabled),
        set: |p, v| p.plant.thruster.enabled = v != 0,
    },
    IntParam {
        name: "imu_seed",
        path: "imu.seed",
        description: "Seed of the IMU's noise generator (the same seed gives the same noise on every machine)",
        min: 0,
        max: i32::MAX,
        get: |p| p.plant.imu.seed as i32,
        set: |p, v| p.plant.imu.seed = v as u64,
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

/// The FMU parameter that sets a plant field path (for error messages in FMI terms). The Integer
/// servo parameters set every servo: `servos[2].ticks_per_turn` is `ticks_per_turn`.
pub fn parameter_for_path(path: &str) -> Option<&'static str> {
    if let Some(p) = PARAMS.iter().find(|p| p.path == path) {
        return Some(p.name);
    }
    let servo_field = path
        .strip_prefix("servos[")
        .and_then(|rest| rest.split_once("]."))
        .map(|(_, field)| field);
    INT_PARAMS
        .iter()
        .find(|p| {
            p.path == path
                || servo_field.is_some_and(|f| p.path.strip_prefix("servos[0].") == Some(f))
        })
        .map(|p| p.name)
}

/// Every unit the variables use, with SI base-unit exponents (kg, m, s, rad).
pub fn units() -> Vec<Unit> {
    vec![
        Unit::mechanical("1", 0, 0, 0, 0),
        Unit::mechanical("rad", 0, 0, 0, 1),
        Unit::mechanical("rad/s", 0, 0, -1, 1),
        Unit::mechanical("rad/s2", 0, 0, -2, 1),
        Unit::mechanical("m", 0, 1, 0, 0),
        Unit::mechanical("m2", 0, 2, 0, 0),
        Unit::mechanical("m3", 0, 3, 0, 0),
        Unit::mechanical("s", 0, 0, 1, 0),
        Unit::mechanical("m/s2", 0, 1, -2, 0),
        Unit::mechanical("kg", 1, 0, 0, 0),
        Unit::mechanical("kg/m3", 1, -3, 0, 0),
        Unit::mechanical("kg.m2", 1, 2, 0, 0),
        Unit::mechanical("N.m", 1, 2, -2, 0),
        Unit::mechanical("N.m/rad", 1, 2, -2, -1),
        Unit::mechanical("N.m.s/rad", 1, 2, -1, -1),
        Unit::mechanical("N.m.s2/rad2", 1, 2, 0, -2),
        Unit::mechanical("N.s/m", 1, 0, -1, 0),
        Unit::mechanical("N.s2/m2", 1, -1, 0, 0),
    ]
}

/// The variable table, with start values from `defaults` (the plant crate's defaults).
pub fn variables(defaults: &Parameters) -> Vec<Variable> {
    let mut v = Vec::new();
    let cmd_desc = [
        "Servo position command of joint 1 (zero hanging down, positive swinging forward); until it is set, the servo holds q_init_1",
        "Servo position command of joint 2, relative to link 1; until it is set, the servo holds q_init_2",
        "Servo position command of joint 3, relative to link 2; until it is set, the servo holds q_init_3",
    ];
    for i in 0..N_JOINTS {
        v.push(Variable::real_input(
            ["q_cmd_1", "q_cmd_2", "q_cmd_3"][i],
            VR_Q_CMD[i],
            "rad",
            defaults.q_init[i],
            cmd_desc[i],
        ));
    }
    for i in 0..N_JOINTS {
        v.push(Variable::real_input(
            ["qd_cmd_1", "qd_cmd_2", "qd_cmd_3"][i],
            VR_QD_CMD[i],
            "rad/s",
            0.0,
            [
                "Servo velocity command of joint 1, fed forward with the share servo_velocity_feedforward_1 (ignored at its default 0)",
                "Servo velocity command of joint 2, fed forward with the share servo_velocity_feedforward_2 (ignored at its default 0)",
                "Servo velocity command of joint 3, fed forward with the share servo_velocity_feedforward_3 (ignored at its default 0)",
            ][i],
        ));
    }
    let out = |name, vr, unit, desc| Variable::real_output(name, vr, unit, desc);
    for i in 0..N_JOINTS {
        v.push(out(
            ["q_1", "q_2", "q_3"][i],
            VR_Q[i],
            "rad",
            [
                "Measured angle of joint 1 (servo encoder, quantised unless quantise = 0)",
                "Measured angle of joint 2, relative to link 1 (servo encoder, quantised unless quantise = 0)",
                "Measured angle of joint 3, relative to link 2 (servo encoder, quantised unless quantise = 0)",
            ][i],
        ));
    }
    for i in 0..N_JOINTS {
        v.push(out(
            ["qd_1", "qd_2", "qd_3"][i],
            VR_QD[i],
            "rad/s",
            [
                "Rate of joint 1 (not quantised)",
                "Rate of joint 2 (not quantised)",
                "Rate of joint 3 (not quantised)",
            ][i],
        ));
    }
    v.push(out(
        "pitch",
        VR_PITCH,
        "rad",
        "IMU pitch of the floater, positive nose-up, with the IMU's bias and noise if configured",
    ));
    v.push(out(
        "pitch_rate",
        VR_PITCH_RATE,
        "rad/s",
        "IMU pitch rate of the floater, positive nose-up, with the IMU's bias and noise if configured",
    ));
    v.push(out(
        "surge_x",
        VR_SURGE_X,
        "m",
        "Surge of the floater's CG, fixed earth frame (x forward; 0 at the start)",
    ));
    v.push(out(
        "heave_z",
        VR_HEAVE_Z,
        "m",
        "Heave of the floater's CG, fixed earth frame (z down; 0 at the design waterline)",
    ));
    v.push(out(
        "ee_x_earth",
        VR_EE_X_EARTH,
        "m",
        "EE x, absolute in the fixed earth frame (subtract surge_x for the controller's earth frame at the floater's CG)",
    ));
    v.push(out(
        "ee_z_earth",
        VR_EE_Z_EARTH,
        "m",
        "EE z (down), absolute in the fixed earth frame (subtract heave_z for the controller's earth frame at the floater's CG)",
    ));
    v.push(out(
        "manipulator_pitch_moment",
        VR_MANIPULATOR_PITCH_MOMENT,
        "N.m",
        "Pitch moment of the arm on the floater about the vehicle's CoG (the reaction at the mount of joint 1's force and servo torque)",
    ));
    v.push(out(
        "thruster_pitch_moment",
        VR_THRUSTER_PITCH_MOMENT,
        "N.m",
        "Pitch moment of the thruster pitch-hold loop (0 when thruster_enabled = 0)",
    ));
    v.push(out(
        "x_zmp",
        VR_X_ZMP,
        "m",
        "Quasi-static ZMP of the measured joints q_i at the IMU pitch, earth-frame x from the floater's CG, floater mass included: the controller's x_zmp_meas for the same readings only when its floater and link masses are the plant's (x_zmp_true is the truth)",
    ));
    v.push(out(
        "pitch_true",
        VR_PITCH_TRUE,
        "rad",
        "True pitch of the floater, positive nose-up (pitch without the IMU's bias and noise)",
    ));
    v.push(out(
        "x_zmp_true",
        VR_X_ZMP_TRUE,
        "m",
        "Quasi-static ZMP of the true joint angles at the true pitch (x_zmp without quantisation and IMU errors)",
    ));
    for i in 0..N_JOINTS {
        v.push(out(
            ["tau_1", "tau_2", "tau_3"][i],
            VR_TAU[i],
            "N.m",
            [
                "Torque servo 1 applies to link 1, positive towards increasing q_1 (eq. P15 of docs/plant.md)",
                "Torque servo 2 applies to link 2, positive towards increasing q_2 (eq. P15 of docs/plant.md)",
                "Torque servo 3 applies to link 3, positive towards increasing q_3 (eq. P15 of docs/plant.md)",
            ][i],
        ));
    }

    for (i, p) in INT_PARAMS.iter().enumerate() {
        v.push(Variable::integer_parameter(
            p.name,
            i as u32,
            (p.get)(defaults),
            p.min,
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
