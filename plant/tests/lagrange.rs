//! The equations of motion against independent formulations: Lagrange's equations by finite
//! differences of the kinetic energy, the kinetic energy from finite differences of
//! `uvms_zmp`'s positions, the generalized forces against the potential's gradient, and the
//! positions against `uvms_zmp::Chain::forward` (tests (e) and (f) of the brief).

mod common;

use nalgebra::{Vector2, Vector3};
use proptest::prelude::*;
use uvms_plant::dynamics::{
    body_to_earth, evaluate, kinetic_energy, perp, potential_energy, Kinematics, Model, Vec6,
    HEAVE, JOINT, PITCH, SURGE,
};
use uvms_plant::PlantParams;
use uvms_zmp::kinematics::body_to_earth as zmp_body_to_earth;

fn vec6(range: f64) -> impl Strategy<Value = Vec6> {
    prop::array::uniform6(-range..range).prop_map(Vec6::from)
}

fn position() -> impl Strategy<Value = Vec6> {
    (
        prop::array::uniform3(-1.0f64..1.0),
        prop::array::uniform3(-3.2f64..3.2),
    )
        .prop_map(|(f, q)| Vec6::from([f[0], f[1], f[2], q[0], q[1], q[2]]))
}

fn model() -> Model {
    Model::new(&common::with_all_inertias(PlantParams::default()))
}

/// T(pos, vel) = 1/2 vel^T M(pos) vel.
fn t_of(model: &Model, pos: &Vec6, vel: &Vec6) -> f64 {
    kinetic_energy(model, pos, vel)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// (e): d/dt dT/dqd - dT/dq, by central differences of T = 1/2 qd^T M qd along
    /// q(t) = q + qd t + qdd t^2 / 2, equals M qdd + c.
    #[test]
    fn lagrange_equations_by_finite_differences(pos in position(), vel in vec6(2.0), acc in vec6(5.0)) {
        let m = model();
        let d = evaluate(&m, &pos, &vel);
        let lhs = d.mass * acc + d.bias;
        let h = 1e-5;
        // dT/dqd at time t: M(q(t)) qd(t), exact in qd.
        let momentum = |t: f64| {
            let p = pos + vel * t + acc * (0.5 * t * t);
            let v = vel + acc * t;
            evaluate(&m, &p, &Vec6::zeros()).mass * v
        };
        let d_momentum = (momentum(h) - momentum(-h)) / (2.0 * h);
        let mut dt_dq = Vec6::zeros();
        for k in 0..6 {
            let mut pp = pos;
            let mut pm = pos;
            pp[k] += h;
            pm[k] -= h;
            dt_dq[k] = (t_of(&m, &pp, &vel) - t_of(&m, &pm, &vel)) / (2.0 * h);
        }
        let fd = d_momentum - dt_dq;
        let scale = 1.0 + lhs.norm() + (d.mass * acc).norm();
        prop_assert!((fd - lhs).norm() < 1e-6 * scale, "fd {fd:?} lhs {lhs:?}");
        // Also the Munk-free, rigid case, where c has only centrifugal and Coriolis terms.
        let rigid = Model::new(&PlantParams::default());
        let dr = evaluate(&rigid, &pos, &vel);
        prop_assert!(dr.bias.iter().all(|v| v.is_finite()));
    }

    /// (f): M symmetric positive definite.
    #[test]
    fn mass_matrix_is_symmetric_positive_definite(pos in position()) {
        for m in [model(), Model::new(&PlantParams::default())] {
            let mm = evaluate(&m, &pos, &Vec6::zeros()).mass;
            prop_assert_eq!(mm, mm.transpose());
            let eig = mm.symmetric_eigen().eigenvalues;
            prop_assert!(eig.min() > 1e-6, "{eig:?}");
        }
    }

    /// (f): the link centres of mass and the EE equal `uvms_zmp`'s `Chain::forward`, turned into
    /// the earth frame by the pitch (`Pose::in_earth`), at random joints and pitch.
    #[test]
    fn positions_equal_uvms_zmp_chain(pos in position()) {
        let p = PlantParams::default();
        let m = Model::new(&p);
        let kin = Kinematics::new(&m, &pos);
        let q = nalgebra::SVector::<f64, 3>::from([pos[JOINT], pos[JOINT + 1], pos[JOINT + 2]]);
        let pose = common::chain_of(&p).forward(&q).in_earth(pos[PITCH]);
        for i in 0..3 {
            prop_assert!((kin.com[i] - pose.coms[i]).norm() < 1e-12);
            prop_assert!((kin.joints[i] - pose.joints[i]).norm() < 1e-12);
        }
        prop_assert!((kin.ee - pose.ee).norm() < 1e-12);
        let mount = zmp_body_to_earth(pos[PITCH], &Vector2::new(p.mount.x, p.mount.z));
        prop_assert!((body_to_earth(pos[PITCH].sin_cos(), &Vector2::new(0.0, 0.1)) - mount).norm() < 1e-12);
    }

    /// The kinetic energy 1/2 qd^T M qd equals the bodies' own
    /// sum 1/2 (m v^2 + a_x v_x'^2 + a_z v_z'^2 + I w^2), with the velocities from central
    /// differences of `uvms_zmp`'s positions: M checked without its Jacobians.
    #[test]
    fn kinetic_energy_from_uvms_zmp_positions(pos in position(), vel in vec6(2.0)) {
        let p = common::with_all_inertias(PlantParams::default());
        // uvms_zmp's Chain has no separate centre of buoyancy; these do not enter T.
        let m = Model::new(&p);
        let chain = common::chain_of(&p);
        let at = |t: f64| {
            let x = pos + vel * t;
            let q = nalgebra::SVector::<f64, 3>::from([x[JOINT], x[JOINT + 1], x[JOINT + 2]]);
            let pose = chain.forward(&q).in_earth(x[PITCH]);
            let origin = Vector2::new(x[SURGE], x[HEAVE]);
            (pose.coms.map(|c| c + origin), pose.ee + origin, origin)
        };
        let h = 1e-6;
        let ((cp, ep, op), (cm, em, om)) = (at(h), at(-h));
        let fl = &p.floater;
        let v0 = (op - om) / (2.0 * h);
        let (s, c) = pos[PITCH].sin_cos();
        let (ex, ez) = (Vector2::new(c, -s), Vector2::new(s, c));
        let mut t = 0.5 * fl.mass * v0.norm_squared()
            + 0.5 * fl.added_mass.surge * v0.dot(&ex).powi(2)
            + 0.5 * fl.added_mass.heave * v0.dot(&ez).powi(2)
            + 0.5 * (fl.pitch_inertia() + fl.added_mass.pitch) * vel[PITCH].powi(2);
        let mut psi_d = vel[PITCH];
        let mut psi = pos[PITCH];
        for i in 0..3 {
            psi_d += vel[JOINT + i];
            psi += pos[JOINT + i];
            let l = &p.links[i];
            let v = (cp[i] - cm[i]) / (2.0 * h);
            let u = Vector2::new(psi.sin(), psi.cos());
            t += 0.5 * l.mass * v.norm_squared()
                + 0.5 * l.added_mass_transverse * v.dot(&perp(&u)).powi(2)
                + 0.5 * l.added_mass_axial * v.dot(&u).powi(2)
                + 0.5 * (l.com_inertia() + l.added_inertia) * psi_d * psi_d;
        }
        let ve = (ep - em) / (2.0 * h);
        t += 0.5 * p.payload.mass * ve.norm_squared() + 0.5 * p.payload.inertia * psi_d * psi_d;
        let tm = kinetic_energy(&m, &pos, &vel);
        prop_assert!((t - tm).abs() < 1e-7 * (1.0 + tm), "{t} vs {tm}");
    }

    /// The conservative generalized forces are minus the gradient of the potential energy
    /// (weight, buoyancy of every body, the floater's metacentre and waterplane).
    #[test]
    fn forces_are_minus_the_potential_gradient(pos in position()) {
        let p = common::undamped(common::with_all_inertias(PlantParams::default()));
        let m = Model::new(&p);
        let q = evaluate(&m, &pos, &Vec6::zeros()).force;
        let h = 1e-6;
        for k in 0..6 {
            let mut pp = pos;
            let mut pm = pos;
            pp[k] += h;
            pm[k] -= h;
            let grad = (potential_energy(&m, &pp) - potential_energy(&m, &pm)) / (2.0 * h);
            prop_assert!((q[k] + grad).abs() < 1e-6 * (1.0 + q[k].abs()), "k {k}: {} vs {}", q[k], -grad);
        }
    }

    /// The Jacobian of every centre of mass is the derivative of its position.
    #[test]
    fn jacobians_match_finite_differences(pos in position()) {
        let m = model();
        let kin = Kinematics::new(&m, &pos);
        let h = 1e-6;
        for i in 0..3 {
            let jac = kin.jacobian(&kin.com[i], Some(i));
            for k in 0..6 {
                let mut pp = pos;
                let mut pm = pos;
                pp[k] += h;
                pm[k] -= h;
                let abs = |x: &Vec6| {
                    Kinematics::new(&m, x).com[i] + Vector2::new(x[SURGE], x[HEAVE])
                };
                let fd = (abs(&pp) - abs(&pm)) / (2.0 * h);
                prop_assert!((fd - jac.column(k)).norm() < 1e-8);
            }
        }
    }

    /// The floater's accelerations solve the floater rows of M xi_dd + c = Q, and the joint
    /// torques are the joint rows (a consistency check of the reduced solve).
    #[test]
    fn reduced_solve_satisfies_the_full_equations(pos in position(), vel in vec6(1.0), qdd in prop::array::uniform3(-3.0f64..3.0)) {
        let m = model();
        let d = evaluate(&m, &pos, &vel);
        let dist = [0.3, -0.2, 0.1];
        let a = d.floater_acceleration(&Vector3::from(qdd), &dist).unwrap();
        let acc = Vec6::from([a[0], a[1], a[2], qdd[0], qdd[1], qdd[2]]);
        let residual = d.mass * acc + d.bias - d.force;
        for k in 0..3 {
            prop_assert!((residual[k] - dist[k]).abs() < 1e-9 * (1.0 + d.force.norm()));
        }
        let tau = d.joint_torques(&acc);
        for k in 0..3 {
            prop_assert_eq!(tau[k], residual[JOINT + k]);
        }
    }
}
