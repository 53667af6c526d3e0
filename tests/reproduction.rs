//! The paper's section IV simulation, reproduced: PI and RR from the same start configuration
//! follow the cubic line from (0, 0.55) m to (0.1, 0.55) m in 6 s at 1 kHz, floater level.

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

#[test]
fn pi_x_zmp_crosses_zero_between_2_5_and_3_5_s() {
    let (pi, _) = runs();
    let t = pi
        .summary
        .x_zmp_zero_crossing
        .expect("PI's x_zmp crosses zero");
    assert!((2.5..=3.5).contains(&t), "crossing at {t} s");
    // It crosses once, from below, as in Fig. 10.
    assert!(pi.summary.initial_x_zmp < 0.0 && pi.summary.final_x_zmp > 0.0);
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
fn rr_stays_inside_joint_and_speed_limits() {
    let (pi, rr) = runs();
    let config = Config::default();
    for run in [pi, rr] {
        assert!(run.summary.limits_respected, "{:?}", run.mode);
        for row in &run.rows {
            for i in 0..3 {
                let l = &config.links[i];
                assert!(row.q[i] >= l.q_min && row.q[i] <= l.q_max);
                assert!(row.qd[i].abs() <= l.qd_max + 1e-12);
            }
        }
    }
}

#[test]
fn both_start_from_the_same_configuration_and_diverge() {
    let (pi, rr) = runs();
    assert_eq!(pi.rows[0].q, rr.rows[0].q);
    let d: f64 = (0..3)
        .map(|i| (pi.rows[6000].q[i] - rr.rows[6000].q[i]).abs())
        .sum();
    assert!(
        d > 0.05,
        "RR must use the self-motion: joint difference {d} rad"
    );
}

#[test]
fn a_start_off_the_trajectory_is_refused_naming_the_field() {
    let mut config = Config::default();
    config.simulation.q0 = vec![0.0, 0.0, 0.0];
    let err = simulation::run(&config, Mode::PseudoInverse).unwrap_err();
    assert!(err.to_string().contains("simulation.q0"), "{err}");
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
            let full = dynamic_x_zmp(&chain, config.floater.mass, config.gravity, &q, &z, &z, pitch);
            prop_assert!((quasi - full).abs() < 1e-12, "{quasi} vs {full}");
            // And it is the centre of mass of the bodies in the earth frame.
            let pose = chain.forward(&q).in_earth(pitch);
            let com_x = (0..3).map(|i| chain.links[i].mass * pose.coms[i].x).sum::<f64>()
                + payload * pose.ee.x;
            prop_assert!((com_x / total - quasi).abs() < 1e-12);
        }
    }
}
