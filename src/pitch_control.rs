//! Pitch feedback through the ZMP target: this project's extension of the paper's Section V.2.
//!
//! The paper holds the EE depth and moves `x_zmp` to pitch the floater: from 0 to -20 deg by
//! moving `x_zmp` from -110 mm to -10 mm, i.e. forward (+x) for nose-down. Physically, with the
//! buoyancy acting up through the centre of buoyancy, shifting the system's mass forward makes a
//! nose-down moment, and the floater settles where the hydrostatic restoring moment balances it.
//! The paper commands the ZMP target itself (open loop: `Mode::RedundancyResolution` with a
//! scheduled target, `config/pitch_experiment.toml`). This mode closes the loop on the measured
//! pitch instead, with a law of this project's:
//!
//! ```text
//! e       = pitch_ref - pitch
//! Delta_x = delta_x0 - k_ff pitch_ref - k_p e - k_i int(e) dt + k_d pitch_rate
//! ```
//!
//! clamped to `[delta_min, delta_max]`. The offset `delta_x0` is the ZMP of the floater's balance
//! at zero pitch: given, or (the default) taken from the measured state when the controller is
//! initialized, `x_zmp + k_ff pitch`, on the assumption that the floater floats in equilibrium
//! then. With the paper's start (level at -110 mm) this gives -110 + 0.29 * 0.349 = -9 mm for
//! -20 deg, the paper's -10 mm. Conditional integration (the integral does not wind
//! up while the output is clamped and the error would push it further). The feed-forward `k_ff`
//! is the static ZMP shift per radian of pitch: the paper's experiment gives 0.1 m / 0.35 rad,
//! about 0.29 m/rad, the default. Signs: raising the nose (positive pitch) needs the ZMP aft
//! (negative), hence the minus signs on the error terms.

use crate::config::PitchControlConfig;

/// The law above, with its integrator state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchController {
    params: PitchControlConfig,
    offset: f64,
    integral: f64,
}

impl PitchController {
    /// A controller with an empty integrator.
    pub fn new(params: PitchControlConfig) -> Self {
        PitchController {
            params,
            offset: params.delta_x0.unwrap_or(0.0),
            integral: 0.0,
        }
    }

    /// Sets the offset `delta_x0` from the measured state at initialization, unless the
    /// parameters give it: `x_zmp + k_ff pitch` (floating in balance now).
    pub fn initialize_offset(&mut self, x_zmp: f64, pitch: f64) {
        self.offset = self
            .params
            .delta_x0
            .unwrap_or(x_zmp + self.params.k_ff * pitch);
    }

    /// The offset `delta_x0` in force \[m\].
    pub fn offset(&self) -> f64 {
        self.offset
    }

    /// Restores the offset (for restoring a saved controller state).
    pub fn set_offset(&mut self, offset: f64) {
        self.offset = offset;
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
        let offset = self.offset;
        let e = pitch_ref - pitch;
        let unclamped = |integral: f64| {
            offset - p.k_ff * pitch_ref - p.k_p * e - p.k_i * integral + p.k_d * pitch_rate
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
    fn the_offset_comes_from_the_balance_at_initialization() {
        // The paper: level at x_zmp = -110 mm; -20 deg then needs about -10 mm.
        let mut c = PitchController::new(PitchControlConfig::default());
        c.initialize_offset(-0.110, 0.0);
        assert_eq!(c.offset(), -0.110);
        let target = c.update(-20f64.to_radians(), -20f64.to_radians(), 0.0, -0.01, 0.001);
        assert!((target + 0.010).abs() < 2e-3, "{target}");
        // Given explicitly, it wins.
        let p = PitchControlConfig {
            delta_x0: Some(0.02),
            ..PitchControlConfig::default()
        };
        let mut c = PitchController::new(p);
        c.initialize_offset(-0.110, 0.0);
        assert_eq!(c.offset(), 0.02);
    }

    #[test]
    fn zero_error_at_the_feed_forward_point_is_steady() {
        let mut c = PitchController::new(PitchControlConfig::default());
        let a = c.update(-0.2, -0.2, 0.0, 0.058, 0.01);
        let b = c.update(-0.2, -0.2, 0.0, 0.058, 0.01);
        assert_eq!(a, b);
    }
}
