//! The zero moment point, eqs. (10)-(12), and its quasi-static reduction.
//!
//! Frame: axes of the earth frame (x forward, y starboard, z down, gravity `+g` along z), origin at
//! the floater's centre of gravity, so `x_zmp` is measured from the vehicle's CG. The ZMP is the
//! point of the plane `z = 0` about which the horizontal components of the moment of gravity,
//! external forces and inertial (d'Alembert) forces vanish. `docs/conventions.md` derives
//! eq. (11) from (10) in this z-down frame; the external moments `M_e` of (10), which the paper
//! drops from (11), are kept here.

use nalgebra::{Matrix3, Vector3};

/// The state of one rigid body for eq. (10): mass, centre-of-mass motion, rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// Mass m_i \[kg\].
    pub mass: f64,
    /// Centre of mass r_gi \[m\].
    pub pos: Vector3<f64>,
    /// Centre-of-mass acceleration a_gi \[m/s^2\].
    pub acc: Vector3<f64>,
    /// Inertia tensor about the centre of mass, in the frame's axes, I_i \[kg m^2\].
    pub inertia: Matrix3<f64>,
    /// Angular velocity omega_i \[rad/s\].
    pub omega: Vector3<f64>,
    /// Angular acceleration omega_dot_i \[rad/s^2\].
    pub omega_dot: Vector3<f64>,
}

impl BodyState {
    /// A body at rest: only its weight counts.
    pub fn at_rest(mass: f64, pos: Vector3<f64>) -> Self {
        BodyState {
            mass,
            pos,
            acc: Vector3::zeros(),
            inertia: Matrix3::zeros(),
            omega: Vector3::zeros(),
            omega_dot: Vector3::zeros(),
        }
    }

    /// `I omega_dot + omega x (I omega)`: the rate of change of the body's angular momentum.
    fn angular_momentum_rate(&self) -> Vector3<f64> {
        self.inertia * self.omega_dot + self.omega.cross(&(self.inertia * self.omega))
    }
}

/// An external force F_e,i acting at r_e,i, with an external moment M_e,i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExternalLoad {
    /// Point of application r_e \[m\].
    pub point: Vector3<f64>,
    /// Force F_e \[N\].
    pub force: Vector3<f64>,
    /// Moment M_e \[N m\].
    pub moment: Vector3<f64>,
}

/// Why a ZMP does not exist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ZmpError {
    /// The vertical load `sum (m_i g - m_i z''_gi + F_ez,i)` is (close to) zero: no point of the
    /// plane balances the moments (the system is in free fall or lifted off).
    NoVerticalLoad,
}

/// The ZMP `(x_zmp, y_zmp)` on the plane z = 0, eqs. (11) and (12).
pub fn zmp(bodies: &[BodyState], loads: &[ExternalLoad], g: f64) -> Result<[f64; 2], ZmpError> {
    let mut num_x = 0.0;
    let mut num_y = 0.0;
    let mut den = 0.0;
    let mut scale = 0.0;
    for b in bodies {
        let h = b.angular_momentum_rate();
        let vertical = b.mass * (g - b.acc.z);
        // eq. (11): m x'' z + m (g - z'') x + [I_yy w'_y + (I_xx - I_zz) w_x w_z]
        num_x += b.mass * b.acc.x * b.pos.z + vertical * b.pos.x + h.y;
        // eq. (12): m y'' z + m (g - z'') y - [I_xx w'_x + (I_zz - I_yy) w_z w_y]
        num_y += b.mass * b.acc.y * b.pos.z + vertical * b.pos.y - h.x;
        den += vertical;
        scale += (b.mass * g).abs() + (b.mass * b.acc.z).abs();
    }
    for l in loads {
        // (F_ez x_e - F_ex z_e) - M_ey, and (F_ez y_e - F_ey z_e) + M_ex
        num_x += l.force.z * l.point.x - l.force.x * l.point.z - l.moment.y;
        num_y += l.force.z * l.point.y - l.force.y * l.point.z + l.moment.x;
        den += l.force.z;
        scale += l.force.z.abs();
    }
    // NaN-safe: a NaN load also has no ZMP.
    let has_load = den.abs() > 1e-12 * scale.max(1e-300);
    if !has_load {
        return Err(ZmpError::NoVerticalLoad);
    }
    Ok([num_x / den, num_y / den])
}

/// The left-hand side of eq. (10) about a point `r` of the plane z = 0: the resultant moment of
/// gravity, external loads and inertial forces. Zero in x and y exactly at the ZMP.
pub fn moment_about(
    bodies: &[BodyState],
    loads: &[ExternalLoad],
    g: f64,
    r: &Vector3<f64>,
) -> Vector3<f64> {
    let gravity = Vector3::new(0.0, 0.0, g);
    let mut m = Vector3::zeros();
    for b in bodies {
        let d = b.pos - r;
        m += d.cross(&(gravity * b.mass));
        m -= d.cross(&(b.acc * b.mass));
        m -= b.angular_momentum_rate();
    }
    for l in loads {
        m += (l.point - r).cross(&l.force) + l.moment;
    }
    m
}

/// Quasi-static ZMP: with no accelerations and no external loads eq. (11) reduces to the x of the
/// whole system's centre of mass, `sum m_i x_gi / sum m_i`.
pub fn quasi_static_x(total_mass: f64, mass_moment_x: f64) -> f64 {
    mass_moment_x / total_mass
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn vec3() -> impl Strategy<Value = Vector3<f64>> {
        prop::array::uniform3(-1.0f64..1.0).prop_map(Vector3::from)
    }

    fn body() -> impl Strategy<Value = BodyState> {
        (
            0.1f64..5.0,
            vec3(),
            vec3(),
            prop::array::uniform3(0.0f64..0.5),
            vec3(),
            vec3(),
        )
            .prop_map(|(mass, pos, acc, inertia, omega, omega_dot)| BodyState {
                mass,
                pos,
                acc,
                inertia: Matrix3::from_diagonal(&Vector3::from(inertia)),
                omega: omega * 2.0,
                omega_dot: omega_dot * 5.0,
            })
    }

    fn load() -> impl Strategy<Value = ExternalLoad> {
        (vec3(), vec3(), vec3()).prop_map(|(point, force, moment)| ExternalLoad {
            point,
            force: force * 10.0,
            moment,
        })
    }

    proptest! {
        #[test]
        fn static_zmp_is_the_centre_of_mass(
            masses in prop::collection::vec(0.1f64..5.0, 1..6),
            positions in prop::collection::vec(vec3(), 6),
        ) {
            let bodies: Vec<BodyState> = masses.iter().zip(&positions)
                .map(|(&m, &p)| BodyState::at_rest(m, p)).collect();
            let [x, y] = zmp(&bodies, &[], 9.81).unwrap();
            let total: f64 = masses.iter().sum();
            let cx: f64 = bodies.iter().map(|b| b.mass * b.pos.x).sum::<f64>() / total;
            let cy: f64 = bodies.iter().map(|b| b.mass * b.pos.y).sum::<f64>() / total;
            prop_assert!((x - cx).abs() < 1e-12);
            prop_assert!((y - cy).abs() < 1e-12);
            prop_assert!((quasi_static_x(total, cx * total) - x).abs() < 1e-12);
        }

        #[test]
        fn moment_vanishes_about_the_zmp(
            bodies in prop::collection::vec(body(), 1..5),
            loads in prop::collection::vec(load(), 0..3),
        ) {
            let g = 9.81;
            if let Ok([x, y]) = zmp(&bodies, &loads, g) {
                let m = moment_about(&bodies, &loads, g, &Vector3::new(x, y, 0.0));
                // Relative to the size of the moments involved.
                let scale: f64 = bodies.iter().map(|b| b.mass * (g + b.acc.norm()) * (1.0 + b.pos.norm() + x.abs() + y.abs())).sum::<f64>()
                    + loads.iter().map(|l| l.force.norm() * (1.0 + l.point.norm() + x.abs() + y.abs()) + l.moment.norm()).sum::<f64>();
                prop_assert!(m.x.abs() <= 1e-9 * scale, "m = {m:?}");
                prop_assert!(m.y.abs() <= 1e-9 * scale, "m = {m:?}");
            }
        }
    }

    #[test]
    fn forward_acceleration_below_the_plane_moves_the_zmp_forward() {
        // A mass 1 m below the plane (z = +1, z down) accelerating forward: the inertial force
        // points aft at its centre; the ZMP moves forward (m x'' z / (m g) > 0).
        let mut b = BodyState::at_rest(1.0, Vector3::new(0.0, 0.0, 1.0));
        b.acc.x = 1.0;
        let [x, _] = zmp(&[b], &[], 10.0).unwrap();
        assert_relative_eq!(x, 0.1);
    }

    #[test]
    fn free_fall_has_no_zmp() {
        let mut b = BodyState::at_rest(1.0, Vector3::new(0.0, 0.0, 1.0));
        b.acc.z = 9.81;
        assert_eq!(zmp(&[b], &[], 9.81), Err(ZmpError::NoVerticalLoad));
    }
}
