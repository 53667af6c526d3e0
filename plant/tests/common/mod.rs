//! Helpers shared by the integration tests.
#![allow(dead_code)]

use nalgebra::{Matrix3, Vector2, Vector3};
use uvms_plant::dynamics::{quasi_static_zmp, Kinematics, Model, Vec6};
use uvms_plant::PlantParams;
use uvms_zmp::kinematics::{Chain, Link};

/// The controller's chain for the plant's parameters (rigid bodies only).
pub fn chain_of(p: &PlantParams) -> Chain<3> {
    Chain {
        mount: Vector2::new(p.mount.x, p.mount.z),
        links: core::array::from_fn(|i| Link {
            length: p.links[i].length,
            mass: p.links[i].mass,
            com: p.links[i].com_distance(),
            inertia: p.links[i].com_inertia(),
        }),
        payload_mass: p.payload.mass,
        payload_inertia: p.payload.inertia,
    }
}

/// The arm configuration that puts the EE at `ee` (earth frame, from the floater's CG) with the
/// quasi-static ZMP at `x_zmp`, the floater at pitch `theta`: Newton's method from `guess`.
pub fn configuration_for(
    model: &Model,
    ee: Vector2<f64>,
    x_zmp: f64,
    theta: f64,
    guess: [f64; 3],
) -> [f64; 3] {
    let residual = |q: &[f64; 3]| {
        let pos = Vec6::from([0.0, 0.0, theta, q[0], q[1], q[2]]);
        let kin = Kinematics::new(model, &pos);
        Vector3::new(
            kin.ee.x - ee.x,
            kin.ee.y - ee.y,
            quasi_static_zmp(model, q, theta) - x_zmp,
        )
    };
    let mut q = guess;
    for _ in 0..100 {
        let r = residual(&q);
        if r.norm() < 1e-14 {
            break;
        }
        let mut jac = Matrix3::zeros();
        for j in 0..3 {
            let (mut qp, mut qm) = (q, q);
            qp[j] += 1e-7;
            qm[j] -= 1e-7;
            jac.set_column(j, &((residual(&qp) - residual(&qm)) / 2e-7));
        }
        let dq = jac.lu().solve(&r).expect("regular configuration");
        for j in 0..3 {
            q[j] -= dq[j];
        }
    }
    assert!(residual(&q).norm() < 1e-12, "no configuration found");
    q
}

/// The paper's Section V.2 start: EE at (-210, 650) mm from the CG, x_zmp = -110 mm, level; the
/// controller's branch (q1 near its -0.7422 rad, elbow positive).
pub fn v2_start(p: &PlantParams) -> [f64; 3] {
    let model = Model::new(p);
    let ee = Vector2::new(-0.21, 0.65);
    let guess = chain_of(p)
        .configuration_with_q1(&ee, -0.7422, 1.0)
        .expect("in reach");
    configuration_for(&model, ee, -0.110, 0.0, guess)
}

/// The Section V.2 held state: EE at (-60, 650) mm from the CG in the earth frame, x_zmp =
/// -10 mm, the floater at -20 deg; continued from the start in small steps.
pub fn v2_end(p: &PlantParams) -> [f64; 3] {
    let model = Model::new(p);
    let mut q = v2_start(p);
    let n = 20;
    for k in 1..=n {
        let f = k as f64 / n as f64;
        let ee = Vector2::new(-0.21 + 0.15 * f, 0.65);
        q = configuration_for(&model, ee, -0.110 + 0.1 * f, (-20f64).to_radians() * f, q);
    }
    q
}

/// Parameters with every dissipation off (floater and links).
pub fn undamped(mut p: PlantParams) -> PlantParams {
    p.floater.linear_damping = Default::default();
    p.floater.quadratic_damping = Default::default();
    for l in &mut p.links {
        l.drag_linear = 0.0;
        l.drag_quadratic = 0.0;
        l.drag_rotational = 0.0;
    }
    p
}

/// Parameters with every added mass on, anisotropic, and a payload: the hardest case for the
/// velocity-product terms.
pub fn with_all_inertias(mut p: PlantParams) -> PlantParams {
    p.floater.added_mass.surge = 1.5;
    p.floater.added_mass.heave = 9.0;
    p.floater.added_mass.pitch = 0.7;
    for (i, l) in p.links.iter_mut().enumerate() {
        l.added_mass_transverse = 1.2 - 0.2 * i as f64;
        l.added_mass_axial = 0.1 + 0.05 * i as f64;
        l.added_inertia = 0.004;
        l.com = Some(0.4 * l.length);
        l.cob = Some(0.6 * l.length);
    }
    p.payload.mass = 0.4;
    p.payload.inertia = 0.002;
    p.payload.volume = 1e-4;
    p
}
