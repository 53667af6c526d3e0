//! The IMU: pitch and pitch rate with a constant bias and white Gaussian noise from a seeded,
//! deterministic generator (xorshift64* seeded by splitmix64, normals by Box-Muller). The same
//! seed gives the same sequence on every machine; with all standard deviations zero no number is
//! drawn at all.

use crate::params::ImuParams;

/// A small deterministic generator: xorshift64* (Vigna 2016), seeded through splitmix64 so any
/// seed, zero included, gives a well-mixed non-zero state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// The generator of `seed`.
    pub fn new(seed: u64) -> Self {
        let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        Rng {
            state: if z == 0 { 0x2545_F491_4F6C_DD1D } else { z },
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.state = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in (0, 1): 53 random bits, never exactly 0 (Box-Muller takes its logarithm).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }
}

/// Standard normal numbers by the Box-Muller transform, keeping the second of each pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian {
    rng: Rng,
    spare: Option<f64>,
}

impl Gaussian {
    /// The normal sequence of `seed`.
    pub fn new(seed: u64) -> Self {
        Gaussian {
            rng: Rng::new(seed),
            spare: None,
        }
    }

    /// The next standard normal number.
    pub fn sample(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let r = (-2.0 * self.rng.uniform().ln()).sqrt();
        let (s, c) = (core::f64::consts::TAU * self.rng.uniform()).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    /// `std` times the next standard normal number; draws nothing when `std` is zero.
    pub fn scaled(&mut self, std: f64) -> f64 {
        if std == 0.0 {
            0.0
        } else {
            std * self.sample()
        }
    }
}

/// The IMU's pitch channel and rate channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imu {
    noise: Gaussian,
    pitch_bias: f64,
    rate_bias: f64,
    pitch_std: f64,
    rate_std: f64,
}

impl Imu {
    /// The IMU of `p`: the fixed biases plus turn-on biases drawn once from the seed.
    pub fn new(p: &ImuParams) -> Self {
        let mut noise = Gaussian::new(p.seed);
        let pitch_bias = p.pitch_bias + noise.scaled(p.pitch_bias_std);
        let rate_bias = p.rate_bias + noise.scaled(p.rate_bias_std);
        Imu {
            noise,
            pitch_bias,
            rate_bias,
            pitch_std: p.pitch_noise_std,
            rate_std: p.rate_noise_std,
        }
    }

    /// The total biases (fixed and turn-on) of pitch \[rad\] and rate \[rad/s\].
    pub fn biases(&self) -> (f64, f64) {
        (self.pitch_bias, self.rate_bias)
    }

    /// One sample of the measured pitch and pitch rate for the true values.
    pub fn measure(&mut self, pitch: f64, rate: f64) -> (f64, f64) {
        let p = pitch + self.pitch_bias + self.noise.scaled(self.pitch_std);
        let r = rate + self.rate_bias + self.noise.scaled(self.rate_std);
        (p, r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_sequence_and_off_by_default() {
        let mut a = Gaussian::new(7);
        let mut b = Gaussian::new(7);
        let mut c = Gaussian::new(8);
        let xs: Vec<f64> = (0..10).map(|_| a.sample()).collect();
        let ys: Vec<f64> = (0..10).map(|_| b.sample()).collect();
        let zs: Vec<f64> = (0..10).map(|_| c.sample()).collect();
        assert_eq!(xs, ys);
        assert_ne!(xs, zs);
        let mut imu = Imu::new(&ImuParams::default());
        assert_eq!(imu.measure(0.1, -0.2), (0.1, -0.2));
    }

    #[test]
    fn normal_moments() {
        let mut g = Gaussian::new(12345);
        let n = 200_000;
        let (mut s1, mut s2, mut s4) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let x = g.sample();
            s1 += x;
            s2 += x * x;
            s4 += x * x * x * x;
        }
        let n = n as f64;
        assert!((s1 / n).abs() < 0.01, "mean {}", s1 / n);
        assert!((s2 / n - 1.0).abs() < 0.01, "variance {}", s2 / n);
        assert!((s4 / n - 3.0).abs() < 0.05, "fourth moment {}", s4 / n);
    }

    #[test]
    fn noise_and_bias_have_their_size() {
        let p = ImuParams {
            pitch_noise_std: 0.01,
            rate_noise_std: 0.0,
            pitch_bias: 0.002,
            rate_bias: -0.001,
            pitch_bias_std: 0.0,
            rate_bias_std: 0.0,
            seed: 3,
        };
        let mut imu = Imu::new(&p);
        let n = 50_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let (pitch, rate) = imu.measure(0.0, 0.0);
            assert_eq!(rate, -0.001);
            s1 += pitch;
            s2 += (pitch - 0.002).powi(2);
        }
        assert!((s1 / n as f64 - 0.002).abs() < 2e-4);
        assert!(((s2 / n as f64).sqrt() - 0.01).abs() < 2e-4);
        // A turn-on bias is drawn from the seed: reproducible, and of its size over seeds.
        let q = ImuParams {
            pitch_bias_std: 0.01,
            ..ImuParams::default()
        };
        assert_eq!(Imu::new(&q).biases(), Imu::new(&q).biases());
        let biases: Vec<f64> = (0..2000)
            .map(|seed| Imu::new(&ImuParams { seed, ..q }).biases().0)
            .collect();
        let rms = (biases.iter().map(|b| b * b).sum::<f64>() / biases.len() as f64).sqrt();
        assert!((rms - 0.01).abs() < 1e-3, "{rms}");
    }
}
