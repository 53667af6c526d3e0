//! The joint servos: a position-controlled, Dynamixel-like response with speed and acceleration
//! limits, and the encoder's quantised reading (`docs/plant.md`, eq. (P13)).
//!
//! The law is a velocity reference from the position error, tracked by a first-order velocity
//! loop: `v_ref = clamp(k_ff qd_cmd + sat(omega / (2 zeta) e), +-v_max)` and
//! `qdd = clamp(2 zeta omega (v_ref - qd), +-a_max)`. Unsaturated, this is exactly
//! `qdd = omega^2 e - 2 zeta omega qd (+ 2 zeta omega k_ff qd_cmd)`, the second-order response
//! of natural frequency `omega` and damping ratio `zeta`. `sat` caps the feedback speed at the
//! braking speed `sqrt(2 a_b |e|)` (`a_b = BRAKING_SHARE a_max`), as a Dynamixel's trapezoidal
//! profile does, so that a large step is not overshot for want of deceleration. The speed never exceeds `v_max`: `qd` approaches `v_ref` from inside
//! the limit.

use crate::params::ServoParams;

/// Share of the acceleration limit that the braking speed plans with. The rest covers the linear
/// law's own deceleration below the crossover (a critically damped loop entered at the braking
/// speed peaks at 1.47 `a_b`) and the velocity loop's lag (`qd` follows a falling `v_ref`
/// `a_b / (2 zeta omega)` behind): with 0.5 a large step is not overshot (`tests/servo.rs`).
pub const BRAKING_SHARE: f64 = 0.5;

/// One servo's constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Servo {
    /// Position gain of the velocity reference, `omega / (2 zeta)` \[1/s\].
    position_gain: f64,
    /// Velocity-loop gain `2 zeta omega` \[1/s\].
    velocity_gain: f64,
    velocity_limit: f64,
    acceleration_limit: f64,
    braking: f64,
    feedforward: f64,
    /// Encoder step \[rad\], `None`: no quantisation.
    quantum: Option<f64>,
}

impl Servo {
    /// The servo of `p` (validated).
    pub fn new(p: &ServoParams) -> Self {
        Servo {
            position_gain: p.natural_frequency / (2.0 * p.damping_ratio),
            velocity_gain: 2.0 * p.damping_ratio * p.natural_frequency,
            velocity_limit: p.velocity_limit,
            acceleration_limit: p.acceleration_limit,
            braking: BRAKING_SHARE * p.acceleration_limit,
            feedforward: p.velocity_feedforward,
            quantum: p
                .quantise
                .then(|| core::f64::consts::TAU / f64::from(p.ticks_per_turn)),
        }
    }

    /// The joint acceleration at position `q` and speed `qd` for the command `q_cmd`, `qd_cmd`
    /// \[rad/s^2\].
    #[inline]
    pub fn acceleration(&self, q: f64, qd: f64, q_cmd: f64, qd_cmd: f64) -> f64 {
        let e = q_cmd - q;
        let linear = self.position_gain * e.abs();
        // The braking cap matters only far from the target (above 8 zeta^2 a_b / omega^2), so
        // the law stays linear, and Lipschitz, around e = 0.
        let feedback = if linear * linear > 2.0 * self.braking * e.abs() {
            (2.0 * self.braking * e.abs()).sqrt()
        } else {
            linear
        };
        let v_ref = (self.feedforward * qd_cmd + feedback.copysign(e))
            .clamp(-self.velocity_limit, self.velocity_limit);
        (self.velocity_gain * (v_ref - qd)).clamp(-self.acceleration_limit, self.acceleration_limit)
    }

    /// The reported position: `q` rounded to the nearest encoder tick (ticks counted from the
    /// joint's zero), or `q` itself without quantisation \[rad\].
    #[inline]
    pub fn measure(&self, q: f64) -> f64 {
        match self.quantum {
            Some(d) => (q / d).round() * d,
            None => q,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo(zeta: f64) -> Servo {
        Servo::new(&ServoParams {
            damping_ratio: zeta,
            ..ServoParams::default()
        })
    }

    #[test]
    fn unsaturated_law_is_the_second_order_response() {
        let p = ServoParams::default();
        for zeta in [0.5, 1.0, 1.5] {
            let s = servo(zeta);
            let (q, qd, cmd) = (0.01, 0.02, 0.0);
            let w = p.natural_frequency;
            let expected = w * w * (cmd - q) - 2.0 * zeta * w * qd;
            assert!((s.acceleration(q, qd, cmd, 0.0) - expected).abs() < 1e-12);
        }
    }

    #[test]
    fn quantisation_is_4096_ticks_per_turn() {
        let s = servo(1.0);
        let tick = core::f64::consts::TAU / 4096.0;
        assert_eq!(s.measure(0.0), 0.0);
        assert!((s.measure(0.4 * tick) - 0.0).abs() < 1e-15);
        assert!((s.measure(0.6 * tick) - tick).abs() < 1e-15);
        assert!((s.measure(-100.4 * tick) + 100.0 * tick).abs() < 1e-12);
        let off = Servo::new(&ServoParams {
            quantise: false,
            ..ServoParams::default()
        });
        assert_eq!(off.measure(0.123456789), 0.123456789);
    }
}
