//! The performance indices (13)-(15) and their gradient for the GPM step (16).

use nalgebra::SVector;

/// Weights and joint ranges of the index (15).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IndexParams<const N: usize> {
    /// W_p1 \[1/m^2\].
    pub w_zmp: f64,
    /// W_p2,i \[1\].
    pub w_limit: [f64; N],
    /// theta_i,mid = (max + min) / 2 \[rad\].
    pub q_mid: SVector<f64, N>,
    /// theta_i,int = (max - min) / 2 \[rad\].
    pub q_half_range: SVector<f64, N>,
    /// 1 / theta_i,int, kept so that a step divides nothing \[1/rad\].
    inv_half_range: SVector<f64, N>,
}

impl<const N: usize> IndexParams<N> {
    /// From the weights and the joint limits.
    pub fn new(w_zmp: f64, w_limit: [f64; N], q_min: &[f64; N], q_max: &[f64; N]) -> Self {
        let q_half_range = SVector::from_fn(|i, _| 0.5 * (q_max[i] - q_min[i]));
        IndexParams {
            w_zmp,
            w_limit,
            q_mid: SVector::from_fn(|i, _| 0.5 * (q_max[i] + q_min[i])),
            q_half_range,
            inv_half_range: q_half_range.map(|h| 1.0 / h),
        }
    }

    /// Eq. (13): `1/2 W_p1 (x_zmp - Delta_x)^2`.
    pub fn zmp_index(&self, x_zmp: f64, delta_x: f64) -> f64 {
        let e = x_zmp - delta_x;
        0.5 * self.w_zmp * e * e
    }

    /// Eq. (14): `1/2 sum W_p2,i ((theta_i - mid_i) / int_i)^2`.
    pub fn joint_limit_index(&self, q: &SVector<f64, N>) -> f64 {
        let mut sum = 0.0;
        for i in 0..N {
            let r = (q[i] - self.q_mid[i]) * self.inv_half_range[i];
            sum += self.w_limit[i] * r * r;
        }
        0.5 * sum
    }

    /// Eq. (15): the sum of (13) and (14).
    pub fn total(&self, x_zmp: f64, delta_x: f64, q: &SVector<f64, N>) -> f64 {
        self.zmp_index(x_zmp, delta_x) + self.joint_limit_index(q)
    }

    /// The gradient of (15) over the joints, eq. (16)'s `grad Xi`, given `d x_zmp / dq`.
    pub fn gradient(
        &self,
        x_zmp: f64,
        delta_x: f64,
        x_zmp_gradient: &SVector<f64, N>,
        q: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        let mut grad = x_zmp_gradient * (self.w_zmp * (x_zmp - delta_x));
        for i in 0..N {
            let inv = self.inv_half_range[i];
            grad[i] += self.w_limit[i] * (q[i] - self.q_mid[i]) * inv * inv;
        }
        grad
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::kinematics::{body_to_earth, Chain};
    use proptest::prelude::*;

    fn params() -> IndexParams<3> {
        IndexParams::new(
            400.0,
            [0.05, 0.1, 0.2],
            &[-1.5, -2.6, -2.0],
            &[1.5, 2.6, 2.4],
        )
    }

    #[test]
    fn joint_index_is_zero_at_mid_range_and_w_half_at_the_limits() {
        let p = params();
        assert_eq!(p.joint_limit_index(&p.q_mid), 0.0);
        let at_max = p.q_mid + p.q_half_range;
        let expected = 0.5 * (0.05 + 0.1 + 0.2);
        assert!((p.joint_limit_index(&at_max) - expected).abs() < 1e-12);
    }

    proptest! {
        /// The full chain: x_zmp from the kinematics (quasi-static, earth frame), its gradient,
        /// and the index gradient, all checked against central differences of eq. (15).
        #[test]
        fn gradient_matches_finite_differences(
            q in prop::array::uniform3(-1.4f64..1.4),
            pitch in -0.5f64..0.5,
            delta in -0.1f64..0.1,
        ) {
            let config = Config::default();
            let chain = Chain::<3>::from_config(&config).unwrap();
            let total = chain.arm_mass() + config.floater.mass;
            let xzmp = |q: &SVector<f64, 3>| {
                let (m, _, _) = chain.mass_moment(&chain.forward(q));
                body_to_earth(pitch, &m).x / total
            };
            let xi = |q: &SVector<f64, 3>| params().total(xzmp(q), delta, q);
            let q = SVector::from(q);
            let (_, dx, dz) = chain.mass_moment(&chain.forward(&q));
            let (s, c) = pitch.sin_cos();
            let dxzmp = (dx * c + dz * s) / total;
            let grad = params().gradient(xzmp(&q), delta, &dxzmp, &q);
            let h = 1e-6;
            for j in 0..3 {
                let mut qp = q; qp[j] += h;
                let mut qm = q; qm[j] -= h;
                let fd = (xi(&qp) - xi(&qm)) / (2.0 * h);
                prop_assert!((fd - grad[j]).abs() < 1e-6 * (1.0 + grad[j].abs()), "j={j} fd={fd} an={}", grad[j]);
                let fdx = (xzmp(&qp) - xzmp(&qm)) / (2.0 * h);
                prop_assert!((fdx - dxzmp[j]).abs() < 1e-8);
            }
        }
    }
}
