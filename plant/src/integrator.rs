//! The classical fixed-step fourth-order Runge-Kutta method, on any state that can be added and
//! scaled (no allocation: the state is a fixed-size value).
//!
//! RK4 rather than a symplectic method: the servos and the damping make the plant dissipative
//! and driven, and RK4's energy error at the default 1 ms step is far below the 1e-6 the energy
//! tests ask for (its local error is O((omega h)^5) with omega h < 0.03 for every mode).

use core::ops::{Add, Mul};

/// A state the integrator can advance: a vector space over `f64`.
pub trait OdeState: Copy + Add<Output = Self> + Mul<f64, Output = Self> {}

impl<T: Copy + Add<Output = T> + Mul<f64, Output = T>> OdeState for T {}

/// One RK4 step of `s' = f(s)` over `dt`. `f` may fail (e.g. a singular mass matrix); the error
/// is passed on.
#[inline]
pub fn rk4<S: OdeState, E>(s: &S, dt: f64, mut f: impl FnMut(&S) -> Result<S, E>) -> Result<S, E> {
    let k1 = f(s)?;
    let k2 = f(&(*s + k1 * (0.5 * dt)))?;
    let k3 = f(&(*s + k2 * (0.5 * dt)))?;
    let k4 = f(&(*s + k3 * dt))?;
    Ok(*s + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn fourth_order_on_the_harmonic_oscillator() {
        // x'' = -x: the error at t = 1 falls 16-fold when the step halves.
        let error = |n: usize| {
            let dt = 1.0 / n as f64;
            let mut s = Vector2::new(1.0, 0.0);
            for _ in 0..n {
                s = rk4(&s, dt, |s: &Vector2<f64>| {
                    Ok::<_, ()>(Vector2::new(s.y, -s.x))
                })
                .unwrap();
            }
            (s.x - 1f64.cos()).abs()
        };
        let ratio = error(20) / error(40);
        assert!((ratio - 16.0).abs() < 1.0, "{ratio}");
    }
}
