//! The paper's Section V.2 experiment, as the paper describes it (redundancy resolution with a
//! scheduled ZMP target and an earth-frame EE trajectory, `config/pitch_experiment.toml`), and
//! this project's pitch-feedback mode on the same scenario, both on the hydrostatic pitch model
//! of the simulation, with its stiffness exact and 30 % off what the feed-forward assumes.

use uvms_zmp::simulation::{self, Run};
use uvms_zmp::{Config, Mode};

fn config(stiffness_factor: f64) -> Config {
    let mut c = Config::pitch_experiment();
    let total_mass = 12.0;
    c.simulation.hydrostatic.stiffness =
        Some(c.gravity * total_mass * c.pitch_control.k_ff * stiffness_factor);
    c
}

fn at(run: &Run, t: f64) -> &simulation::Row {
    run.rows
        .iter()
        .find(|r| r.t >= t - 1e-9)
        .expect("the run reaches t")
}

fn check_limits(config: &Config, run: &Run) {
    assert!(
        run.summary.limits_respected,
        "{:?}: speed ratio {}, acceleration ratio {}, margin {}",
        run.mode,
        run.summary.max_speed_ratio,
        run.summary.max_accel_ratio,
        run.summary.min_limit_margin
    );
    for r in &run.rows {
        for i in 0..3 {
            let l = &config.links[i];
            assert!(r.q[i] >= l.q_min && r.q[i] <= l.q_max);
            assert!(r.qd[i].abs() <= l.qd_max + 1e-12);
            assert!(r.qdd[i].abs() <= l.qdd_max * (1.0 + 1e-6), "t = {}", r.t);
        }
    }
}

#[test]
fn the_papers_experiment_holds_the_depth_and_moves_the_zmp_as_commanded() {
    for factor in [1.0, 1.3, 0.7] {
        let config = config(factor);
        let run = simulation::run(&config, Mode::RedundancyResolution).unwrap();
        check_limits(&config, &run);
        for r in &run.rows {
            // Earth frame: the depth held at 650 mm while the floater pitches, x on its line.
            assert!(
                (r.ee[1] - 0.65).abs() <= 5e-3,
                "x{factor}: depth {} m at t = {}",
                r.ee[1],
                r.t
            );
            assert!(
                (r.ee[0] - r.ee_des[0]).abs() <= 1e-3,
                "x{factor}: x {} m against {} m at t = {}",
                r.ee[0],
                r.ee_des[0],
                r.t
            );
            assert!(
                (r.x_zmp - r.delta_x).abs() <= 2e-3,
                "x{factor}: x_zmp {} m against its target {} m at t = {}",
                r.x_zmp,
                r.delta_x,
                r.t
            );
        }
        // The commands are the paper's: -110 -> -10 mm and (-210, 650) -> (-60, 650) mm.
        assert!((at(&run, 0.0).delta_x + 0.110).abs() < 1e-12);
        assert!((at(&run, 30.0).delta_x + 0.010).abs() < 1e-12);
        assert!((at(&run, 30.0).ee_des[0] + 0.06).abs() < 1e-12);
        assert!((at(&run, 70.0).delta_x + 0.110).abs() < 1e-12);
        // With the stiffness the paper's numbers imply (20 deg per 100 mm), the floater goes to
        // -20 deg and back; 30 % stiffer or softer it goes to -20 deg / 1.3 or / 0.7.
        let expected = -20.0 / factor;
        let held = at(&run, 40.0).pitch.to_degrees();
        assert!(
            (held - expected).abs() < 0.5,
            "x{factor}: pitch {held} deg, expected {expected}"
        );
        assert!(at(&run, 70.0).pitch.to_degrees().abs() < 0.5);
    }
}

#[test]
fn pitch_feedback_reaches_the_commanded_pitch_with_an_uncertain_stiffness() {
    for factor in [1.0, 1.3, 0.7] {
        let config = config(factor);
        let run = simulation::run(&config, Mode::PitchControl).unwrap();
        check_limits(&config, &run);
        let deg = |t: f64| at(&run, t).pitch.to_degrees();
        // The setpoint ramps to -20 deg over 2..10 s: within 1 deg by 15 s, 0.5 deg by 25 s.
        for t in [15.0, 20.0, 25.0, 30.0, 40.0, 48.0] {
            let tol = if t < 25.0 { 1.0 } else { 0.5 };
            assert!(
                (deg(t) + 20.0).abs() < tol,
                "x{factor}: {} deg at {t} s",
                deg(t)
            );
        }
        // Back to level after the return (48..56 s).
        assert!(
            deg(70.0).abs() < 0.5,
            "x{factor}: {} deg at 70 s",
            deg(70.0)
        );
        for r in &run.rows {
            assert!(
                r.tracking_error <= 5e-3,
                "x{factor}: depth error {} at {}",
                r.tracking_error,
                r.t
            );
        }
        // Nose-down needs the ZMP forward of the centre of buoyancy (the paper: +100 mm).
        assert!(at(&run, 40.0).delta_x - at(&run, 0.0).delta_x > 0.05);
        // The offset rule reproduces the paper's target for -20 deg: about -10 mm.
        if factor == 1.0 {
            assert!(
                (at(&run, 40.0).delta_x + 0.010).abs() < 3e-3,
                "{}",
                at(&run, 40.0).delta_x
            );
        }
    }
}
