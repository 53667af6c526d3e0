//! Task-space trajectories: the cubic polynomial of eqs. (18)-(20), per coordinate, and a
//! sequence of waypoints joined by cubics.
//!
//! Eq. (19) in the paper reads `a_1 t + 2 a_2 t + 3 a_3 t^2`; the derivative of (18) is
//! `a_1 + 2 a_2 t + 3 a_3 t^2`, which is what is implemented. Before `t_0` the start point is held,
//! after `t_f` the end point (with zero velocity reported, whatever `v_f` was).

use nalgebra::SVector;

/// A cubic in each of `D` coordinates between `(t0, q0, v0)` and `(tf, qf, vf)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cubic<const D: usize> {
    t0: f64,
    tf: f64,
    /// Coefficients `[a0, a1, a2, a3]` per coordinate, in local time `tau = t - t0`.
    coeffs: [[f64; 4]; D],
    start: SVector<f64, D>,
    end: SVector<f64, D>,
}

/// A sampled reference: position and velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample<const D: usize> {
    /// Desired position.
    pub pos: SVector<f64, D>,
    /// Desired velocity.
    pub vel: SVector<f64, D>,
}

impl<const D: usize> Cubic<D> {
    /// Solves eq. (20) for each coordinate. `tf` must exceed `t0`.
    ///
    /// The 4x4 system of (20) is solved in local time `tau = t - t0`, where it is triangular:
    /// `a0 = q0, a1 = v0, a2 = (3 dq - (2 v0 + vf) T) / T^2, a3 = (-2 dq + (v0 + vf) T) / T^3`.
    /// The identical polynomial in absolute time is what (20) gives directly (test below).
    pub fn new(
        t0: f64,
        tf: f64,
        q0: SVector<f64, D>,
        v0: SVector<f64, D>,
        qf: SVector<f64, D>,
        vf: SVector<f64, D>,
    ) -> Self {
        let t = tf - t0;
        let coeffs = core::array::from_fn(|k| {
            let dq = qf[k] - q0[k];
            [
                q0[k],
                v0[k],
                (3.0 * dq - (2.0 * v0[k] + vf[k]) * t) / (t * t),
                (-2.0 * dq + (v0[k] + vf[k]) * t) / (t * t * t),
            ]
        });
        Cubic {
            t0,
            tf,
            coeffs,
            start: q0,
            end: qf,
        }
    }

    /// Rest-to-rest line from `q0` to `qf`.
    pub fn rest_to_rest(t0: f64, tf: f64, q0: SVector<f64, D>, qf: SVector<f64, D>) -> Self {
        Self::new(t0, tf, q0, SVector::zeros(), qf, SVector::zeros())
    }

    /// Eqs. (18), (19) at time `t`, holding the ends outside `[t0, tf]`.
    #[inline]
    pub fn sample(&self, t: f64) -> Sample<D> {
        if t <= self.t0 {
            return Sample {
                pos: self.start,
                vel: SVector::zeros(),
            };
        }
        if t >= self.tf {
            return Sample {
                pos: self.end,
                vel: SVector::zeros(),
            };
        }
        let tau = t - self.t0;
        let mut pos = SVector::zeros();
        let mut vel = SVector::zeros();
        for k in 0..D {
            let [a0, a1, a2, a3] = self.coeffs[k];
            pos[k] = a0 + tau * (a1 + tau * (a2 + tau * a3));
            vel[k] = a1 + tau * (2.0 * a2 + tau * 3.0 * a3);
        }
        Sample { pos, vel }
    }

    /// Start time.
    pub fn t0(&self) -> f64 {
        self.t0
    }

    /// End time.
    pub fn tf(&self) -> f64 {
        self.tf
    }
}

/// A rest-to-rest cubic out, and optionally the same cubic back from a later time: the shape of
/// the paper's Section V.2 commands (out at the start, back at 48 s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutAndBack<const D: usize> {
    out: Cubic<D>,
    back: Option<Cubic<D>>,
}

impl<const D: usize> OutAndBack<D> {
    /// From `from` to `to` over `[t0, t0 + duration]`, and back over
    /// `[t_return, t_return + duration]` if `t_return` is given (not before `t0 + duration`).
    pub fn new(
        t0: f64,
        duration: f64,
        from: SVector<f64, D>,
        to: SVector<f64, D>,
        t_return: Option<f64>,
    ) -> Self {
        OutAndBack {
            out: Cubic::rest_to_rest(t0, t0 + duration, from, to),
            back: t_return.map(|tr| Cubic::rest_to_rest(tr, tr + duration, to, from)),
        }
    }

    /// Position and velocity at `t`.
    #[inline]
    pub fn sample(&self, t: f64) -> Sample<D> {
        match &self.back {
            Some(back) if t > back.t0() => back.sample(t),
            _ => self.out.sample(t),
        }
    }
}

/// Why a waypoint list is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WaypointError {
    /// Fewer than two points, or more than the capacity.
    #[error("need between 2 and {capacity} waypoints, got {got}")]
    Count {
        /// How many were given.
        got: usize,
        /// The fixed capacity.
        capacity: usize,
    },
    /// Times must increase strictly.
    #[error("waypoint {index}: time {time} does not come after the previous one")]
    TimeOrder {
        /// Index of the offending waypoint.
        index: usize,
        /// Its time.
        time: f64,
    },
    /// A non-finite coordinate or time.
    #[error("waypoint {index}: not finite")]
    NotFinite {
        /// Index of the offending waypoint.
        index: usize,
    },
}

/// Up to `CAP` waypoints `(t_i, p_i)` joined by cubics, rest at both ends. Interior velocities
/// follow the usual heuristic: the mean of the adjacent segment slopes, zero where the slope
/// changes sign (no overshoot at a turning point). Fixed capacity: no allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoints<const D: usize, const CAP: usize> {
    segments: [Option<Cubic<D>>; CAP],
    len: usize,
}

impl<const D: usize, const CAP: usize> Waypoints<D, CAP> {
    /// Builds the segments; `points` are `(time, position)`.
    pub fn new(points: &[(f64, SVector<f64, D>)]) -> Result<Self, WaypointError> {
        if points.len() < 2 || points.len() - 1 > CAP {
            return Err(WaypointError::Count {
                got: points.len(),
                capacity: CAP + 1,
            });
        }
        for (i, (t, p)) in points.iter().enumerate() {
            if !t.is_finite() || p.iter().any(|x| !x.is_finite()) {
                return Err(WaypointError::NotFinite { index: i });
            }
            if i > 0 && *t <= points[i - 1].0 {
                return Err(WaypointError::TimeOrder { index: i, time: *t });
            }
        }
        let n = points.len();
        let slope = |i: usize| (points[i + 1].1 - points[i].1) / (points[i + 1].0 - points[i].0);
        let velocity = |i: usize| -> SVector<f64, D> {
            if i == 0 || i == n - 1 {
                return SVector::zeros();
            }
            let (a, b) = (slope(i - 1), slope(i));
            SVector::from_fn(|k, _| {
                if a[k] * b[k] > 0.0 {
                    0.5 * (a[k] + b[k])
                } else {
                    0.0
                }
            })
        };
        let mut segments = [None; CAP];
        for (i, seg) in segments.iter_mut().enumerate().take(n - 1) {
            *seg = Some(Cubic::new(
                points[i].0,
                points[i + 1].0,
                points[i].1,
                velocity(i),
                points[i + 1].1,
                velocity(i + 1),
            ));
        }
        Ok(Waypoints {
            segments,
            len: n - 1,
        })
    }

    /// Position and velocity at `t`, holding the ends.
    pub fn sample(&self, t: f64) -> Sample<D> {
        let mut chosen = self.segments[0].expect("at least one segment");
        for seg in self.segments[..self.len].iter().flatten() {
            chosen = *seg;
            if t < seg.tf() {
                break;
            }
        }
        chosen.sample(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{Matrix4, Vector2, Vector4};
    use proptest::prelude::*;

    #[test]
    fn paper_line_starts_and_ends_at_rest() {
        let c = Cubic::rest_to_rest(0.0, 6.0, Vector2::new(0.0, 0.55), Vector2::new(0.1, 0.55));
        assert_eq!(c.sample(0.0).pos, Vector2::new(0.0, 0.55));
        assert_relative_eq!(c.sample(6.0).pos, Vector2::new(0.1, 0.55));
        assert_relative_eq!(c.sample(3.0).pos, Vector2::new(0.05, 0.55), epsilon = 1e-15);
        assert_relative_eq!(c.sample(5.999_999).vel.norm(), 0.0, epsilon = 1e-6);
        // Peak speed of a rest-to-rest cubic: 1.5 * distance / duration, at mid-time.
        assert_relative_eq!(c.sample(3.0).vel.x, 1.5 * 0.1 / 6.0, epsilon = 1e-15);
        assert_eq!(c.sample(10.0).pos, Vector2::new(0.1, 0.55));
        assert_eq!(c.sample(10.0).vel, Vector2::zeros());
    }

    proptest! {
        /// The coefficients solve the paper's matrix equation (20) in absolute time.
        #[test]
        fn coefficients_solve_equation_20(
            t0 in -5.0f64..5.0, dur in 0.1f64..10.0,
            q0 in -1.0f64..1.0, v0 in -1.0f64..1.0, qf in -1.0f64..1.0, vf in -1.0f64..1.0,
        ) {
            let tf = t0 + dur;
            let c = Cubic::<1>::new(t0, tf, SVector::from([q0]), SVector::from([v0]), SVector::from([qf]), SVector::from([vf]));
            let m = Matrix4::new(
                1.0, t0, t0 * t0, t0 * t0 * t0,
                0.0, 1.0, 2.0 * t0, 3.0 * t0 * t0,
                1.0, tf, tf * tf, tf * tf * tf,
                0.0, 1.0, 2.0 * tf, 3.0 * tf * tf,
            );
            let a = m.lu().solve(&Vector4::new(q0, v0, qf, vf)).unwrap();
            let t = t0 + 0.37 * dur;
            let direct = a[0] + a[1] * t + a[2] * t * t + a[3] * t * t * t;
            let direct_v = a[1] + 2.0 * a[2] * t + 3.0 * a[3] * t * t;
            let s = c.sample(t);
            prop_assert!((s.pos[0] - direct).abs() < 1e-6 * (1.0 + direct.abs()));
            prop_assert!((s.vel[0] - direct_v).abs() < 1e-6 * (1.0 + direct_v.abs()));
            // Velocity is the derivative of position (the corrected eq. (19)).
            let h = 1e-6 * dur;
            let fd = (c.sample(t + h).pos[0] - c.sample(t - h).pos[0]) / (2.0 * h);
            prop_assert!((fd - s.vel[0]).abs() < 1e-5 * (1.0 + s.vel[0].abs()));
        }
    }

    #[test]
    fn waypoints_pass_through_their_points_and_are_continuous() {
        let pts = [
            (0.0, Vector2::new(0.0, 0.55)),
            (2.0, Vector2::new(0.05, 0.6)),
            (4.0, Vector2::new(0.1, 0.55)),
            (5.0, Vector2::new(0.1, 0.5)),
        ];
        let w = Waypoints::<2, 8>::new(&pts).unwrap();
        for (t, p) in pts {
            assert_relative_eq!(w.sample(t).pos, p, epsilon = 1e-12);
        }
        for t in [2.0, 4.0] {
            let a = w.sample(t - 1e-9);
            let b = w.sample(t + 1e-9);
            assert_relative_eq!(a.vel, b.vel, epsilon = 1e-6);
        }
        assert_eq!(w.sample(-1.0).vel, Vector2::zeros());
        assert_eq!(w.sample(9.0).pos, Vector2::new(0.1, 0.5));
    }

    #[test]
    fn bad_waypoints_are_refused() {
        let p = Vector2::new(0.0, 0.0);
        assert!(matches!(
            Waypoints::<2, 4>::new(&[(0.0, p)]),
            Err(WaypointError::Count { .. })
        ));
        assert!(matches!(
            Waypoints::<2, 4>::new(&[(1.0, p), (1.0, p)]),
            Err(WaypointError::TimeOrder { index: 1, .. })
        ));
        assert!(matches!(
            Waypoints::<2, 4>::new(&[(0.0, p), (1.0, Vector2::new(f64::NAN, 0.0))]),
            Err(WaypointError::NotFinite { index: 1 })
        ));
    }

    #[test]
    fn out_and_back_returns_on_the_same_cubic() {
        let go = OutAndBack::new(
            2.0,
            4.0,
            SVector::from([1.0]),
            SVector::from([3.0]),
            Some(10.0),
        );
        assert_eq!(go.sample(0.0).pos[0], 1.0);
        assert_eq!(go.sample(6.0).pos[0], 3.0);
        assert_eq!(go.sample(9.0).pos[0], 3.0);
        assert!((go.sample(12.0).pos[0] - 2.0).abs() < 1e-12);
        assert!((go.sample(4.0).vel[0] + go.sample(12.0).vel[0]).abs() < 1e-12);
        assert_eq!(go.sample(20.0).pos[0], 1.0);
        let once = OutAndBack::new(0.0, 1.0, SVector::from([0.0]), SVector::from([1.0]), None);
        assert_eq!(once.sample(100.0).pos[0], 1.0);
    }
}
