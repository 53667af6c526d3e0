//! The monitors the loop runs each cycle and before Torque Enable: pure functions and small
//! state machines over fixed arrays, no I/O, no allocation.

use super::{Fault, Source};
use crate::config::MAX_JOINTS;
use crate::config::{JointLimits, OnLimit};

/// Late cycles (`safety.max_late_periods`, `safety.max_overruns`).
///
/// A cycle is an overrun when it ends after the next deadline (`docs/hil.md`); this many in a
/// row is a fault. A cycle that starts more than `max_late_periods` periods after the previous
/// one is a fault before its FMU step, so that no step covers more than that many periods.
#[derive(Clone, Copy, Debug)]
pub struct LateMonitor {
    max_late_periods: u64,
    max_overruns: u32,
    in_a_row: u32,
    overruns: u64,
}

impl LateMonitor {
    /// The monitor with its bounds.
    pub fn new(max_late_periods: u32, max_overruns: u32) -> LateMonitor {
        LateMonitor {
            max_late_periods: u64::from(max_late_periods),
            max_overruns,
            in_a_row: 0,
            overruns: 0,
        }
    }

    /// Before the step: it covers `periods` periods (1 when on time). An error when that is
    /// more than the bound; the step must not be taken.
    pub fn check_step(&self, periods: u64, h: f64) -> Result<(), Fault> {
        if periods > self.max_late_periods {
            return Err(Fault::of(
                Source::Timing,
                "runner",
                format!(
                    "the cycle started {periods} periods ({:.1} ms) after the previous one, more than safety.max_late_periods = {}; the FMU was not stepped",
                    periods as f64 * h * 1e3,
                    self.max_late_periods
                ),
            ));
        }
        Ok(())
    }

    /// After the cycle: whether it ended after the next deadline. An error after
    /// `max_overruns` in a row.
    pub fn cycle_ended(&mut self, late: bool) -> Result<(), Fault> {
        if !late {
            self.in_a_row = 0;
            return Ok(());
        }
        self.overruns += 1;
        self.in_a_row += 1;
        if self.in_a_row >= self.max_overruns {
            return Err(Fault::of(
                Source::Timing,
                "runner",
                format!(
                    "{} cycles in a row ended after the next deadline (safety.max_overruns = {})",
                    self.in_a_row, self.max_overruns
                ),
            ));
        }
        Ok(())
    }

    /// Overruns so far.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }
}

/// Before Torque Enable: every measured position inside its joint's limits, and the FMU's
/// first command within `max_start_error` of it.
pub fn check_start(
    limits: &[JointLimits],
    q_meas: &[f64],
    q_first: &[f64],
    max_start_error: f64,
) -> Result<(), Fault> {
    for (i, ((lim, &q), &c)) in limits.iter().zip(q_meas).zip(q_first).enumerate() {
        if !(q.is_finite() && q >= lim.min && q <= lim.max) {
            return Err(Fault::of(
                Source::Motion,
                format!("joint {}", i + 1),
                format!(
                    "measured at {q:.4} rad, outside joints[{i}]'s limits [{}, {}]: move it inside by hand (torque off) before a run",
                    lim.min, lim.max
                ),
            ));
        }
        let e = (c - q).abs();
        // a NaN command is refused too
        if e.is_nan() || e > max_start_error {
            return Err(Fault::of(
                Source::Motion,
                format!("joint {}", i + 1),
                format!(
                    "the controller's first command {c:.4} rad is {e:.4} rad from the measured {q:.4} rad, more than safety.max_start_error = {max_start_error} rad; the torque was not enabled"
                ),
            ));
        }
    }
    Ok(())
}

/// The speed and acceleration limits on the goals (as ros2_control's joint_limits does for
/// position commands): each goal may move at most `max_speed · dt` from the last one sent,
/// and its speed may change by at most `max_accel · dt` from the last cycle's.
#[derive(Clone, Copy, Debug)]
pub struct MotionLimiter {
    n: usize,
    max_speed: f64,
    max_accel: f64,
    policy: OnLimit,
    last: [f64; MAX_JOINTS],
    speed: [f64; MAX_JOINTS],
    limited: u64,
}

impl MotionLimiter {
    /// The limiter for `n` joints, starting at rest at `start` (the first goals sent).
    pub fn new(
        n: usize,
        max_speed: f64,
        max_accel: f64,
        policy: OnLimit,
        start: &[f64],
    ) -> MotionLimiter {
        let mut last = [0.0; MAX_JOINTS];
        last[..n].copy_from_slice(&start[..n]);
        MotionLimiter {
            n,
            max_speed,
            max_accel,
            policy,
            last,
            speed: [0.0; MAX_JOINTS],
            limited: 0,
        }
    }

    /// Limits `goals` for a cycle of `dt` seconds, in place. Returns whether a goal was
    /// clamped; with `on_limit = "fault"`, a goal beyond the limits is an error instead, and
    /// `goals` is left as it was (nothing must be sent).
    pub fn limit(&mut self, dt: f64, goals: &mut [f64]) -> Result<bool, Fault> {
        let mut clamped = false;
        let mut out = [0.0; MAX_JOINTS];
        let mut v_out = [0.0; MAX_JOINTS];
        for i in 0..self.n {
            let v_want = (goals[i] - self.last[i]) / dt;
            let dv = self.max_accel * dt;
            let lo = (self.speed[i] - dv).max(-self.max_speed);
            let hi = (self.speed[i] + dv).min(self.max_speed);
            // `lo <= hi` always: |speed| <= max_speed after every cycle
            let v = v_want.clamp(lo, hi);
            if v != v_want {
                if self.policy == OnLimit::Fault {
                    return Err(Fault::of(
                        Source::Motion,
                        format!("joint {}", i + 1),
                        format!(
                            "goal {:.4} rad moves at {v_want:.3} rad/s from the last goal {:.4} rad (speed {:.3} rad/s): beyond safety.max_speed = {} rad/s or safety.max_accel = {} rad/s^2; not sent",
                            goals[i], self.last[i], self.speed[i], self.max_speed, self.max_accel
                        ),
                    ));
                }
                clamped = true;
            }
            out[i] = self.last[i] + v * dt;
            v_out[i] = v;
        }
        goals[..self.n].copy_from_slice(&out[..self.n]);
        self.last[..self.n].copy_from_slice(&out[..self.n]);
        self.speed[..self.n].copy_from_slice(&v_out[..self.n]);
        if clamped {
            self.limited += 1;
        }
        Ok(clamped)
    }

    /// Cycles with a clamped goal so far.
    pub fn limited(&self) -> u64 {
        self.limited
    }
}

/// The tracking error: |q_meas − q_cmd| of each joint, between the goal sent in one cycle and
/// the position read in the next, above `max_error` for longer than `max_time` is a fault.
#[derive(Clone, Copy, Debug)]
pub struct TrackingMonitor {
    n: usize,
    max_error: f64,
    max_time: f64,
    above: [f64; MAX_JOINTS],
    worst: f64,
}

impl TrackingMonitor {
    /// The monitor for `n` joints.
    pub fn new(n: usize, max_error: f64, max_time: f64) -> TrackingMonitor {
        TrackingMonitor {
            n,
            max_error,
            max_time,
            above: [0.0; MAX_JOINTS],
            worst: 0.0,
        }
    }

    /// One cycle of `dt` seconds: the positions read now against the goals sent last.
    pub fn check(&mut self, dt: f64, q_meas: &[f64], q_sent: &[f64]) -> Result<(), Fault> {
        for i in 0..self.n {
            let e = (q_meas[i] - q_sent[i]).abs();
            self.worst = self.worst.max(e);
            if e > self.max_error {
                self.above[i] += dt;
                if self.above[i] > self.max_time {
                    return Err(Fault::of(
                        Source::Motion,
                        format!("joint {}", i + 1),
                        format!(
                            "tracking error {e:.4} rad (measured {:.4}, goal {:.4}) above safety.max_tracking_error = {} rad for {:.3} s (safety.tracking_time_s = {})",
                            q_meas[i], q_sent[i], self.max_error, self.above[i], self.max_time
                        ),
                    ));
                }
            } else {
                self.above[i] = 0.0;
            }
        }
        Ok(())
    }

    /// The largest tracking error seen \[rad\].
    pub fn worst(&self) -> f64 {
        self.worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lim(a: f64) -> JointLimits {
        JointLimits { min: -a, max: a }
    }

    #[test]
    fn start_refuses_outside_limits_and_far_commands() {
        let l = [lim(1.0), lim(2.0)];
        assert!(check_start(&l, &[0.1, 0.2], &[0.12, 0.19], 0.05).is_ok());
        let e = check_start(&l, &[1.2, 0.2], &[1.2, 0.2], 0.05).unwrap_err();
        assert!(e.what.contains("outside joints[0]'s limits"), "{e}");
        let e = check_start(&l, &[0.1, 0.2], &[0.1, 0.9], 0.05).unwrap_err();
        assert_eq!(e.device, "joint 2");
        assert!(check_start(&l, &[0.1, 0.2], &[0.1, f64::NAN], 0.05).is_err());
        assert!(check_start(&l, &[f64::NAN, 0.2], &[0.1, 0.2], 0.05).is_err());
    }

    #[test]
    fn late_monitor_counts_overruns_in_a_row() {
        let mut m = LateMonitor::new(3, 3);
        assert!(m.check_step(3, 0.005).is_ok());
        assert!(m.check_step(4, 0.005).is_err());
        assert!(m.cycle_ended(true).is_ok());
        assert!(m.cycle_ended(true).is_ok());
        assert!(m.cycle_ended(false).is_ok());
        assert!(m.cycle_ended(true).is_ok());
        assert!(m.cycle_ended(true).is_ok());
        assert!(m.cycle_ended(true).is_err());
        assert_eq!(m.overruns(), 5);
    }

    #[test]
    fn a_jump_is_clamped_or_refused() {
        let mut m = MotionLimiter::new(1, 2.0, 20.0, OnLimit::Clamp, &[0.0]);
        let mut g = [1.0];
        assert!(m.limit(0.005, &mut g).unwrap());
        // from rest: at most max_accel * dt^2 in the first cycle
        assert!((g[0] - 20.0 * 0.005 * 0.005).abs() < 1e-15, "{}", g[0]);
        let mut f = MotionLimiter::new(1, 2.0, 20.0, OnLimit::Fault, &[0.0]);
        let mut g = [1.0];
        assert!(f.limit(0.005, &mut g).is_err());
        assert_eq!(g[0], 1.0, "left as it was");
    }

    proptest! {
        // Whatever the goals, the goals sent never move faster than max_speed and their speed
        // never changes faster than max_accel; goals inside the limits pass unchanged.
        #[test]
        fn limiter_holds_its_bounds_every_step(
            goals in proptest::collection::vec(-3.0f64..3.0, 1..200),
            dt in 0.001f64..0.02,
        ) {
            let (vmax, amax) = (2.0, 20.0);
            let mut m = MotionLimiter::new(1, vmax, amax, OnLimit::Clamp, &[0.0]);
            let (mut last, mut v_last) = (0.0f64, 0.0f64);
            for &g in &goals {
                let mut x = [g];
                let clamped = m.limit(dt, &mut x).unwrap();
                let v = (x[0] - last) / dt;
                prop_assert!(v.abs() <= vmax * (1.0 + 1e-9), "{v}");
                prop_assert!((v - v_last).abs() <= amax * dt * (1.0 + 1e-9) + 1e-12);
                let want = (g - last) / dt;
                if !clamped {
                    prop_assert!((x[0] - g).abs() < 1e-12);
                    prop_assert!(want.abs() <= vmax * (1.0 + 1e-9));
                }
                last = x[0];
                v_last = v;
            }
        }
    }

    #[test]
    fn tracking_needs_the_error_for_longer_than_the_time() {
        let mut t = TrackingMonitor::new(1, 0.1, 0.02);
        for _ in 0..4 {
            assert!(t.check(0.005, &[0.5], &[0.0]).is_ok());
        }
        assert!(t.check(0.005, &[0.5], &[0.0]).is_err());
        let mut t = TrackingMonitor::new(1, 0.1, 0.02);
        for _ in 0..100 {
            assert!(t.check(0.005, &[0.5], &[0.0]).is_ok());
            assert!(t.check(0.005, &[0.0], &[0.0]).is_ok());
        }
    }
}
