//! The pitch estimator: a complementary filter that fuses the IMU's pitch and pitch rate.
//!
//! The IMU's pitch is unbiased but noisy from sample to sample. Its rate is smooth to
//! integrate but drifts with the gyro's bias. The filter integrates the rate and pulls the
//! result towards the measured pitch at the crossover frequency `k_p`:
//!
//! ```text
//! omega_hat' = omega_c (omega_m - b_hat - omega_hat)
//! theta_hat' = omega_hat + k_p (theta_m - theta_hat)
//! b_hat'     = -k_i (theta_m - theta_hat)
//! ```
//!
//! Below `k_p` the estimate follows the measured pitch, above it the integrated rate. The bias
//! integrator (`k_i`, 0 switches it off) removes a constant gyro bias; without it the bias
//! leaves a steady pitch error of `b / k_p`.
//!
//! The rate is low-passed (at `omega_c`) before it is integrated. What the controller needs is
//! an estimate that changes little from one step to the next: its null-space motion reacts to
//! a change of x_zmp of a micrometre, and x_zmp moves 0.2 mm per milliradian of pitch. Raw
//! gyro noise integrated moves the estimate `h sigma_rate` per step (5.6 microradians for the
//! MTi at 1 kHz); low-passed first, ten times less. The price is a lag that grows with the
//! pitch acceleration: for a clean IMU the error is `theta'' / (omega_c k_p)` at low
//! frequency (the transfer function `s^2 / ((s + omega_c)(s + k_p))`), 0.8 mrad at the
//! V.2 experiment's peak 0.033 rad/s^2.
//!
//! Each update is the implicit-Euler step of these equations over the step `h`. It is stable
//! for any `h > 0`, and a step cut in two gives nearly the same result as one step.

use crate::config::PitchEstimatorConfig;

/// The filter's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EstimatorState {
    /// Estimated pitch \[rad\].
    pub pitch: f64,
    /// Estimated gyro bias \[rad/s\].
    pub bias: f64,
    /// Low-passed, bias-corrected pitch rate \[rad/s\].
    pub rate: f64,
}

/// The estimator with its parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchEstimator {
    params: PitchEstimatorConfig,
    state: EstimatorState,
    /// The implicit step's coefficients for the last step length (derived data: a step of the
    /// same length, the usual case, divides by nothing).
    coefficients: Coefficients,
}

/// [`PitchEstimator::update`]'s coefficients for one step length `h`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Coefficients {
    h: f64,
    /// `1 / (1 + h omega_c)` and `h omega_c / (1 + h omega_c)`.
    rate_keep: f64,
    rate_take: f64,
    /// With `d = 1 + h k_p + h^2 k_i`: `1 / d`, `h / d` and `(h k_p + h^2 k_i) / d`.
    pitch_keep: f64,
    pitch_rate: f64,
    pitch_take: f64,
    /// `h k_i`.
    bias_gain: f64,
}

impl Coefficients {
    fn of(p: &PitchEstimatorConfig, h: f64) -> Self {
        let a = h * p.rate_cutoff;
        let pull = h * p.crossover + h * h * p.bias_gain;
        let d = 1.0 + pull;
        Coefficients {
            h,
            rate_keep: 1.0 / (1.0 + a),
            rate_take: a / (1.0 + a),
            pitch_keep: 1.0 / d,
            pitch_rate: h / d,
            pitch_take: pull / d,
            bias_gain: h * p.bias_gain,
        }
    }
}

impl PitchEstimator {
    /// An estimator with the given (validated) parameters, at zero.
    pub fn new(params: PitchEstimatorConfig) -> Self {
        PitchEstimator {
            params,
            state: EstimatorState::default(),
            coefficients: Coefficients::of(&params, 1e-3),
        }
    }

    /// Whether the estimator is on; off, [`PitchEstimator::update`] passes the measurement through.
    pub fn enabled(&self) -> bool {
        self.params.enabled
    }

    /// Starts at the measured pitch and rate, with no bias.
    pub fn initialize(&mut self, pitch: f64, rate: f64) {
        self.state = EstimatorState {
            pitch,
            bias: 0.0,
            rate,
        };
    }

    /// The state, to save.
    pub fn state(&self) -> EstimatorState {
        self.state
    }

    /// Restores a saved state.
    pub fn set_state(&mut self, state: EstimatorState) {
        self.state = state;
    }

    /// Takes the measurements held over the step `h` (positive) and returns the estimated
    /// `(pitch, rate)` at its end. Off, returns the measurements and keeps them as the state.
    pub fn update(&mut self, pitch_meas: f64, rate_meas: f64, h: f64) -> (f64, f64) {
        if !self.params.enabled {
            self.initialize(pitch_meas, rate_meas);
            return (pitch_meas, rate_meas);
        }
        if self.coefficients.h != h {
            self.coefficients = Coefficients::of(&self.params, h);
        }
        let c = &self.coefficients;
        let s = &mut self.state;
        // Implicit Euler, the rate first: rate_new = (rate + a (omega_m - b)) / (1 + a). Then
        // (theta_hat, b_hat) together: with e = theta_m - theta_new,
        //   theta_new = theta + h (rate_new + k_p e - ...),  b_new = b - h k_i e,
        // which solved for theta_new is (theta + h rate_new + (h k_p + h^2 k_i) theta_m) / d.
        s.rate = c.rate_keep * s.rate + c.rate_take * (rate_meas - s.bias);
        let theta = c.pitch_keep * s.pitch + c.pitch_rate * s.rate + c.pitch_take * pitch_meas;
        s.bias -= c.bias_gain * (pitch_meas - theta);
        s.pitch = theta;
        (s.pitch, s.rate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on() -> PitchEstimatorConfig {
        PitchEstimatorConfig {
            enabled: true,
            ..PitchEstimatorConfig::default()
        }
    }

    /// A reproducible uniform noise in [-1, 1] (no dependency on a random crate here).
    fn noise(state: &mut u64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    #[test]
    fn off_passes_the_measurement_through() {
        let mut e = PitchEstimator::new(PitchEstimatorConfig {
            enabled: false,
            ..PitchEstimatorConfig::default()
        });
        assert_eq!(e.update(0.3, -0.2, 1e-3), (0.3, -0.2));
        assert_eq!(e.state().pitch, 0.3);
    }

    #[test]
    fn a_clean_imu_is_followed_within_the_lag_of_the_transfer_function() {
        // theta = A sin(w t) with its exact rate. The error's amplitude is
        // |s^2 / ((s + omega_c)(s + k_p))| A at s = i w, plus the step's own O(h A w^2).
        let c = on();
        for w in [0.5, 2.0, 4.0] {
            let mut e = PitchEstimator::new(c);
            let (a, h) = (0.3, 1e-3);
            e.initialize(0.0, a * w);
            let mut worst: f64 = 0.0;
            for k in 1..40_000 {
                let t = k as f64 * h;
                let (p, _) = e.update(a * (w * t).sin(), a * w * (w * t).cos(), h);
                if t > 10.0 {
                    worst = worst.max((p - a * (w * t).sin()).abs());
                }
            }
            let gain = w * w
                / ((w * w + c.rate_cutoff * c.rate_cutoff).sqrt()
                    * (w * w + c.crossover * c.crossover).sqrt());
            let bound = gain * a * 1.05 + 2.0 * h * a * w * w;
            assert!(worst < bound, "w = {w}: worst {worst}, bound {bound}");
            assert!(worst > 0.9 * gain * a, "w = {w}: the lag is the model's");
        }
    }

    #[test]
    fn a_constant_gyro_bias_is_removed() {
        let mut e = PitchEstimator::new(on());
        let bias = 0.01;
        e.initialize(-0.2, bias);
        // The slow root of s^2 + k_p s + k_i is about k_i / k_p (1/12 s by default): 300 s is
        // 25 of its time constants.
        for _ in 0..300_000 {
            e.update(-0.2, bias, 1e-3);
        }
        assert!((e.state().bias - bias).abs() < 1e-6, "{:?}", e.state());
        assert!((e.state().pitch + 0.2).abs() < 1e-7);
        assert!(e.state().rate.abs() < 1e-6);
        // Without the bias integrator the error is b / k_p.
        let mut e = PitchEstimator::new(PitchEstimatorConfig {
            bias_gain: 0.0,
            ..on()
        });
        e.initialize(-0.2, bias);
        for _ in 0..60_000 {
            e.update(-0.2, bias, 1e-3);
        }
        let expected = bias / on().crossover;
        assert!((e.state().pitch + 0.2 - expected).abs() < 1e-9);
    }

    /// The MTi's noise at 1 kHz: pitch std per sample and rate std per sample.
    const H: f64 = 1e-3;
    const PITCH_NOISE: f64 = 8.7e-4;
    const RATE_NOISE: f64 = 5.6e-3;

    /// The estimates of `n` steps of pure noise (after 20 000 steps to settle).
    fn estimates_of_noise(seed: u64, n: usize) -> Vec<f64> {
        let mut e = PitchEstimator::new(on());
        e.initialize(0.0, 0.0);
        let mut rng = seed;
        let unit = 3f64.sqrt(); // a uniform in [-1, 1] has std 1/sqrt(3)
        (0..n + 20_000)
            .map(|_| {
                let p = PITCH_NOISE * noise(&mut rng) * unit;
                let r = RATE_NOISE * noise(&mut rng) * unit;
                e.update(p, r, H).0
            })
            .skip(20_000)
            .collect()
    }

    fn rms(values: impl Iterator<Item = f64>) -> f64 {
        let (sum2, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
        (sum2 / n as f64).sqrt()
    }

    #[test]
    fn noise_is_reduced_by_the_theory_of_the_filter() {
        // White pitch noise of std s_p per sample: the first-order low-pass at k_p passes
        // s_p^2 k_p h / 2 of its variance. White rate noise s_r integrated through the high-pass
        // adds s_r^2 h / (2 k_p). The measured std must be within 20 % of that sum.
        let std = rms(estimates_of_noise(0x9E37_79B9_7F4A_7C15, 380_000).into_iter());
        let kp = on().crossover;
        let theory = (PITCH_NOISE * PITCH_NOISE * kp * H / 2.0
            + RATE_NOISE * RATE_NOISE * H / (2.0 * kp))
            .sqrt();
        assert!(
            (std / theory - 1.0).abs() < 0.2,
            "std {std}, theory {theory}"
        );
        assert!(
            std < PITCH_NOISE / 5.0,
            "std {std} against the raw {PITCH_NOISE}"
        );
    }

    #[test]
    fn the_estimate_moves_little_from_step_to_step() {
        // The step-to-step change of the estimate is a small share of the raw pitch's
        // (sqrt(2) s_p) and of the integrated raw rate's (h s_r).
        let p = estimates_of_noise(0x2545_F491_4F6C_DD1D, 180_000);
        let step = rms(p.windows(2).map(|w| w[1] - w[0]));
        assert!(step < H * RATE_NOISE / 2.0, "step-to-step {step}");
        assert!(step < PITCH_NOISE / 100.0, "step-to-step {step}");
    }

    #[test]
    fn one_long_step_is_close_to_many_short_ones() {
        let mut a = PitchEstimator::new(on());
        let mut b = a;
        a.initialize(0.1, 0.0);
        b.initialize(0.1, 0.0);
        a.update(0.12, 0.05, 5e-3);
        for _ in 0..5 {
            b.update(0.12, 0.05, 1e-3);
        }
        let (sa, sb) = (a.state(), b.state());
        assert!((sa.pitch - sb.pitch).abs() < 1e-5, "{sa:?} {sb:?}");
        assert!((sa.rate - sb.rate).abs() < 2e-3, "{sa:?} {sb:?}");
    }
}
