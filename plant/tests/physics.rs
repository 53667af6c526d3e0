//! Physics checks of the plant as it is stepped (tests (a)-(d) of the brief, plus the work of
//! the servos and Newton-Euler checks of the reaction moment and the joint torques).

mod common;

use nalgebra::{SVector, Vector2};
use uvms_plant::dynamics::{Kinematics, HEAVE, JOINT, PITCH, SURGE};
use uvms_plant::{Plant, PlantInputs, PlantParams, PlantState};

const H: f64 = 1e-3;

fn run(plant: &mut Plant, inputs: &PlantInputs, seconds: f64) {
    let n = (seconds / H).round() as usize;
    for _ in 0..n {
        plant.step(inputs, H).unwrap();
    }
}

/// A moving state with the joints held at `q`: floater velocities and a displacement.
fn moving_state(q: [f64; 3], displaced: [f64; 3]) -> PlantState {
    let mut s = PlantState::at_rest(displaced, q);
    s.velocity[SURGE] = 0.08;
    s.velocity[HEAVE] = -0.05;
    s.velocity[PITCH] = 0.4;
    s
}

/// (a) Gravity and buoyancy off (g = 0), damping off, joints locked by their servos: the
/// kinetic energy (bodies and added mass, anisotropic, so the Munk moment acts) is conserved
/// over 10 s.
#[test]
fn energy_is_conserved_without_gravity() {
    let p = common::undamped(common::with_all_inertias(PlantParams {
        gravity: 0.0,
        ..PlantParams::default()
    }));
    let q = [0.4, 0.9, -0.6];
    let mut plant = Plant::with_state(&p, moving_state(q, [0.0; 3])).unwrap();
    let e0 = plant.energy();
    assert!(e0.kinetic > 0.05 && e0.potential == 0.0);
    let inputs = PlantInputs::hold(q);
    let mut worst: f64 = 0.0;
    for _ in 0..10_000 {
        plant.step(&inputs, H).unwrap();
        worst = worst.max((plant.energy().total() - e0.total()).abs() / e0.total());
    }
    assert!(worst < 1e-6, "relative energy error {worst:e}");
    println!("no gravity: largest relative energy error {worst:e}");
    // The joints did not move: the servos held them exactly.
    assert_eq!(plant.state().joints(), q);
    // And the floater did: the test is not vacuous.
    assert!(plant.state().position[PITCH].abs() > 0.5);
}

/// (a) Gravity and buoyancy on, damping off, joints locked: kinetic plus potential energy
/// (weight, buoyancy of every body, metacentre, waterplane) is conserved over 10 s, relative to
/// the energy above the equilibrium.
#[test]
fn mechanical_energy_is_conserved_with_hydrostatics() {
    let p = common::undamped(common::with_all_inertias(PlantParams::default()));
    let q = common::v2_start(&PlantParams::default());
    let eq = Plant::at_equilibrium(&p, q).unwrap();
    let u_eq = eq.energy().potential;
    let mut s = moving_state(q, [0.0, 0.0, 0.0]);
    s.position[HEAVE] = eq.state().position[HEAVE] + 0.02;
    s.position[PITCH] = eq.state().position[PITCH] + 0.15;
    let mut plant = Plant::with_state(&p, s).unwrap();
    let e0 = plant.energy().total();
    let scale = e0 - u_eq;
    assert!(scale > 0.1, "{scale}");
    let inputs = PlantInputs::hold(q);
    let mut worst: f64 = 0.0;
    let mut pitch_range: (f64, f64) = (0.0, 0.0);
    for _ in 0..10_000 {
        let o = plant.step(&inputs, H).unwrap();
        pitch_range = (pitch_range.0.min(o.pitch), pitch_range.1.max(o.pitch));
        worst = worst.max((plant.energy().total() - e0).abs() / scale);
    }
    assert!(worst < 1e-6, "relative energy error {worst:e}");
    println!("hydrostatics: largest relative energy error {worst:e}");
    assert!(
        pitch_range.1 - pitch_range.0 > 0.2,
        "it oscillated: {pitch_range:?}"
    );
}

/// The servos' work: with gravity on, damping off and the joints moving, the energy changes by
/// the work of the servo torques, `integral tau . qd dt` (trapezoidal rule on a fine step).
#[test]
fn energy_changes_by_the_servo_work() {
    let mut p = common::undamped(common::with_all_inertias(PlantParams::default()));
    p.internal_step = 5e-5;
    let q = common::v2_start(&PlantParams::default());
    let mut plant = Plant::at_equilibrium(&p, q).unwrap();
    let e0 = plant.energy().total();
    let inputs = PlantInputs::hold([q[0] + 0.3, q[1] - 0.4, q[2] + 0.2]);
    let power =
        |o: &uvms_plant::PlantOutputs| -> f64 { (0..3).map(|i| o.joint_torque[i] * o.qd[i]).sum() };
    let h = 5e-5;
    let mut previous = 0.0; // at rest: no power at t = 0
    let mut work = 0.0;
    let mut history = Vec::new();
    for _ in 0..30_000 {
        let o = *plant.step(&inputs, h).unwrap();
        let now = power(&o);
        work += 0.5 * (previous + now) * h;
        previous = now;
        history.push((plant.energy().total() - e0, work));
    }
    let max_work = history.iter().map(|(_, w)| w.abs()).fold(0.0, f64::max);
    for (de, w) in &history {
        assert!((de - w).abs() < 1e-6 * max_work, "dE {de} vs W {w}");
    }
    assert!(max_work > 0.1, "the servos did work: {max_work}");
}

/// (b) Everything on (hydrostatics, damping, added mass), at rest in the equilibrium: nothing
/// moves by more than 1e-9 over 10 s. Checked at the Section V.2 start and end, with the
/// Section IV trim, and with the thruster loop on.
#[test]
fn the_equilibrium_stays_at_rest() {
    let base = PlantParams::default();
    let mut thruster = PlantParams::default();
    thruster.thruster.enabled = true;
    for (p, q) in [
        (base.clone(), common::v2_start(&base)),
        (base.clone(), common::v2_end(&base)),
        (PlantParams::section_iv(), [0.3, 1.0, -0.8]),
        (thruster, common::v2_end(&base)),
        (common::with_all_inertias(base.clone()), [-0.2, 0.5, 1.1]),
    ] {
        let mut plant = Plant::at_equilibrium(&p, q).unwrap();
        let start = *plant.state();
        run(&mut plant, &PlantInputs::hold(q), 10.0);
        let s = plant.state();
        let drift = (s.position - start.position).amax();
        assert!(drift < 1e-9, "drift {drift:e} at q = {q:?}");
        assert!(s.velocity.amax() < 1e-9, "{:?}", s.velocity);
    }
}

/// (c) A static shift of the centre of mass (the arm moved to a new pose and held there) gives
/// the equilibrium pitch of the hydrostatic formula for this floater:
/// `sum m g x^E - sum rho g V x_B^E - rho g V_f x_M^E = 0` with `x^E = cos th x + sin th z` for
/// every body point (centres of mass, of buoyancy, the metacentre M), i.e.
/// `tan th = -A / B` with A, B the x and z weighted sums in the body frame. The floater gets
/// there by itself, damped, from the old equilibrium.
#[test]
fn a_static_shift_of_the_centre_of_mass_gives_the_hydrostatic_pitch() {
    let p = PlantParams::default();
    let q_a = common::v2_start(&p);
    for q_b in [
        [q_a[0] + 0.4, q_a[1] - 0.3, q_a[2]],
        [q_a[0] - 0.2, q_a[1] + 0.5, q_a[2] - 0.4],
        [0.0, 0.0, 0.0],
    ] {
        let mut plant = Plant::at_equilibrium(&p, q_a).unwrap();
        run(&mut plant, &PlantInputs::hold(q_b), 80.0);
        // The formula, from the body-frame positions (pitch 0).
        let body = Kinematics::new(
            plant.model(),
            &SVector::from([0.0, 0.0, 0.0, q_b[0], q_b[1], q_b[2]]),
        );
        let (g, rho) = (p.gravity, p.water_density);
        let mut sum = Vector2::zeros();
        for i in 0..3 {
            sum +=
                body.com[i] * (p.links[i].mass * g) - body.cob[i] * (rho * g * p.links[i].volume);
        }
        let metacentre = Vector2::new(
            p.floater.buoyancy_x,
            p.floater.buoyancy_z - p.floater.metacentric_radius,
        );
        sum -= metacentre * (rho * g * p.floater.displacement);
        let predicted = (-sum.x).atan2(sum.y);
        let s = plant.state();
        assert!(
            (s.position[PITCH] - predicted).abs() < 1e-6,
            "pitch {} vs formula {predicted}",
            s.position[PITCH]
        );
        // The solver agrees to round-off, and the draft at the centre of buoyancy is the design
        // draft again (weight = buoyancy).
        let eq = Plant::equilibrium(&p, q_b).unwrap();
        assert!((eq.position[PITCH] - predicted).abs() < 1e-10);
        let (sn, cs) = predicted.sin_cos();
        let zb = p.floater.buoyancy_z;
        let z = zb - (-sn * p.floater.buoyancy_x + cs * zb);
        assert!((eq.position[HEAVE] - z).abs() < 1e-10);
    }
}

/// (d) Free floating (no gravity, buoyancy, damping or added mass): the arm moves by its
/// servos, the floater recoils, and the system's centre of mass does not move, nor does its
/// angular momentum about it leave zero.
#[test]
fn the_centre_of_mass_stays_put_while_the_arm_moves() {
    let mut p = common::undamped(PlantParams {
        gravity: 0.0,
        ..PlantParams::default()
    });
    p.floater.added_mass = Default::default();
    p.payload.mass = 0.3;
    // The equations conserve the momentum; RK4 keeps it to its O(h^4) truncation error, which
    // the servo steps (joint accelerations up to 500 rad/s^2) make a slow drift of the centre
    // of mass: about 1e-7 m over these 6 s at the default 1 ms, 4e-9 m at 0.5 ms, 3e-10 m at
    // the 0.25 ms used here.
    p.internal_step = 2.5e-4;
    // Limits out of reach: the servo response is the smooth second-order one.
    for s in &mut p.servos {
        s.velocity_limit = 1e3;
        s.acceleration_limit = 1e4;
    }
    let q0 = [0.2, 0.7, -0.4];
    let mut plant = Plant::new(&p, q0).unwrap();
    let com0 = plant.system_com();
    let mut floater_moved: f64 = 0.0;
    let mut peak: f64 = 0.0;
    let mut worst: f64 = 0.0;
    for (k, cmd) in [[0.9, -0.3, 0.6], [-0.5, 0.8, 1.2], q0].iter().enumerate() {
        for _ in 0..2000 {
            plant.step(&PlantInputs::hold(*cmd), H).unwrap();
            let drift = (plant.system_com() - com0).norm();
            worst = worst.max(drift);
            assert!(drift < 1e-9, "segment {k}: centre of mass moved {drift:e}");
            let (h, scale) = angular_momentum(&plant);
            peak = peak.max(scale);
            // Not a linear invariant: RK4 keeps it to its truncation error, (omega h)^5 ~ 3e-9
            // of the servo's omega = 20 rad/s.
            assert!(h.abs() < 1e-8 * peak, "angular momentum {h:e} of {peak}");
            let s = plant.state().position;
            floater_moved = floater_moved.max(Vector2::new(s[SURGE], s[HEAVE]).norm());
        }
    }
    assert!(
        floater_moved > 0.05,
        "the floater recoiled: {floater_moved}"
    );
    println!("centre of mass: largest drift {worst:e} m while the floater moved {floater_moved} m");
}

/// Angular momentum of the whole system about its centre of mass (y) \[kg m^2/s\], and the sum
/// of its bodies' magnitudes (its scale).
fn angular_momentum(plant: &Plant) -> (f64, f64) {
    let m = plant.model();
    let s = plant.state();
    let kin = Kinematics::new(m, &s.position);
    let com = plant.system_com();
    let origin = Vector2::new(s.position[SURGE], s.position[HEAVE]);
    let cross = |d: Vector2<f64>, v: Vector2<f64>| d.y * v.x - d.x * v.y;
    let v0 = Vector2::new(s.velocity[SURGE], s.velocity[HEAVE]);
    let mut parts = vec![
        m.floater_mass * cross(origin - com, v0),
        m.floater_inertia * s.velocity[PITCH],
    ];
    let mut psi_d = s.velocity[PITCH];
    for i in 0..3 {
        psi_d += s.velocity[JOINT + i];
        let v = kin.jacobian(&kin.com[i], Some(i)) * s.velocity;
        parts.push(m.links[i].mass * cross(origin + kin.com[i] - com, v));
        parts.push(m.links[i].inertia * psi_d);
    }
    let v = kin.jacobian(&kin.ee, Some(2)) * s.velocity;
    parts.push(m.payload_mass * cross(origin + kin.ee - com, v));
    parts.push(m.payload_inertia * psi_d);
    (
        parts.iter().sum(),
        parts.iter().map(|p| p.abs()).sum::<f64>().max(1e-3),
    )
}

/// The reaction moment on the floater and the servo torques equal the Newton-Euler balance of
/// the arm computed from `uvms_zmp`'s earth-frame point accelerations (`Chain::point_motion`):
/// `M_arm = sum [d x F_ext - d x m a - I psi_dd]` about the CG, and
/// `tau_j = sum_{i >= j} [d_j x m a + I psi_dd - d_j x F_ext]` about joint j.
#[test]
fn reaction_moment_and_torques_match_newton_euler() {
    let mut p = PlantParams::default();
    p.payload.mass = 0.3;
    p.payload.volume = 1e-4;
    let chain = common::chain_of(&p);
    let q = common::v2_start(&p);
    let mut plant = Plant::at_equilibrium(&p, q).unwrap();
    let inputs = PlantInputs::hold([q[0] + 0.5, q[1] - 0.5, q[2] + 0.3]);
    let (g, rho) = (p.gravity, p.water_density);
    let cross = |d: Vector2<f64>, f: Vector2<f64>| d.y * f.x - d.x * f.y;
    let mut worst: f64 = 0.0;
    for k in 0..3000 {
        let o = *plant.step(&inputs, H).unwrap();
        if k % 50 != 0 {
            continue;
        }
        let s = plant.state();
        let a = plant.acceleration();
        let sv = |v: &SVector<f64, 6>| SVector::<f64, 3>::from([v[3], v[4], v[5]]);
        let (links, payload) = chain.point_motion(
            &sv(&s.position),
            &sv(&s.velocity),
            &sv(a),
            [s.position[PITCH], s.velocity[PITCH], a[PITCH]],
        );
        let kin = Kinematics::new(plant.model(), &s.position);
        let a0 = Vector2::new(a[SURGE], a[HEAVE]);
        // Loads of each arm body: (point, force) pairs, and its inertial terms.
        let mut m_arm = 0.0;
        let mut tau = [0.0; 3];
        for (i, l) in p.links.iter().enumerate() {
            let weight = (kin.com[i], Vector2::new(0.0, l.mass * g));
            let buoy = (kin.cob[i], Vector2::new(0.0, -rho * g * l.volume));
            let inertial = links[i].acc + a0;
            let rot = l.com_inertia() * links[i].omega_dot;
            m_arm += cross(weight.0, weight.1) + cross(buoy.0, buoy.1)
                - cross(kin.com[i], inertial * l.mass)
                - rot;
            for (j, t) in tau.iter_mut().enumerate().take(i + 1) {
                let o = kin.joints[j];
                *t += cross(kin.com[i] - o, inertial * l.mass) + rot
                    - cross(weight.0 - o, weight.1)
                    - cross(buoy.0 - o, buoy.1);
            }
        }
        let fp = Vector2::new(0.0, p.payload.mass * g - rho * g * p.payload.volume);
        let ap = payload.acc + a0;
        m_arm += cross(kin.ee, fp) - cross(kin.ee, ap * p.payload.mass);
        for (j, t) in tau.iter_mut().enumerate() {
            let o = kin.joints[j];
            *t += cross(kin.ee - o, ap * p.payload.mass) - cross(kin.ee - o, fp);
        }
        let scale = 1.0 + m_arm.abs();
        worst = worst.max((o.manipulator_pitch_moment - m_arm).abs() / scale);
        for (j, (got, want)) in o.joint_torque.iter().zip(tau).enumerate() {
            assert!(
                (got - want).abs() < 1e-9 * (1.0 + want.abs()),
                "tau_{j}: {got} vs {want}"
            );
        }
    }
    assert!(worst < 1e-9, "{worst:e}");
}

/// At rest the arm's moment on the floater is its weight-in-water moment about the CG, and it
/// balances the floater's own buoyancy moment.
#[test]
fn reaction_moment_at_rest_is_the_arm_weight_moment() {
    let p = PlantParams::default();
    let q = common::v2_end(&p);
    let plant = Plant::at_equilibrium(&p, q).unwrap();
    let kin = Kinematics::new(plant.model(), &plant.state().position);
    let (g, rho) = (p.gravity, p.water_density);
    let mut expected = 0.0;
    for i in 0..3 {
        expected +=
            -p.links[i].mass * g * kin.com[i].x + rho * g * p.links[i].volume * kin.cob[i].x;
    }
    let o = plant.outputs();
    assert!(
        (o.manipulator_pitch_moment - expected).abs() < 1e-9,
        "{} vs {expected}",
        o.manipulator_pitch_moment
    );
    // At -20 deg with x_zmp = -10 mm the arm's weight in water is aft of the CG: a nose-up moment
    // of 0.59 N m, which the buoyancy through the metacentre (now forward of the CG's vertical
    // by less than the arm's lever) balances.
    assert!(
        (expected - 0.5 * 12.0 * g * 0.010).abs() < 1e-3,
        "{expected}"
    );
    let m = Vector2::new(
        p.floater.buoyancy_x,
        p.floater.buoyancy_z - p.floater.metacentric_radius,
    );
    let th = plant.state().position[PITCH];
    let m_earth_x = th.cos() * m.x + th.sin() * m.y;
    let buoyancy_moment = rho * g * p.floater.displacement * m_earth_x;
    assert!((expected + buoyancy_moment).abs() < 1e-9);
}
