//! Redundancy resolution: the pseudo-inverse (17), the gradient projection method (8), (9), (16),
//! and what a real controller needs on top of the paper: damped least squares near singular
//! configurations; joint position, speed and acceleration limits that hold for the total motion
//! and keep the primary task wherever that is feasible (in the spirit of Flacco et al.'s
//! saturation in the null space); and a self-motion that approaches the ZMP target without
//! overshoot ([`Approach`]).
//!
//! Generic over the task size `M` (2 for the EE position, 1 for the depth of pitch control, 3 with
//! the EE orientation) and the number of joints `N`. Every matrix is fixed-size: no allocation.

use nalgebra::{SMatrix, SVector};

/// Bit flags reported by a resolution step (and, extended, by the controller).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Flags(pub u32);

impl Flags {
    /// Damped least squares was active (the smallest singular value was below the threshold).
    pub const DAMPING_ACTIVE: u32 = 1;
    /// A position limit (or braking in time for one) changed the result.
    pub const JOINT_LIMIT_ACTIVE: u32 = 2;
    /// A speed or acceleration bound changed the result: a joint held at one, the self-motion
    /// scaled down to fit, or the task slowed.
    pub const VELOCITY_SATURATED: u32 = 4;
    /// An input was refused (non-finite); set by the controller, never here.
    pub const INPUT_REFUSED: u32 = 8;
    /// The primary task could not be kept within the limits: it was slowed.
    pub const TASK_INFEASIBLE: u32 = 16;
    /// The EE reference is out of the arm's reach (set by the controller, never here).
    pub const OUT_OF_REACH: u32 = 32;

    /// Is the flag `bit` set?
    pub fn has(self, bit: u32) -> bool {
        self.0 & bit != 0
    }

    fn set(&mut self, bit: u32) {
        self.0 |= bit;
    }
}

/// Joint position and speed limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointBounds<const N: usize> {
    /// Lower position limits \[rad\].
    pub q_min: SVector<f64, N>,
    /// Upper position limits \[rad\].
    pub q_max: SVector<f64, N>,
    /// Symmetric speed limits \[rad/s\].
    pub qd_max: SVector<f64, N>,
    /// Symmetric acceleration limits \[rad/s^2\]: the commanded rates change by at most
    /// `qdd_max dt` per step, and joints approaching a position limit are slowed so that they can
    /// brake to rest at it.
    pub qdd_max: SVector<f64, N>,
}

/// The damped-least-squares schedule (Nakamura & Hanafusa; Maciejewski & Klein):
/// `lambda^2 = lambda_max^2 (1 - (sigma_min / sigma_threshold)^2)` below the threshold, else 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Damping {
    /// Smallest singular value below which damping starts \[task units\].
    pub sigma_threshold: f64,
    /// Damping at an exact singularity \[task units\].
    pub lambda_max: f64,
}

impl Damping {
    /// `lambda^2` for a smallest singular value `sigma`.
    pub fn lambda_squared(&self, sigma: f64) -> f64 {
        if sigma >= self.sigma_threshold {
            0.0
        } else {
            let r = sigma / self.sigma_threshold;
            self.lambda_max * self.lambda_max * (1.0 - r * r)
        }
    }
}

/// The outcome of one resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolution<const N: usize> {
    /// Joint rates \[rad/s\], inside the bounds: speed, acceleration (against
    /// [`JointState::qd_prev`]) and position.
    pub qd: SVector<f64, N>,
    /// Smallest singular value of the full Jacobian.
    pub sigma_min: f64,
    /// Task scale actually achieved (1 = the whole task velocity).
    pub task_scale: f64,
    /// The null-space part of `qd` (zero when the null-space term was dropped) \[rad/s\].
    pub null: SVector<f64, N>,
    /// What was active.
    pub flags: Flags,
}

/// Smallest singular value of `J` (M <= N): the square root of the smallest eigenvalue of the
/// symmetric `J J^T`, in closed form for M <= 2 and by cyclic Jacobi rotations above.
pub fn smallest_singular_value<const M: usize, const N: usize>(jac: &SMatrix<f64, M, N>) -> f64 {
    smallest_singular_value_of_gram(&(jac * jac.transpose()))
}

/// [`smallest_singular_value`] from the Gram matrix `J J^T`, which the pseudo-inverse needs too.
fn smallest_singular_value_of_gram<const M: usize>(a: &SMatrix<f64, M, M>) -> f64 {
    let lambda_min = match M {
        0 => 0.0,
        1 => a[(0, 0)],
        2 => {
            let mean = 0.5 * (a[(0, 0)] + a[(1, 1)]);
            let half_diff = 0.5 * (a[(0, 0)] - a[(1, 1)]);
            // sqrt rather than hypot: the entries are bounded by the squared reach (no
            // overflow), and hypot costs as much as the rest of this function.
            mean - (half_diff * half_diff + a[(0, 1)] * a[(0, 1)]).sqrt()
        }
        _ => jacobi_smallest_eigenvalue(*a),
    };
    // Plain comparison rather than f64::max (which tests for NaN): a NaN gives 0 either way.
    (if lambda_min > 0.0 { lambda_min } else { 0.0 }).sqrt()
}

/// Smallest eigenvalue of a small symmetric matrix by cyclic Jacobi sweeps (at most 10).
fn jacobi_smallest_eigenvalue<const M: usize>(mut a: SMatrix<f64, M, M>) -> f64 {
    for _sweep in 0..10 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for p in 0..M {
            diag += a[(p, p)] * a[(p, p)];
            for r in (p + 1)..M {
                off += a[(p, r)] * a[(p, r)];
            }
        }
        if off <= 1e-30 * diag {
            break;
        }
        for p in 0..M {
            for r in (p + 1)..M {
                let apr = a[(p, r)];
                if apr == 0.0 {
                    continue;
                }
                let tau = (a[(r, r)] - a[(p, p)]) / (2.0 * apr);
                let t = if tau == 0.0 {
                    1.0
                } else {
                    tau.signum() / (tau.abs() + (1.0 + tau * tau).sqrt())
                };
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = t * c;
                // a <- G^T a G on rows and columns p and r.
                for k in 0..M {
                    let (akp, akr) = (a[(k, p)], a[(k, r)]);
                    a[(k, p)] = c * akp - s * akr;
                    a[(k, r)] = s * akp + c * akr;
                }
                for k in 0..M {
                    let (apk, ark) = (a[(p, k)], a[(r, k)]);
                    a[(p, k)] = c * apk - s * ark;
                    a[(r, k)] = s * apk + c * ark;
                }
            }
        }
    }
    (0..M).map(|i| a[(i, i)]).fold(f64::INFINITY, f64::min)
}

/// Damped pseudo-inverse `J^T (J J^T + lambda^2 I)^-1`, eq. (9) when `lambda = 0`.
///
/// Never returns a non-finite matrix for a finite `J`: if `J J^T + lambda^2 I` is not positive
/// definite (exactly singular with no damping) a tiny regularisation is added.
pub fn damped_pseudo_inverse<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    lambda_squared: f64,
) -> SMatrix<f64, N, M> {
    damped_pseudo_inverse_with_gram(jac, &(jac * jac.transpose()), lambda_squared)
}

/// [`damped_pseudo_inverse`] given the Gram matrix `J J^T`.
fn damped_pseudo_inverse_with_gram<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    gram: &SMatrix<f64, M, M>,
    lambda_squared: f64,
) -> SMatrix<f64, N, M> {
    let mut a = *gram;
    for i in 0..M {
        a[(i, i)] += lambda_squared;
    }
    // Closed-form inverses (by hand for the usual M = 2, nalgebra's try_inverse otherwise); a
    // singular or non-finite result gets a tiny regularisation, then zero (no task motion) as
    // the last resort.
    let inv = symmetric_inverse(&a).unwrap_or_else(|| {
        let scale = a.trace().abs().max(1.0);
        let mut b = a;
        for i in 0..M {
            b[(i, i)] += 1e-12 * scale;
        }
        symmetric_inverse(&b).unwrap_or_else(SMatrix::<f64, M, M>::zeros)
    });
    jac.transpose() * inv
}

/// The inverse of a symmetric positive (semi-)definite matrix, if it is finite.
#[inline]
fn symmetric_inverse<const M: usize>(a: &SMatrix<f64, M, M>) -> Option<SMatrix<f64, M, M>> {
    if M == 2 {
        let det = a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)];
        let inv_det = 1.0 / det;
        // Usable: positive and finite (a NaN fails, an infinite one gives 1/det = 0). Tested on
        // 1/det rather than with is_finite, which compiles to a long integer test here.
        if !(det > 0.0 && inv_det > 0.0) {
            return None;
        }
        let mut inv = SMatrix::<f64, M, M>::zeros();
        inv[(0, 0)] = a[(1, 1)] * inv_det;
        inv[(1, 1)] = a[(0, 0)] * inv_det;
        inv[(0, 1)] = -a[(0, 1)] * inv_det;
        inv[(1, 0)] = -a[(1, 0)] * inv_det;
        return Some(inv);
    }
    a.try_inverse().filter(|m| m.iter().all(|x| x.is_finite()))
}

/// Pseudo-inverse solution, eq. (17), with damping and limits: `qd = J# v`.
pub fn pseudo_inverse<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    v: &SVector<f64, M>,
    joints: &JointState<N>,
    bounds: &JointBounds<N>,
    damping: &Damping,
) -> Resolution<N> {
    resolve(jac, v, None, joints, bounds, damping)
}

/// Where the joints are and how they were moving: what the limits of the next step depend on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState<const N: usize> {
    /// Joint angles \[rad\].
    pub q: SVector<f64, N>,
    /// Step length \[s\].
    pub dt: f64,
    /// The total joint rates commanded in the previous step \[rad/s\]. This step's rates stay
    /// within `qdd_max dt` of them: the acceleration limit holds for the whole motion, task and
    /// self-motion together. Zero at rest.
    pub qd_prev: SVector<f64, N>,
    /// The null-space part of the previous step's rates, [`Resolution::null`] \[rad/s\]: the
    /// self-motion continues from it (re-projected onto this step's null space) towards the
    /// gradient step.
    pub null_prev: SVector<f64, N>,
}

impl<const N: usize> JointState<N> {
    /// At rest at `q`.
    pub fn at_rest(q: SVector<f64, N>, dt: f64) -> Self {
        JointState {
            q,
            dt,
            qd_prev: SVector::zeros(),
            null_prev: SVector::zeros(),
        }
    }
}

/// The null-space term of eq. (8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NullSpaceTerm<const N: usize> {
    /// `gamma = -kappa grad Xi`, eq. (16) \[rad/s\].
    pub gamma: SVector<f64, N>,
    /// How the self-motion approaches the minimum of the index's ZMP term; `None`: the plain
    /// gradient step (still within the limits).
    pub approach: Option<Approach<N>>,
}

/// Braking-distance shaping of the self-motion (this project's addition to the GPM).
///
/// The gradient step of (16) is fast (its rate, `kappa W_p1 g^T P g`, is about 200 1/s with the
/// defaults) and the joints can only accelerate at `qdd_max`: a self-motion that starts at the
/// acceleration limit and follows the gradient arrives with speed and overshoots, ringing like an
/// under-damped oscillator. So the null-space step is scaled down, never reversed, until the
/// rate at which it closes the ZMP error `e = x_zmp - Delta_x` is at most
///
/// ```text
/// v(e) = sqrt(2 A |e| + c^2) - c,   c = A / lambda,
/// ```
///
/// the speed from which `e` can still be braked to zero at a deceleration `A`: linear
/// (`lambda |e|`, the gradient step's own rate) very close to the target and `sqrt(2 A |e|)`
/// further out, with `v dv/de < A` everywhere, so following it never needs more than `A`. `A` is
/// what the joint accelerations `accel` (a share of `qdd_max`) give along the step's direction; the rest
/// of the acceleration budget is left to the task and to the change of direction. The closing
/// rate counted is the total one: the joints' task motion and the `drift` (the floater's pitch
/// rate, a moving target) included.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach<const N: usize> {
    /// `d e / d q` (the gradient of the quasi-static x_zmp) \[m/rad\].
    pub gradient: SVector<f64, N>,
    /// `e = x_zmp - Delta_x` \[m\].
    pub error: f64,
    /// The rate of `e` not caused by the joints \[m/s\].
    pub drift: f64,
    /// The joint accelerations the braking plans with: a share of `qdd_max` \[rad/s^2\].
    pub accel: SVector<f64, N>,
}

impl<const N: usize> Approach<N> {
    /// The scale in [0, 1] of the null-space step `goal` that keeps the closing rate within
    /// `v(e)`, given the joints' other motion `other`.
    ///
    /// With `S = |g . goal|` the closing rate of the whole step, the deceleration along it is
    /// `A = S r`, `r = min_i accel_i / |goal_i|` (the first joint to reach its share of
    /// `qdd_max`), and the gradient step's rate is `lambda = S / |e|`, so `c = A / lambda = r |e|`
    /// and `2 A |e| = 2 r S |e|`: one division per joint (independent ones) and one for the scale.
    #[inline]
    fn scale(&self, other: &SVector<f64, N>, goal: &SVector<f64, N>) -> f64 {
        let e = self.error;
        let s_goal = self.gradient.dot(goal);
        // Only an approach is braked: a step that moves away from the target, or none (or a
        // NaN), is kept.
        let approaching = s_goal * e < 0.0;
        if !approaching {
            return 1.0;
        }
        // Joints that do not move (accel_i / 0 = infinity) do not limit it.
        let mut r = f64::INFINITY;
        for i in 0..N {
            let ri = self.accel[i] / goal[i].abs();
            if ri < r {
                r = ri;
            }
        }
        let (abs_e, abs_s) = (e.abs(), s_goal.abs());
        let c = r * abs_e;
        let two_a_e = 2.0 * r * abs_s * abs_e;
        // v(e) = sqrt(2 A |e| + c^2) - c = 2 A |e| / root, root = sqrt(2 A |e| + c^2) + c,
        // without cancellation.
        let root = (two_a_e + c * c).sqrt() + c;
        // e is neither 0 nor NaN here (s_goal e < 0).
        let sigma = if e > 0.0 { 1.0 } else { -1.0 };
        let s_other = self.gradient.dot(other) + self.drift;
        // (v(e) + sigma s_other) / (-sigma s_goal), where -sigma s_goal = S.
        let alpha = (two_a_e + sigma * s_other * root) / (root * abs_s);
        if alpha >= 1.0 {
            1.0
        } else if alpha > 0.0 {
            alpha
        } else {
            0.0 // also NaN
        }
    }
}

/// Redundancy resolution, eqs. (8), (9), (16), within the limits: `qd = J# v + (I - J# J) u`,
/// where the self-motion `u` moves from the previous step's towards the gradient step
/// `P gamma` (shaped by [`Approach`]) as far as the rate bounds allow.
///
/// The rate bounds of the step, `lo <= qd <= hi` per joint, are the intersection of the speed
/// limit, the acceleration window `|qd - qd_prev| <= qdd_max dt` and the position limits (with
/// braking in time for them, see `braking_rate`). Then, in order:
/// 1. task + self-motion: `qd(b) = task + u_prev + b (goal - u_prev)`, the largest `b` in [0, 1]
///    that fits. `b < 1` means a bound changed the result and is reported (status value 4 for
///    a speed or acceleration bound, value 2 for a position bound).
/// 2. If not even `b = 0` fits, the joint that leaves its bounds most is held at its bound and
///    the others re-solve the task and the self-motion without it (saturation in the null space,
///    after Flacco et al.); again while more than `M` joints are free.
/// 3. If the free joints cannot carry the task, the task is slowed (`TASK_INFEASIBLE`, value 16,
///    and the binding bound's bit): steps 1 and 2 are solved again with the speed and position
///    bounds only (what the joints would do if they could accelerate at will; if even that
///    fails, that task scaled down along its direction until it fits), and the rates move from
///    the previous ones towards that solution as far as the acceleration window allows.
///
/// `null_term = None` is the pseudo-inverse of eq. (17).
pub fn resolve<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    v: &SVector<f64, M>,
    null_term: Option<&NullSpaceTerm<N>>,
    joints: &JointState<N>,
    bounds: &JointBounds<N>,
    damping: &Damping,
) -> Resolution<N> {
    let rb = RateBounds::new(&joints.q, joints.dt, Some(&joints.qd_prev), bounds);
    let problem = Problem::new(jac, v, null_term, &joints.null_prev, damping);
    let sigma_min = problem.sigma_min;
    let mut flags = Flags::default();
    if problem.lambda_squared > 0.0 {
        flags.set(Flags::DAMPING_ACTIVE);
    }
    match problem.saturate(&rb) {
        Ok(sol) => {
            flags.0 |= sol.flags.0;
            return Resolution {
                qd: sol.qd,
                sigma_min,
                task_scale: 1.0,
                null: sol.null,
                flags,
            };
        }
        Err(fail) => flags.0 |= fail.flags.0,
    }
    problem.slowed(&rb, joints, bounds, flags)
}

/// One resolution problem: the task, the null-space term, and what is computed once per step.
struct Problem<'a, const M: usize, const N: usize> {
    jac: &'a SMatrix<f64, M, N>,
    v: &'a SVector<f64, M>,
    null_term: Option<&'a NullSpaceTerm<N>>,
    null_prev: &'a SVector<f64, N>,
    damping: &'a Damping,
    /// Smallest singular value of the full Jacobian, and the damping it calls for.
    sigma_min: f64,
    lambda_squared: f64,
    /// The damped pseudo-inverse of the full Jacobian (the task's and, at the end of a slowed
    /// step, the achieved motion's).
    pinv: SMatrix<f64, N, M>,
    /// The first pass, every joint free: it does not depend on the bounds, so the two calls of
    /// [`Problem::saturate`] of a slowed step share it.
    free: Pass<N>,
}

/// One pass of [`Problem::saturate`] with a set of free joints: the rates
/// `qd(b) = start + b dir` and their null-space part `base + b dir`.
struct Pass<const N: usize> {
    base: SVector<f64, N>,
    start: SVector<f64, N>,
    dir: SVector<f64, N>,
}

impl<const N: usize> Pass<N> {
    /// From the task rates `task` and the null-space projector of the free joints, `project`:
    /// from the previous self-motion (projected) towards the gradient step (projected, shaped).
    #[inline(always)]
    fn new(
        task: &SVector<f64, N>,
        null_term: Option<&NullSpaceTerm<N>>,
        null_prev: &SVector<f64, N>,
        project: impl Fn(&SVector<f64, N>) -> SVector<f64, N>,
    ) -> Self {
        let (base, goal) = match null_term {
            Some(term) => {
                let base = project(null_prev);
                let mut goal = project(&term.gamma);
                if let Some(approach) = &term.approach {
                    goal *= approach.scale(task, &goal);
                }
                (base, goal)
            }
            None => (SVector::zeros(), SVector::zeros()),
        };
        Pass {
            base,
            start: task + base,
            dir: goal - base,
        }
    }
}

/// A solution of [`Problem::saturate`].
struct Solved<const N: usize> {
    qd: SVector<f64, N>,
    null: SVector<f64, N>,
    flags: Flags,
}

/// Why [`Problem::saturate`] gave up: the task rates of its last pass (`task + u_prev`), which do
/// not fit, and the bounds it had held joints at.
struct Failed<const N: usize> {
    start: SVector<f64, N>,
    flags: Flags,
}

impl<'a, const M: usize, const N: usize> Problem<'a, M, N> {
    /// The Gram matrix, its smallest singular value, the damping, the pseudo-inverse and the
    /// all-free pass, once per step.
    #[inline(always)]
    fn new(
        jac: &'a SMatrix<f64, M, N>,
        v: &'a SVector<f64, M>,
        null_term: Option<&'a NullSpaceTerm<N>>,
        null_prev: &'a SVector<f64, N>,
        damping: &'a Damping,
    ) -> Self {
        let gram = jac * jac.transpose();
        let sigma_min = smallest_singular_value_of_gram(&gram);
        let lambda_squared = damping.lambda_squared(sigma_min);
        let pinv = damped_pseudo_inverse_with_gram(jac, &gram, lambda_squared);
        // P = I - J# J applied to a vector without forming it.
        let free = Pass::new(&(pinv * v), null_term, null_prev, |x| x - pinv * (jac * x));
        Problem {
            jac,
            v,
            null_term,
            null_prev,
            damping,
            sigma_min,
            lambda_squared,
            pinv,
            free,
        }
    }

    /// Steps 1 and 2 of [`resolve`] within the bounds `rb`.
    #[inline(always)]
    fn saturate(&self, rb: &RateBounds<N>) -> Result<Solved<N>, Failed<N>> {
        // The common case inline: every joint free, and the first pass fits.
        match fit(&self.free, rb, Flags::default()) {
            Some(sol) => Ok(sol),
            None => self.saturate_held(rb),
        }
    }

    /// [`Problem::saturate`] once the all-free pass does not fit: joints held one by one.
    #[inline(never)]
    fn saturate_held(&self, rb: &RateBounds<N>) -> Result<Solved<N>, Failed<N>> {
        let mut flags = Flags::default();
        let mut held = Held::none();
        let mut n_free = N;
        let mut pass: Pass<N>;
        let mut current = &self.free;
        // Each pass returns or holds one more joint, and the loop ends once M joints are free:
        // at most N - M + 1 passes (the first one, all free, already failed).
        loop {
            let start = &current.start;
            // Not even b = 0 fits: hold the free joint that leaves its bounds most (relative
            // to its window), if enough joints stay free for the task.
            let mut worst = None;
            let mut worst_excess = 0.0;
            for i in 0..N {
                if !held.free[i] {
                    continue;
                }
                let (over, under) = (start[i] - rb.hi[i], rb.lo[i] - start[i]);
                let outside = if over > under { over } else { under };
                let excess = outside / (rb.hi[i] - rb.lo[i]).abs().max(1e-12);
                if excess > worst_excess {
                    worst_excess = excess;
                    worst = Some(i);
                }
            }
            match worst {
                Some(i) if n_free > M => {
                    held.free[i] = false;
                    held.qd[i] = clamp_plain(start[i], rb.lo[i], rb.hi[i]);
                    n_free -= 1;
                    flags.set(rb.flag(i, start[i] > rb.hi[i]));
                }
                _ => {
                    return Err(Failed {
                        start: *start,
                        flags,
                    })
                }
            }
            pass = self.held_pass(&held);
            current = &pass;
            if let Some(sol) = fit(current, rb, flags) {
                return Ok(sol);
            }
        }
    }

    /// A pass with some joints held: the free joints' Jacobian `J W` (mask `W`) carries the task
    /// left by the held ones, and the self-motion lies in its null space.
    #[inline(never)]
    fn held_pass(&self, held: &Held<N>) -> Pass<N> {
        let jac = self.jac;
        let mut jw = *jac;
        let mut w = SVector::<f64, N>::repeat(1.0);
        for i in 0..N {
            if !held.free[i] {
                w[i] = 0.0;
                jw.column_mut(i).fill(0.0);
            }
        }
        let gram = jw * jw.transpose();
        let sigma_w = smallest_singular_value_of_gram(&gram);
        let pinv =
            damped_pseudo_inverse_with_gram(&jw, &gram, self.damping.lambda_squared(sigma_w));
        let task = held.qd + pinv * (self.v - jac * held.qd);
        // The null-space projector of the free joints, P = W - (J W)# (J W), applied to a
        // vector without forming it.
        Pass::new(&task, self.null_term, self.null_prev, |x| {
            let xw = x.component_mul(&w);
            xw - pinv * (jw * xw)
        })
    }

    /// Step 3 of [`resolve`]: the task slowed, `flags` what was found so far.
    #[inline(never)]
    fn slowed(
        &self,
        rb: &RateBounds<N>,
        joints: &JointState<N>,
        bounds: &JointBounds<N>,
        mut flags: Flags,
    ) -> Resolution<N> {
        // The target: the same problem within the speed and position bounds only, or, if the
        // task does not fit those either, the last solution scaled down until it does (from
        // zero, which always fits them).
        flags.set(Flags::TASK_INFEASIBLE);
        let rb_sp = RateBounds::new(&joints.q, joints.dt, None, bounds);
        let target = match self.saturate(&rb_sp) {
            Ok(sol) => sol.qd,
            Err(fail) => {
                let (s, _) = largest_fitting_scale(&SVector::zeros(), &fail.start, &rb_sp)
                    .unwrap_or((0.0, None));
                let mut t = fail.start * s;
                for i in 0..N {
                    t[i] = clamp_plain(t[i], rb_sp.lo[i], rb_sp.hi[i]);
                }
                t
            }
        };
        // From the previous rates (clamped into the bounds, which they fit by construction)
        // towards the target, as far as fits.
        let anchor =
            SVector::<f64, N>::from_fn(|i, _| clamp_plain(joints.qd_prev[i], rb.lo[i], rb.hi[i]));
        let dir = target - anchor;
        let (s, binding) = largest_fitting_scale(&anchor, &dir, rb).unwrap_or((0.0, None));
        if let Some(i) = binding {
            flags.set(rb.flag(i, dir[i] > 0.0));
        }
        let mut qd = anchor + dir * s;
        for i in 0..N {
            qd[i] = clamp_plain(qd[i], rb.lo[i], rb.hi[i]);
        }
        let v = self.v;
        let achieved = self.jac * qd;
        let task_scale = if v.norm_squared() > 0.0 {
            (achieved.dot(v) / v.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        // The self-motion continues from the null-space part of what was commanded.
        let null = match self.null_term {
            Some(_) => qd - self.pinv * achieved,
            None => SVector::zeros(),
        };
        Resolution {
            qd,
            sigma_min: self.sigma_min,
            task_scale,
            null,
            flags,
        }
    }
}

/// Step 1 of [`resolve`] for one pass: the largest `b` in [0, 1] that fits the bounds, and the
/// bit of the bound that set it if it is below 1 (added to `flags`); `None` if not even `b = 0`
/// fits.
#[inline(always)]
fn fit<const N: usize>(pass: &Pass<N>, rb: &RateBounds<N>, mut flags: Flags) -> Option<Solved<N>> {
    let (b, binding) = largest_fitting_scale(&pass.start, &pass.dir, rb)?;
    if let Some(i) = binding {
        flags.set(rb.flag(i, pass.dir[i] > 0.0));
    }
    Some(Solved {
        qd: pass.start + pass.dir * b,
        null: pass.base + pass.dir * b,
        flags,
    })
}

/// `x` clamped into `[lo, hi]` with plain comparisons (`f64::clamp` asserts `lo <= hi`).
#[inline]
fn clamp_plain(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// The largest rate towards a limit `d` away from which the joint can still stop at it with
/// steps of `dt` decelerating at `a`: the exact discrete braking curve, so that following it never
/// needs more than `a` (a continuous `sqrt(2 a d)` would, by up to `a dt` per step, near the
/// limit). With `k` full braking steps before the last, partial one, the distance covered from
/// `v` is `dt (k + 1) (v - a dt k / 2)`; inverted for `v`. Infinite where it cannot bind (above
/// `bound`, the tightest of the other bounds on that side).
#[inline]
fn braking_rate(d: f64, dt: f64, a: f64, bound: f64) -> f64 {
    if braking_cannot_bind(d, dt, a, bound) {
        return f64::INFINITY;
    }
    braking_curve(if d > 0.0 { d } else { 0.0 }, dt, a)
}

/// Where [`braking_rate`] is infinite: the curve lies above `sqrt(2 a d) - a dt`, so it cannot
/// tighten a `bound` below that. (False for a NaN.)
#[inline(always)]
fn braking_cannot_bind(d: f64, dt: f64, a: f64, bound: f64) -> bool {
    let d = if d > 0.0 { d } else { 0.0 };
    let v_lim = bound + a * dt;
    2.0 * a * d >= v_lim * v_lim
}

/// [`braking_rate`] where it can bind (out of line: most steps need none).
#[inline(never)]
fn braking_curve(d: f64, dt: f64, a: f64) -> f64 {
    let u = a * dt * dt;
    let k = ((1.0 + 8.0 * d / u).sqrt() - 1.0) * 0.5;
    // floor() of a non-negative number by truncation (libm's floor is a call here).
    let k = if k > 0.0 { (k as u64) as f64 } else { 0.0 };
    d / ((k + 1.0) * dt) + 0.5 * a * dt * k
}

/// Which limit sets a rate bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bound {
    Speed,
    Acceleration,
    Position,
}

/// One joint's rate window of a step, and which limit sets each side.
struct JointWindow {
    lo: f64,
    hi: f64,
    lo_kind: Bound,
    hi_kind: Bound,
}

impl JointWindow {
    /// The rate window of joint `i` for a step of `dt` from `q` after the rate `prev`: the speed
    /// limit, the acceleration window around `prev`, and the position limits with braking.
    /// Without `prev`, no acceleration window (the speed and position bounds only).
    ///
    /// Always inlined: [`RateBounds::new`] keeps only `lo` and `hi`, so the kinds cost nothing
    /// there (plain min and max), and [`RateBounds::flag`] evaluates the same code again for the
    /// kinds, only when a bound binds.
    #[inline(always)]
    fn new<const N: usize>(
        q: f64,
        dt: f64,
        prev: Option<f64>,
        b: &JointBounds<N>,
        i: usize,
    ) -> Self {
        let JointWindow {
            mut lo,
            mut hi,
            mut lo_kind,
            mut hi_kind,
        } = JointWindow::speed_and_acceleration(dt, prev, b, i);
        let amax = b.qdd_max[i];
        let prev = prev.unwrap_or(0.0);
        // The braking curves, evaluated only where they can tighten the bound (a joint
        // moving away from a limit, or far from it, skips them).
        let brake_hi = braking_rate(b.q_max[i] - q, dt, amax, if hi > 0.0 { hi } else { 0.0 });
        if brake_hi < hi {
            hi = brake_hi;
            hi_kind = Bound::Position;
        }
        let brake_lo = -braking_rate(q - b.q_min[i], dt, amax, if lo < 0.0 { -lo } else { 0.0 });
        if brake_lo > lo {
            lo = brake_lo;
            lo_kind = Bound::Position;
        }
        if lo > hi {
            // Only where the previous rates were not commanded by these bounds (a restored
            // state, a start in motion, a lowered limit) or by rounding: keep the position
            // and speed limits, give up the acceleration window (reported as its bound).
            let x = conflict_rate(q, dt, prev, b, i);
            lo = x;
            hi = x;
            lo_kind = Bound::Acceleration;
            hi_kind = Bound::Acceleration;
        }
        JointWindow {
            lo,
            hi,
            lo_kind,
            hi_kind,
        }
    }

    /// The first part of [`JointWindow::new`]: the speed limit and the acceleration window.
    #[inline(always)]
    fn speed_and_acceleration<const N: usize>(
        dt: f64,
        prev: Option<f64>,
        b: &JointBounds<N>,
        i: usize,
    ) -> Self {
        let (vmax, amax) = (b.qd_max[i], b.qdd_max[i]);
        let (mut hi, mut hi_kind) = (vmax, Bound::Speed);
        let (mut lo, mut lo_kind) = (-vmax, Bound::Speed);
        if let Some(prev) = prev {
            let step = amax * dt;
            if prev + step < hi {
                hi = prev + step;
                hi_kind = Bound::Acceleration;
            }
            if prev - step > lo {
                lo = prev - step;
                lo_kind = Bound::Acceleration;
            }
        }
        JointWindow {
            lo,
            hi,
            lo_kind,
            hi_kind,
        }
    }

    /// Whether this window, the [`JointWindow::speed_and_acceleration`] of joint `i`, is already
    /// its [`JointWindow::new`]: neither braking curve can bind, and the two sides do not
    /// conflict.
    #[inline(always)]
    fn is_final<const N: usize>(&self, q: f64, dt: f64, b: &JointBounds<N>, i: usize) -> bool {
        let amax = b.qdd_max[i];
        let (lo, hi) = (self.lo, self.hi);
        braking_cannot_bind(b.q_max[i] - q, dt, amax, if hi > 0.0 { hi } else { 0.0 })
            & braking_cannot_bind(q - b.q_min[i], dt, amax, if lo < 0.0 { -lo } else { 0.0 })
            & (lo <= hi)
    }
}

/// The rate of a joint whose windows do not overlap (see [`JointWindow::new`]): `prev` clamped
/// into the position and speed bounds, or zero if those do not overlap either.
#[inline(never)]
fn conflict_rate<const N: usize>(q: f64, dt: f64, prev: f64, b: &JointBounds<N>, i: usize) -> f64 {
    let (vmax, amax) = (b.qd_max[i], b.qdd_max[i]);
    let brake_hi = braking_rate(b.q_max[i] - q, dt, amax, vmax);
    let brake_lo = -braking_rate(q - b.q_min[i], dt, amax, vmax);
    let plo = if brake_lo > -vmax { brake_lo } else { -vmax };
    let phi = if brake_hi < vmax { brake_hi } else { vmax };
    if plo <= phi {
        clamp_plain(prev, plo, phi)
    } else {
        0.0
    }
}

/// Rate bounds of one step, and what they were computed from.
struct RateBounds<'a, const N: usize> {
    lo: SVector<f64, N>,
    hi: SVector<f64, N>,
    /// The inputs, kept so that [`RateBounds::flag`] can tell which limit set a bound (only
    /// needed when one binds, so not worked out for every step).
    q: &'a SVector<f64, N>,
    dt: f64,
    qd_prev: Option<&'a SVector<f64, N>>,
    b: &'a JointBounds<N>,
}

impl<'a, const N: usize> RateBounds<'a, N> {
    /// The rate window of each joint for a step of `dt` from `q` after rates `qd_prev`: the speed
    /// limit, the acceleration window around `qd_prev`, and the position limits with braking.
    /// Without `qd_prev`, no acceleration window (the speed and position bounds only).
    #[inline(always)]
    fn new(
        q: &'a SVector<f64, N>,
        dt: f64,
        qd_prev: Option<&'a SVector<f64, N>>,
        b: &'a JointBounds<N>,
    ) -> Self {
        // Most steps, no joint is near a limit: the speed and acceleration bounds are final, and
        // this loop calls nothing (so it keeps everything in registers). Otherwise all again,
        // with the braking curves.
        let mut lo = SVector::zeros();
        let mut hi = SVector::zeros();
        let mut plain = true;
        for i in 0..N {
            let w = JointWindow::speed_and_acceleration(dt, qd_prev.map(|p| p[i]), b, i);
            plain &= w.is_final(q[i], dt, b, i);
            lo[i] = w.lo;
            hi[i] = w.hi;
        }
        if !plain {
            (lo, hi) = Self::with_braking(q, dt, qd_prev, b);
        }
        RateBounds {
            lo,
            hi,
            q,
            dt,
            qd_prev,
            b,
        }
    }

    /// [`RateBounds::new`] near a position limit (or with conflicting bounds).
    #[inline(never)]
    fn with_braking(
        q: &SVector<f64, N>,
        dt: f64,
        qd_prev: Option<&SVector<f64, N>>,
        b: &JointBounds<N>,
    ) -> (SVector<f64, N>, SVector<f64, N>) {
        let mut lo = SVector::zeros();
        let mut hi = SVector::zeros();
        for i in 0..N {
            let w = JointWindow::new(q[i], dt, qd_prev.map(|p| p[i]), b, i);
            lo[i] = w.lo;
            hi[i] = w.hi;
        }
        (lo, hi)
    }

    /// The status flag for joint `i` bound on its upper (`upper`) or lower side.
    #[inline(never)]
    fn flag(&self, i: usize, upper: bool) -> u32 {
        let w = JointWindow::new(self.q[i], self.dt, self.qd_prev.map(|p| p[i]), self.b, i);
        let kind = if upper { w.hi_kind } else { w.lo_kind };
        match kind {
            Bound::Position => Flags::JOINT_LIMIT_ACTIVE,
            Bound::Speed | Bound::Acceleration => Flags::VELOCITY_SATURATED,
        }
    }
}

/// The joints held at a bound, and at which rate.
struct Held<const N: usize> {
    free: [bool; N],
    qd: SVector<f64, N>,
}

impl<const N: usize> Held<N> {
    fn none() -> Self {
        Held {
            free: [true; N],
            qd: SVector::zeros(),
        }
    }
}

/// The interval of scales `a` with `lo <= base + a dir <= hi` for every joint, and the joints
/// whose bounds set its ends.
struct FitWindow {
    lo: f64,
    hi: f64,
    hi_joint: Option<usize>,
}

impl FitWindow {
    /// `None` if no scale fits.
    fn new<const N: usize>(
        base: &SVector<f64, N>,
        dir: &SVector<f64, N>,
        rb: &RateBounds<N>,
    ) -> Option<Self> {
        const EPS: f64 = 1e-12;
        let mut w = FitWindow {
            lo: f64::NEG_INFINITY,
            hi: f64::INFINITY,
            hi_joint: None,
        };
        for i in 0..N {
            if dir[i].abs() <= EPS {
                if base[i] < rb.lo[i] - EPS || base[i] > rb.hi[i] + EPS {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / dir[i];
            let t1 = (rb.lo[i] - base[i]) * inv;
            let t2 = (rb.hi[i] - base[i]) * inv;
            let (l, h) = if dir[i] > 0.0 { (t1, t2) } else { (t2, t1) };
            if l > w.lo {
                w.lo = l;
            }
            if h < w.hi {
                w.hi = h;
                w.hi_joint = Some(i);
            }
        }
        (w.lo <= w.hi).then_some(w)
    }
}

/// The largest scale `a` in [0, 1] with `base + a dir` inside the bounds, and the joint whose
/// bound sets it (if it is below 1); `None` if no `a` in [0, 1] fits.
#[inline(always)]
fn largest_fitting_scale<const N: usize>(
    base: &SVector<f64, N>,
    dir: &SVector<f64, N>,
    rb: &RateBounds<N>,
) -> Option<(f64, Option<usize>)> {
    // The common case first, without a division: the whole segment `a` in [0, 1] inside the
    // bounds with a margin, `base` in them and `base + dir` at least `1e-15 |dir|` short of
    // them. The margin (about 9 ulps, more than the rounding of the window's
    // `(hi - base) * (1 / dir)`) makes this exactly the window's answer: every joint's upper end
    // rounds to at least 1 and its lower end to at most 0, so (1, no binding joint). An end
    // that only touches a bound is left to the window, which may find it binding by rounding,
    // as before.
    const K: f64 = 1.0 + 1e-15;
    let (to_hi, to_lo, step) = (rb.hi - base, base - rb.lo, dir * K);
    let mut inside = true;
    for i in 0..N {
        inside &= (to_hi[i] >= 0.0) & (to_lo[i] >= 0.0);
        inside &= (to_hi[i] >= step[i]) & (to_lo[i] >= -step[i]);
    }
    if inside {
        return Some((1.0, None));
    }
    largest_fitting_scale_window(base, dir, rb)
}

/// [`largest_fitting_scale`] from the [`FitWindow`].
#[inline(never)]
fn largest_fitting_scale_window<const N: usize>(
    base: &SVector<f64, N>,
    dir: &SVector<f64, N>,
    rb: &RateBounds<N>,
) -> Option<(f64, Option<usize>)> {
    let w = FitWindow::new(base, dir, rb)?;
    if w.lo > 1.0 || w.hi < 0.0 {
        return None;
    }
    Some(if w.hi < 1.0 {
        (w.hi, w.hi_joint)
    } else {
        (1.0, None)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::kinematics::Chain;
    use proptest::prelude::*;

    fn chain() -> Chain<3> {
        Chain::from_config(&Config::default()).unwrap()
    }

    fn bounds() -> JointBounds<3> {
        JointBounds {
            q_min: SVector::from([-1.5, -2.6, -2.6]),
            q_max: SVector::from([1.5, 2.6, 2.6]),
            qd_max: SVector::from([1.5, 1.5, 1.5]),
            qdd_max: SVector::from([1e6, 1e6, 1e6]),
        }
    }

    fn at(q: SVector<f64, 3>, dt: f64) -> JointState<3> {
        JointState::at_rest(q, dt)
    }

    fn damping() -> Damping {
        Damping {
            sigma_threshold: 0.04,
            lambda_max: 0.04,
        }
    }

    fn gpm(gamma: SVector<f64, 3>) -> NullSpaceTerm<3> {
        NullSpaceTerm {
            gamma,
            approach: None,
        }
    }

    #[test]
    fn pseudo_inverse_is_a_right_inverse_away_from_singularities() {
        let c = chain();
        let q = SVector::from([-0.6, 1.2, 0.3]);
        let jac = c.ee_jacobian(&c.forward(&q));
        let pinv = damped_pseudo_inverse(&jac, 0.0);
        let id = jac * pinv;
        assert!((id - SMatrix::<f64, 2, 2>::identity()).norm() < 1e-12);
        // Moore-Penrose: J# J J# = J#, and J# J symmetric.
        assert!((pinv * jac * pinv - pinv).norm() < 1e-12);
        let p = pinv * jac;
        assert!((p - p.transpose()).norm() < 1e-12);
    }

    #[test]
    fn singular_values_match_the_svd() {
        let c = chain();
        for q in [[-0.6, 1.2, 0.3], [0.0, 0.0, 0.0], [0.3, -0.2, 2.0]] {
            let jac = c.ee_jacobian(&c.forward(&SVector::from(q)));
            let svd = jac.svd(false, false);
            let expected = svd.singular_values.min();
            assert!((smallest_singular_value(&jac) - expected).abs() < 1e-10);
            let jac3 = c.ee_pose_jacobian(&c.forward(&SVector::from(q)));
            let expected3 = jac3.svd(false, false).singular_values.min();
            assert!((smallest_singular_value(&jac3) - expected3).abs() < 1e-9);
        }
    }

    #[test]
    fn null_space_term_does_not_move_the_task() {
        let c = chain();
        let q = SVector::from([-0.6, 1.2, 0.3]);
        let jac = c.ee_jacobian(&c.forward(&q));
        let term = gpm(SVector::from([0.3, -0.5, 0.2]));
        let r = resolve(
            &jac,
            &SVector::zeros(),
            Some(&term),
            &at(q, 1e-3),
            &bounds(),
            &damping(),
        );
        assert!((jac * r.qd).norm() < 1e-12);
        assert!(r.qd.norm() > 0.01, "the null-space motion must not vanish");
        assert_eq!(r.flags.0, 0);
    }

    #[test]
    fn a_saturated_joint_is_held_and_the_task_kept() {
        let c = chain();
        let q = SVector::from([-0.6, 1.2, 1.5]);
        let jac = c.ee_jacobian(&c.forward(&q));
        let mut b = bounds();
        b.qd_max = SVector::from([0.05, 5.0, 5.0]);
        let v = SVector::from([0.3, 0.0]);
        let unconstrained = pseudo_inverse(&jac, &v, &at(q, 1e-3), &bounds(), &damping());
        assert!(
            unconstrained.qd[0].abs() > 0.05,
            "premise: joint 1 wants more than 0.05 rad/s"
        );
        let r = pseudo_inverse(&jac, &v, &at(q, 1e-3), &b, &damping());
        assert!(r.qd[0].abs() <= 0.05 + 1e-12);
        assert!((jac * r.qd - v).norm() < 1e-9);
        assert!(r.flags.has(Flags::VELOCITY_SATURATED));
        assert!(!r.flags.has(Flags::TASK_INFEASIBLE));
    }

    #[test]
    fn infeasible_task_is_slowed_and_reported() {
        let c = chain();
        let q = SVector::from([-0.6, 1.2, 0.3]);
        let jac = c.ee_jacobian(&c.forward(&q));
        let mut b = bounds();
        b.qd_max = SVector::from([0.01, 0.01, 0.01]);
        let v = SVector::from([1.0, 1.0]);
        let r = pseudo_inverse(&jac, &v, &at(q, 1e-3), &b, &damping());
        assert!(r.flags.has(Flags::TASK_INFEASIBLE));
        assert!(r.flags.has(Flags::VELOCITY_SATURATED));
        assert!(r.task_scale < 1.0);
        for i in 0..3 {
            assert!(r.qd[i].abs() <= 0.01 + 1e-12);
        }
    }

    #[test]
    fn a_task_that_needs_more_acceleration_is_slowed_not_the_limit_broken() {
        let c = chain();
        let q = SVector::from([-0.6, 1.2, 0.3]);
        let jac = c.ee_jacobian(&c.forward(&q));
        let mut b = bounds();
        b.qdd_max = SVector::from([2.0, 2.0, 2.0]);
        // From rest, 0.1 m/s in one millisecond needs far more than 2 rad/s^2.
        let v = SVector::from([0.1, 0.0]);
        let r = pseudo_inverse(&jac, &v, &at(q, 1e-3), &b, &damping());
        assert!(r.flags.has(Flags::TASK_INFEASIBLE));
        assert!(r.flags.has(Flags::VELOCITY_SATURATED));
        for i in 0..3 {
            assert!(r.qd[i].abs() <= 2.0 * 1e-3 + 1e-15);
        }
        // Slowed along the task direction: the EE moves towards +x, not z.
        let ee_rate = jac * r.qd;
        assert!(ee_rate.x > 0.0 && ee_rate.y.abs() < 1e-9 + 1e-3 * ee_rate.x.abs());
    }

    #[test]
    fn position_limit_is_never_crossed() {
        let c = chain();
        let mut q = SVector::from([1.4999, 0.5, 0.3]);
        let jac = c.ee_jacobian(&c.forward(&q));
        let term = gpm(SVector::from([50.0, 0.0, 0.0]));
        let r = resolve(
            &jac,
            &SVector::zeros(),
            Some(&term),
            &at(q, 1e-3),
            &bounds(),
            &damping(),
        );
        q += r.qd * 1e-3;
        assert!(q[0] <= 1.5 + 1e-12);
        assert!(r.flags.has(Flags::JOINT_LIMIT_ACTIVE));
    }

    #[test]
    fn exact_singularity_is_damped_and_finite() {
        let c = chain();
        let q = SVector::zeros(); // arm straight down: J loses rank in z
        let jac = c.ee_jacobian(&c.forward(&q));
        assert!(smallest_singular_value(&jac) < 1e-9);
        let r = pseudo_inverse(
            &jac,
            &SVector::from([0.0, -0.5]),
            &at(q, 1e-3),
            &bounds(),
            &damping(),
        );
        assert!(r.qd.iter().all(|x| x.is_finite()));
        assert!(r.flags.has(Flags::DAMPING_ACTIVE));
    }

    /// Brakes from `v` with steps of `dt` at `a` and returns the distance covered.
    fn braking_distance(mut v: f64, dt: f64, a: f64) -> f64 {
        let mut d = 0.0;
        while v > 0.0 {
            d += v * dt;
            v -= a * dt;
        }
        d
    }

    #[test]
    fn braking_rate_is_the_exact_discrete_curve() {
        let (dt, a, vmax) = (1e-3, 2.0, 1.5);
        for d in [0.0, 1e-7, 2e-6, 3e-6, 1e-4, 0.01, 0.1, 0.5] {
            let v = braking_rate(d, dt, a, vmax);
            if v.is_infinite() {
                assert!(braking_distance(vmax, dt, a) <= d, "d = {d}");
                continue;
            }
            // It can stop in time, and 0.1 % faster could not.
            assert!(
                braking_distance(v, dt, a) <= d * (1.0 + 1e-9) + 1e-15,
                "d = {d}"
            );
            assert!(braking_distance(v * 1.001 + 1e-12, dt, a) > d, "d = {d}");
        }
    }

    fn angle() -> impl Strategy<Value = f64> {
        prop_oneof![
            -3.2f64..3.2,
            Just(0.0),
            Just(std::f64::consts::PI),
            Just(-std::f64::consts::PI),
        ]
    }

    proptest! {
        /// The braking curve needs no more than `a` from one step to the next: from any rate on
        /// or below it, after a step, the rate lower by `a dt` is still on or below it.
        #[test]
        fn braking_rate_is_consistent_with_the_acceleration_limit(
            d in 0.0f64..0.5,
            frac in 0.0f64..=1.0,
            dt in 1e-4f64..0.02,
            a in 0.1f64..20.0,
        ) {
            let vmax = 1.5;
            let v = braking_rate(d, dt, a, vmax).min(vmax) * frac;
            let next = braking_rate(d - v * dt, dt, a, vmax);
            prop_assert!(v - a * dt <= next * (1.0 + 1e-9) + 1e-12, "v {v} next {next}");
            prop_assert!(d - v * dt >= -1e-15);
        }

        /// Never a NaN, never a panic, always inside the bounds: random configurations including
        /// exact singularities (straight and folded arms), random task and null-space demands,
        /// previous rates and limits, undamped and damped settings.
        #[test]
        fn resolution_is_always_finite_and_bounded(
            q in prop::array::uniform3(angle()),
            v in prop::array::uniform2(-5.0f64..5.0),
            gamma in prop::array::uniform3(-50.0f64..50.0),
            qd_prev in prop::array::uniform3(-1.5f64..1.5),
            null_prev in prop::array::uniform3(-1.5f64..1.5),
            qdd_max in 0.5f64..100.0,
            lambda_max in prop_oneof![Just(0.0), 0.0f64..0.1],
            dt in 1e-4f64..0.05,
        ) {
            let c = chain();
            let q = SVector::from(q);
            let jac = c.ee_jacobian(&c.forward(&q));
            let d = Damping { sigma_threshold: 0.04, lambda_max };
            let mut b = bounds();
            b.q_min = SVector::from([-3.3, -3.3, -3.3]);
            b.q_max = SVector::from([3.3, 3.3, 3.3]);
            b.qdd_max = SVector::from([qdd_max; 3]);
            let joints = JointState { q, dt, qd_prev: SVector::from(qd_prev), null_prev: SVector::from(null_prev) };
            let rb = RateBounds::new(&q, dt, Some(&joints.qd_prev), &b);
            let term = gpm(SVector::from(gamma));
            let r = resolve(&jac, &SVector::from(v), Some(&term), &joints, &b, &d);
            prop_assert!(r.sigma_min.is_finite());
            for i in 0..3 {
                prop_assert!(r.qd[i].is_finite() && r.null[i].is_finite());
                prop_assert!(r.qd[i] >= rb.lo[i] - 1e-12 && r.qd[i] <= rb.hi[i] + 1e-12);
                prop_assert!(r.qd[i].abs() <= b.qd_max[i] + 1e-12);
                let next = q[i] + r.qd[i] * dt;
                prop_assert!(next <= b.q_max[i] + 1e-9 && next >= b.q_min[i] - 1e-9);
            }
            // 1-D and 3-D tasks too.
            let j1 = jac.fixed_rows::<1>(1).into_owned();
            let r1 = resolve(&j1, &SVector::from([v[1]]), Some(&term), &joints, &b, &d);
            prop_assert!(r1.qd.iter().all(|x| x.is_finite()));
            let j3 = c.ee_pose_jacobian(&c.forward(&q));
            let r3 = resolve(&j3, &SVector::from([v[0], v[1], 0.1]), Some(&term), &joints, &b, &d);
            prop_assert!(r3.qd.iter().all(|x| x.is_finite()));
        }

        /// Status value 4 is true in both directions: set exactly when a speed or acceleration
        /// bound changed the result, against the same resolution with those bounds lifted.
        #[test]
        fn velocity_bit_is_set_exactly_when_a_bound_changed_the_result(
            q in prop::array::uniform3(-1.2f64..1.2),
            v in prop::array::uniform2(-0.3f64..0.3),
            gamma in prop::array::uniform3(-3.0f64..3.0),
            qd_prev in prop::array::uniform3(-1.0f64..1.0),
            null_prev in prop::array::uniform3(-1.0f64..1.0),
            qd_max in 0.2f64..3.0,
            qdd_max in 0.5f64..50.0,
            error in -0.05f64..0.05,
            shaped in any::<bool>(),
        ) {
            let c = chain();
            let q = SVector::from(q);
            let jac = c.ee_jacobian(&c.forward(&q));
            prop_assume!(smallest_singular_value(&jac) > 0.05);
            let (_, dx, _) = c.mass_moment(&c.forward(&q));
            let term = NullSpaceTerm {
                gamma: SVector::from(gamma),
                approach: shaped.then_some(Approach {
                    gradient: dx / 12.0,
                    error,
                    drift: 0.0,
                    accel: SVector::from([1.0; 3]),
                }),
            };
            // Far position limits: only speed and acceleration can bind.
            let far = |qd_max: f64, qdd_max: f64| JointBounds {
                q_min: SVector::from([-100.0; 3]),
                q_max: SVector::from([100.0; 3]),
                qd_max: SVector::from([qd_max; 3]),
                qdd_max: SVector::from([qdd_max; 3]),
            };
            let joints = JointState { q, dt: 1e-3, qd_prev: SVector::from(qd_prev), null_prev: SVector::from(null_prev) };
            let limited = resolve(&jac, &SVector::from(v), Some(&term), &joints, &far(qd_max, qdd_max), &damping());
            let free = resolve(&jac, &SVector::from(v), Some(&term), &joints, &far(1e9, 1e12), &damping());
            prop_assert!(!free.flags.has(Flags::VELOCITY_SATURATED));
            let changed = (limited.qd - free.qd).amax() > 1e-12;
            prop_assert_eq!(limited.flags.has(Flags::VELOCITY_SATURATED), changed,
                "limited {:?} free {:?} flags {}", limited.qd, free.qd, limited.flags.0);
            prop_assert!(!limited.flags.has(Flags::JOINT_LIMIT_ACTIVE));
        }

        /// Without a task, the self-motion stays in the null space and its rates change by at
        /// most `qdd_max dt` per step, from any start.
        #[test]
        fn self_motion_is_acceleration_limited_and_in_the_null_space(
            q in prop::array::uniform3(-1.2f64..1.2),
            gamma in prop::array::uniform3(-50.0f64..50.0),
            steps in 1usize..200,
        ) {
            let c = chain();
            let mut b = bounds();
            b.qdd_max = SVector::from([2.0, 2.0, 2.0]);
            let dt = 1e-3;
            let q = SVector::from(q);
            let jac = c.ee_jacobian(&c.forward(&q));
            prop_assume!(smallest_singular_value(&jac) > 0.05);
            let term = gpm(SVector::from(gamma));
            let mut joints = at(q, dt);
            for _ in 0..steps {
                let r = resolve(&jac, &SVector::zeros(), Some(&term), &joints, &b, &damping());
                for i in 0..3 {
                    prop_assert!((r.qd[i] - joints.qd_prev[i]).abs() <= 2.0 * dt + 1e-12);
                }
                prop_assert!((jac * r.qd).norm() < 1e-9);
                prop_assert!((jac * r.null).norm() < 1e-9);
                joints.qd_prev = r.qd;
                joints.null_prev = r.null;
            }
        }

        /// Where no limit binds, the task velocity is reproduced exactly (undamped region).
        #[test]
        fn task_is_exact_when_nothing_binds(
            q in prop::array::uniform3(-1.2f64..1.2),
            v in prop::array::uniform2(-0.05f64..0.05),
            gamma in prop::array::uniform3(-0.05f64..0.05),
        ) {
            let c = chain();
            let q = SVector::from(q);
            let jac = c.ee_jacobian(&c.forward(&q));
            prop_assume!(smallest_singular_value(&jac) > 0.05);
            let r = resolve(&jac, &SVector::from(v), Some(&gpm(SVector::from(gamma))), &at(q, 1e-3), &bounds(), &damping());
            prop_assume!(r.flags.0 == 0);
            prop_assert!((jac * r.qd - SVector::from(v)).norm() < 1e-10);
        }
    }
}
