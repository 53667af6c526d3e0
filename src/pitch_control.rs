//! Pitch control through the ZMP target (section V.2 of the paper).
//!
//! The paper holds the EE depth and moves `x_zmp` to pitch the floater: from 0 to -20 deg by
//! moving `x_zmp` from -110 mm to -10 mm, i.e. forward (+x) for nose-down. Physically, with the
//! buoyancy acting up through the centre of buoyancy, shifting the system's mass forward makes a
//! nose-down moment, and the floater settles where the hydrostatic restoring moment balances it.
//! The paper does not state its law; this one is:
//!
//! ```text
//! e       = pitch_ref - pitch
//! Delta_x = delta_x0 - k_ff pitch_ref - k_p e - k_i int(e) dt + k_d pitch_rate
//! ```
//!
//! clamped to `[delta_min, delta_max]`, with conditional integration (the integral does not wind
//! up while the output is clamped and the error would push it further). The feed-forward `k_ff`
//! is the static ZMP shift per radian of pitch: the paper's experiment gives 0.1 m / 0.35 rad,
//! about 0.29 m/rad, the default. Signs: raising the nose (positive pitch) needs the ZMP aft
//! (negative), hence the minus signs on the error terms.

use crate::config::PitchControlConfig;

/// The law above, with its integrator state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchController {
    params: PitchControlConfig,
    integral: f64,
}

impl PitchController {
    /// A controller with an empty integrator.
    pub fn new(params: PitchControlConfig) -> Self {
        PitchController {
            params,
            integral: 0.0,
        }
    }

    /// The integrator's state `int(e) dt` \[rad s\] (for saving the controller state).
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Restores the integrator.
    pub fn set_integral(&mut self, integral: f64) {
        self.integral = integral;
    }

    /// The ZMP target for this step; advances the integrator by `dt`.
    ///
    /// `x_zmp` is the ZMP the arm achieves now. The arm cannot put the ZMP everywhere (reach,
    /// joint limits, the depth task), so besides the output clamp the integrator also stops while
    /// the achieved ZMP lags the target by more than [`PitchController::LAG_TOLERANCE`] in the
    /// direction the integration would push it further.
    pub fn update(
        &mut self,
        pitch_ref: f64,
        pitch: f64,
        pitch_rate: f64,
        x_zmp: f64,
        dt: f64,
    ) -> f64 {
        let p = &self.params;
        let e = pitch_ref - pitch;
        let unclamped = |integral: f64| {
            p.delta_x0 - p.k_ff * pitch_ref - p.k_p * e - p.k_i * integral + p.k_d * pitch_rate
        };
        let push = -p.k_i * e; // sign of the integral's effect on the output
        let out = unclamped(self.integral + e * dt);
        let clamped = (out > p.delta_max && push > 0.0) || (out < p.delta_min && push < 0.0);
        let lag = out - x_zmp;
        let not_following = lag.abs() > Self::LAG_TOLERANCE && lag * push > 0.0;
        if !clamped && !not_following {
            self.integral += e * dt;
        }
        unclamped(self.integral).clamp(p.delta_min, p.delta_max)
    }

    /// How far the achieved ZMP may lag the target before the integrator stops \[m\].
    pub const LAG_TOLERANCE: f64 = 0.005;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrator_stops_while_the_arm_cannot_follow() {
        let mut c = PitchController::new(PitchControlConfig::default());
        // The arm is stuck 5 cm behind whatever is asked: the integral must not grow.
        for _ in 0..1000 {
            let d = c.update(-0.35, 0.0, 0.0, 0.0, 0.01);
            assert!(d > 0.0);
        }
        assert!(c.integral().abs() < 0.01, "integral {}", c.integral());
        // Once the arm follows, it integrates.
        let d = c.update(-0.35, 0.0, 0.0, 0.0, 0.01);
        for _ in 0..10 {
            c.update(-0.35, 0.0, 0.0, d, 0.01);
        }
        assert!(c.integral() < -0.01);
    }

    #[test]
    fn nose_down_command_moves_the_zmp_forward() {
        let mut c = PitchController::new(PitchControlConfig::default());
        let level = c.update(0.0, 0.0, 0.0, 0.0, 0.001);
        let mut c = PitchController::new(PitchControlConfig::default());
        let down = c.update(-20f64.to_radians(), 0.0, 0.0, 0.0, 0.001);
        assert!(down > level + 0.05, "level {level}, nose-down {down}");
    }

    #[test]
    fn output_is_clamped_and_integral_does_not_wind_up() {
        let p = PitchControlConfig::default();
        let mut c = PitchController::new(p);
        let mut d_prev = 0.0;
        for _ in 0..100_000 {
            let d = c.update(-1.0, 0.0, 0.0, d_prev, 0.01);
            d_prev = d;
            assert!(d <= p.delta_max && d >= p.delta_min);
        }
        // Once the error reverses, the output leaves the bound at once.
        let d = c.update(1.0, 0.0, 0.0, d_prev, 0.01);
        assert!(d < p.delta_max);
    }

    #[test]
    fn zero_error_at_the_feed_forward_point_is_steady() {
        let mut c = PitchController::new(PitchControlConfig::default());
        let a = c.update(-0.2, -0.2, 0.0, 0.058, 0.01);
        let b = c.update(-0.2, -0.2, 0.0, 0.058, 0.01);
        assert_eq!(a, b);
    }
}
