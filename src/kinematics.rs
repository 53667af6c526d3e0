//! Kinematics of a planar chain of `N` revolute joints on a pitching floater (eqs. (1)-(3), (7)).
//!
//! The chain moves in the body x-z plane; every joint axis is parallel to body y. Points are
//! [`Vector2`]s holding `(x, z)`. Conventions (`docs/conventions.md`): x forward, z down, y to
//! starboard; a joint angle is a rotation about +y, zero when its link points straight down
//! (+z), positive swinging the link forward (+x). The absolute angle of link i is
//! `phi_i = q_1 + ... + q_i` and its direction is `u(phi) = (sin phi, cos phi)`.
//!
//! The earth frame used here has the same origin as the body frame (the floater's centre of
//! gravity) and is turned by the pitch `theta` (positive nose-up), so eq. (3) reduces to
//! `p_E = R(theta) p_b` with `R = [[cos, sin], [-sin, cos]]` on `(x, z)`.

use nalgebra::{SMatrix, SVector, Vector2};

use crate::config::{Config, ConfigError};
use crate::trig::sin_cos;

/// One link's geometry and mass, as the kinematics and the ZMP need them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// Joint-to-joint length \[m\].
    pub length: f64,
    /// Mass \[kg\].
    pub mass: f64,
    /// Distance of the centre of mass from the proximal joint \[m\].
    pub com: f64,
    /// Inertia about the centre of mass, y axis \[kg m^2\].
    pub inertia: f64,
}

/// A planar chain of `N` links mounted on the floater, with an optional EE payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain<const N: usize> {
    /// Body-frame position of joint 1 \[m\].
    pub mount: Vector2<f64>,
    /// The links, from the floater outwards.
    pub links: [Link; N],
    /// Payload mass lumped at the EE \[kg\].
    pub payload_mass: f64,
    /// Payload inertia about its centre, y axis \[kg m^2\].
    pub payload_inertia: f64,
}

/// Forward kinematics of one configuration, body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose<const N: usize> {
    /// Absolute link angles `phi_i` \[rad\].
    pub phi: [f64; N],
    /// `sin phi_i`.
    pub sin: [f64; N],
    /// `cos phi_i`.
    pub cos: [f64; N],
    /// Position of joint i (the proximal end of link i) \[m\].
    pub joints: [Vector2<f64>; N],
    /// Centre of mass of link i \[m\].
    pub coms: [Vector2<f64>; N],
    /// The end-effector (distal end of link N) \[m\].
    pub ee: Vector2<f64>,
}

impl<const N: usize> Pose<N> {
    /// The same pose in the earth frame (origin at the floater's CG) for a floater pitch `pitch`:
    /// every point rotated by eq. (3)'s `R(theta)`, every absolute angle increased by `pitch`.
    pub fn in_earth(&self, pitch: f64) -> Pose<N> {
        let mut out = *self;
        for i in 0..N {
            out.phi[i] += pitch;
            let (s, c) = sin_cos(out.phi[i]);
            out.sin[i] = s;
            out.cos[i] = c;
            out.joints[i] = body_to_earth(pitch, &self.joints[i]);
            out.coms[i] = body_to_earth(pitch, &self.coms[i]);
        }
        out.ee = body_to_earth(pitch, &self.ee);
        out
    }
}

/// Rotation of the body frame into the earth frame by the pitch, on `(x, z)` vectors.
#[inline]
pub fn body_to_earth(pitch: f64, p: &Vector2<f64>) -> Vector2<f64> {
    let (s, c) = sin_cos(pitch);
    Vector2::new(c * p.x + s * p.y, -s * p.x + c * p.y)
}

impl<const N: usize> Chain<N> {
    /// Builds the chain from a validated config; the config must have exactly `N` links.
    pub fn from_config(config: &Config) -> Result<Self, ConfigError> {
        if config.links.len() != N {
            return Err(ConfigError::Invalid {
                field: "links".into(),
                reason: format!("this build needs {N} links, got {}", config.links.len()),
            });
        }
        let links = core::array::from_fn(|i| {
            let l = &config.links[i];
            Link {
                length: l.length,
                mass: l.mass,
                com: l.com_distance(),
                inertia: l.com_inertia(),
            }
        });
        Ok(Chain {
            mount: Vector2::new(config.mount.x, config.mount.z),
            links,
            payload_mass: config.payload.mass,
            payload_inertia: config.payload.inertia,
        })
    }

    /// Positions of every joint, link centre of mass and the EE in the body frame (eq. (2)).
    #[inline]
    pub fn forward(&self, q: &SVector<f64, N>) -> Pose<N> {
        let mut pose = Pose {
            phi: [0.0; N],
            sin: [0.0; N],
            cos: [0.0; N],
            joints: [Vector2::zeros(); N],
            coms: [Vector2::zeros(); N],
            ee: Vector2::zeros(),
        };
        self.forward_into(q, &mut pose);
        pose
    }

    /// [`Chain::forward`] written into `pose`, for a caller that keeps poses (the controller's
    /// step): no copy of the finished pose.
    pub fn forward_into(&self, q: &SVector<f64, N>, pose: &mut Pose<N>) {
        let mut p = self.mount;
        let mut acc = 0.0;
        for i in 0..N {
            acc += q[i];
            let (s, c) = sin_cos(acc);
            pose.phi[i] = acc;
            pose.sin[i] = s;
            pose.cos[i] = c;
            pose.joints[i] = p;
            let u = Vector2::new(s, c);
            pose.coms[i] = p + u * self.links[i].com;
            p += u * self.links[i].length;
        }
        pose.ee = p;
    }

    /// Position Jacobian of the EE in the body frame, eq. (7) reduced to the x-z plane (2 x N).
    ///
    /// Column j: `d p_ee / d q_j = sum_{i >= j} l_i (cos phi_i, -sin phi_i)`.
    #[inline]
    pub fn ee_jacobian(&self, pose: &Pose<N>) -> SMatrix<f64, 2, N> {
        let mut jac = SMatrix::<f64, 2, N>::zeros();
        let mut sx = 0.0;
        let mut sz = 0.0;
        for j in (0..N).rev() {
            sx += self.links[j].length * pose.cos[j];
            sz -= self.links[j].length * pose.sin[j];
            jac[(0, j)] = sx;
            jac[(1, j)] = sz;
        }
        jac
    }

    /// Jacobian of the EE pose `(x, z, phi_N)`: the 3 x N task with the EE orientation.
    pub fn ee_pose_jacobian(&self, pose: &Pose<N>) -> SMatrix<f64, 3, N> {
        let pos = self.ee_jacobian(pose);
        let mut jac = SMatrix::<f64, 3, N>::zeros();
        jac.fixed_rows_mut::<2>(0).copy_from(&pos);
        jac.row_mut(2).fill(1.0);
        jac
    }

    /// Jacobian of the x coordinate of the system's mass moment `sum m_i x_gi` in the body frame,
    /// as a row over the joints, together with that moment's x and z components.
    ///
    /// Returns `(sum m_i p_gi, d(sum m_i x_gi)/dq, d(sum m_i z_gi)/dq)`, floater excluded (its CG
    /// is the origin). Used for the quasi-static ZMP and its gradient.
    #[inline]
    pub fn mass_moment(&self, pose: &Pose<N>) -> (Vector2<f64>, SVector<f64, N>, SVector<f64, N>) {
        // Mass carried outboard of the distal end of link i: links i+1.. plus payload.
        let mut moment = Vector2::zeros();
        let mut dx = SVector::<f64, N>::zeros();
        let mut dz = SVector::<f64, N>::zeros();
        // Effective lever of link i: sum over every mass point of (mass * distance along link i).
        let mut outboard = self.payload_mass;
        // Accumulate from the tip inwards; the derivative w.r.t. q_j involves links i >= j.
        let mut sx = 0.0;
        let mut sz = 0.0;
        for i in (0..N).rev() {
            let link = &self.links[i];
            let lever = link.mass * link.com + outboard * link.length;
            sx += lever * pose.cos[i];
            sz -= lever * pose.sin[i];
            dx[i] = sx;
            dz[i] = sz;
            outboard += link.mass;
        }
        for i in 0..N {
            moment += self.links[i].mass * pose.coms[i];
        }
        moment += self.payload_mass * pose.ee;
        (moment, dx, dz)
    }

    /// Total mass of the chain and payload (floater excluded) \[kg\].
    pub fn arm_mass(&self) -> f64 {
        self.links.iter().map(|l| l.mass).sum::<f64>() + self.payload_mass
    }

    /// Total arm length (for reach checks) \[m\].
    pub fn reach(&self) -> f64 {
        self.links.iter().map(|l| l.length).sum()
    }

    /// Earth-frame motion of every link's centre of mass and of the payload, for the full ZMP of
    /// eq. (11): positions, accelerations, angular velocities and accelerations about y.
    ///
    /// `q, qd, qdd` are joint angles, rates, accelerations; `pitch, pitch_rate, pitch_acc` the
    /// floater's. Entry N is the payload at the EE.
    pub fn point_motion(
        &self,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        qdd: &SVector<f64, N>,
        pitch: [f64; 3],
    ) -> ([PointMotion; N], PointMotion) {
        let pose = self.forward(q);
        let [theta, theta_d, theta_dd] = pitch;
        // Body-frame velocity and acceleration of points on the chain:
        // p = mount + sum_k l_k u(phi_k), u' = w = (cos, -sin), u'' = -u.
        let mut phid = [0.0; N];
        let mut phidd = [0.0; N];
        let mut a = 0.0;
        let mut b = 0.0;
        for i in 0..N {
            a += qd[i];
            b += qdd[i];
            phid[i] = a;
            phidd[i] = b;
        }
        let mut vel = Vector2::zeros();
        let mut acc = Vector2::zeros();
        let mut links = [PointMotion::default(); N];
        for i in 0..N {
            let u = Vector2::new(pose.sin[i], pose.cos[i]);
            let w = Vector2::new(pose.cos[i], -pose.sin[i]);
            let point_vel = |d: f64| vel + w * (d * phid[i]);
            let point_acc = |d: f64| acc + (w * phidd[i] - u * phid[i] * phid[i]) * d;
            let d = self.links[i].com;
            links[i] = earth_motion(
                &pose.coms[i],
                &point_vel(d),
                &point_acc(d),
                theta,
                theta_d,
                theta_dd,
                phid[i],
                phidd[i],
            );
            let l = self.links[i].length;
            let v_end = point_vel(l);
            let a_end = point_acc(l);
            vel = v_end;
            acc = a_end;
        }
        let last = N - 1;
        let payload = earth_motion(
            &pose.ee,
            &vel,
            &acc,
            theta,
            theta_d,
            theta_dd,
            phid[last],
            phidd[last],
        );
        (links, payload)
    }
}

impl Chain<3> {
    /// A configuration on the self-motion manifold of the EE position `ee`: joint 1 is given,
    /// joints 2 and 3 are solved in closed form (`elbow` = sign of `q_3`). `None` if out of reach.
    pub fn configuration_with_q1(
        &self,
        ee: &Vector2<f64>,
        q1: f64,
        elbow: f64,
    ) -> Option<[f64; 3]> {
        let (l1, l2, l3) = (
            self.links[0].length,
            self.links[1].length,
            self.links[2].length,
        );
        let p2 = self.mount + Vector2::new(q1.sin(), q1.cos()) * l1;
        let d = ee - p2;
        let c3 = (d.norm_squared() - l2 * l2 - l3 * l3) / (2.0 * l2 * l3);
        if !(-1.0..=1.0).contains(&c3) {
            return None;
        }
        let q3 = elbow.signum() * c3.acos();
        let phi2 = d.x.atan2(d.y) - (l3 * q3.sin()).atan2(l2 + l3 * q3.cos());
        Some([q1, phi2 - q1, q3])
    }
}

/// Earth-frame motion of one point of the chain (see [`Chain::point_motion`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PointMotion {
    /// Position (x, z) \[m\].
    pub pos: Vector2<f64>,
    /// Acceleration (x, z) \[m/s^2\].
    pub acc: Vector2<f64>,
    /// Angular velocity of the body the point belongs to, about y \[rad/s\].
    pub omega: f64,
    /// Angular acceleration about y \[rad/s^2\].
    pub omega_dot: f64,
}

/// `p_E = R p_b`, `a_E = R'' p_b + 2 R' v_b + R a_b`, with the rotation's derivatives from the
/// pitch rate and acceleration.
#[allow(clippy::too_many_arguments)]
fn earth_motion(
    p: &Vector2<f64>,
    v: &Vector2<f64>,
    a: &Vector2<f64>,
    theta: f64,
    theta_d: f64,
    theta_dd: f64,
    phid: f64,
    phidd: f64,
) -> PointMotion {
    let (s, c) = sin_cos(theta);
    let r = |x: &Vector2<f64>| Vector2::new(c * x.x + s * x.y, -s * x.x + c * x.y);
    // dR/dtheta applied to x
    let dr = |x: &Vector2<f64>| Vector2::new(-s * x.x + c * x.y, -c * x.x - s * x.y);
    // d2R/dtheta2 = -R
    let acc = r(a) + dr(v) * (2.0 * theta_d) + dr(p) * theta_dd - r(p) * (theta_d * theta_d);
    PointMotion {
        pos: r(p),
        acc,
        omega: phid + theta_d,
        omega_dot: phidd + theta_dd,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn chain() -> Chain<3> {
        let mut config = Config::default();
        config.payload.mass = 0.7;
        Chain::from_config(&config).unwrap()
    }

    #[test]
    fn zero_angles_hang_straight_down() {
        let c = chain();
        let pose = c.forward(&SVector::zeros());
        assert_relative_eq!(pose.ee.x, 0.0);
        assert_relative_eq!(pose.ee.y, 0.1 + 0.68, epsilon = 1e-12);
        assert_relative_eq!(pose.coms[0].y, 0.1 + 0.15, epsilon = 1e-12);
    }

    #[test]
    fn positive_joint_swings_forward() {
        let c = chain();
        let pose = c.forward(&SVector::from([0.1, 0.0, 0.0]));
        assert!(pose.ee.x > 0.0);
    }

    #[test]
    fn positive_pitch_lifts_the_nose() {
        // The nose is at body (+L/2, 0): nose-up must move it to negative earth z (z down).
        let nose = body_to_earth(0.2, &Vector2::new(0.5, 0.0));
        assert!(nose.y < 0.0);
        // A point below the CG swings forward when the nose goes up.
        let keel = body_to_earth(0.2, &Vector2::new(0.0, 0.1));
        assert!(keel.x > 0.0);
    }

    fn angles() -> impl Strategy<Value = [f64; 3]> {
        prop::array::uniform3(-3.2f64..3.2)
    }

    proptest! {
        #[test]
        fn jacobian_matches_finite_differences(q in angles()) {
            let c = chain();
            let q = SVector::from(q);
            let jac = c.ee_jacobian(&c.forward(&q));
            let h = 1e-6;
            for j in 0..3 {
                let mut qp = q; qp[j] += h;
                let mut qm = q; qm[j] -= h;
                let fd = (c.forward(&qp).ee - c.forward(&qm).ee) / (2.0 * h);
                prop_assert!((fd - jac.column(j)).norm() < 1e-8);
            }
        }

        #[test]
        fn mass_moment_gradient_matches_finite_differences(q in angles()) {
            let c = chain();
            let q = SVector::from(q);
            let (_, dx, dz) = c.mass_moment(&c.forward(&q));
            let h = 1e-6;
            for j in 0..3 {
                let mut qp = q; qp[j] += h;
                let mut qm = q; qm[j] -= h;
                let fd = (c.mass_moment(&c.forward(&qp)).0 - c.mass_moment(&c.forward(&qm)).0) / (2.0 * h);
                prop_assert!((fd.x - dx[j]).abs() < 1e-8);
                prop_assert!((fd.y - dz[j]).abs() < 1e-8);
            }
        }

        #[test]
        fn links_keep_their_lengths(q in angles()) {
            let c = chain();
            let pose = c.forward(&SVector::from(q));
            for i in 0..3 {
                let next = if i + 1 < 3 { pose.joints[i + 1] } else { pose.ee };
                prop_assert!(((next - pose.joints[i]).norm() - c.links[i].length).abs() < 1e-12);
            }
        }

        #[test]
        fn point_accelerations_match_finite_differences(
            q in angles(),
            qd in prop::array::uniform3(-2.0f64..2.0),
            qdd in prop::array::uniform3(-5.0f64..5.0),
            pitch in prop::array::uniform3(-1.0f64..1.0),
        ) {
            // Integrate the motion at constant acceleration and difference the positions twice.
            let c = chain();
            let (q, qd, qdd) = (SVector::from(q), SVector::from(qd), SVector::from(qdd));
            let at = |t: f64| {
                let qt = q + qd * t + qdd * (0.5 * t * t);
                let th = pitch[0] + pitch[1] * t + 0.5 * pitch[2] * t * t;
                let (links, payload) = c.point_motion(&qt, &SVector::zeros(), &SVector::zeros(), [th, 0.0, 0.0]);
                (links.map(|m| m.pos), payload.pos)
            };
            let h = 1e-4;
            let (lp, pp) = at(h);
            let (l0, p0) = at(0.0);
            let (lm, pm) = at(-h);
            let (links, payload) = c.point_motion(&q, &qd, &qdd, pitch);
            for i in 0..3 {
                let fd = (lp[i] - 2.0 * l0[i] + lm[i]) / (h * h);
                prop_assert!((fd - links[i].acc).norm() < 1e-4 * (1.0 + links[i].acc.norm()));
            }
            let fd = (pp - 2.0 * p0 + pm) / (h * h);
            prop_assert!((fd - payload.acc).norm() < 1e-4 * (1.0 + payload.acc.norm()));
        }

        #[test]
        fn earth_pose_is_the_chain_rotated_with_the_floater(q in angles(), pitch in -1.0f64..1.0) {
            // Pitching the floater by theta is the same as adding theta to joint 1 and rotating
            // the mount point: distances from the mount are preserved, and the link directions
            // follow the absolute angles phi + theta.
            let c = chain();
            let q = SVector::from(q);
            let body = c.forward(&q);
            let earth = body.in_earth(pitch);
            let mount = body_to_earth(pitch, &c.mount);
            prop_assert!((earth.joints[0] - mount).norm() < 1e-12);
            for i in 0..3 {
                let next = if i + 1 < 3 { earth.joints[i + 1] } else { earth.ee };
                let u = Vector2::new(earth.sin[i], earth.cos[i]);
                prop_assert!((next - earth.joints[i] - u * c.links[i].length).norm() < 1e-12);
            }
            prop_assert!(((earth.ee - earth.joints[0]).norm() - (body.ee - body.joints[0]).norm()).abs() < 1e-12);
        }

        #[test]
        fn configuration_with_q1_lands_on_the_point(q1 in -1.0f64..1.0, elbow in prop_oneof![Just(1.0), Just(-1.0)]) {
            let c = chain();
            let target = Vector2::new(0.0, 0.55);
            if let Some(q) = c.configuration_with_q1(&target, q1, elbow) {
                prop_assert!((c.forward(&SVector::from(q)).ee - target).norm() < 1e-12);
                prop_assert!(q[2] * elbow >= 0.0);
            }
        }

        #[test]
        fn pose_jacobian_orientation_row_is_ones(q in angles()) {
            let c = chain();
            let jac = c.ee_pose_jacobian(&c.forward(&SVector::from(q)));
            for j in 0..3 { prop_assert_eq!(jac[(2, j)], 1.0); }
        }
    }
}
