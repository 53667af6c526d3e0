//! Rigid-body dynamics of the floater and the three links: kinematics, the mass matrix M(xi) and
//! the velocity-product (Coriolis, centrifugal, Munk) terms c(xi, xi_dot), from the bodies'
//! Jacobians (`docs/plant.md`, eqs. (P1)-(P7)).
//!
//! Generalized coordinates `xi = (x, z, theta, q1, q2, q3)`: the floater CG's surge and heave in
//! the fixed earth frame (x forward, z down), its pitch (positive nose-up) and the joint angles
//! (zero hanging straight down, positive swinging forward). Planar vectors are `Vector2`s
//! holding `(x, z)`, as in `uvms_zmp`: component `.y` is z.
//!
//! Everything here is closed form: the mass matrix is `sum J^T M_b J + I_b w w^T` over the bodies
//! and the velocity-product terms are the bodies' Lagrange terms written with their
//! velocity-product accelerations (P6), never a numerical derivative.

use nalgebra::{SMatrix, SVector, Vector2, Vector3};

use crate::params::{PlantParams, N_JOINTS};
use uvms_zmp::trig::sin_cos;

/// Generalized coordinates, velocities, forces: `(x, z, theta, q1, q2, q3)`.
pub type Vec6 = SVector<f64, 6>;
/// The 6 x 6 mass matrix.
pub type Mat6 = SMatrix<f64, 6, 6>;
/// A point's 2 x 6 position Jacobian.
pub type Jacobian = SMatrix<f64, 2, 6>;

/// Index of surge `x` in the generalized coordinates.
pub const SURGE: usize = 0;
/// Index of heave `z`.
pub const HEAVE: usize = 1;
/// Index of pitch `theta`.
pub const PITCH: usize = 2;
/// Index of joint 1 (joints 2, 3 follow).
pub const JOINT: usize = 3;

/// `perp(d) = (d_z, -d_x)`: the velocity of the tip of `d` turning about +y at 1 rad/s (a
/// positive rotation moves a point below the pivot forward and a point ahead of it up).
#[inline]
pub fn perp(d: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(d.y, -d.x)
}

/// One link's constants (defaults applied).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkModel {
    /// Length \[m\].
    pub length: f64,
    /// Mass \[kg\].
    pub mass: f64,
    /// Centre of mass from the proximal joint \[m\].
    pub com: f64,
    /// Inertia about the centre of mass plus added inertia \[kg m^2\].
    pub inertia: f64,
    /// Volume \[m^3\].
    pub volume: f64,
    /// Centre of buoyancy from the proximal joint \[m\].
    pub cob: f64,
    /// Added mass across the link (link x) \[kg\].
    pub added_transverse: f64,
    /// Added mass along the link (link z) \[kg\].
    pub added_axial: f64,
    /// Linear transverse drag \[N s/m\].
    pub drag_linear: f64,
    /// Quadratic transverse drag \[N s^2/m^2\].
    pub drag_quadratic: f64,
    /// Rotational drag \[N m s/rad\].
    pub drag_rotational: f64,
}

/// The plant's constants, from validated [`PlantParams`], in the form the equations use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    /// g \[m/s^2\].
    pub gravity: f64,
    /// rho \[kg/m^3\].
    pub rho: f64,
    /// Floater mass \[kg\].
    pub floater_mass: f64,
    /// Floater pitch inertia, rigid plus added \[kg m^2\].
    pub floater_inertia: f64,
    /// Floater added mass in surge and heave, body frame \[kg\].
    pub floater_added: [f64; 2],
    /// Floater displacement at the design waterline \[m^3\].
    pub displacement: f64,
    /// Centre of buoyancy (and of the waterplane spring), body frame \[m\].
    pub buoyancy: Vector2<f64>,
    /// Metacentre, body frame: `(x_b, z_b - BM)` \[m\].
    pub metacentre: Vector2<f64>,
    /// Waterplane area \[m^2\].
    pub waterplane_area: f64,
    /// Linear damping, surge, heave, pitch.
    pub linear_damping: [f64; 3],
    /// Quadratic damping, surge, heave, pitch.
    pub quadratic_damping: [f64; 3],
    /// Joint 1, body frame \[m\].
    pub mount: Vector2<f64>,
    /// The links.
    pub links: [LinkModel; N_JOINTS],
    /// Payload mass \[kg\].
    pub payload_mass: f64,
    /// Payload inertia \[kg m^2\].
    pub payload_inertia: f64,
    /// Payload volume \[m^3\].
    pub payload_volume: f64,
    /// Thruster loop: `Some((kp, kd, max, setpoint))` when enabled.
    pub thruster: Option<[f64; 4]>,
}

impl Model {
    /// The constants of `p` (which should be validated).
    pub fn new(p: &PlantParams) -> Self {
        let f = &p.floater;
        Model {
            gravity: p.gravity,
            rho: p.water_density,
            floater_mass: f.mass,
            floater_inertia: f.pitch_inertia() + f.added_mass.pitch,
            floater_added: [f.added_mass.surge, f.added_mass.heave],
            displacement: f.displacement,
            buoyancy: Vector2::new(f.buoyancy_x, f.buoyancy_z),
            metacentre: Vector2::new(f.buoyancy_x, f.buoyancy_z - f.metacentric_radius),
            waterplane_area: f.waterplane_area,
            linear_damping: [
                f.linear_damping.surge,
                f.linear_damping.heave,
                f.linear_damping.pitch,
            ],
            quadratic_damping: [
                f.quadratic_damping.surge,
                f.quadratic_damping.heave,
                f.quadratic_damping.pitch,
            ],
            mount: Vector2::new(p.mount.x, p.mount.z),
            links: core::array::from_fn(|i| {
                let l = &p.links[i];
                LinkModel {
                    length: l.length,
                    mass: l.mass,
                    com: l.com_distance(),
                    inertia: l.com_inertia() + l.added_inertia,
                    volume: l.volume,
                    cob: l.cob_distance(),
                    added_transverse: l.added_mass_transverse,
                    added_axial: l.added_mass_axial,
                    drag_linear: l.drag_linear,
                    drag_quadratic: l.drag_quadratic,
                    drag_rotational: l.drag_rotational,
                }
            }),
            payload_mass: p.payload.mass,
            payload_inertia: p.payload.inertia,
            payload_volume: p.payload.volume,
            thruster: p.thruster.enabled.then_some([
                p.thruster.kp,
                p.thruster.kd,
                p.thruster.max_moment,
                p.thruster.setpoint,
            ]),
        }
    }

    /// Total mass in air \[kg\].
    pub fn total_mass(&self) -> f64 {
        self.floater_mass + self.links.iter().map(|l| l.mass).sum::<f64>() + self.payload_mass
    }
}

/// Positions of one configuration, as earth-frame offsets from the floater's CG (the controller's
/// earth frame, `docs/conventions.md`); absolute positions add `(x, z)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Kinematics {
    /// `sin theta`, `cos theta`.
    pub pitch_sin_cos: (f64, f64),
    /// `sin psi_i` of the earth-frame link angles `psi_i = theta + q_1 + .. + q_i`.
    pub sin: [f64; N_JOINTS],
    /// `cos psi_i`.
    pub cos: [f64; N_JOINTS],
    /// Joint i (the proximal end of link i; joint 1 is the mount) \[m\].
    pub joints: [Vector2<f64>; N_JOINTS],
    /// Centre of mass of link i \[m\].
    pub com: [Vector2<f64>; N_JOINTS],
    /// Centre of buoyancy of link i \[m\].
    pub cob: [Vector2<f64>; N_JOINTS],
    /// The end-effector \[m\].
    pub ee: Vector2<f64>,
}

/// `R(theta) p`: a body-frame vector in the earth frame (eq. (3), `docs/conventions.md`).
#[inline]
pub fn body_to_earth(sin_cos: (f64, f64), p: &Vector2<f64>) -> Vector2<f64> {
    let (s, c) = sin_cos;
    Vector2::new(c * p.x + s * p.y, -s * p.x + c * p.y)
}

impl Kinematics {
    /// Forward kinematics of the generalized position `pos` (eq. (P1)).
    #[inline(always)]
    pub fn new(model: &Model, pos: &Vec6) -> Self {
        let pitch = sin_cos(pos[PITCH]);
        let mut sin = [0.0; N_JOINTS];
        let mut cos = [0.0; N_JOINTS];
        let mut joints = [Vector2::zeros(); N_JOINTS];
        let mut com = [Vector2::zeros(); N_JOINTS];
        let mut cob = [Vector2::zeros(); N_JOINTS];
        let mut p = body_to_earth(pitch, &model.mount);
        let mut psi = pos[PITCH];
        for i in 0..N_JOINTS {
            psi += pos[JOINT + i];
            let (s, c) = sin_cos(psi);
            sin[i] = s;
            cos[i] = c;
            let u = Vector2::new(s, c);
            let link = &model.links[i];
            joints[i] = p;
            com[i] = p + u * link.com;
            cob[i] = p + u * link.cob;
            p += u * link.length;
        }
        Kinematics {
            pitch_sin_cos: pitch,
            sin,
            cos,
            joints,
            com,
            cob,
            ee: p,
        }
    }

    /// Link i's direction `u(psi_i) = (sin, cos)`: its axis, proximal to distal.
    #[inline]
    pub fn axis(&self, i: usize) -> Vector2<f64> {
        Vector2::new(self.sin[i], self.cos[i])
    }

    /// The non-zero columns of the Jacobian of a point at offset `p` from the CG, fixed to link
    /// `link` (`None`: to the floater), eq. (P2): `e_x`, `e_z`, `perp(p)`, then `perp(p - joint_j)`
    /// for the joints that move it. Returns the columns and how many of them there are; the
    /// rest are zero (a link does not move with the joints beyond it).
    #[inline]
    pub fn jacobian_columns(
        &self,
        p: &Vector2<f64>,
        link: Option<usize>,
    ) -> ([Vector2<f64>; 6], usize) {
        let mut cols = [Vector2::zeros(); 6];
        cols[SURGE] = Vector2::new(1.0, 0.0);
        cols[HEAVE] = Vector2::new(0.0, 1.0);
        cols[PITCH] = perp(p);
        let mut active = JOINT;
        if let Some(i) = link {
            for k in 0..=i {
                cols[JOINT + k] = perp(&(p - self.joints[k]));
            }
            active = JOINT + i + 1;
        }
        (cols, active)
    }

    /// The 2 x 6 position Jacobian of that point (eq. (P2)), as a matrix.
    pub fn jacobian(&self, p: &Vector2<f64>, link: Option<usize>) -> Jacobian {
        let (cols, _) = self.jacobian_columns(p, link);
        Jacobian::from_columns(&cols)
    }
}

/// The angular-velocity row `w` of link `link` (`None`: the floater): `psi_dot = w . xi_dot`,
/// ones for the pitch and the joints up to the link's own.
pub fn rotation_row(link: Option<usize>) -> Vec6 {
    let mut w = Vec6::zeros();
    w[PITCH] = 1.0;
    if let Some(i) = link {
        for k in 0..=i {
            w[JOINT + k] = 1.0;
        }
    }
    w
}

/// The equations of motion at one state: `M xi_dd + c = Q` (eq. (P7)).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Dynamics {
    /// Mass matrix M(xi), rigid and added mass (P4).
    pub mass: Mat6,
    /// Velocity-product terms c(xi, xi_dot) = C(xi, xi_dot) xi_dot (P6).
    pub bias: Vec6,
    /// Generalized applied forces Q: weight, buoyancy, damping, thruster (P8)-(P12); the
    /// external disturbance on the floater is added where it is used.
    pub force: Vec6,
    /// Pitch component of the loads on the floater alone (its buoyancy, damping and thruster)
    /// \[N m\].
    pub floater_force_pitch: f64,
    /// Pitch row of the floater body's own velocity-product term (its Munk moment) \[N m\].
    pub floater_bias_pitch: f64,
    /// The thruster loop's moment \[N m\].
    pub thruster_moment: f64,
    /// The positions these were computed at.
    pub kinematics: Kinematics,
}

/// One body as M and c see it (eqs. (P4), (P6)): its reference point `p` (the centre of mass, an
/// offset from the CG) moves with the Jacobian columns `e_x`, `e_z`, `perp(p)` and
/// `perp(p - joint_k)` for the `LINKS` joints that carry it, at velocity `v` with
/// velocity-product acceleration `a0`; it turns with the row `w` of [`rotation_row`] at rate
/// `omega`. Its translational inertia is `m I + R A R^T`, with the added mass
/// `A = diag(a_x, a_z)` in the body's own axes `ex`, `ez` (earth components).
struct Body {
    p: Vector2<f64>,
    mass: f64,
    added: [f64; 2],
    axes: (Vector2<f64>, Vector2<f64>),
    inertia: f64,
    v: Vector2<f64>,
    omega: f64,
    a0: Vector2<f64>,
}

/// Adds one body's `J^T M_b J + I w w^T` to M (upper triangle; the full evaluation mirrors it)
/// and its `J^T (M_b a0 + omega M_b' v) - w (v^T M_b' v) / 2` to c, over the non-zero columns
/// only. The first three columns of `J` are `e_x`, `e_z` and `perp(p)`, so their rows are the
/// components of `M_b J` and one dot product; `LINKS` is the number of joint columns, a
/// constant so that the compiler unrolls the sums. With `FULL` false only the floater's rows
/// (0..3) are filled, and those exactly as with `FULL` true.
#[inline(always)]
fn add_body<const LINKS: usize, const FULL: bool>(
    mass: &mut Mat6,
    bias: &mut Vec6,
    joints: &[Vector2<f64>; N_JOINTS],
    b: &Body,
) {
    let [ax, az] = b.added;
    if ax == 0.0 && az == 0.0 {
        add_rigid_body::<LINKS, FULL>(mass, bias, joints, b);
        return;
    }
    let (ex, ez) = b.axes;
    // M_b = m I + a_x ex ex^T + a_z ez ez^T, symmetric: (xx, xz, zz).
    let mxx = b.mass + ax * ex.x * ex.x + az * ez.x * ez.x;
    let mxz = ax * ex.x * ex.y + az * ez.x * ez.y;
    let mzz = b.mass + ax * ex.y * ex.y + az * ez.y * ez.y;
    let mul = |p: &Vector2<f64>| Vector2::new(mxx * p.x + mxz * p.y, mxz * p.x + mzz * p.y);
    // The translation block: e_r . M_b e_c.
    mass[(SURGE, SURGE)] += mxx;
    mass[(SURGE, HEAVE)] += mxz;
    mass[(HEAVE, HEAVE)] += mzz;
    let cp = perp(&b.p);
    let kp = mul(&cp);
    mass[(SURGE, PITCH)] += kp.x;
    mass[(HEAVE, PITCH)] += kp.y;
    mass[(PITCH, PITCH)] += cp.dot(&kp);
    mass[(PITCH, PITCH)] += b.inertia;
    let cj: [Vector2<f64>; LINKS] = core::array::from_fn(|k| perp(&(b.p - joints[k])));
    for k in 0..LINKS {
        let c = JOINT + k;
        let kk = mul(&cj[k]);
        mass[(SURGE, c)] += kk.x;
        mass[(HEAVE, c)] += kk.y;
        mass[(PITCH, c)] += cp.dot(&kk);
        if FULL {
            for r in 0..=k {
                mass[(JOINT + r, c)] += cj[r].dot(&kk);
            }
        }
        mass[(PITCH, c)] += b.inertia;
        if FULL {
            for r in 0..=k {
                mass[(JOINT + r, c)] += b.inertia;
            }
        }
    }
    // M_b' = dM_b/dpsi = (a_z - a_x) (ex ez^T + ez ex^T): the added mass turns with the body.
    let da = az - ax;
    let (vx, vz) = (b.v.dot(&ex), b.v.dot(&ez));
    let f = mul(&b.a0) + (ex * vz + ez * vx) * (da * b.omega);
    let munk = da * vx * vz;
    bias[SURGE] += f.x;
    bias[HEAVE] += f.y;
    bias[PITCH] += cp.dot(&f);
    bias[PITCH] -= munk;
    if FULL {
        for k in 0..LINKS {
            bias[JOINT + k] += cj[k].dot(&f);
            bias[JOINT + k] -= munk;
        }
    }
}

/// [`add_body`] for a body without added mass (the default links, the payload): `M_b = m I`,
/// no turning added mass and no Munk moment. The same numbers as the general form, whose
/// added-mass terms are then exact zeros (up to the sign of a zero).
#[inline(always)]
fn add_rigid_body<const LINKS: usize, const FULL: bool>(
    mass: &mut Mat6,
    bias: &mut Vec6,
    joints: &[Vector2<f64>; N_JOINTS],
    b: &Body,
) {
    let m = b.mass;
    mass[(SURGE, SURGE)] += m;
    mass[(HEAVE, HEAVE)] += m;
    let cp = perp(&b.p);
    let kp = cp * m;
    mass[(SURGE, PITCH)] += kp.x;
    mass[(HEAVE, PITCH)] += kp.y;
    mass[(PITCH, PITCH)] += cp.dot(&kp);
    mass[(PITCH, PITCH)] += b.inertia;
    let cj: [Vector2<f64>; LINKS] = core::array::from_fn(|k| perp(&(b.p - joints[k])));
    for k in 0..LINKS {
        let c = JOINT + k;
        let kk = cj[k] * m;
        mass[(SURGE, c)] += kk.x;
        mass[(HEAVE, c)] += kk.y;
        mass[(PITCH, c)] += cp.dot(&kk);
        if FULL {
            for r in 0..=k {
                mass[(JOINT + r, c)] += cj[r].dot(&kk);
            }
        }
        mass[(PITCH, c)] += b.inertia;
        if FULL {
            for r in 0..=k {
                mass[(JOINT + r, c)] += b.inertia;
            }
        }
    }
    let f = b.a0 * m;
    bias[SURGE] += f.x;
    bias[HEAVE] += f.y;
    bias[PITCH] += cp.dot(&f);
    if FULL {
        for k in 0..LINKS {
            bias[JOINT + k] += cj[k].dot(&f);
        }
    }
}

/// A force `f` (earth frame) at the point `p` carried by the first `LINKS` joints (0: the
/// floater): `Q += J^T f` (the joint rows only with `FULL`).
#[inline(always)]
fn add_point_force<const LINKS: usize, const FULL: bool>(
    q: &mut Vec6,
    joints: &[Vector2<f64>; N_JOINTS],
    p: &Vector2<f64>,
    f: &Vector2<f64>,
) {
    q[SURGE] += f.x;
    q[HEAVE] += f.y;
    q[PITCH] += f.dot(&perp(p));
    if FULL {
        for k in 0..LINKS {
            q[JOINT + k] += f.dot(&perp(&(p - joints[k])));
        }
    }
}

/// A vertical force `(0, fz)` at `p`, as [`add_point_force`] without the products with zero:
/// `f . perp(d) = -fz d_x`.
#[inline(always)]
fn add_vertical_force<const LINKS: usize, const FULL: bool>(
    q: &mut Vec6,
    joints: &[Vector2<f64>; N_JOINTS],
    p: &Vector2<f64>,
    fz: f64,
) {
    q[HEAVE] += fz;
    q[PITCH] += fz * -p.x;
    if FULL {
        for k in 0..LINKS {
            q[JOINT + k] += fz * -(p.x - joints[k].x);
        }
    }
}

/// A pure moment `m` (about +y) on a body carried by the first `LINKS` joints: `Q += w m`.
#[inline(always)]
fn add_link_moment<const LINKS: usize, const FULL: bool>(q: &mut Vec6, m: f64) {
    q[PITCH] += m;
    if FULL {
        for k in 0..LINKS {
            q[JOINT + k] += m;
        }
    }
}

/// The drag across a link of `length`, spread evenly along it (eq. (P11)): per unit length
/// `-(c/l + c_q/l |v_n(s)|) v_n(s)` with the transverse velocity `v_n(s) = v0 + omega s` at the
/// distance `s` from the joint. So a link that translates gets `-(c + c_q |v|) v`, the lumped
/// value; one that swings about its joint gets `c_q omega^2 l^2 / 3` (4/3 of the load lumped at
/// the middle) with the moment `c_q omega^2 l^3 / 4` about the joint (twice the lumped one).
/// Returns the resultant along the link's normal and its moment about the joint,
/// `(int f ds, int s f ds)`. Exact: the integrand is a polynomial of degree 3 on each side of
/// the point where `v_n` changes sign, and two-point Gauss-Legendre is exact for that.
#[inline]
pub fn link_drag(linear: f64, quadratic: f64, length: f64, v0: f64, omega: f64) -> (f64, f64) {
    let (cl, cq) = (linear / length, quadratic / length);
    let root = -v0 / omega; // NaN or infinite for omega = 0: no split
    let split = root > 0.0 && root < length;
    let pieces = if split {
        [(0.0, root), (root, length)]
    } else {
        [(0.0, length), (length, length)]
    };
    let g = 0.5 / 3f64.sqrt();
    let (mut total, mut moment) = (0.0, 0.0);
    for (a, b) in pieces {
        let (mid, h) = (0.5 * (a + b), b - a);
        for s in [mid - g * h, mid + g * h] {
            let v = v0 + omega * s;
            let f = -(cl + cq * v.abs()) * v * (0.5 * h);
            total += f;
            moment += f * s;
        }
    }
    (total, moment)
}

/// `x |x|`-type damping: `-(d_l + d_q |v|) v`.
#[inline]
fn damping(linear: f64, quadratic: f64, v: f64) -> f64 {
    -(linear + quadratic * v.abs()) * v
}

/// The thruster loop's moment at pitch `theta` and rate `omega` (eq. (P12)).
#[inline]
pub fn thruster_moment(model: &Model, theta: f64, omega: f64) -> f64 {
    match model.thruster {
        Some([kp, kd, max, setpoint]) => (-kp * (theta - setpoint) - kd * omega).clamp(-max, max),
        None => 0.0,
    }
}

/// The floater's own hydrostatic loads (P9): the displacement's buoyancy through the metacentre
/// and the waterplane spring on the draft change at the centre of buoyancy. Returns the vertical
/// forces and their earth-frame points (offsets from the CG): `[(F_z, p); 2]`.
#[inline]
pub fn floater_hydrostatics(
    model: &Model,
    kin: &Kinematics,
    heave: f64,
) -> [(f64, Vector2<f64>); 2] {
    let rg = model.rho * model.gravity;
    let m = body_to_earth(kin.pitch_sin_cos, &model.metacentre);
    let b = body_to_earth(kin.pitch_sin_cos, &model.buoyancy);
    let draft_change = heave + b.y - model.buoyancy.y;
    [
        (-rg * model.displacement, m),
        (-rg * model.waterplane_area * draft_change, b),
    ]
}

/// M, c and Q at the state `(pos, vel)`: a function of the state alone, so one evaluation serves
/// every input.
pub fn evaluate(model: &Model, pos: &Vec6, vel: &Vec6) -> Dynamics {
    let mut d = Dynamics::default();
    evaluate_into(model, pos, vel, &mut d);
    d
}

/// [`evaluate`] into `d` (overwritten): the integrator's stages reuse one value instead of
/// returning a new one each time.
pub fn evaluate_into(model: &Model, pos: &Vec6, vel: &Vec6, d: &mut Dynamics) {
    evaluate_rows::<true>(model, pos, vel, d);
}

/// What the floater's accelerations (eq. (P14), [`Dynamics::floater_acceleration`]) need: the
/// floater's rows (0..3) of M (upper triangle), c and Q, the same numbers as
/// [`evaluate_into`]'s. The joint rows, the lower triangle and the kinematics in `d` are left
/// as they were. The integrator's inner stages use it; the outputs need the full equations.
pub fn evaluate_floater_rows(model: &Model, pos: &Vec6, vel: &Vec6, d: &mut Dynamics) {
    evaluate_rows::<false>(model, pos, vel, d);
}

/// The equations at `(pos, vel)`, every row (`FULL`) or the floater's rows only. The floater's
/// rows take the same operations in the same order either way, so they are bit for bit equal.
#[inline(always)]
fn evaluate_rows<const FULL: bool>(model: &Model, pos: &Vec6, vel: &Vec6, d: &mut Dynamics) {
    let kin = Kinematics::new(model, pos);
    if FULL {
        d.mass.fill(0.0);
        d.bias.fill(0.0);
        d.force.fill(0.0);
    } else {
        for c in 0..6 {
            for r in 0..3 {
                d.mass[(r, c)] = 0.0;
            }
        }
        for r in 0..3 {
            d.bias[r] = 0.0;
            d.force[r] = 0.0;
        }
    }
    let (mass, bias, force) = (&mut d.mass, &mut d.bias, &mut d.force);
    let joints = &kin.joints;
    let g = model.gravity;
    let rg = model.rho * g;
    let theta_d = vel[PITCH];
    let (s, c) = kin.pitch_sin_cos;
    // The floater's body axes in earth components: R e_x, R e_z.
    let (fx, fz) = (Vector2::new(c, -s), Vector2::new(s, c));

    // The floater: its reference point is the CG, so a0 = 0 and J = [I 0].
    let v0 = Vector2::new(vel[SURGE], vel[HEAVE]);
    add_body::<0, FULL>(
        mass,
        bias,
        joints,
        &Body {
            p: Vector2::zeros(),
            mass: model.floater_mass,
            added: model.floater_added,
            axes: (fx, fz),
            inertia: model.floater_inertia,
            v: v0,
            omega: theta_d,
            a0: Vector2::zeros(),
        },
    );
    d.floater_bias_pitch = bias[PITCH];

    // The links and the payload: velocities and velocity-product accelerations of the joints
    // and centres of mass (P3), (P5), accumulated outwards along the chain.
    let mount = kin.joints[0];
    let mut v_joint = v0 + perp(&mount) * theta_d;
    let mut a_joint = -mount * (theta_d * theta_d);
    let mut psi_d = theta_d;
    macro_rules! link {
        ($i:literal) => {{
            const I: usize = $i;
            psi_d += vel[JOINT + I];
            let link = &model.links[I];
            let u = kin.axis(I);
            let n = perp(&u);
            let v_com = v_joint + n * (link.com * psi_d);
            // Link frame: x across the link (n = R(psi) e_x), z along it (u = R(psi) e_z).
            add_body::<{ I + 1 }, FULL>(
                mass,
                bias,
                joints,
                &Body {
                    p: kin.com[I],
                    mass: link.mass,
                    added: [link.added_transverse, link.added_axial],
                    axes: (n, u),
                    inertia: link.inertia,
                    v: v_com,
                    omega: psi_d,
                    a0: a_joint - u * (link.com * psi_d * psi_d),
                },
            );
            // Weight at the centre of mass, buoyancy at the centre of buoyancy (P10).
            add_vertical_force::<{ I + 1 }, FULL>(force, joints, &kin.com[I], link.mass * g);
            add_vertical_force::<{ I + 1 }, FULL>(force, joints, &kin.cob[I], -rg * link.volume);
            // Drag across the link, integrated along it, and against its rotation (P11). The
            // distributed load is applied as the two forces at the link's ends that have its
            // resultant and its moment about the joint.
            if link.drag_linear != 0.0 || link.drag_quadratic != 0.0 {
                let (total, moment) = link_drag(
                    link.drag_linear,
                    link.drag_quadratic,
                    link.length,
                    v_joint.dot(&n),
                    psi_d,
                );
                let end = if I + 1 < N_JOINTS {
                    kin.joints[(I + 1) % N_JOINTS]
                } else {
                    kin.ee
                };
                let at_end = moment / link.length;
                add_point_force::<{ I + 1 }, FULL>(force, joints, &end, &(n * at_end));
                add_point_force::<{ I + 1 }, FULL>(
                    force,
                    joints,
                    &kin.joints[I],
                    &(n * (total - at_end)),
                );
            }
            if link.drag_rotational != 0.0 {
                add_link_moment::<{ I + 1 }, FULL>(force, -link.drag_rotational * psi_d);
            }
            v_joint += n * (link.length * psi_d);
            a_joint -= u * (link.length * psi_d * psi_d);
        }};
    }
    link!(0);
    link!(1);
    link!(2);
    // The payload: a point mass at the EE, turning with the last link.
    let last = N_JOINTS - 1;
    if model.payload_mass > 0.0 || model.payload_inertia > 0.0 {
        let u = kin.axis(last);
        add_body::<N_JOINTS, FULL>(
            mass,
            bias,
            joints,
            &Body {
                p: kin.ee,
                mass: model.payload_mass,
                added: [0.0, 0.0],
                axes: (perp(&u), u),
                inertia: model.payload_inertia,
                v: v_joint,
                omega: psi_d,
                a0: a_joint,
            },
        );
    }
    let payload_fz = model.payload_mass * g - rg * model.payload_volume;
    if payload_fz != 0.0 {
        add_vertical_force::<N_JOINTS, FULL>(force, joints, &kin.ee, payload_fz);
    }

    // The floater's own loads: weight at the CG, hydrostatics (P9), damping in the body frame
    // (P11) and thruster (P12).
    let before = force[PITCH];
    force[HEAVE] += model.floater_mass * g;
    for (fz_load, p) in floater_hydrostatics(model, &kin, pos[HEAVE]) {
        add_vertical_force::<0, FULL>(force, joints, &p, fz_load);
    }
    let (u_b, w_b) = (v0.dot(&fx), v0.dot(&fz));
    let [ls, lh, lp] = model.linear_damping;
    let [qs, qh, qp] = model.quadratic_damping;
    let f_damp = fx * damping(ls, qs, u_b) + fz * damping(lh, qh, w_b);
    force[SURGE] += f_damp.x;
    force[HEAVE] += f_damp.y;
    d.thruster_moment = thruster_moment(model, pos[PITCH], theta_d);
    force[PITCH] += damping(lp, qp, theta_d) + d.thruster_moment;
    d.floater_force_pitch = force[PITCH] - before;
    if FULL {
        d.mass.fill_lower_triangle_with_upper_triangle();
        d.kinematics = kin;
    }
}

impl Dynamics {
    /// The floater's accelerations `(x_dd, z_dd, theta_dd)` for the prescribed joint
    /// accelerations `qdd` and the disturbance `(F_x, F_z, M_y)` on the floater's CG (earth
    /// frame), eq. (P14): `M_ff a = Q_f + F_dist - c_f - M_fq qdd` ([`solve_spd3`]). Reads the
    /// floater's rows only (M's upper triangle), so it also serves the integrator's
    /// [`evaluate_floater_rows`]. `None` if M_ff is not positive definite.
    #[inline]
    pub fn floater_acceleration(
        &self,
        qdd: &Vector3<f64>,
        disturbance: &[f64; 3],
    ) -> Option<Vector3<f64>> {
        let m = &self.mass;
        // rhs = Q_f + F_dist - c_f - M_fq qdd
        let rhs: [f64; 3] = core::array::from_fn(|r| {
            let mq =
                m[(r, JOINT)] * qdd[0] + m[(r, JOINT + 1)] * qdd[1] + m[(r, JOINT + 2)] * qdd[2];
            self.force[r] + disturbance[r] - self.bias[r] - mq
        });
        solve_spd3(
            [
                m[(SURGE, SURGE)],
                m[(SURGE, HEAVE)],
                m[(SURGE, PITCH)],
                m[(HEAVE, HEAVE)],
                m[(HEAVE, PITCH)],
                m[(PITCH, PITCH)],
            ],
            rhs,
        )
        .map(Vector3::from)
    }

    /// The torques the servos apply, joint rows of `M xi_dd + c - Q` (eq. (P15)) \[N m\].
    pub fn joint_torques(&self, acc: &Vec6) -> Vector3<f64> {
        let lhs = self.mass * acc + self.bias - self.force;
        lhs.fixed_rows::<3>(JOINT).into_owned()
    }

    /// The pitch moment of the arm on the floater about the floater's CG (eq. (P16)): the
    /// floater's own pitch equation, `I theta_dd + c_f,theta - Q_f,theta - M_dist` \[N m\].
    pub fn manipulator_pitch_moment(
        &self,
        model: &Model,
        theta_dd: f64,
        disturbance_moment: f64,
    ) -> f64 {
        model.floater_inertia * theta_dd + self.floater_bias_pitch
            - self.floater_force_pitch
            - disturbance_moment
    }
}

/// Solves `A x = b` for a symmetric positive definite 3 x 3 `A` given by its upper triangle
/// `[a00, a01, a02, a11, a12, a22]`: `x = adj(A) b / det(A)`, one division and no square root,
/// a short dependency chain (the integrator solves it four times a step, one stage after the
/// other). Positive definiteness by Sylvester's criterion (the leading minors `a00`,
/// `a00 a11 - a01^2` and `det A` positive); `None` if `A` is not positive definite (or NaN).
/// M_ff is well conditioned (diagonal 13, 22, 2.4 with the defaults), so this is as accurate
/// as a factorisation.
#[inline]
pub fn solve_spd3(a: [f64; 6], b: [f64; 3]) -> Option<[f64; 3]> {
    let [a00, a01, a02, a11, a12, a22] = a;
    // The cofactors, symmetric like A.
    let c00 = a11 * a22 - a12 * a12;
    let c01 = a02 * a12 - a01 * a22;
    let c02 = a01 * a12 - a02 * a11;
    let c11 = a00 * a22 - a02 * a02;
    let c12 = a01 * a02 - a00 * a12;
    let c22 = a00 * a11 - a01 * a01;
    let det = a00 * c00 + a01 * c01 + a02 * c02;
    if !(a00 > 0.0 && c22 > 0.0 && det > 0.0) {
        return None;
    }
    let inv = 1.0 / det;
    Some([
        (c00 * b[0] + c01 * b[1] + c02 * b[2]) * inv,
        (c01 * b[0] + c11 * b[1] + c12 * b[2]) * inv,
        (c02 * b[0] + c12 * b[1] + c22 * b[2]) * inv,
    ])
}

/// Kinetic energy `T = 1/2 xi_dot^T M xi_dot` (rigid bodies and the fluid's added mass) \[J\].
pub fn kinetic_energy(model: &Model, pos: &Vec6, vel: &Vec6) -> f64 {
    let d = evaluate(model, pos, &Vec6::zeros());
    0.5 * vel.dot(&(d.mass * vel))
}

/// Potential energy of weight and hydrostatics (eq. (P8)), zero with everything at the origin
/// of the earth frame's depth \[J\].
pub fn potential_energy(model: &Model, pos: &Vec6) -> f64 {
    let kin = Kinematics::new(model, pos);
    let g = model.gravity;
    let rg = model.rho * g;
    let z = pos[HEAVE];
    let m = body_to_earth(kin.pitch_sin_cos, &model.metacentre);
    let b = body_to_earth(kin.pitch_sin_cos, &model.buoyancy);
    let draft_change = z + b.y - model.buoyancy.y;
    let mut u = -model.floater_mass * g * z
        + rg * model.displacement * (z + m.y)
        + 0.5 * rg * model.waterplane_area * draft_change * draft_change;
    for (i, link) in model.links.iter().enumerate() {
        u += -link.mass * g * (z + kin.com[i].y) + rg * link.volume * (z + kin.cob[i].y);
    }
    u += (-model.payload_mass * g + rg * model.payload_volume) * (z + kin.ee.y);
    u
}

/// The whole system's centre of mass, absolute earth frame \[m\].
pub fn system_com(model: &Model, pos: &Vec6) -> Vector2<f64> {
    let kin = Kinematics::new(model, pos);
    let mut moment = Vector2::zeros();
    for (i, link) in model.links.iter().enumerate() {
        moment += kin.com[i] * link.mass;
    }
    moment += kin.ee * model.payload_mass;
    Vector2::new(pos[SURGE], pos[HEAVE]) + moment / model.total_mass()
}

/// The quasi-static ZMP of eq. (11) at rest: the x of the whole system's centre of mass, from
/// the floater's CG in the earth frame, floater included in the denominator (as `uvms_zmp`
/// computes it, `docs/conventions.md`) \[m\].
pub fn quasi_static_zmp(model: &Model, q: &[f64; N_JOINTS], pitch: f64) -> f64 {
    let pos = Vec6::from([0.0, 0.0, pitch, q[0], q[1], q[2]]);
    system_com(model, &pos).x
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// The integral by a fine midpoint rule, for comparison.
    fn drag_by_midpoints(c: f64, cq: f64, l: f64, v0: f64, w: f64) -> (f64, f64) {
        let n = 200_000;
        let ds = l / n as f64;
        (0..n).fold((0.0, 0.0), |(f, m), k| {
            let s = (k as f64 + 0.5) * ds;
            let v = v0 + w * s;
            let df = -(c / l + cq / l * v.abs()) * v * ds;
            (f + df, m + df * s)
        })
    }

    #[test]
    fn link_drag_is_the_lumped_drag_for_a_translating_link() {
        let (c, cq, l, v) = (1.5, 12.0, 0.3, -0.4);
        let (f, m) = link_drag(c, cq, l, v, 0.0);
        let lumped = -(c + cq * v.abs()) * v;
        assert_relative_eq!(f, lumped, max_relative = 1e-14);
        assert_relative_eq!(m, lumped * l / 2.0, max_relative = 1e-14);
    }

    #[test]
    fn a_swinging_link_gets_four_thirds_the_force_and_twice_the_moment() {
        let (cq, l, w) = (12.0, 0.3, 2.0);
        let (f, m) = link_drag(0.0, cq, l, 0.0, w);
        let lumped = -cq * (w * l / 2.0).powi(2);
        assert_relative_eq!(f / lumped, 4.0 / 3.0, max_relative = 1e-12);
        assert_relative_eq!(m / (lumped * l / 2.0), 2.0, max_relative = 1e-12);
    }

    proptest::proptest! {
        #[test]
        fn link_drag_is_the_integral_along_the_link(
            c in 0.0f64..5.0, cq in 0.0f64..20.0, l in 0.05f64..0.5,
            v0 in -1.0f64..1.0, w in -5.0f64..5.0,
        ) {
            let (f, m) = link_drag(c, cq, l, v0, w);
            let (fr, mr) = drag_by_midpoints(c, cq, l, v0, w);
            let scale = (c + cq * (v0.abs() + w.abs() * l)) * (v0.abs() + w.abs() * l) + 1e-12;
            proptest::prop_assert!((f - fr).abs() <= 1e-8 * scale, "{} {}", f, fr);
            proptest::prop_assert!((m - mr).abs() <= 1e-8 * scale * l, "{} {}", m, mr);
        }
    }

    #[test]
    fn zero_angles_hang_straight_down() {
        let model = Model::new(&PlantParams::default());
        let kin = Kinematics::new(&model, &Vec6::zeros());
        assert_relative_eq!(kin.ee.x, 0.0);
        assert_relative_eq!(kin.ee.y, 0.1 + 0.68, epsilon = 1e-12);
    }

    /// Every optional term on: added mass on the links (anisotropic), drag, a payload, the
    /// thruster.
    fn all_options() -> PlantParams {
        let mut p = PlantParams::default();
        for (i, l) in p.links.iter_mut().enumerate() {
            l.added_mass_transverse = 1.2 - 0.2 * i as f64;
            l.added_mass_axial = 0.1 + 0.05 * i as f64;
            l.added_inertia = 0.004;
            l.drag_linear = 1.0;
            l.drag_quadratic = 12.0;
            l.drag_rotational = 0.05;
        }
        p.payload.mass = 0.4;
        p.payload.inertia = 0.002;
        p.payload.volume = 1e-4;
        p.thruster.enabled = true;
        p
    }

    /// The integrator's inner stages use the floater's rows alone: they must be the full
    /// equations' rows to the bit (a step of k h is k steps of h exactly), for rigid links (the
    /// default) and with every option on.
    #[test]
    fn floater_rows_are_the_full_equations_rows_to_the_bit() {
        let mut rng = crate::imu::Rng::new(11);
        let mut x = |scale: f64| scale * (2.0 * rng.uniform() - 1.0);
        for p in [PlantParams::default(), all_options()] {
            let model = Model::new(&p);
            let mut rows = Dynamics::default();
            for _ in 0..500 {
                let pos = Vec6::from([x(0.1), x(0.1), x(0.5), x(2.0), x(2.0), x(2.0)]);
                let vel = Vec6::from([x(0.2), x(0.2), x(1.0), x(3.0), x(3.0), x(3.0)]);
                let full = evaluate(&model, &pos, &vel);
                evaluate_floater_rows(&model, &pos, &vel, &mut rows);
                for r in 0..JOINT {
                    for c in r..6 {
                        assert_eq!(rows.mass[(r, c)].to_bits(), full.mass[(r, c)].to_bits());
                    }
                    assert_eq!(rows.bias[r].to_bits(), full.bias[r].to_bits());
                    assert_eq!(rows.force[r].to_bits(), full.force[r].to_bits());
                }
                let qdd = Vector3::new(x(20.0), x(20.0), x(20.0));
                let dist = [x(1.0), x(1.0), x(1.0)];
                let a = full.floater_acceleration(&qdd, &dist).unwrap();
                assert_eq!(rows.floater_acceleration(&qdd, &dist), Some(a));
            }
        }
    }

    #[test]
    fn the_3x3_solve_matches_a_cholesky_solve_and_refuses_what_is_not_positive_definite() {
        let mut rng = crate::imu::Rng::new(3);
        for _ in 0..1000 {
            let b = nalgebra::Matrix3::from_fn(|_, _| 2.0 * rng.uniform() - 1.0);
            let a = b * b.transpose() + nalgebra::Matrix3::identity() * 0.1;
            let rhs = Vector3::from_fn(|_, _| 2.0 * rng.uniform() - 1.0);
            let expected = a.cholesky().unwrap().solve(&rhs);
            let upper = [
                a[(0, 0)],
                a[(0, 1)],
                a[(0, 2)],
                a[(1, 1)],
                a[(1, 2)],
                a[(2, 2)],
            ];
            let x = Vector3::from(solve_spd3(upper, rhs.into()).unwrap());
            assert!(
                (x - expected).norm() <= 1e-11 * expected.norm(),
                "{x} {expected}"
            );
            assert!((a * x - rhs).norm() <= 1e-12 * (a.norm() * x.norm() + rhs.norm()));
        }
        let b = [1.0, 2.0, 3.0];
        assert!(solve_spd3([1.0, 0.0, 0.0, 1.0, 0.0, 1.0], b).is_some());
        // Indefinite at each leading minor in turn, singular, NaN.
        assert_eq!(solve_spd3([-1.0, 0.0, 0.0, 1.0, 0.0, 1.0], b), None);
        assert_eq!(solve_spd3([1.0, 2.0, 0.0, 1.0, 0.0, 1.0], b), None);
        assert_eq!(solve_spd3([1.0, 0.0, 0.0, 1.0, 0.0, -1.0], b), None);
        assert_eq!(solve_spd3([1.0, 1.0, 1.0, 1.0, 1.0, 1.0], b), None);
        assert_eq!(solve_spd3([0.0; 6], b), None);
        assert_eq!(solve_spd3([f64::NAN, 0.0, 0.0, 1.0, 0.0, 1.0], b), None);
    }

    #[test]
    fn positive_pitch_lifts_the_bow() {
        let model = Model::new(&PlantParams::default());
        let bow = body_to_earth((0.2f64).sin_cos(), &Vector2::new(0.5, 0.0));
        assert!(bow.y < 0.0);
        // The Jacobian's pitch column: the bow moves up (negative z) for positive pitch rate.
        let kin = Kinematics::new(&model, &Vec6::zeros());
        let j = kin.jacobian(&Vector2::new(0.5, 0.0), None);
        assert!(j[(1, PITCH)] < 0.0);
    }
}
