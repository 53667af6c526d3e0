//! The paper's section IV simulation, reproduced: PI and RR from the same start configuration
//! follow the cubic line from (0, 0.55) m to (0.1, 0.55) m in 6 s at 1 kHz, floater level. The
//! default start is calibrated (PI crosses zero at 3 s, as in Fig. 10), so the claims are also
//! checked at starts that were not.

use std::sync::OnceLock;

use uvms_zmp::simulation::{self, Run};
use uvms_zmp::{Config, Mode};

fn runs() -> &'static (Run, Run) {
    static RUNS: OnceLock<(Run, Run)> = OnceLock::new();
    RUNS.get_or_init(|| {
        let config = Config::default();
        (
            simulation::run(&config, Mode::PseudoInverse).unwrap(),
            simulation::run(&config, Mode::RedundancyResolution).unwrap(),
        )
    })
}

#[test]
fn both_methods_track_the_line_within_1_mm_at_every_step() {
    let (pi, rr) = runs();
    for run in [pi, rr] {
        assert_eq!(run.rows.len(), 6001);
        for row in &run.rows {
            assert!(
                row.tracking_error <= 1e-3,
                "{:?} at t = {}: {} m",
                run.mode,
                row.t,
                row.tracking_error
            );
            // The reference really is the paper's line.
            assert!((row.ee_des[1] - 0.55).abs() < 1e-12);
        }
        let last = run.rows.last().unwrap();
        assert!((last.ee_des[0] - 0.1).abs() < 1e-12 && (last.t - 6.0).abs() < 1e-9);
    }
}

/// The shape of RR's approach to the ZMP target, as the paper's Figs. 10 and 12 describe it:
/// `|x_zmp - Delta_x|` non-increasing (within 0.05 mm) from the start until it first enters
/// 1 mm, never more than 2 mm afterwards, and never more than 1 mm to the other side.
fn check_approach(run: &Run, what: &str) -> Result<(), String> {
    let err: Vec<f64> = run.rows.iter().map(|r| r.x_zmp - r.delta_x).collect();
    let side = err[0].signum();
    let first_in = err.iter().position(|e| e.abs() <= 1e-3).ok_or_else(|| {
        format!(
            "{what}: never within 1 mm (ends at {:e} m)",
            err[err.len() - 1]
        )
    })?;
    let mut lowest = err[0].abs();
    for (k, e) in err[..=first_in].iter().enumerate() {
        if e.abs() > lowest + 0.05e-3 {
            return Err(format!(
                "{what}: |x_zmp - delta_x| rose to {:.4} mm at t = {:.3} s after {:.4} mm",
                e.abs() * 1e3,
                run.rows[k].t,
                lowest * 1e3
            ));
        }
        lowest = lowest.min(e.abs());
    }
    for (k, e) in err.iter().enumerate().skip(first_in) {
        if e.abs() > 2e-3 {
            return Err(format!(
                "{what}: left 2 mm ({:.4} mm) at t = {:.3} s",
                e * 1e3,
                run.rows[k].t
            ));
        }
    }
    for (k, e) in err.iter().enumerate() {
        if -side * e > 1e-3 {
            return Err(format!(
                "{what}: {:.4} mm to the other side at t = {:.3} s",
                e * 1e3,
                run.rows[k].t
            ));
        }
    }
    Ok(())
}

#[test]
fn rr_approaches_the_zmp_target_without_overshoot() {
    let (_, rr) = runs();
    check_approach(rr, "default start").unwrap();
    assert!(rr.summary.opposite_excursion < 1e-3);
}

/// Every step of a run inside the position, speed and acceleration limits (the latter two are
/// checked against the commanded rates, which the ideal servos follow).
fn check_limits(config: &Config, run: &Run) {
    for w in run.rows.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        for i in 0..3 {
            let l = &config.links[i];
            assert!(
                b.q[i] >= l.q_min && b.q[i] <= l.q_max,
                "{:?} t = {}",
                run.mode,
                b.t
            );
            assert!(
                b.qd[i].abs() <= l.qd_max + 1e-12,
                "{:?} t = {}",
                run.mode,
                b.t
            );
            let dt = b.t - a.t;
            let accel = (b.qd[i] - a.qd[i]) / dt;
            assert!(
                accel.abs() <= l.qdd_max * (1.0 + 1e-6),
                "{:?} joint {} at t = {}: {accel} rad/s^2",
                run.mode,
                i + 1,
                b.t
            );
        }
    }
}

#[test]
fn every_step_keeps_the_total_speed_and_acceleration_limits() {
    let (pi, rr) = runs();
    let config = Config::default();
    check_limits(&config, pi);
    check_limits(&config, rr);
    assert!(rr.summary.limits_respected && pi.summary.limits_respected);
    // The acceleration limit binds in RR's start (the self-motion ramps up), and the status
    // says so in exactly those steps: not in PI, which never comes near it.
    assert!(rr.summary.max_accel_ratio > 0.99);
    assert!(rr.rows.iter().any(|r| r.status & 4 != 0));
    assert!(pi.rows.iter().all(|r| r.status & 4 == 0));
    assert!(rr.rows.iter().all(|r| r.status & 16 == 0));
}

#[test]
fn the_dynamic_zmp_stays_close_to_the_quasi_static_one() {
    let (pi, rr) = runs();
    // The design goal: below the 7.6 mm of the first acceleration-limited design.
    assert!(
        rr.summary.max_dynamic_zmp_difference < 6e-3,
        "{}",
        rr.summary.max_dynamic_zmp_difference
    );
    assert!(pi.summary.max_dynamic_zmp_difference < 1e-3);
}

/// Starts that were not tuned: joint 1 anywhere on the EE start point's self-motion manifold
/// (both elbow branches) where the joints are inside their limits and the target is reachable
/// by self-motion, and the RR figures of the default run must hold there too.
#[test]
fn rr_approaches_without_overshoot_from_other_starts_on_both_branches() {
    use uvms_zmp::config::Elbow;
    let mut checked = 0;
    let mut failures = Vec::new();
    for elbow in [Elbow::Positive, Elbow::Negative] {
        for k in 0..=16 {
            let q1 = -0.9 + 0.1125 * k as f64;
            let mut config = Config::default();
            config.simulation.q1 = q1;
            config.simulation.elbow = elbow;
            let Ok(rr) = simulation::run(&config, Mode::RedundancyResolution) else {
                continue; // out of the joint limits on this branch
            };
            checked += 1;
            eprintln!(
                "{elbow:?} q1 = {q1:+.4}: e(0) = {:+.2} mm, within 2 mm at {:?} s, opposite {:.3} mm, end {:.3} mm, band 2-6 s {:.3}..{:.3} mm, dynamic {:.2} mm, status {}",
                (rr.rows[0].x_zmp - rr.rows[0].delta_x) * 1e3,
                rr.summary.time_to_2mm,
                rr.summary.opposite_excursion * 1e3,
                rr.summary.final_zmp_error * 1e3,
                rr.summary.band_2_6_s.0 * 1e3,
                rr.summary.band_2_6_s.1 * 1e3,
                rr.summary.max_dynamic_zmp_difference * 1e3,
                rr.summary.status_seen
            );
            check_limits(&config, &rr);
            if let Err(e) = check_approach(&rr, &format!("{elbow:?} q1 = {q1:.4}")) {
                failures.push(e);
            }
            assert!(rr.summary.max_tracking_error < 1e-3);
        }
    }
    assert!(checked >= 12, "only {checked} starts were feasible");
    assert!(failures.is_empty(), "{failures:#?}");
}

/// The PI-vs-RR comparison at a start that was not calibrated: joint 1 shifted by 0.1 rad, and
/// the other elbow branch.
#[test]
fn rr_beats_pi_at_uncalibrated_starts() {
    use uvms_zmp::config::Elbow;
    for (q1, elbow) in [
        (uvms_zmp::config::DEFAULT_Q1 + 0.1, Elbow::Positive),
        (uvms_zmp::config::DEFAULT_Q1, Elbow::Negative),
    ] {
        let mut config = Config::default();
        config.simulation.q1 = q1;
        config.simulation.elbow = elbow;
        let pi = simulation::run(&config, Mode::PseudoInverse).unwrap();
        let rr = simulation::run(&config, Mode::RedundancyResolution).unwrap();
        let (rr_err, pi_err) = (rr.summary.final_zmp_error, pi.summary.final_zmp_error);
        assert!(
            rr_err <= 2e-3,
            "{elbow:?} q1 = {q1}: RR ends {rr_err} m off"
        );
        assert!(
            rr_err * 5.0 < pi_err,
            "{elbow:?} q1 = {q1}: RR {rr_err} m, PI {pi_err} m"
        );
        assert!(pi.summary.max_tracking_error < 1e-3 && rr.summary.max_tracking_error < 1e-3);
    }
}

#[test]
fn rr_brings_x_zmp_to_its_target_and_beats_pi_fivefold() {
    let (pi, rr) = runs();
    let rr_err = rr.summary.final_zmp_error;
    let pi_err = pi.summary.final_zmp_error;
    assert!(rr_err <= 2e-3, "RR |x_zmp - delta_x| at 6 s = {rr_err} m");
    assert!(rr_err < pi_err / 5.0, "RR {rr_err} m vs PI {pi_err} m");
}

#[test]
fn a_start_off_the_trajectory_is_refused_naming_the_field() {
    let mut config = Config::default();
    config.simulation.q0 = Some(vec![0.0, 0.0, 0.0]);
    let err = simulation::run(&config, Mode::PseudoInverse).unwrap_err();
    assert!(err.to_string().contains("simulation.q0"), "{err}");
}

#[test]
fn a_start_out_of_reach_of_joints_2_and_3_says_so() {
    let mut config = Config::default();
    config.simulation.q1 = -1.5; // joint 2 then too far from the start point
    let err = simulation::run(&config, Mode::PseudoInverse).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("simulation.q1") && text.contains("out of reach"),
        "{text}"
    );
}

#[test]
fn a_changed_trajectory_start_is_solved_for() {
    let mut config = Config::default();
    config.trajectory.start = [0.05, 0.5];
    config.trajectory.end = [0.15, 0.5];
    let rr = simulation::run(&config, Mode::RedundancyResolution).unwrap();
    assert!(rr.summary.max_tracking_error < 1e-3);
}

mod zmp_paths_agree {
    use nalgebra::SVector;
    use proptest::prelude::*;
    use uvms_zmp::kinematics::{body_to_earth, Chain};
    use uvms_zmp::simulation::dynamic_x_zmp;
    use uvms_zmp::Config;

    proptest! {
        /// The controller's quasi-static ZMP (mass moments) equals the full eq. (11) of the
        /// zmp module evaluated on the chain at rest, at any configuration and pitch, with a
        /// payload: the static x_zmp is the whole system's centre-of-mass x.
        #[test]
        fn quasi_static_equals_full_zmp_at_rest(
            q in prop::array::uniform3(-3.0f64..3.0),
            pitch in -0.6f64..0.6,
            payload in 0.0f64..3.0,
        ) {
            let mut config = Config::default();
            config.payload.mass = payload;
            config.payload.inertia = 0.01;
            let chain = Chain::<3>::from_config(&config).unwrap();
            let q = SVector::from(q);
            let total = config.floater.mass + chain.arm_mass();
            let (moment, _, _) = chain.mass_moment(&chain.forward(&q));
            let quasi = body_to_earth(pitch, &moment).x / total;
            let z = SVector::zeros();
            let full = dynamic_x_zmp(&chain, (config.floater.mass, 0.4), config.gravity, &q, &z, &z, [pitch, 0.0, 0.0]);
            prop_assert!((quasi - full).abs() < 1e-12, "{quasi} vs {full}");
            // And it is the centre of mass of the bodies in the earth frame.
            let pose = chain.forward(&q).in_earth(pitch);
            let com_x = (0..3).map(|i| chain.links[i].mass * pose.coms[i].x).sum::<f64>()
                + payload * pose.ee.x;
            prop_assert!((com_x / total - quasi).abs() < 1e-12);
        }
    }
}

/// Every CSV column is documented, with its unit, where the user reads about the files.
#[test]
fn every_csv_column_is_documented_with_its_unit() {
    let doc = include_str!("../docs/reproduction.md");
    for (name, unit, _) in simulation::CSV_COLUMNS {
        let unit = if unit.is_empty() { "–" } else { unit };
        let row = format!("| `{name}` | {unit} |");
        assert!(
            doc.contains(&row),
            "docs/reproduction.md lacks the row {row:?}"
        );
    }
    assert_eq!(
        simulation::csv_header().split(',').count(),
        simulation::CSV_COLUMNS.len()
    );
}
