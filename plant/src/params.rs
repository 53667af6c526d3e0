//! The plant's parameters, with serde and a [`PlantParams::validate`] whose error names the field.
//!
//! Every field has a default. Where the paper's Table 1 gives a value (floater 1 x 0.2 x 0.3 m and
//! 5 kg; links 0.3 / 0.2 / 0.18 m and 3 / 2 / 2 kg) the default is that value; the hydrostatic
//! defaults are calibrated to the paper's Section V.2 experiment (`docs/plant.md`, "Calibration");
//! the rest are documented estimates. Units are SI: metres, kilograms, seconds, radians. Unknown
//! keys are refused by serde (`deny_unknown_fields`).

use serde::{Deserialize, Serialize};

use crate::PlantError;

/// Number of joints (and links) of the arm.
pub const N_JOINTS: usize = 3;

/// Three values for the floater's degrees of freedom, in the body frame: surge (body x), heave
/// (body z) and pitch (about body y).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Dof3 {
    /// Surge, along body x.
    pub surge: f64,
    /// Heave, along body z (down).
    pub heave: f64,
    /// Pitch, about body y.
    pub pitch: f64,
}

/// The floater (the vehicle body). Its centre of gravity is the body-frame origin.
///
/// Hydrostatics (`docs/plant.md`, eqs. (P8)-(P10)): the floater's displacement `V` gives an
/// upward force `rho g V` whose line of action passes through the body-fixed metacentre
/// `(buoyancy_x, buoyancy_z - metacentric_radius)`; a surface-piercing hull adds the waterplane's
/// heave stiffness `rho g A_wp` on the draft change at the centre of buoyancy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FloaterParams {
    /// Length along body x \[m\] (Table 1: 1 m).
    pub length: f64,
    /// Height along body z \[m\] (Table 1: 0.2 m).
    pub height: f64,
    /// Width along body y \[m\] (Table 1: 0.3 m).
    pub width: f64,
    /// Mass \[kg\] (Table 1: 5 kg).
    pub mass: f64,
    /// Pitch inertia about the CG \[kg m^2\]. `None`: a uniform box, `m (L^2 + H^2) / 12`
    /// (0.4333 kg m^2 with the defaults).
    pub inertia: Option<f64>,
    /// Displaced volume at the design waterline (heave z = 0, level) \[m^3\]. Default 8.5e-3:
    /// with the links' 3.5 l the system's 12 kg float at z = 0 in fresh water.
    pub displacement: f64,
    /// Body x of the centre of buoyancy at the design waterline \[m\]: the trim. Default
    /// -0.077647 (= 0.5 * 12 * -0.110 / 8.5): the floater floats level with the system's
    /// quasi-static ZMP at -110 mm (the paper's Section V.2 start). The Section IV trim, level
    /// at x_zmp = 0, is 0 ([`PlantParams::section_iv`]).
    pub buoyancy_x: f64,
    /// Body z of the centre of buoyancy at the design waterline \[m\] (positive: below the CG).
    /// Default 0.06824: half the 63.5 mm draft of the equivalent hull above its keel, the keel
    /// 0.1 m below the CG (`docs/plant.md`).
    pub buoyancy_z: f64,
    /// Longitudinal metacentric radius `BM = I_wp / V` \[m\] (0 for a fully submerged floater).
    /// Default 0.26094: with `buoyancy_z` it puts the metacentre `GM = BM - buoyancy_z` =
    /// 0.19270 m above the CG, calibrated so that x_zmp = -10 mm holds the floater at -20 deg.
    pub metacentric_radius: f64,
    /// Waterplane area `A_wp` \[m^2\]: heave stiffness `rho g A_wp` (0 for a fully submerged
    /// floater). Default 0.1338 (the equivalent hull's 0.446 m x 0.3 m waterplane).
    pub waterplane_area: f64,
    /// Added mass in surge and heave \[kg\] and added inertia in pitch \[kg m^2\], diagonal in the
    /// body frame, at the CG. Defaults 1 kg, 10 kg, 0.5 kg m^2: estimates for the equivalent
    /// hull (strip theory, `docs/plant.md`); no measured values exist.
    pub added_mass: Dof3,
    /// Linear damping, body frame: surge, heave \[N s/m\], pitch \[N m s/rad\].
    /// Defaults 5, 20, 10 (estimates).
    pub linear_damping: Dof3,
    /// Quadratic damping, body frame: surge, heave \[N s^2/m^2\], pitch \[N m s^2/rad^2\].
    /// Defaults 20, 50, 5 (estimates: `0.5 rho C_d A` with C_d ~ 1 on the hull's faces).
    pub quadratic_damping: Dof3,
}

impl Default for FloaterParams {
    fn default() -> Self {
        FloaterParams {
            length: 1.0,
            height: 0.2,
            width: 0.3,
            mass: 5.0,
            inertia: None,
            displacement: 8.5e-3,
            buoyancy_x: SECTION_V2_BUOYANCY_X,
            buoyancy_z: 0.06824,
            metacentric_radius: 0.26094,
            waterplane_area: 0.1338,
            added_mass: Dof3 {
                surge: 1.0,
                heave: 10.0,
                pitch: 0.5,
            },
            linear_damping: Dof3 {
                surge: 5.0,
                heave: 20.0,
                pitch: 10.0,
            },
            quadratic_damping: Dof3 {
                surge: 20.0,
                heave: 50.0,
                pitch: 5.0,
            },
        }
    }
}

/// The trim of the paper's Section V.2 experiment: level at x_zmp = -110 mm, `buoyancy_x` \[m\].
pub const SECTION_V2_BUOYANCY_X: f64 = -0.077647;

impl FloaterParams {
    /// Pitch inertia with the uniform-box default applied \[kg m^2\].
    pub fn pitch_inertia(&self) -> f64 {
        self.inertia
            .unwrap_or(self.mass * (self.length.powi(2) + self.height.powi(2)) / 12.0)
    }

    /// Metacentric height `GM = BM - z_b`: the metacentre's height above the CG \[m\].
    pub fn metacentric_height(&self) -> f64 {
        self.metacentric_radius - self.buoyancy_z
    }
}

/// Where joint 1 sits on the floater, body frame (x forward, z down) \[m\].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MountParams {
    /// Body x of joint 1 \[m\]. Default 0: under the CG.
    pub x: f64,
    /// Body z of joint 1 \[m\]. Default 0.1: the bottom face of the 0.2 m high floater.
    pub z: f64,
}

impl Default for MountParams {
    fn default() -> Self {
        MountParams { x: 0.0, z: 0.1 }
    }
}

/// One link (joint i drives link i): rigid body, hydrostatics and optional hydrodynamics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkParams {
    /// Joint axis to the next joint axis (to the EE for the last link) \[m\].
    pub length: f64,
    /// Mass \[kg\].
    pub mass: f64,
    /// Centre of mass, distance from the proximal joint along the link \[m\]. `None`: half the
    /// length (a uniform rod, as in `uvms_zmp`).
    pub com: Option<f64>,
    /// Inertia about the centre of mass, axis y \[kg m^2\]. `None`: uniform rod, `m l^2 / 12`.
    pub inertia: Option<f64>,
    /// Displaced volume \[m^3\]. Defaults 1.5e-3, 1e-3, 1e-3: the links at 2000 kg/m^3 (servo
    /// housings and aluminium), so each link's weight in water is half its weight in air.
    pub volume: f64,
    /// Centre of buoyancy, distance from the proximal joint along the link \[m\]. `None`: half
    /// the length (the centroid of a link of uniform section).
    pub cob: Option<f64>,
    /// Added mass across the link, in the plane (link-frame x) \[kg\], at the centre of mass.
    /// Default 0 (a 70 mm cylinder of 0.3 m would have about 1.2 kg).
    pub added_mass_transverse: f64,
    /// Added mass along the link \[kg\], at the centre of mass. Default 0.
    pub added_mass_axial: f64,
    /// Added inertia about the centre of mass \[kg m^2\]. Default 0.
    pub added_inertia: f64,
    /// Linear drag on the transverse velocity, spread evenly along the link \[N s/m\]: a
    /// translating link gets this times its speed. Default 0.
    pub drag_linear: f64,
    /// Quadratic drag on the transverse velocity, spread evenly along the link and integrated
    /// (`dynamics::link_drag`) \[N s^2/m^2\]. Default 0
    /// (`0.5 rho C_d d l`: about 12 for a 70 mm x 0.3 m cylinder).
    pub drag_quadratic: f64,
    /// Linear drag on the link's absolute angular velocity \[N m s/rad\]. Default 0.
    pub drag_rotational: f64,
}

impl LinkParams {
    /// A link of Table 1's `length` and `mass` with the default hydrostatics (2000 kg/m^3).
    pub fn table_1(length: f64, mass: f64) -> Self {
        LinkParams {
            length,
            mass,
            com: None,
            inertia: None,
            volume: mass / DEFAULT_LINK_DENSITY,
            cob: None,
            added_mass_transverse: 0.0,
            added_mass_axial: 0.0,
            added_inertia: 0.0,
            drag_linear: 0.0,
            drag_quadratic: 0.0,
            drag_rotational: 0.0,
        }
    }

    /// Centre-of-mass distance with the uniform-rod default applied \[m\].
    pub fn com_distance(&self) -> f64 {
        self.com.unwrap_or(0.5 * self.length)
    }

    /// Inertia about the centre of mass with the uniform-rod default applied \[kg m^2\].
    pub fn com_inertia(&self) -> f64 {
        self.inertia
            .unwrap_or(self.mass * self.length * self.length / 12.0)
    }

    /// Centre-of-buoyancy distance with the default applied \[m\].
    pub fn cob_distance(&self) -> f64 {
        self.cob.unwrap_or(0.5 * self.length)
    }
}

/// The density the default link volumes assume \[kg/m^3\].
pub const DEFAULT_LINK_DENSITY: f64 = 2000.0;

impl Default for LinkParams {
    fn default() -> Self {
        LinkParams::table_1(0.2, 2.0)
    }
}

/// A payload lumped at the end-effector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct PayloadParams {
    /// Mass \[kg\]. Default 0.
    pub mass: f64,
    /// Inertia about its centre, axis y \[kg m^2\]. Default 0.
    pub inertia: f64,
    /// Displaced volume \[m^3\], its buoyancy acting at the EE. Default 0.
    pub volume: f64,
}

/// A position-controlled servo (Dynamixel-like) driving one joint (`docs/plant.md`, (P13)).
///
/// The joint follows the command with a second-order response of natural frequency
/// `natural_frequency` and damping ratio `damping_ratio`, its speed within `velocity_limit` and
/// its acceleration within `acceleration_limit` (braking planned so a large step does not
/// overshoot). The motion is prescribed: the servo is assumed strong enough, and the torque it
/// needs is an output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServoParams {
    /// Natural frequency of the position loop \[rad/s\]. Default 20 (a 3 Hz loop).
    pub natural_frequency: f64,
    /// Damping ratio \[1\]. Default 1 (critically damped: no overshoot).
    pub damping_ratio: f64,
    /// Speed limit \[rad/s\]. Default 4 (a Dynamixel XM430-W350 under load: about 40 rpm).
    pub velocity_limit: f64,
    /// Acceleration limit \[rad/s^2\]. Default 20.
    pub acceleration_limit: f64,
    /// Share of the commanded velocity fed forward, in \[0, 1\]. Default 0 (Dynamixel's
    /// default velocity feed-forward gain).
    pub velocity_feedforward: f64,
    /// Report the measured position quantised to `ticks_per_turn`. Default true.
    pub quantise: bool,
    /// Encoder resolution \[ticks per turn\]. Default 4096 (Dynamixel X and MX series).
    pub ticks_per_turn: u32,
}

impl Default for ServoParams {
    fn default() -> Self {
        ServoParams {
            natural_frequency: 20.0,
            damping_ratio: 1.0,
            velocity_limit: 4.0,
            acceleration_limit: 20.0,
            velocity_feedforward: 0.0,
            quantise: true,
            ticks_per_turn: 4096,
        }
    }
}

/// The IMU's pitch and pitch-rate outputs: truth plus a constant bias plus white Gaussian noise,
/// from a seeded generator. Off (all zero) by default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuParams {
    /// Standard deviation of the pitch noise, per output sample \[rad\]. Default 0.
    pub pitch_noise_std: f64,
    /// Standard deviation of the pitch-rate noise, per output sample \[rad/s\]. Default 0.
    pub rate_noise_std: f64,
    /// Fixed pitch bias \[rad\]. Default 0.
    pub pitch_bias: f64,
    /// Fixed pitch-rate bias \[rad/s\]. Default 0.
    pub rate_bias: f64,
    /// Standard deviation of a random turn-on pitch bias, drawn once from the seed \[rad\].
    pub pitch_bias_std: f64,
    /// Standard deviation of a random turn-on rate bias, drawn once from the seed \[rad/s\].
    pub rate_bias_std: f64,
    /// Seed of the noise generator. Default 1.
    pub seed: u64,
}

impl Default for ImuParams {
    fn default() -> Self {
        ImuParams {
            pitch_noise_std: 0.0,
            rate_noise_std: 0.0,
            pitch_bias: 0.0,
            rate_bias: 0.0,
            pitch_bias_std: 0.0,
            rate_bias_std: 0.0,
            seed: 1,
        }
    }
}

/// An optional thruster pitch-hold loop: a PD moment on the true pitch, saturated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ThrusterParams {
    /// Whether the loop runs. Default false.
    pub enabled: bool,
    /// Proportional gain \[N m/rad\]. Default 20.
    pub kp: f64,
    /// Derivative gain \[N m s/rad\]. Default 5.
    pub kd: f64,
    /// Saturation of the moment \[N m\]. Default 5.
    pub max_moment: f64,
    /// Pitch setpoint \[rad\]. Default 0 (level).
    pub setpoint: f64,
}

impl Default for ThrusterParams {
    fn default() -> Self {
        ThrusterParams {
            enabled: false,
            kp: 20.0,
            kd: 5.0,
            max_moment: 5.0,
            setpoint: 0.0,
        }
    }
}

/// All parameters of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantParams {
    /// Gravitational acceleration \[m/s^2\]. Default 9.81. Zero switches off weight and every
    /// hydrostatic force at once (buoyancy is `rho g V`).
    pub gravity: f64,
    /// Water density \[kg/m^3\]. Default 1000 (a fresh-water tank).
    pub water_density: f64,
    /// The floater.
    pub floater: FloaterParams,
    /// Joint 1 on the floater.
    pub mount: MountParams,
    /// The links, from the floater outwards (Table 1: 0.3 / 0.2 / 0.18 m, 3 / 2 / 2 kg).
    pub links: [LinkParams; N_JOINTS],
    /// The EE payload.
    pub payload: PayloadParams,
    /// One servo per joint.
    pub servos: [ServoParams; N_JOINTS],
    /// The IMU.
    pub imu: ImuParams,
    /// The thruster pitch-hold loop.
    pub thruster: ThrusterParams,
    /// Longest internal integration step \[s\]. Default 1e-3; a step is cut into equal sub-steps
    /// no longer than this.
    pub internal_step: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        PlantParams {
            gravity: 9.81,
            water_density: 1000.0,
            floater: FloaterParams::default(),
            mount: MountParams::default(),
            links: [
                LinkParams::table_1(0.3, 3.0),
                LinkParams::table_1(0.2, 2.0),
                LinkParams::table_1(0.18, 2.0),
            ],
            payload: PayloadParams::default(),
            servos: [ServoParams::default(); N_JOINTS],
            imu: ImuParams::default(),
            thruster: ThrusterParams::default(),
            internal_step: 1e-3,
        }
    }
}

impl PlantParams {
    /// The defaults, trimmed for the paper's Section V.2 experiment: level at x_zmp = -110 mm,
    /// -20 deg at x_zmp = -10 mm (the same as [`PlantParams::default`]).
    pub fn section_v2() -> Self {
        PlantParams::default()
    }

    /// The defaults with the Section IV trim: the centre of buoyancy above the CG
    /// (`buoyancy_x = 0`), so the floater floats level with the quasi-static ZMP at 0 (with links
    /// of one density and no payload, for any arm configuration: `docs/plant.md`).
    pub fn section_iv() -> Self {
        let mut p = PlantParams::default();
        p.floater.buoyancy_x = 0.0;
        p
    }

    /// Total mass in air: floater, links and payload \[kg\].
    pub fn total_mass(&self) -> f64 {
        self.floater.mass + self.links.iter().map(|l| l.mass).sum::<f64>() + self.payload.mass
    }

    /// Total displaced volume at the design waterline \[m^3\].
    pub fn total_volume(&self) -> f64 {
        self.floater.displacement
            + self.links.iter().map(|l| l.volume).sum::<f64>()
            + self.payload.volume
    }

    /// Checks every value; the error names the first field at fault (`links[1].mass`).
    pub fn validate(&self) -> Result<(), PlantError> {
        non_negative("gravity", self.gravity)?;
        positive("water_density", self.water_density)?;
        let f = &self.floater;
        positive("floater.length", f.length)?;
        positive("floater.height", f.height)?;
        positive("floater.width", f.width)?;
        positive("floater.mass", f.mass)?;
        if let Some(i) = f.inertia {
            positive("floater.inertia", i)?;
        }
        non_negative("floater.displacement", f.displacement)?;
        finite("floater.buoyancy_x", f.buoyancy_x)?;
        finite("floater.buoyancy_z", f.buoyancy_z)?;
        non_negative("floater.metacentric_radius", f.metacentric_radius)?;
        non_negative("floater.waterplane_area", f.waterplane_area)?;
        dof3("floater.added_mass", &f.added_mass)?;
        dof3("floater.linear_damping", &f.linear_damping)?;
        dof3("floater.quadratic_damping", &f.quadratic_damping)?;
        finite("mount.x", self.mount.x)?;
        finite("mount.z", self.mount.z)?;
        for (i, l) in self.links.iter().enumerate() {
            let name = |field: &str| format!("links[{i}].{field}");
            positive(&name("length"), l.length)?;
            positive(&name("mass"), l.mass)?;
            if let Some(c) = l.com {
                finite(&name("com"), c)?;
            }
            if let Some(v) = l.inertia {
                non_negative(&name("inertia"), v)?;
            }
            non_negative(&name("volume"), l.volume)?;
            if let Some(c) = l.cob {
                finite(&name("cob"), c)?;
            }
            non_negative(&name("added_mass_transverse"), l.added_mass_transverse)?;
            non_negative(&name("added_mass_axial"), l.added_mass_axial)?;
            non_negative(&name("added_inertia"), l.added_inertia)?;
            non_negative(&name("drag_linear"), l.drag_linear)?;
            non_negative(&name("drag_quadratic"), l.drag_quadratic)?;
            non_negative(&name("drag_rotational"), l.drag_rotational)?;
        }
        non_negative("payload.mass", self.payload.mass)?;
        non_negative("payload.inertia", self.payload.inertia)?;
        non_negative("payload.volume", self.payload.volume)?;
        for (i, s) in self.servos.iter().enumerate() {
            let name = |field: &str| format!("servos[{i}].{field}");
            positive(&name("natural_frequency"), s.natural_frequency)?;
            positive(&name("damping_ratio"), s.damping_ratio)?;
            positive(&name("velocity_limit"), s.velocity_limit)?;
            positive(&name("acceleration_limit"), s.acceleration_limit)?;
            non_negative(&name("velocity_feedforward"), s.velocity_feedforward)?;
            if s.velocity_feedforward > 1.0 {
                return Err(PlantError::invalid(
                    name("velocity_feedforward"),
                    format!("must be at most 1, got {}", s.velocity_feedforward),
                ));
            }
            if s.ticks_per_turn == 0 {
                return Err(PlantError::invalid(
                    name("ticks_per_turn"),
                    "must be positive",
                ));
            }
        }
        let m = &self.imu;
        non_negative("imu.pitch_noise_std", m.pitch_noise_std)?;
        non_negative("imu.rate_noise_std", m.rate_noise_std)?;
        finite("imu.pitch_bias", m.pitch_bias)?;
        finite("imu.rate_bias", m.rate_bias)?;
        non_negative("imu.pitch_bias_std", m.pitch_bias_std)?;
        non_negative("imu.rate_bias_std", m.rate_bias_std)?;
        let t = &self.thruster;
        non_negative("thruster.kp", t.kp)?;
        non_negative("thruster.kd", t.kd)?;
        non_negative("thruster.max_moment", t.max_moment)?;
        finite("thruster.setpoint", t.setpoint)?;
        positive("internal_step", self.internal_step)?;
        Ok(())
    }
}

fn dof3(field: &str, v: &Dof3) -> Result<(), PlantError> {
    non_negative(&format!("{field}.surge"), v.surge)?;
    non_negative(&format!("{field}.heave"), v.heave)?;
    non_negative(&format!("{field}.pitch"), v.pitch)
}

fn finite(field: &str, v: f64) -> Result<(), PlantError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(PlantError::invalid(
            field,
            format!("must be finite, got {v}"),
        ))
    }
}

fn positive(field: &str, v: f64) -> Result<(), PlantError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(PlantError::invalid(
            field,
            format!("must be positive, got {v}"),
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), PlantError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(PlantError::invalid(
            field,
            format!("must not be negative, got {v}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::de::value::{Error as DeError, MapDeserializer};

    fn field_of(p: &PlantParams) -> String {
        match p.validate() {
            Err(PlantError::Invalid { field, .. }) => field,
            other => panic!("expected an Invalid error, got {other:?}"),
        }
    }

    #[test]
    fn defaults_are_table_1_and_valid() {
        let p = PlantParams::default();
        p.validate().unwrap();
        assert_eq!(
            (p.floater.length, p.floater.height, p.floater.width),
            (1.0, 0.2, 0.3)
        );
        assert_eq!(p.floater.mass, 5.0);
        assert_eq!(p.links.each_ref().map(|l| l.length), [0.3, 0.2, 0.18]);
        assert_eq!(p.links.each_ref().map(|l| l.mass), [3.0, 2.0, 2.0]);
        assert_eq!((p.mount.x, p.mount.z), (0.0, 0.1));
        assert!((p.floater.pitch_inertia() - 5.0 * 1.04 / 12.0).abs() < 1e-15);
        // The system floats at the design waterline: buoyancy = weight.
        let excess = p.water_density * p.total_volume() - p.total_mass();
        assert!(excess.abs() < 1e-12, "{excess}");
        PlantParams::section_iv().validate().unwrap();
        assert_eq!(PlantParams::section_iv().floater.buoyancy_x, 0.0);
    }

    #[test]
    fn bad_values_name_the_field() {
        let mut p = PlantParams::default();
        p.links[1].mass = -2.0;
        assert_eq!(field_of(&p), "links[1].mass");
        let mut p = PlantParams::default();
        p.floater.quadratic_damping.heave = f64::NAN;
        assert_eq!(field_of(&p), "floater.quadratic_damping.heave");
        let mut p = PlantParams::default();
        p.servos[2].velocity_feedforward = 1.5;
        assert_eq!(field_of(&p), "servos[2].velocity_feedforward");
        let mut p = PlantParams::default();
        p.servos[0].ticks_per_turn = 0;
        assert_eq!(field_of(&p), "servos[0].ticks_per_turn");
        let p = PlantParams {
            internal_step: 0.0,
            ..PlantParams::default()
        };
        assert_eq!(field_of(&p), "internal_step");
        let p = PlantParams {
            gravity: -1.0,
            ..PlantParams::default()
        };
        assert_eq!(field_of(&p), "gravity");
        let mut p = PlantParams::default();
        p.imu.rate_noise_std = f64::INFINITY;
        assert_eq!(field_of(&p), "imu.rate_noise_std");
    }

    #[test]
    fn unknown_keys_are_refused_with_their_name() {
        let map = vec![("gravity", 9.81), ("colour", 3.0)];
        let err = PlantParams::deserialize(MapDeserializer::<_, DeError>::new(map.into_iter()))
            .unwrap_err();
        assert!(err.to_string().contains("colour"), "{err}");
        let map = vec![("mas", 5.0)];
        let err = FloaterParams::deserialize(MapDeserializer::<_, DeError>::new(map.into_iter()))
            .unwrap_err();
        assert!(err.to_string().contains("mas"), "{err}");
        // A partial map keeps the defaults for the rest.
        let map = vec![("gravity", 0.0)];
        let p: PlantParams =
            PlantParams::deserialize(MapDeserializer::<_, DeError>::new(map.into_iter())).unwrap();
        assert_eq!(p.gravity, 0.0);
        assert_eq!(p.floater, FloaterParams::default());
    }
}
