//! The stateful controller: one object that the reference simulation, the FMU and the HIL runner
//! step with measurements and read commands from.
//!
//! Each step (`dt`, normally 1 ms): sample the EE reference; evaluate the kinematics at the
//! commanded configuration (the internal model, closed-loop inverse kinematics: the task error is
//! taken there, so integration drift is corrected and servo lag does not enter the loop); form the
//! task velocity `xdot_d + K e` (the feedback's speed capped for braking); add the null-space
//! gradient of eq. (15) in RR and pitch-control modes, its rate limited by the joints'
//! acceleration limits; resolve with damping and limits; integrate `q_cmd += qd dt`. Outputs
//! refer to the end of the step, except `ee` and `ee_error`, which come from the measured joints.
//!
//! No allocation and no I/O: every type here is fixed-size and `Copy`.

use core::fmt;

use nalgebra::{SMatrix, SVector, Vector2};

use crate::config::{Config, ConfigError, Mode, TrajectorySource};
use crate::kinematics::{body_to_earth, Chain, Pose};
use crate::performance::IndexParams;
use crate::pitch_control::PitchController;
use crate::redundancy::{self, Damping, Flags, JointBounds, JointState, Resolution};
use crate::trajectory::Cubic;
use crate::trig::sin_cos;
use crate::zmp::quasi_static_x;

/// Measurements and references, as the FMU's inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs<const N: usize> {
    /// Measured joint angles `q_meas_i` \[rad\].
    pub q_meas: [f64; N],
    /// Measured floater pitch, positive nose-up \[rad\].
    pub pitch_meas: f64,
    /// Measured pitch rate \[rad/s\].
    pub pitch_rate_meas: f64,
    /// External EE reference `(ee_x_ref, ee_z_ref)`, body frame \[m\].
    pub ee_ref: [f64; 2],
    /// Pitch setpoint (pitch-control mode) \[rad\].
    pub pitch_ref: f64,
}

impl<const N: usize> Default for Inputs<N> {
    fn default() -> Self {
        Inputs {
            q_meas: [0.0; N],
            pitch_meas: 0.0,
            pitch_rate_meas: 0.0,
            ee_ref: [0.0; 2],
            pitch_ref: 0.0,
        }
    }
}

/// The name of an input, as the FMU spells it (`q_meas_2`), without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputName {
    /// `q_meas_{i+1}`.
    QMeas(usize),
    /// `pitch_meas`.
    PitchMeas,
    /// `pitch_rate_meas`.
    PitchRateMeas,
    /// `ee_x_ref`.
    EeXRef,
    /// `ee_z_ref`.
    EeZRef,
    /// `pitch_ref`.
    PitchRef,
}

impl fmt::Display for InputName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InputName::QMeas(i) => write!(f, "q_meas_{}", i + 1),
            InputName::PitchMeas => f.write_str("pitch_meas"),
            InputName::PitchRateMeas => f.write_str("pitch_rate_meas"),
            InputName::EeXRef => f.write_str("ee_x_ref"),
            InputName::EeZRef => f.write_str("ee_z_ref"),
            InputName::PitchRef => f.write_str("pitch_ref"),
        }
    }
}

/// An input the controller refuses; its state and outputs are left as they were.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("input `{name}` is not finite ({value})")]
pub struct NonFiniteInput {
    /// Which input.
    pub name: InputName,
    /// Its value.
    pub value: f64,
}

impl<const N: usize> Inputs<N> {
    /// The first non-finite input, if any.
    pub fn check(&self) -> Result<(), NonFiniteInput> {
        let bad = |name: InputName, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(NonFiniteInput { name, value })
            }
        };
        for (i, q) in self.q_meas.iter().enumerate() {
            bad(InputName::QMeas(i), *q)?;
        }
        bad(InputName::PitchMeas, self.pitch_meas)?;
        bad(InputName::PitchRateMeas, self.pitch_rate_meas)?;
        bad(InputName::EeXRef, self.ee_ref[0])?;
        bad(InputName::EeZRef, self.ee_ref[1])?;
        bad(InputName::PitchRef, self.pitch_ref)
    }
}

/// Commands and monitoring signals, as the FMU's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outputs<const N: usize> {
    /// Commanded joint angles `q_cmd_i` \[rad\].
    pub q_cmd: [f64; N],
    /// Commanded joint rates `qd_cmd_i` \[rad/s\].
    pub qd_cmd: [f64; N],
    /// ZMP x from the floater's CG, quasi-static eq. (11), earth frame \[m\].
    pub x_zmp: f64,
    /// The performance index (15) \[1\].
    pub xi: f64,
    /// The ZMP target in force (delta_x, or the pitch law's output) \[m\].
    pub delta_x: f64,
    /// EE position from the measured joints, body frame \[m\].
    pub ee: [f64; 2],
    /// EE reference, body frame \[m\].
    pub ee_des: [f64; 2],
    /// `|ee_des - ee|` over the task coordinates \[m\].
    pub ee_error: f64,
    /// Smallest singular value of the 2 x N position Jacobian at `q_cmd` \[m\].
    pub sigma_min: f64,
    /// [`Flags`] bits.
    pub status: u32,
}

impl<const N: usize> Default for Outputs<N> {
    fn default() -> Self {
        Outputs {
            q_cmd: [0.0; N],
            qd_cmd: [0.0; N],
            x_zmp: 0.0,
            xi: 0.0,
            delta_x: 0.0,
            ee: [0.0; 2],
            ee_des: [0.0; 2],
            ee_error: 0.0,
            sigma_min: 0.0,
            status: 0,
        }
    }
}

/// The part of the controller that changes while it runs: enough to restore it exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerState<const N: usize> {
    /// Time of the last completed step \[s\].
    pub time: f64,
    /// Commanded joint angles \[rad\].
    pub q_cmd: [f64; N],
    /// The null-space part of the joint rates of the last internal step \[rad/s\].
    pub null_prev: [f64; N],
    /// Pitch-law integrator \[rad s\].
    pub pitch_integral: f64,
    /// Last external reference and the velocity estimated from it.
    pub external_ref: [f64; 2],
    /// Velocity feed-forward of the external reference \[m/s\].
    pub external_ref_vel: [f64; 2],
    /// Whether `external_ref` holds a sample yet.
    pub external_ref_valid: bool,
    /// The outputs of the last step.
    pub outputs: Outputs<N>,
}

/// Forward kinematics kept between steps (derived data, not state): the pose and mass moments of
/// the commanded configuration, computed once when a step ends and used by the outputs and by
/// the next step, and the pose of the configuration before it, which is what servos that follow
/// report as measured. Two slots, swapped rather than copied. This saves two of the three
/// kinematics evaluations of a control cycle; the results are bit-identical to fresh ones.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Poses<const N: usize> {
    slots: [Kinematics<N>; 2],
    keys: [[f64; N]; 2],
    cmd: usize,
}

/// One configuration's pose and [`Chain::mass_moment`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Kinematics<const N: usize> {
    pose: Pose<N>,
    moment: Vector2<f64>,
    d_moment_x: SVector<f64, N>,
    d_moment_z: SVector<f64, N>,
}

impl<const N: usize> Kinematics<N> {
    fn of(chain: &Chain<N>, q: &[f64; N]) -> Self {
        let pose = chain.forward(&SVector::from(*q));
        let (moment, d_moment_x, d_moment_z) = chain.mass_moment(&pose);
        Kinematics {
            pose,
            moment,
            d_moment_x,
            d_moment_z,
        }
    }
}

impl<const N: usize> Poses<N> {
    fn at(chain: &Chain<N>, q: &[f64; N]) -> Self {
        let k = Kinematics::of(chain, q);
        Poses {
            slots: [k; 2],
            keys: [*q; 2],
            cmd: 0,
        }
    }

    /// The kinematics of the commanded configuration.
    fn cmd(&self) -> &Kinematics<N> {
        &self.slots[self.cmd]
    }

    /// The commanded configuration moved to `q_next`.
    fn advance(&mut self, chain: &Chain<N>, q_next: &[f64; N]) {
        let k = 1 - self.cmd;
        self.slots[k] = Kinematics::of(chain, q_next);
        self.keys[k] = *q_next;
        self.cmd = k;
    }

    /// The EE position of `q` (the measured joints), from a kept pose when `q` is exactly one.
    fn ee_of(&self, chain: &Chain<N>, q: &[f64; N]) -> Vector2<f64> {
        for k in 0..2 {
            if self.keys[k] == *q {
                return self.slots[k].pose.ee;
            }
        }
        chain.forward(&SVector::from(*q)).ee
    }
}

/// What one internal step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult<const N: usize> {
    /// Joint rates applied \[rad/s\].
    pub qd: SVector<f64, N>,
    /// EE reference at the end of the step \[m\].
    pub ee_des: Vector2<f64>,
    /// ZMP target in force \[m\].
    pub delta: f64,
    /// What was active.
    pub flags: Flags,
}

impl<const N: usize> Default for ControllerState<N> {
    /// At rest at t = 0 with all joints at zero (the state before `initialize`).
    fn default() -> Self {
        ControllerState {
            time: 0.0,
            q_cmd: [0.0; N],
            null_prev: [0.0; N],
            pitch_integral: 0.0,
            external_ref: [0.0; 2],
            external_ref_vel: [0.0; 2],
            external_ref_valid: false,
            outputs: Outputs::default(),
        }
    }
}

impl<const N: usize> ControllerState<N> {
    /// The state as a flat list of numbers, in a fixed order (flags as 0/1 and the status bits
    /// as an exact integer), for hosts that save it: the FMU's serialized state, a log. The one
    /// place that knows the layout; [`ControllerState::from_words`] reads it back.
    pub fn to_words(&self, mut put: impl FnMut(f64)) {
        let o = &self.outputs;
        put(self.time);
        self.q_cmd.iter().for_each(|&x| put(x));
        self.null_prev.iter().for_each(|&x| put(x));
        put(self.pitch_integral);
        self.external_ref.iter().for_each(|&x| put(x));
        self.external_ref_vel.iter().for_each(|&x| put(x));
        put(if self.external_ref_valid { 1.0 } else { 0.0 });
        o.q_cmd.iter().for_each(|&x| put(x));
        o.qd_cmd.iter().for_each(|&x| put(x));
        let mut scalars = *o;
        output_scalars(&mut scalars)
            .into_iter()
            .for_each(|x| put(*x));
        put(f64::from(o.status));
    }

    /// Reads what [`ControllerState::to_words`] wrote; `None` if `next` runs out or a flag or
    /// the status is not what `to_words` writes.
    pub fn from_words(mut next: impl FnMut() -> Option<f64>) -> Option<Self> {
        let array = |n: &mut dyn FnMut() -> Option<f64>, out: &mut [f64]| {
            for x in out.iter_mut() {
                *x = n()?;
            }
            Some(())
        };
        let mut s = ControllerState {
            time: next()?,
            ..ControllerState::default()
        };
        array(&mut next, &mut s.q_cmd)?;
        array(&mut next, &mut s.null_prev)?;
        s.pitch_integral = next()?;
        array(&mut next, &mut s.external_ref)?;
        array(&mut next, &mut s.external_ref_vel)?;
        s.external_ref_valid = match next()? {
            0.0 => false,
            1.0 => true,
            _ => return None,
        };
        let o = &mut s.outputs;
        array(&mut next, &mut o.q_cmd)?;
        array(&mut next, &mut o.qd_cmd)?;
        for x in output_scalars(o) {
            *x = next()?;
        }
        let status = next()?;
        if !(0.0..=f64::from(u32::MAX)).contains(&status) || status.fract() != 0.0 {
            return None;
        }
        o.status = status as u32;
        Some(s)
    }
}

/// The scalar outputs, in the order of the state's word layout.
fn output_scalars<const N: usize>(o: &mut Outputs<N>) -> [&mut f64; 9] {
    let [ee_x, ee_z] = &mut o.ee;
    let [des_x, des_z] = &mut o.ee_des;
    [
        &mut o.x_zmp,
        &mut o.xi,
        &mut o.delta_x,
        ee_x,
        ee_z,
        des_x,
        des_z,
        &mut o.ee_error,
        &mut o.sigma_min,
    ]
}

/// The controller of one N-joint testbed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller<const N: usize> {
    chain: Chain<N>,
    bounds: JointBounds<N>,
    damping: Damping,
    index: IndexParams<N>,
    mode: Mode,
    kappa: f64,
    delta_x: f64,
    k_task: f64,
    task_accel: f64,
    internal_step: f64,
    total_mass: f64,
    source: TrajectorySource,
    trajectory: Cubic<2>,
    pitch: PitchController,
    state: ControllerState<N>,
    poses: Poses<N>,
    /// `(t, reference position at t)` of the last step's end: derived data, like `poses`.
    last_reference: (f64, Vector2<f64>),
}

/// The testbed's three-joint controller.
pub type TestbedController = Controller<3>;

impl<const N: usize> Controller<N> {
    /// Validates the config and builds the controller; call [`Controller::initialize`] next.
    pub fn new(config: &Config) -> Result<Self, ConfigError> {
        config.validate()?;
        let chain = Chain::<N>::from_config(config)?;
        let c = &config.controller;
        let q_min: [f64; N] = core::array::from_fn(|i| config.links[i].q_min);
        let q_max: [f64; N] = core::array::from_fn(|i| config.links[i].q_max);
        let w_limit: [f64; N] = core::array::from_fn(|i| c.w_limit[i]);
        let t = &config.trajectory;
        Ok(Controller {
            chain,
            bounds: JointBounds {
                q_min: SVector::from(q_min),
                q_max: SVector::from(q_max),
                qd_max: SVector::from_fn(|i, _| config.links[i].qd_max),
                qdd_max: SVector::from_fn(|i, _| config.links[i].qdd_max),
            },
            damping: Damping {
                sigma_threshold: c.sigma_threshold,
                lambda_max: c.lambda_max,
            },
            index: IndexParams::new(c.w_zmp, w_limit, &q_min, &q_max),
            mode: c.mode,
            kappa: c.kappa,
            delta_x: c.delta_x,
            k_task: c.k_task,
            task_accel: c.task_accel,
            internal_step: c.internal_step,
            total_mass: config.floater.mass + chain.arm_mass(),
            source: t.source,
            trajectory: Cubic::rest_to_rest(
                t.start_time,
                t.start_time + t.duration,
                Vector2::from(t.start),
                Vector2::from(t.end),
            ),
            pitch: PitchController::new(config.pitch_control),
            state: ControllerState::default(),
            poses: Poses::at(&chain, &[0.0; N]),
            last_reference: (f64::NAN, Vector2::zeros()),
        })
    }

    /// The chain the controller was built with.
    pub fn chain(&self) -> &Chain<N> {
        &self.chain
    }

    /// The control law.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Starts at `t0` from the measured joints: `q_cmd = q_meas` (clamped into the limits).
    pub fn initialize(
        &mut self,
        t0: f64,
        inputs: &Inputs<N>,
    ) -> Result<&Outputs<N>, NonFiniteInput> {
        inputs.check()?;
        self.state.time = t0;
        for i in 0..N {
            self.state.q_cmd[i] =
                inputs.q_meas[i].clamp(self.bounds.q_min[i], self.bounds.q_max[i]);
        }
        self.poses = Poses::at(&self.chain, &self.state.q_cmd);
        self.state.null_prev = [0.0; N];
        self.pitch.set_integral(0.0);
        self.state.external_ref = inputs.ee_ref;
        self.state.external_ref_vel = [0.0; 2];
        self.state.external_ref_valid = true;
        let delta = match self.mode {
            Mode::PitchControl => self.pitch_target_preview(inputs),
            _ => self.delta_x,
        };
        let step = StepResult {
            qd: SVector::zeros(),
            ee_des: self.reference(t0).0,
            delta,
            flags: Flags::default(),
        };
        self.state.outputs = self.outputs(&step, inputs);
        Ok(&self.state.outputs)
    }

    /// Advances by a communication step `h`, in equal internal sub-steps no longer than the
    /// configured internal step. The inputs are held over the step. On a refused input nothing
    /// changes but the `INPUT_REFUSED` bit of the status output.
    pub fn advance(
        &mut self,
        t: f64,
        h: f64,
        inputs: &Inputs<N>,
    ) -> Result<&Outputs<N>, NonFiniteInput> {
        if let Err(e) = inputs.check() {
            self.state.outputs.status |= Flags::INPUT_REFUSED;
            return Err(e);
        }
        if self.source == TrajectorySource::External {
            // Velocity feed-forward: backward difference of the reference over the last step.
            let s = &mut self.state;
            if s.external_ref_valid && h > 0.0 {
                s.external_ref_vel = [
                    (inputs.ee_ref[0] - s.external_ref[0]) / h,
                    (inputs.ee_ref[1] - s.external_ref[1]) / h,
                ];
            }
            s.external_ref = inputs.ee_ref;
            s.external_ref_valid = true;
        }
        let n = ((h / self.internal_step) - 1e-9).ceil().max(1.0);
        let dt = h / n;
        let steps = n as u64;
        let mut flags = Flags::default();
        let mut last = None;
        for k in 0..steps {
            let r = self.step(t + dt * k as f64, dt, inputs);
            flags.0 |= r.flags.0;
            last = Some(r);
        }
        if let Some(mut r) = last {
            // A limit or damping that was active in any sub-step shows in the status.
            r.flags = flags;
            self.state.outputs = self.outputs(&r, inputs);
        }
        self.state.time = t + h;
        Ok(&self.state.outputs)
    }

    /// The desired EE position and velocity at `t` (body frame).
    fn reference(&self, t: f64) -> (Vector2<f64>, Vector2<f64>) {
        match self.source {
            TrajectorySource::Internal => {
                let s = self.trajectory.sample(t);
                (s.pos, s.vel)
            }
            TrajectorySource::External => (
                Vector2::from(self.state.external_ref),
                Vector2::from(self.state.external_ref_vel),
            ),
        }
    }

    fn pitch_target_preview(&self, inputs: &Inputs<N>) -> f64 {
        let mut p = self.pitch;
        p.update(
            inputs.pitch_ref,
            inputs.pitch_meas,
            inputs.pitch_rate_meas,
            0.0,
            0.0,
        )
    }

    /// One internal step from `t` to `t + dt`: the controller's real-time core (benchmarked).
    /// It updates the commanded configuration but not the outputs, which [`Controller::advance`]
    /// computes once per communication step. Inputs must have passed [`Inputs::check`].
    pub fn step(&mut self, t: f64, dt: f64, inputs: &Inputs<N>) -> StepResult<N> {
        let t1 = t + dt;
        let q = SVector::from(self.state.q_cmd);
        let kin = self.poses.cmd();
        let pose = &kin.pose;
        let jac = self.chain.ee_jacobian(pose);
        // Discrete closed-loop inverse kinematics: the error is taken now, at t, and the
        // feed-forward is the reference's secant over the step, so that the error decays by
        // (1 - K dt) per step instead of settling at one step of motion, v dt.
        // The internal reference at t is the previous step's at its end (a pure function of
        // time: kept, not sampled again).
        let pos_now = match self.last_reference {
            (t_kept, pos) if t_kept == t && self.source == TrajectorySource::Internal => pos,
            _ => self.reference(t).0,
        };
        let (pos_d, vel_ref) = self.reference(t1);
        self.last_reference = (t1, pos_d);
        let vel_d = match self.source {
            TrajectorySource::Internal => (pos_d - pos_now) * (1.0 / dt),
            TrajectorySource::External => vel_ref,
        };
        let pitch = inputs.pitch_meas;

        let mut delta = self.delta_x;
        let gamma = match self.mode {
            Mode::PseudoInverse => SVector::zeros(),
            _ => {
                // eq. (16): gamma = -kappa grad Xi, at the commanded configuration, with the
                // quasi-static ZMP of eq. (11) in the earth frame (measured pitch).
                let (moment, dx, dz) = (kin.moment, kin.d_moment_x, kin.d_moment_z);
                let (s, c) = sin_cos(pitch);
                let x_zmp = quasi_static_x(self.total_mass, c * moment.x + s * moment.y);
                let dxzmp = (dx * c + dz * s) / self.total_mass;
                if self.mode == Mode::PitchControl {
                    delta = self.pitch.update(
                        inputs.pitch_ref,
                        pitch,
                        inputs.pitch_rate_meas,
                        x_zmp,
                        dt,
                    );
                }
                -self.index.gradient(x_zmp, delta, &dxzmp, &q) * self.kappa
            }
        };

        let joints = JointState {
            q,
            dt,
            null_prev: SVector::from(self.state.null_prev),
        };
        let res: Resolution<N> = match self.mode {
            Mode::PseudoInverse | Mode::RedundancyResolution => {
                let v = vel_d + self.feedback(&(pos_now - pose.ee));
                if self.mode == Mode::PseudoInverse {
                    redundancy::pseudo_inverse(&jac, &v, &joints, &self.bounds, &self.damping)
                } else {
                    redundancy::resolve(&jac, &v, &gamma, &joints, &self.bounds, &self.damping)
                }
            }
            Mode::PitchControl => {
                // Depth task in the earth frame: the reference's z is the EE depth below the
                // floater's CG, z_E = -sin(theta) x_b + cos(theta) z_b. The floater's own pitch
                // rate moves z_E by -theta' x_E; the joints cancel it (feed-forward).
                let (s, c) = sin_cos(pitch);
                let ee_earth = body_to_earth(pitch, &pose.ee);
                let mut j1 = SMatrix::<f64, 1, N>::zeros();
                for k in 0..N {
                    j1[(0, k)] = -s * jac[(0, k)] + c * jac[(1, k)];
                }
                let e = SVector::<f64, 1>::new(pos_now.y - ee_earth.y);
                let v = SVector::<f64, 1>::new(vel_d.y + inputs.pitch_rate_meas * ee_earth.x)
                    + self.feedback(&e);
                redundancy::resolve(&j1, &v, &gamma, &joints, &self.bounds, &self.damping)
            }
        };

        let mut q_next = q + res.qd * dt;
        for i in 0..N {
            q_next[i] = q_next[i].clamp(self.bounds.q_min[i], self.bounds.q_max[i]);
        }
        let q_next: [f64; N] = q_next.into();
        self.poses.advance(&self.chain, &q_next);
        self.state.q_cmd = q_next;
        self.state.null_prev = res.null.into();
        self.state.time = t1;
        self.state.pitch_integral = self.pitch.integral();
        StepResult {
            qd: res.qd,
            ee_des: pos_d,
            delta,
            flags: res.flags,
        }
    }

    /// Task feedback `K e`, its speed capped at `sqrt(2 a |e|)` (the speed from which the task
    /// can still brake to zero error at `a`): linear for small errors, no overshoot for large.
    fn feedback<const M: usize>(&self, e: &SVector<f64, M>) -> SVector<f64, M> {
        // Linear while K |e| <= sqrt(2 a |e|), i.e. K^4 |e|^2 <= (2a)^2: no square root there.
        let n2 = e.norm_squared();
        let k2 = self.k_task * self.k_task;
        let two_a = 2.0 * self.task_accel;
        if k2 * k2 * n2 <= two_a * two_a {
            return e * self.k_task;
        }
        let n = n2.sqrt();
        e * ((two_a * n).sqrt() / n)
    }

    /// The outputs at the commanded configuration (with measured pitch and joints).
    fn outputs(&self, step: &StepResult<N>, inputs: &Inputs<N>) -> Outputs<N> {
        let q = &SVector::from(self.state.q_cmd);
        let pos_d = step.ee_des;
        let delta = step.delta;
        let kin = self.poses.cmd();
        let (pose, moment) = (&kin.pose, kin.moment);
        let x_zmp = quasi_static_x(self.total_mass, body_to_earth(inputs.pitch_meas, &moment).x);
        let measured = self.poses.ee_of(&self.chain, &inputs.q_meas);
        let (ee_des, ee_error) = match self.mode {
            Mode::PitchControl => {
                // The x of the EE is free in this mode: report the commanded one as "desired";
                // z is the depth in the earth frame.
                let depth = body_to_earth(inputs.pitch_meas, &measured).y;
                (Vector2::new(pose.ee.x, pos_d.y), (pos_d.y - depth).abs())
            }
            _ => (pos_d, (pos_d - measured).norm()),
        };
        let sigma_min = redundancy::smallest_singular_value(&self.chain.ee_jacobian(pose));
        Outputs {
            q_cmd: (*q).into(),
            qd_cmd: step.qd.into(),
            x_zmp,
            xi: self.index.total(x_zmp, delta, q),
            delta_x: delta,
            ee: measured.into(),
            ee_des: ee_des.into(),
            ee_error,
            sigma_min,
            status: step.flags.0,
        }
    }

    /// The last outputs.
    pub fn last_outputs(&self) -> &Outputs<N> {
        &self.state.outputs
    }

    /// A copy of the running state.
    pub fn state(&self) -> ControllerState<N> {
        let mut s = self.state;
        s.pitch_integral = self.pitch.integral();
        s
    }

    /// Restores a state taken with [`Controller::state`] (from a controller of the same config).
    pub fn set_state(&mut self, state: &ControllerState<N>) {
        self.state = *state;
        self.pitch.set_integral(state.pitch_integral);
        self.poses = Poses::at(&self.chain, &self.state.q_cmd);
    }
}
