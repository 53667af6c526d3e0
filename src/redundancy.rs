//! Redundancy resolution: the pseudo-inverse (17), the gradient projection method (8), (9), (16),
//! and what a real controller needs on top of the paper: damped least squares near singular
//! configurations, and joint position and speed limits that keep the primary task wherever that
//! is feasible (in the spirit of Flacco et al.'s saturation in the null space).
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
    /// A joint was held at a position limit.
    pub const JOINT_LIMIT_ACTIVE: u32 = 2;
    /// A joint was held at its speed limit (or at the rate its acceleration limit allows).
    pub const VELOCITY_SATURATED: u32 = 4;
    /// An input was refused (non-finite); set by the controller, never here.
    pub const INPUT_REFUSED: u32 = 8;
    /// The primary task could not be kept within the limits: the null-space term was dropped or
    /// the task velocity scaled down.
    pub const TASK_INFEASIBLE: u32 = 16;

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
    /// Symmetric acceleration limits \[rad/s^2\]: joints approaching a position limit are slowed
    /// so that they could brake to rest at it, `|qd| <= sqrt(2 qdd_max d)` at a distance `d`.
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
    /// Joint rates \[rad/s\], inside the bounds.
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
    lambda_min.max(0.0).sqrt()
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
        // NaN-safe: a NaN determinant fails the test.
        let usable = det > 0.0 && det.is_finite();
        if !usable {
            return None;
        }
        let inv_det = 1.0 / det;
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
    resolve(jac, v, &SVector::zeros(), joints, bounds, damping)
}

/// Where the joints are, the length of the step to resolve, and the self-motion so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState<const N: usize> {
    /// Joint angles \[rad\].
    pub q: SVector<f64, N>,
    /// Step length \[s\].
    pub dt: f64,
    /// The null-space part of the previous step's rates, [`Resolution::null`] \[rad/s\]. The
    /// null-space term may differ from it by at most `qdd_max dt` per joint: without this the
    /// self-motion starts and stops with a step in joint speed, whose accelerations move the
    /// true (dynamic) ZMP by centimetres.
    pub null_prev: SVector<f64, N>,
}

/// The gradient projection method, eqs. (8), (9), (16): `qd = J# v + (I - J# J) gamma`, with
/// `gamma = -kappa grad Xi` given by the caller, damped least squares, and the limits.
///
/// Limits become rate bounds for this step, `lo <= qd <= hi`, from the speed, acceleration and
/// position limits (see `RateBounds::new`). While a free joint leaves its bounds, the worst one is held at
/// its bound and the rest re-solve the task around it (its column removed from J, its share of
/// the task subtracted). If the free joints can no longer carry the task, the task is solved
/// alone and the null-space term scaled down until it fits; if the task alone does not fit
/// either, the task velocity is scaled down and `TASK_INFEASIBLE` is reported.
pub fn resolve<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    v: &SVector<f64, M>,
    gamma: &SVector<f64, N>,
    joints: &JointState<N>,
    bounds: &JointBounds<N>,
    damping: &Damping,
) -> Resolution<N> {
    let rb = RateBounds::new(&joints.q, joints.dt, bounds);
    let slew = Slew {
        prev: joints.null_prev,
        step: bounds.qdd_max * joints.dt,
    };
    let gram = jac * jac.transpose();
    let sigma_min = smallest_singular_value_of_gram(&gram);
    let full = Full { gram, sigma_min };
    let mut flags = Flags::default();
    if damping.lambda_squared(sigma_min) > 0.0 {
        flags.set(Flags::DAMPING_ACTIVE);
    }

    // Phase 0: the task and the whole null-space term. A joint driven into a position limit is
    // held there and the others carry on, with the task and the null-space motion.
    let mut held = Held::none();
    let stopped = match saturate_in_null_space(
        jac,
        v,
        Some((gamma, &slew)),
        &rb,
        damping,
        &full,
        &mut held,
        true,
    ) {
        Outcome::Solved(sol) => {
            flags.0 |= sol.flags.0;
            return Resolution {
                qd: sol.qd,
                sigma_min,
                task_scale: 1.0,
                null: sol.null,
                flags,
            };
        }
        Outcome::Stopped(last) => last,
    };
    // Phase 1: a speed bound stopped phase 0. Keep the task and scale the null-space term as a
    // whole: qd(a) = task + a null, the largest a in [0, 1] that fits.
    if let Some((alpha, binding)) = largest_fitting_scale(&stopped.task, &stopped.null, &rb) {
        flags.0 |= held.flags.0;
        let null = stopped.null * alpha;
        let qd = stopped.task + null;
        if let Some(i) = binding {
            flags.set(rb.flag(i, qd[i]));
        }
        return Resolution {
            qd,
            sigma_min,
            task_scale: 1.0,
            null,
            flags,
        };
    }
    // Phase 1b: the task alone, holding joints at any bound it needs, then as much of the
    // null-space term of the free joints as fits.
    if let Outcome::Solved(sol) =
        saturate_in_null_space(jac, v, None, &rb, damping, &full, &mut held, false)
    {
        flags.0 |= sol.flags.0;
        let null = sol.projector * slew.apply(&(sol.projector * gamma));
        let (alpha, binding) = largest_fitting_scale(&sol.qd, &null, &rb).unwrap_or((0.0, None));
        let null = null * alpha;
        let qd = sol.qd + null;
        if let Some(i) = binding {
            flags.set(rb.flag(i, qd[i]));
        }
        if alpha < 1.0 && null.norm() > 0.0 && binding.is_none() {
            flags.set(Flags::VELOCITY_SATURATED);
        }
        return Resolution {
            qd,
            sigma_min,
            task_scale: 1.0,
            null,
            flags,
        };
    }

    // Phase 2: scale the task. qd(s) = s J# v; the largest s in [0, 1] that fits keeps the
    // direction of the task motion. (s = 0 always fits unless a joint is outside its limits and
    // must return, which the clamp below does.)
    flags.set(Flags::TASK_INFEASIBLE);
    let pinv = damped_pseudo_inverse_with_gram(jac, &full.gram, damping.lambda_squared(sigma_min));
    let task = pinv * v;
    let (s, binding) = match FitWindow::new(&SVector::zeros(), &task, &rb) {
        Some(w) if w.lo <= 1.0 && w.hi >= 0.0 => {
            if w.hi < 1.0 {
                (w.hi, w.hi_joint)
            } else {
                (1.0, None)
            }
        }
        _ => (0.0, None),
    };
    let mut qd = task * s;
    for i in 0..N {
        qd[i] = qd[i].clamp(rb.lo[i], rb.hi[i]);
    }
    if let Some(i) = binding {
        flags.set(rb.flag(i, qd[i]));
    }
    Resolution {
        qd,
        sigma_min,
        task_scale: s,
        null: SVector::zeros(),
        flags,
    }
}

/// The rate bound towards a limit `d` away (`d` may be negative: beyond it): the speed limit, or
/// reaching the limit within the step, `d / dt`, or braking in time for it, `sqrt(2 amax d)`,
/// whichever is tightest, and whether a position term set it. The square root is only taken
/// closer to the limit than `vmax^2 / (2 amax)`, where it can bind.
#[inline]
fn tighter(speed: f64, d: f64, inv_dt: f64, vmax: f64, amax: f64) -> (f64, bool) {
    let (mut bound, mut from_position) = (speed, false);
    let within_step = d * inv_dt;
    if within_step < bound {
        bound = within_step;
        from_position = true;
    }
    let two_a_d = 2.0 * amax * d;
    if two_a_d < vmax * vmax {
        let braking = if two_a_d > 0.0 { two_a_d.sqrt() } else { 0.0 };
        if braking < bound {
            bound = braking;
            from_position = true;
        }
    }
    (bound, from_position)
}

/// Rate bounds of one step, and for each side whether it comes from a position limit.
struct RateBounds<const N: usize> {
    lo: SVector<f64, N>,
    hi: SVector<f64, N>,
    lo_from_position: [bool; N],
    hi_from_position: [bool; N],
}

impl<const N: usize> RateBounds<N> {
    /// The rate window of each joint for a step of `dt` from `q`: the speed limit, the position
    /// limits `q_min <= q + qd dt <= q_max`, and braking in time for them,
    /// `|qd| <= sqrt(2 qdd_max d)` at a distance `d` from the limit.
    fn new(q: &SVector<f64, N>, dt: f64, b: &JointBounds<N>) -> Self {
        let mut r = RateBounds {
            lo: SVector::zeros(),
            hi: SVector::zeros(),
            lo_from_position: [false; N],
            hi_from_position: [false; N],
        };
        let inv_dt = 1.0 / dt;
        for i in 0..N {
            let vmax = b.qd_max[i];
            let amax = b.qdd_max[i];
            // Plain comparisons rather than f64::min/max: the values are finite, and this runs
            // every step.
            let (hi, hi_pos) = tighter(vmax, b.q_max[i] - q[i], inv_dt, vmax, amax);
            let (neg_lo, lo_pos) = tighter(vmax, q[i] - b.q_min[i], inv_dt, vmax, amax);
            let (mut lo, mut hi) = (-neg_lo, hi);
            if lo > hi {
                // Outside a limit by more than one step at full speed: return at full speed.
                let back = if q[i] < b.q_min[i] { vmax } else { -vmax };
                lo = back;
                hi = back;
            }
            r.lo[i] = lo;
            r.hi[i] = hi;
            r.lo_from_position[i] = lo_pos;
            r.hi_from_position[i] = hi_pos;
        }
        r
    }

    /// Whether the bound of joint `i` on the side of `qd` comes from a position limit.
    fn bound_is_position(&self, i: usize, qd: f64) -> bool {
        if qd >= 0.5 * (self.lo[i] + self.hi[i]) {
            self.hi_from_position[i]
        } else {
            self.lo_from_position[i]
        }
    }

    /// The flag for holding joint `i` at the bound on the side of `qd`.
    fn flag(&self, i: usize, qd: f64) -> u32 {
        if self.bound_is_position(i, qd) {
            Flags::JOINT_LIMIT_ACTIVE
        } else {
            Flags::VELOCITY_SATURATED
        }
    }
}

/// The rate limit of the null-space term: it may differ from the previous step's by at most
/// `step` per joint.
struct Slew<const N: usize> {
    prev: SVector<f64, N>,
    step: SVector<f64, N>,
}

impl<const N: usize> Slew<N> {
    fn apply(&self, null: &SVector<f64, N>) -> SVector<f64, N> {
        SVector::from_fn(|i, _| {
            let (lo, hi) = (self.prev[i] - self.step[i], self.prev[i] + self.step[i]);
            // Plain comparisons: f64::clamp asserts lo <= hi on every call.
            let x = null[i];
            if x < lo {
                lo
            } else if x > hi {
                hi
            } else {
                x
            }
        })
    }
}

/// A solution of the saturation loop.
struct Saturated<const N: usize> {
    qd: SVector<f64, N>,
    /// Its null-space part.
    null: SVector<f64, N>,
    /// The null-space projector of the free joints, `W - (J W)# (J W)`.
    projector: SMatrix<f64, N, N>,
    flags: Flags,
}

/// The full Jacobian's Gram matrix `J J^T` and smallest singular value, computed once per step.
struct Full<const M: usize> {
    gram: SMatrix<f64, M, M>,
    sigma_min: f64,
}

/// The joints held at a bound, and at which rate.
struct Held<const N: usize> {
    free: [bool; N],
    qd: SVector<f64, N>,
    flags: Flags,
}

impl<const N: usize> Held<N> {
    fn none() -> Self {
        Held {
            free: [true; N],
            qd: SVector::zeros(),
            flags: Flags::default(),
        }
    }
}

/// How a saturation loop ended.
enum Outcome<const N: usize> {
    /// Every free joint is inside its bounds.
    Solved(Saturated<N>),
    /// A joint left a bound this loop may not hold it at (or too few joints would stay free):
    /// the last solution, split into its task part and its null-space part.
    Stopped(Split<N>),
}

/// `qd = task + null`.
struct Split<const N: usize> {
    task: SVector<f64, N>,
    null: SVector<f64, N>,
}

/// The interval of scales `a` with `lo <= base + a dir <= hi` for every joint, and the joints
/// whose bounds set its ends.
struct FitWindow {
    lo: f64,
    hi: f64,
    lo_joint: Option<usize>,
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
            lo_joint: None,
            hi_joint: None,
        };
        for i in 0..N {
            if dir[i].abs() <= EPS {
                if base[i] < rb.lo[i] - EPS || base[i] > rb.hi[i] + EPS {
                    return None;
                }
                continue;
            }
            let t1 = (rb.lo[i] - base[i]) / dir[i];
            let t2 = (rb.hi[i] - base[i]) / dir[i];
            let (l, h) = if dir[i] > 0.0 { (t1, t2) } else { (t2, t1) };
            if l > w.lo {
                w.lo = l;
                w.lo_joint = Some(i);
            }
            if h < w.hi {
                w.hi = h;
                w.hi_joint = Some(i);
            }
        }
        (w.lo <= w.hi + EPS).then_some(w)
    }
}

/// The largest scale `a` in [0, 1] of the null-space part that fits, and the joint whose bound
/// sets it (if it is below 1); `None` if no `a` in [0, 1] fits.
fn largest_fitting_scale<const N: usize>(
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

/// The saturation loop: solve `qd = qd_held + (J W)# (v - J qd_held) + P_W slew(P_W gamma)`,
/// `P_W = W - (J W)# J W`,
/// over the free joints (mask W); while a free joint leaves its bounds, hold the worst one
/// (largest excess relative to its window) at its bound and solve again. With
/// `position_only`, only position bounds may be held; any other violation stops the loop.
#[allow(clippy::too_many_arguments)]
fn saturate_in_null_space<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    v: &SVector<f64, M>,
    null_term: Option<(&SVector<f64, N>, &Slew<N>)>,
    rb: &RateBounds<N>,
    damping: &Damping,
    full: &Full<M>,
    held: &mut Held<N>,
    position_only: bool,
) -> Outcome<N> {
    // Each pass either returns or holds one more joint, and it returns once no more than M
    // joints are free: the loop ends within N + 1 passes.
    loop {
        let mut jw = *jac;
        let mut w = SMatrix::<f64, N, N>::zeros();
        let mut n_free = 0;
        for i in 0..N {
            if held.free[i] {
                w[(i, i)] = 1.0;
                n_free += 1;
            } else {
                jw.column_mut(i).fill(0.0);
            }
        }
        let (gram, sigma_w) = if n_free == N {
            (full.gram, full.sigma_min)
        } else {
            let gram = jw * jw.transpose();
            (gram, smallest_singular_value_of_gram(&gram))
        };
        let pinv = damped_pseudo_inverse_with_gram(&jw, &gram, damping.lambda_squared(sigma_w));
        let residual = v - jac * held.qd;
        let projector = w - pinv * jw;
        let task = held.qd + pinv * residual;
        // The slewed term is projected again so that it stays in the null space of the task.
        let null = match null_term {
            Some((gamma, slew)) => {
                let raw = projector * gamma;
                let slewed = slew.apply(&raw);
                if slewed == raw {
                    raw
                } else {
                    projector * slewed
                }
            }
            None => SVector::zeros(),
        };
        let qd = task + null;

        let mut worst = None;
        let mut worst_excess = 0.0;
        for i in 0..N {
            if !held.free[i] {
                continue;
            }
            let (over, under) = (qd[i] - rb.hi[i], rb.lo[i] - qd[i]);
            if over <= 0.0 && under <= 0.0 {
                continue;
            }
            let outside = if over > under { over } else { under };
            let excess = outside / (rb.hi[i] - rb.lo[i]).abs().max(1e-12);
            if excess > 1e-12 && excess > worst_excess {
                worst_excess = excess;
                worst = Some(i);
            }
        }
        let Some(i) = worst else {
            return Outcome::Solved(Saturated {
                qd,
                null,
                projector,
                flags: held.flags,
            });
        };
        if (position_only && !rb.bound_is_position(i, qd[i])) || n_free <= M {
            return Outcome::Stopped(Split { task, null });
        }
        held.free[i] = false;
        held.qd[i] = qd[i].clamp(rb.lo[i], rb.hi[i]);
        held.flags.set(rb.flag(i, qd[i]));
    }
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
        JointState {
            q,
            dt,
            null_prev: SVector::zeros(),
        }
    }

    fn damping() -> Damping {
        Damping {
            sigma_threshold: 0.04,
            lambda_max: 0.04,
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
        let gamma = SVector::from([0.3, -0.5, 0.2]);
        let r = resolve(
            &jac,
            &SVector::zeros(),
            &gamma,
            &at(q, 1e-3),
            &bounds(),
            &damping(),
        );
        assert!((jac * r.qd).norm() < 1e-12);
        assert!(r.qd.norm() > 0.01, "the null-space motion must not vanish");
    }

    #[test]
    fn a_saturated_joint_is_held_and_the_task_kept() {
        let c = chain();
        let q = SVector::from([-0.6, 1.2, 1.5]);
        let jac = c.ee_jacobian(&c.forward(&q));
        let mut b = bounds();
        b.qd_max = SVector::from([0.05, 5.0, 5.0]);
        let v = SVector::from([0.3, 0.0]);
        let unconstrained = resolve(
            &jac,
            &v,
            &SVector::zeros(),
            &at(q, 1e-3),
            &bounds(),
            &damping(),
        );
        assert!(
            unconstrained.qd[0].abs() > 0.05,
            "premise: joint 1 wants more than 0.05 rad/s"
        );
        let r = resolve(&jac, &v, &SVector::zeros(), &at(q, 1e-3), &b, &damping());
        assert!(r.qd[0].abs() <= 0.05 + 1e-12);
        assert!((jac * r.qd - v).norm() < 1e-9);
        assert!(r.flags.has(Flags::VELOCITY_SATURATED));
        assert!(!r.flags.has(Flags::TASK_INFEASIBLE));
    }

    #[test]
    fn infeasible_task_is_scaled_and_reported() {
        let c = chain();
        let q = SVector::from([-0.6, 1.2, 0.3]);
        let jac = c.ee_jacobian(&c.forward(&q));
        let mut b = bounds();
        b.qd_max = SVector::from([0.01, 0.01, 0.01]);
        let v = SVector::from([1.0, 1.0]);
        let r = resolve(&jac, &v, &SVector::zeros(), &at(q, 1e-3), &b, &damping());
        assert!(r.flags.has(Flags::TASK_INFEASIBLE));
        assert!(r.task_scale < 1.0);
        for i in 0..3 {
            assert!(r.qd[i].abs() <= 0.01 + 1e-12);
        }
    }

    #[test]
    fn position_limit_is_never_crossed() {
        let c = chain();
        let mut q = SVector::from([1.4999, 0.5, 0.3]);
        let jac = c.ee_jacobian(&c.forward(&q));
        let gamma = SVector::from([50.0, 0.0, 0.0]);
        let r = resolve(
            &jac,
            &SVector::zeros(),
            &gamma,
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
        let r = resolve(
            &jac,
            &SVector::from([0.0, -0.5]),
            &SVector::zeros(),
            &at(q, 1e-3),
            &bounds(),
            &damping(),
        );
        assert!(r.qd.iter().all(|x| x.is_finite()));
        assert!(r.flags.has(Flags::DAMPING_ACTIVE));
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
        /// Never a NaN, never a panic, always inside the bounds: random configurations including
        /// exact singularities (straight and folded arms), random task and null-space demands,
        /// undamped and damped settings.
        #[test]
        fn resolution_is_always_finite_and_bounded(
            q in prop::array::uniform3(angle()),
            v in prop::array::uniform2(-5.0f64..5.0),
            gamma in prop::array::uniform3(-50.0f64..50.0),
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
            let r = resolve(&jac, &SVector::from(v), &SVector::from(gamma), &at(q, dt), &b, &d);
            prop_assert!(r.sigma_min.is_finite());
            for i in 0..3 {
                prop_assert!(r.qd[i].is_finite());
                prop_assert!(r.qd[i].abs() <= b.qd_max[i] + 1e-9);
                let next = q[i] + r.qd[i] * dt;
                prop_assert!(next <= b.q_max[i] + 1e-9 && next >= b.q_min[i] - 1e-9);
            }
            // 1-D and 3-D tasks too.
            let j1 = jac.fixed_rows::<1>(1).into_owned();
            let r1 = resolve(&j1, &SVector::from([v[1]]), &SVector::from(gamma), &at(q, dt), &b, &d);
            prop_assert!(r1.qd.iter().all(|x| x.is_finite()));
            let j3 = c.ee_pose_jacobian(&c.forward(&q));
            let r3 = resolve(&j3, &SVector::from([v[0], v[1], 0.1]), &SVector::from(gamma), &at(q, dt), &b, &d);
            prop_assert!(r3.qd.iter().all(|x| x.is_finite()));
        }

        /// The null-space part changes by at most qdd_max dt per joint and step (up to the
        /// re-projection, which can spread a change over the joints: at most sqrt(N) of it), it
        /// stays in the null space, and the task is kept.
        #[test]
        fn null_space_motion_is_rate_limited(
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
            let mut null_prev = SVector::zeros();
            for _ in 0..steps {
                let joints = JointState { q, dt, null_prev };
                let r = resolve(&jac, &SVector::zeros(), &SVector::from(gamma), &joints, &b, &damping());
                for i in 0..3 {
                    prop_assert!((r.null[i] - null_prev[i]).abs() <= 3f64.sqrt() * 2.0 * dt + 1e-12);
                }
                prop_assert!((jac * r.qd).norm() < 1e-9);
                prop_assert!((jac * r.null).norm() < 1e-9);
                null_prev = r.null;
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
            let r = resolve(&jac, &SVector::from(v), &SVector::from(gamma), &at(q, 1e-3), &bounds(), &damping());
            prop_assume!(r.flags.0 == 0);
            prop_assert!((jac * r.qd - SVector::from(v)).norm() < 1e-10);
        }
    }
}
