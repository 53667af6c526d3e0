//! The calibration of the default hydrostatics to the paper's Section V.2 experiment, and the
//! Section IV trim (`docs/plant.md`, "Calibration").

mod common;

use nalgebra::Vector2;
use uvms_plant::dynamics::{Model, HEAVE, PITCH};
use uvms_plant::{Plant, PlantInputs, PlantParams};

const DEG: f64 = core::f64::consts::PI / 180.0;

/// The claims as the brief states them: level with the EE at (-210, 650) mm and x_zmp =
/// -110 mm; -20 deg (within 2 deg) with the EE at (-60, 650) mm and x_zmp = -10 mm (EE in the
/// earth frame from the floater's CG; x_zmp quasi-static, the floater's 5 kg in the
/// denominator). Here both hold to far better than asked (the constants are rounded to 5
/// digits).
#[test]
fn section_v2_level_start_and_minus_20_degrees() {
    let p = PlantParams::default();
    let start = Plant::equilibrium(&p, common::v2_start(&p)).unwrap();
    assert!(
        start.position[PITCH].abs() < 0.01 * DEG,
        "{}",
        start.position[PITCH] / DEG
    );
    assert!(start.position[HEAVE].abs() < 1e-5);
    let end = Plant::equilibrium(&p, common::v2_end(&p)).unwrap();
    let pitch = end.position[PITCH] / DEG;
    assert!((pitch + 20.0).abs() < 2.0, "{pitch}");
    assert!((pitch + 20.0).abs() < 0.01, "{pitch}");
}

/// The same, dynamically: floating level at the start, the servos move the arm to the
/// held configuration, and the floater settles at -20 deg with the EE at (-60, 650) mm from its
/// CG and x_zmp = -10 mm (from the quantised joints and the IMU, as a controller sees them).
#[test]
fn section_v2_settles_at_minus_20_degrees() {
    let p = PlantParams::default();
    let q_end = common::v2_end(&p);
    let mut plant = Plant::at_equilibrium(&p, common::v2_start(&p)).unwrap();
    assert!(plant.outputs().pitch.abs() < 0.01 * DEG);
    assert!((plant.outputs().x_zmp + 0.110).abs() < 2e-4);
    let inputs = PlantInputs::hold(q_end);
    for _ in 0..40_000 {
        plant.step(&inputs, 1e-3).unwrap();
    }
    let o = plant.outputs();
    assert!((o.pitch / DEG + 20.0).abs() < 0.05, "{}", o.pitch / DEG);
    let ee = Vector2::new(o.ee_x_earth - o.surge_x, o.ee_z_earth - o.heave_z);
    assert!((ee - Vector2::new(-0.06, 0.65)).norm() < 1e-4, "{ee:?}");
    assert!((plant.ee_from_cg() - ee).norm() < 1e-12);
    assert!((o.x_zmp + 0.010).abs() < 2e-4, "{}", o.x_zmp);
    // The true ZMP: the locked arm pitches with the floater, so it is -10 mm where the floater
    // is at -20 deg exactly; the equilibrium is 3e-4 deg from that (rounded constants).
    assert!(
        (plant.true_x_zmp() + 0.010).abs() < 1e-5,
        "{}",
        plant.true_x_zmp()
    );
}

/// The physical floater the defaults describe (`docs/plant.md`): 8.5 l displaced by the hull,
/// metacentre 0.1927 m above the CG, restoring stiffness rho g V GM = 16.07 N m/rad; and the
/// ZMP-per-pitch slope it gives the whole system, dx_zmp/d(sin theta) = -0.273 m, next to the
/// controller's feed-forward k_ff = 0.29 m/rad.
#[test]
fn the_calibrated_floater() {
    let p = PlantParams::default();
    let f = &p.floater;
    assert!((f.displacement - 8.5e-3).abs() < 1e-12);
    assert!((f.metacentric_height() - 0.19270).abs() < 1e-5);
    let stiffness = p.water_density * p.gravity * f.displacement * f.metacentric_height();
    assert!((stiffness - 16.07).abs() < 0.01, "{stiffness}");
    // The equivalent hull: waterplane 0.446 m x 0.3 m, draft V / A_wp = 63.5 mm, centre of
    // buoyancy half the draft above the keel (0.1 m below the CG), BM = I_wp / V.
    let (l, b) = (0.446, 0.3);
    assert!((f.waterplane_area - l * b).abs() < 1e-4);
    let draft = f.displacement / f.waterplane_area;
    assert!((f.buoyancy_z - (0.1 - 0.5 * draft)).abs() < 1e-4);
    assert!((f.metacentric_radius - b * l * l * l / 12.0 / f.displacement).abs() < 1e-3);
    // Links of one density (2000 kg/m^3): their weight in water is half their weight, so the
    // arm's moment is 0.5 g M x_zmp and the level trim is x_b = 0.5 M x_zmp / (rho V).
    let m = p.total_mass();
    assert!((f.buoyancy_x - 0.5 * m * -0.110 / (p.water_density * f.displacement)).abs() < 1e-6);
    let slope = p.water_density * f.displacement * f.metacentric_height() / (0.5 * m);
    assert!((slope - 0.273).abs() < 1e-3, "{slope}");
}

/// The Section IV trim (`PlantParams::section_iv`, buoyancy_x = 0): level exactly when the
/// quasi-static ZMP is 0, for any configuration (links of one density, no payload), e.g. the
/// end of the paper's Section IV line with x_zmp on its target 0. Off it, the equilibrium obeys
/// x_zmp(theta) = -0.273 m sin(theta): forward ZMP, nose down.
#[test]
fn section_iv_trim_levels_at_zero_zmp() {
    let p = PlantParams::section_iv();
    let model = Model::new(&p);
    let chain = common::chain_of(&p);
    for (ee, q1) in [
        ([0.1, 0.55], 0.2),
        ([0.0, 0.55], 0.1375),
        ([-0.1, 0.6], -0.3),
    ] {
        let ee = Vector2::new(ee[0], ee[1]);
        let guess = chain.configuration_with_q1(&ee, q1, 1.0).unwrap();
        let q = common::configuration_for(&model, ee, 0.0, 0.0, guess);
        let eq = Plant::equilibrium(&p, q).unwrap();
        assert!(eq.position[PITCH].abs() < 1e-9, "{}", eq.position[PITCH]);
    }
    let f = &p.floater;
    let slope = p.water_density * f.displacement * f.metacentric_height() / (0.5 * p.total_mass());
    for q in [[0.3, 0.4, -0.2], [-0.5, 1.0, 0.8], [0.1, -0.2, 0.3]] {
        let eq = Plant::equilibrium(&p, q).unwrap();
        let th = eq.position[PITCH];
        let x_zmp = uvms_plant::dynamics::quasi_static_zmp(&model, &q, th);
        assert!((x_zmp + slope * th.sin()).abs() < 1e-12, "{x_zmp} at {th}");
        assert!(th.abs() > 0.01);
    }
    // The Section V.2 trim levels the floater at -110 mm instead, not at 0: the arm posed for
    // x_zmp = 0 and locked tips it nose-down (by about 12 deg: the locked arm swings aft as the
    // floater pitches, which moves its ZMP back and stiffens the floater).
    let v2 = PlantParams::default();
    let ee = Vector2::new(0.1, 0.55);
    let guess = chain.configuration_with_q1(&ee, 0.2, 1.0).unwrap();
    let q = common::configuration_for(&Model::new(&v2), ee, 0.0, 0.0, guess);
    let th = Plant::equilibrium(&v2, q).unwrap().position[PITCH];
    assert!(th / DEG < -10.0, "{}", th / DEG);
}

/// The one-point fit's sensitivity to the links' density (`docs/plant.md`, "How much the fit
/// rests on"): the balance at -20 deg gives k = g f M (cos th x_1 - x_2) / sin th, with f the
/// links' weight in water over their weight. At the default 2000 kg/m^3 it is the plant's own
/// rho g V GM; at 1200 kg/m^3 it would be 5.36 N m/rad, with links that displace nothing 32.1.
#[test]
fn the_fit_scales_with_the_links_weight_in_water() {
    let p = PlantParams::default();
    let f = &p.floater;
    let m = p.total_mass();
    let (th, x1, x2) = (-20.0 * DEG, -0.110, -0.010);
    let k_of = |weight_share: f64| p.gravity * weight_share * m * (th.cos() * x1 - x2) / th.sin();
    let own = p.water_density * p.gravity * f.displacement * f.metacentric_height();
    let share = 1.0 - p.water_density / 2000.0;
    for l in &p.links {
        assert!((p.water_density * l.volume / l.mass - (1.0 - share)).abs() < 1e-12);
    }
    assert!(
        (k_of(share) - own).abs() < 1e-3 * own,
        "{} vs {own}",
        k_of(share)
    );
    assert!((k_of(1.0 - p.water_density / 1200.0) - 5.36).abs() < 0.01);
    assert!((k_of(1.0) - 32.14).abs() < 0.01, "{}", k_of(1.0));
}

/// The pitch mode of `docs/plant.md` ("Dynamics it gives"), from the eigenvalues of the floater's
/// equations linearised at the V.2 start with the arm held: with surge free, as the plant has
/// it, 4.00 rad/s and a damping ratio of 0.72; with surge locked 3.53 rad/s and 0.62; heave at
/// 7.7 rad/s. The degrees of freedom not in a set are held: their rows and columns drop out
/// of the mass matrix.
#[test]
fn the_pitch_mode_with_surge_locked_and_free() {
    use nalgebra::DMatrix;
    use uvms_plant::dynamics::{evaluate, Vec6};
    let p = PlantParams::default();
    let model = Model::new(&p);
    let eq = Plant::equilibrium(&p, common::v2_start(&p)).unwrap();
    // Q - c, the generalized forces less the velocity products.
    let load = |pos: &Vec6, vel: &Vec6| {
        let d = evaluate(&model, pos, vel);
        d.force - d.bias
    };
    let modes = |dofs: &[usize]| {
        let n = dofs.len();
        let d0 = evaluate(&model, &eq.position, &eq.velocity);
        let m = DMatrix::<f64>::from_fn(n, n, |i, j| d0.mass[(dofs[i], dofs[j])]);
        let m_inv = m.try_inverse().unwrap();
        let eps = 1e-7;
        let mut k = DMatrix::<f64>::zeros(n, 2 * n);
        for (j, &dj) in dofs.iter().enumerate() {
            for (col, is_vel) in [(j, false), (n + j, true)] {
                let (mut pp, mut pm, mut vp, mut vm) =
                    (eq.position, eq.position, eq.velocity, eq.velocity);
                if is_vel {
                    vp[dj] += eps;
                    vm[dj] -= eps;
                } else {
                    pp[dj] += eps;
                    pm[dj] -= eps;
                }
                let d = (load(&pp, &vp) - load(&pm, &vm)) / (2.0 * eps);
                for (i, &di) in dofs.iter().enumerate() {
                    k[(i, col)] = d[di];
                }
            }
        }
        let lower = m_inv * k;
        let mut a = DMatrix::<f64>::zeros(2 * n, 2 * n);
        for j in 0..n {
            a[(j, n + j)] = 1.0;
        }
        a.view_mut((n, 0), (n, 2 * n)).copy_from(&lower);
        let mut out: Vec<(f64, f64)> = a
            .complex_eigenvalues()
            .iter()
            .filter(|l| l.im > 1e-6)
            .map(|l| (l.norm(), -l.re / l.norm()))
            .collect();
        out.sort_by(|x, y| x.0.total_cmp(&y.0));
        out
    };
    let locked = modes(&[HEAVE, PITCH]);
    let free = modes(&[0, HEAVE, PITCH]);
    println!("surge locked {locked:?}, surge free {free:?}");
    assert!(
        (free[0].0 - 4.00).abs() < 0.01 && (free[0].1 - 0.72).abs() < 0.01,
        "{free:?}"
    );
    assert!(
        (locked[0].0 - 3.53).abs() < 0.01 && (locked[0].1 - 0.62).abs() < 0.01,
        "{locked:?}"
    );
    assert!((locked[1].0 - 7.7).abs() < 0.1, "{locked:?}");
}
