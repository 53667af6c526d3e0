//! The stateful controller: one object that the reference simulation, the FMU and the HIL runner
//! step with measurements and read commands from.
//!
//! Each step (`dt`, normally 1 ms): sample the EE reference and the ZMP target; evaluate the
//! kinematics at the commanded configuration (the internal model, closed-loop inverse kinematics:
//! the task error is taken there, so integration drift is corrected and servo lag does not enter
//! the loop); form the task velocity `xdot_d + K e` (the feedback's speed capped for braking; in
//! the earth frame with the floater's pitch rate fed forward when the reference is); add the
//! null-space gradient of eq. (15) in RR and pitch-feedback modes, shaped to approach the ZMP
//! target without overshoot; resolve within the speed, acceleration and position limits of the
//! total motion; integrate `q += qd dt`. Outputs refer to the end of the step, except `ee`,
//! `ee_error` and `x_zmp_meas`, which come from the measured joints.
//!
//! Two things stand between the measurements and this law, and between it and the servos. The
//! IMU's pitch and rate pass through the pitch estimator (`pitch_estimator`) once per
//! communication step; every use of "the measured pitch" below is its output. The joint
//! command sent out is the internal model's angle plus `servo_lead * qd` (clamped into the
//! limits): a position servo follows a ramp with a lag, and the lead cancels it.
//!
//! No allocation and no I/O: every type here is fixed-size and `Copy`.

use core::fmt;

use nalgebra::{SMatrix, SVector, Vector2};

use crate::config::{Config, ConfigError, Frame, Mode, TrajectorySource};
use crate::kinematics::{body_to_earth, Chain, Pose};
use crate::performance::IndexParams;
use crate::pitch_control::PitchController;
use crate::pitch_estimator::{EstimatorState, PitchEstimator};
use crate::redundancy::{
    self, Approach, Damping, Flags, JointBounds, JointState, NullSpaceTerm, Resolution,
};
use crate::trajectory::OutAndBack;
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
    /// External EE reference `(ee_x_ref, ee_z_ref)`, in the trajectory's frame \[m\].
    pub ee_ref: [f64; 2],
    /// External ZMP target `delta_x_ref` (external trajectory source) \[m\].
    pub delta_x_ref: f64,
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
            delta_x_ref: 0.0,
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
    /// `delta_x_ref`.
    DeltaXRef,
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
            InputName::DeltaXRef => f.write_str("delta_x_ref"),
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

/// The most internal steps one call of [`Controller::advance`] takes: a communication step
/// longer than `MAX_SUBSTEPS * internal_step` (100 s at the default 1 ms) is refused rather
/// than blocking the caller (about 20 ms of computing at this bound).
pub const MAX_SUBSTEPS: u64 = 100_000;

/// A step the controller refuses; its state is left as it was.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StepError {
    /// A non-finite input (the status output's `INPUT_REFUSED` bit is set).
    #[error(transparent)]
    Input(#[from] NonFiniteInput),
    /// A time argument that is not finite.
    #[error("time `{name}` must be finite, got {value}")]
    Time {
        /// The argument's name (`t`, `t0`).
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A step size that is not positive and finite.
    #[error("step size `{name}` must be positive and finite, got {value}")]
    StepSize {
        /// The argument's name (`h`, `dt`).
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A communication step that needs more than [`MAX_SUBSTEPS`] internal steps.
    #[error(
        "step size `h` = {h} s needs {substeps} internal steps of {internal_step} s, more than the {max} one call may take: use shorter communication steps"
    )]
    TooManySubsteps {
        /// The communication step \[s\].
        h: f64,
        /// The configured internal step \[s\].
        internal_step: f64,
        /// The internal steps it would need.
        substeps: f64,
        /// [`MAX_SUBSTEPS`].
        max: u64,
    },
}

fn check_time(name: &'static str, value: f64) -> Result<(), StepError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(StepError::Time { name, value })
    }
}

fn check_step(name: &'static str, value: f64) -> Result<(), StepError> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(StepError::StepSize { name, value })
    }
}

impl<const N: usize> Inputs<N> {
    /// The first non-finite input, if any.
    #[inline]
    pub fn check(&self) -> Result<(), NonFiniteInput> {
        if self.sum().is_finite() {
            return Ok(());
        }
        self.first_non_finite()
    }

    /// The sum of the inputs, for one test of the common case: a NaN or an infinity makes it
    /// non-finite, so a finite sum means finite inputs (a sum that overflows only takes the
    /// slow path, which tests them one by one, in order).
    #[inline]
    fn sum(&self) -> f64 {
        let mut sum = self.pitch_meas
            + self.pitch_rate_meas
            + self.ee_ref[0]
            + self.ee_ref[1]
            + self.delta_x_ref
            + self.pitch_ref;
        for q in &self.q_meas {
            sum += q;
        }
        sum
    }

    /// [`Inputs::check`] one input after the other (out of line: the rare case).
    #[inline(never)]
    fn first_non_finite(&self) -> Result<(), NonFiniteInput> {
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
        bad(InputName::DeltaXRef, self.delta_x_ref)?;
        bad(InputName::PitchRef, self.pitch_ref)
    }
}

/// Commands and monitoring signals, as the FMU's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outputs<const N: usize> {
    /// Joint angles sent to the servos `q_cmd_i`: the internal model's angles plus
    /// `servo_lead_i qd_cmd_i`, within the joint limits \[rad\].
    pub q_cmd: [f64; N],
    /// Commanded joint rates `qd_cmd_i` \[rad/s\].
    pub qd_cmd: [f64; N],
    /// ZMP x from the floater's CG, quasi-static eq. (11), earth frame, of the internal model's
    /// joints at the estimated pitch: what the controller drives to the target \[m\].
    pub x_zmp: f64,
    /// The same of the measured joints: what the rig does \[m\].
    pub x_zmp_meas: f64,
    /// The performance index (15) \[1\].
    pub xi: f64,
    /// The ZMP target in force (delta_x, or the pitch law's output) \[m\].
    pub delta_x: f64,
    /// EE position from the measured joints, in the trajectory's frame \[m\].
    pub ee: [f64; 2],
    /// EE reference, in the trajectory's frame \[m\].
    pub ee_des: [f64; 2],
    /// `|ee_des - ee|` over the task coordinates \[m\].
    pub ee_error: f64,
    /// Smallest singular value of the 2 x N position Jacobian at `q_cmd` \[m\].
    pub sigma_min: f64,
    /// The pitch estimator's pitch, what the law used (the IMU's pitch when it is off) \[rad\].
    pub pitch_est: f64,
    /// The pitch estimator's pitch rate \[rad/s\].
    pub pitch_rate_est: f64,
    /// [`Flags`] bits.
    pub status: u32,
}

impl<const N: usize> Default for Outputs<N> {
    fn default() -> Self {
        Outputs {
            q_cmd: [0.0; N],
            qd_cmd: [0.0; N],
            x_zmp: 0.0,
            x_zmp_meas: 0.0,
            xi: 0.0,
            delta_x: 0.0,
            ee: [0.0; 2],
            ee_des: [0.0; 2],
            ee_error: 0.0,
            sigma_min: 0.0,
            pitch_est: 0.0,
            pitch_rate_est: 0.0,
            status: 0,
        }
    }
}

/// The part of the controller that changes while it runs: enough to restore it exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerState<const N: usize> {
    /// Time of the last completed step \[s\].
    pub time: f64,
    /// The internal model's joint angles (the command before the servo lead) \[rad\].
    pub q_cmd: [f64; N],
    /// The joint rates of the last internal step \[rad/s\] (the acceleration limit's reference).
    pub qd_prev: [f64; N],
    /// The null-space part of the joint rates of the last internal step \[rad/s\].
    pub null_prev: [f64; N],
    /// Pitch-law integrator \[rad s\].
    pub pitch_integral: f64,
    /// Pitch-law offset `delta_x0` in force \[m\].
    pub pitch_offset: f64,
    /// Last external reference and the velocity estimated from it.
    pub external_ref: [f64; 2],
    /// Velocity feed-forward of the external reference \[m/s\].
    pub external_ref_vel: [f64; 2],
    /// Whether `external_ref` holds a sample yet.
    pub external_ref_valid: bool,
    /// The pitch estimator's state (kept by the estimator while it runs; [`Controller::state`]
    /// copies it in).
    pub estimator: EstimatorState,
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

    /// [`Kinematics::of`] in place (the same numbers), without building and copying a new one.
    fn update(&mut self, chain: &Chain<N>, q: &[f64; N]) {
        chain.forward_into(&SVector::from(*q), &mut self.pose);
        let (moment, d_moment_x, d_moment_z) = chain.mass_moment(&self.pose);
        self.moment = moment;
        self.d_moment_x = d_moment_x;
        self.d_moment_z = d_moment_z;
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
        self.slots[k].update(chain, q_next);
        self.keys[k] = *q_next;
        self.cmd = k;
    }

    /// The kinematics of `q` (the measured joints): a kept one when `q` is exactly one (borrowed,
    /// not copied), else evaluated into `scratch`.
    fn of<'a>(
        &'a self,
        chain: &Chain<N>,
        q: &[f64; N],
        scratch: &'a mut Option<Kinematics<N>>,
    ) -> &'a Kinematics<N> {
        for k in 0..2 {
            if self.keys[k] == *q {
                return &self.slots[k];
            }
        }
        scratch.insert(Kinematics::of(chain, q))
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
            qd_prev: [0.0; N],
            null_prev: [0.0; N],
            pitch_integral: 0.0,
            pitch_offset: 0.0,
            external_ref: [0.0; 2],
            external_ref_vel: [0.0; 2],
            external_ref_valid: false,
            estimator: EstimatorState::default(),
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
        self.qd_prev.iter().for_each(|&x| put(x));
        self.null_prev.iter().for_each(|&x| put(x));
        put(self.pitch_integral);
        put(self.pitch_offset);
        self.external_ref.iter().for_each(|&x| put(x));
        self.external_ref_vel.iter().for_each(|&x| put(x));
        put(if self.external_ref_valid { 1.0 } else { 0.0 });
        let e = &self.estimator;
        [e.pitch, e.bias, e.rate].into_iter().for_each(&mut put);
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
        array(&mut next, &mut s.qd_prev)?;
        array(&mut next, &mut s.null_prev)?;
        s.pitch_integral = next()?;
        s.pitch_offset = next()?;
        array(&mut next, &mut s.external_ref)?;
        array(&mut next, &mut s.external_ref_vel)?;
        s.external_ref_valid = match next()? {
            0.0 => false,
            1.0 => true,
            _ => return None,
        };
        s.estimator = EstimatorState {
            pitch: next()?,
            bias: next()?,
            rate: next()?,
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
fn output_scalars<const N: usize>(o: &mut Outputs<N>) -> [&mut f64; 12] {
    let [ee_x, ee_z] = &mut o.ee;
    let [des_x, des_z] = &mut o.ee_des;
    [
        &mut o.x_zmp,
        &mut o.x_zmp_meas,
        &mut o.xi,
        &mut o.delta_x,
        ee_x,
        ee_z,
        des_x,
        des_z,
        &mut o.ee_error,
        &mut o.sigma_min,
        &mut o.pitch_est,
        &mut o.pitch_rate_est,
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
    k_task: f64,
    task_accel: f64,
    internal_step: f64,
    /// The joint accelerations the self-motion's approach brakes with.
    braking_accel: SVector<f64, N>,
    total_mass: f64,
    /// `1 / total_mass`, kept so that a step divides by it not at all.
    inv_total_mass: f64,
    /// The arm's reach from joint 1, `(inner, outer)` \[m\].
    reach: (f64, f64),
    /// What [`Controller::reachable`] compares squared distances with: `inner^2 (1 - 1e-12)` and
    /// `outer^2 (1 + 1e-12)` \[m^2\], worked out once.
    reach_squared: (f64, f64),
    source: TrajectorySource,
    frame: Frame,
    trajectory: OutAndBack<2>,
    /// The ZMP target's schedule, or `None` for the constant `delta_x`.
    zmp_target: Option<OutAndBack<1>>,
    delta_x: f64,
    pitch: PitchController,
    estimator: PitchEstimator,
    /// `servo_lead_i` \[s\].
    servo_lead: SVector<f64, N>,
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
        let limit_scale = match c.mode {
            Mode::PitchControl => config.pitch_control.limit_weight_scale,
            _ => 1.0,
        };
        let w_limit: [f64; N] = core::array::from_fn(|i| c.w_limit[i] * limit_scale);
        let qdd_max = SVector::from_fn(|i, _| config.links[i].qdd_max);
        let t = &config.trajectory;
        let total_mass = config.floater.mass + chain.arm_mass();
        let reach = config.reach();
        Ok(Controller {
            chain,
            bounds: JointBounds {
                q_min: SVector::from(q_min),
                q_max: SVector::from(q_max),
                qd_max: SVector::from_fn(|i, _| config.links[i].qd_max),
                qdd_max,
            },
            damping: Damping {
                sigma_threshold: c.sigma_threshold,
                lambda_max: c.lambda_max,
            },
            index: IndexParams::new(c.w_zmp, w_limit, &q_min, &q_max),
            mode: c.mode,
            kappa: c.kappa,
            k_task: c.k_task,
            task_accel: c.task_accel,
            internal_step: c.internal_step,
            braking_accel: qdd_max * c.braking_share,
            total_mass,
            inv_total_mass: 1.0 / total_mass,
            reach,
            reach_squared: (
                reach.0 * reach.0 * (1.0 - 1e-12),
                reach.1 * reach.1 * (1.0 + 1e-12),
            ),
            source: t.source,
            frame: t.frame,
            trajectory: OutAndBack::new(
                t.start_time,
                t.duration,
                Vector2::from(t.start),
                Vector2::from(t.end),
                t.return_time,
            ),
            zmp_target: t.delta_x_end.map(|end| {
                OutAndBack::new(
                    t.start_time,
                    t.duration,
                    SVector::from([c.delta_x]),
                    SVector::from([end]),
                    t.return_time,
                )
            }),
            delta_x: c.delta_x,
            pitch: PitchController::new(config.pitch_control),
            estimator: PitchEstimator::new(config.pitch_estimator),
            servo_lead: SVector::from_fn(|i, _| c.servo_lead[i]),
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

    /// The arm's reach from joint 1, `(inner, outer)` \[m\] (what status value 32 is judged against).
    pub fn reach(&self) -> (f64, f64) {
        self.reach
    }

    /// Starts at `t0` from the measured joints, at rest: `q_cmd = q_meas` (clamped into the
    /// limits). In pitch-feedback mode the law's offset is taken from the measured state unless
    /// the config gives it.
    pub fn initialize(&mut self, t0: f64, inputs: &Inputs<N>) -> Result<&Outputs<N>, StepError> {
        check_time("t0", t0)?;
        inputs.check()?;
        self.estimator
            .initialize(inputs.pitch_meas, inputs.pitch_rate_meas);
        self.state = ControllerState::default();
        self.state.time = t0;
        for i in 0..N {
            self.state.q_cmd[i] =
                inputs.q_meas[i].clamp(self.bounds.q_min[i], self.bounds.q_max[i]);
        }
        self.poses = Poses::at(&self.chain, &self.state.q_cmd);
        self.last_reference = (f64::NAN, Vector2::zeros());
        self.pitch.set_integral(0.0);
        let x_zmp_meas = self.x_zmp_of(
            self.poses.of(&self.chain, &inputs.q_meas, &mut None),
            inputs,
        );
        self.pitch.initialize_offset(x_zmp_meas, inputs.pitch_meas);
        self.state.pitch_offset = self.pitch.offset();
        self.state.external_ref = inputs.ee_ref;
        self.state.external_ref_valid = true;
        let delta = match self.mode {
            Mode::PitchControl => self.pitch_target_preview(inputs),
            _ => self.zmp_target_at(t0, inputs).0,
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

    /// Advances by a communication step `h` from `t`, in equal internal sub-steps no longer than
    /// the configured internal step (at most [`MAX_SUBSTEPS`]). The inputs are held over the
    /// step. A non-finite `t`, a step that is not positive and finite or too long, or a
    /// non-finite input is refused and changes nothing (a refused input sets the
    /// `INPUT_REFUSED` bit of the status output, which the next good step clears).
    pub fn advance(
        &mut self,
        t: f64,
        h: f64,
        inputs: &Inputs<N>,
    ) -> Result<&Outputs<N>, StepError> {
        // The common case in one test (see Inputs::sum); the checks in order only if it fails.
        let plain = h > 0.0 && (t + h + inputs.sum()).is_finite();
        if !plain {
            check_time("t", t)?;
            check_step("h", h)?;
        }
        let n = (h / self.internal_step) - 1e-9;
        // One sub-step, the usual case, without a call of libm's ceil.
        let n = if n <= 1.0 { 1.0 } else { n.ceil().max(1.0) };
        let within = n <= MAX_SUBSTEPS as f64; // false for a NaN too
        if !within {
            return Err(StepError::TooManySubsteps {
                h,
                internal_step: self.internal_step,
                substeps: n,
                max: MAX_SUBSTEPS,
            });
        }
        if !plain {
            if let Err(e) = inputs.check() {
                self.state.outputs.status |= Flags::INPUT_REFUSED;
                return Err(e.into());
            }
        }
        if self.source == TrajectorySource::External {
            // Velocity feed-forward: backward difference of the reference over the last step.
            let s = &mut self.state;
            if s.external_ref_valid {
                s.external_ref_vel = [
                    (inputs.ee_ref[0] - s.external_ref[0]) / h,
                    (inputs.ee_ref[1] - s.external_ref[1]) / h,
                ];
            }
            s.external_ref = inputs.ee_ref;
            s.external_ref_valid = true;
        }
        let inputs = &self.estimate(inputs, h);
        let dt = h / n;
        let steps = n as u64;
        let mut flags = Flags::default();
        let mut last = None;
        for k in 0..steps {
            let r = self.step_unchecked(t + dt * k as f64, dt, inputs);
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

    /// The inputs with the IMU's pitch and rate replaced by the estimator's, which takes the
    /// measurements held over `h`.
    fn estimate(&mut self, inputs: &Inputs<N>, h: f64) -> Inputs<N> {
        let (pitch, rate) = self
            .estimator
            .update(inputs.pitch_meas, inputs.pitch_rate_meas, h);
        Inputs {
            pitch_meas: pitch,
            pitch_rate_meas: rate,
            ..*inputs
        }
    }

    /// The desired EE position and velocity at `t`, in the trajectory's frame.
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

    /// The ZMP target at `t` and its rate.
    fn zmp_target_at(&self, t: f64, inputs: &Inputs<N>) -> (f64, f64) {
        match self.source {
            TrajectorySource::Internal => match &self.zmp_target {
                Some(schedule) => {
                    let s = schedule.sample(t);
                    (s.pos[0], s.vel[0])
                }
                None => (self.delta_x, 0.0),
            },
            TrajectorySource::External => (inputs.delta_x_ref, 0.0),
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

    /// One internal step from `t` to `t + dt`: the controller's real-time core (benchmarked),
    /// the pitch estimator's update included. It updates the commanded configuration but not
    /// the outputs, which [`Controller::advance`] computes once per communication step. Refuses
    /// what `advance` refuses (but takes any `dt > 0`, with no sub-steps), changing nothing.
    pub fn step(
        &mut self,
        t: f64,
        dt: f64,
        inputs: &Inputs<N>,
    ) -> Result<StepResult<N>, StepError> {
        // The common case in one test (see Inputs::sum); the checks in order only if it fails.
        if !(dt > 0.0 && (t + dt + inputs.sum()).is_finite()) {
            check_time("t", t)?;
            check_step("dt", dt)?;
            inputs.check()?;
        }
        let inputs = &self.estimate(inputs, dt);
        Ok(self.step_unchecked(t, dt, inputs))
    }

    fn step_unchecked(&mut self, t: f64, dt: f64, inputs: &Inputs<N>) -> StepResult<N> {
        let t1 = t + dt;
        let q = SVector::from(self.state.q_cmd);
        let kin = self.poses.cmd();
        let pose = &kin.pose;
        let jac = self.chain.ee_jacobian(pose);
        let pitch = inputs.pitch_meas;
        let pitch_rate = inputs.pitch_rate_meas;
        let (s, c) = sin_cos(pitch);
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

        // The quasi-static ZMP of eq. (11) in the earth frame (measured pitch), its gradient
        // and its rate of change with the pitch.
        let (moment, dx, dz) = (kin.moment, kin.d_moment_x, kin.d_moment_z);
        let inv_mass = self.inv_total_mass;
        let x_zmp = (c * moment.x + s * moment.y) * inv_mass;
        let dxzmp = (dx * c + dz * s) * inv_mass;
        let dxzmp_dpitch = (c * moment.y - s * moment.x) * inv_mass;
        let (delta, delta_rate) = match self.mode {
            Mode::PitchControl => (
                self.pitch
                    .update(inputs.pitch_ref, pitch, pitch_rate, x_zmp, dt),
                0.0,
            ),
            _ => self.zmp_target_at(t1, inputs),
        };
        let term = match self.mode {
            Mode::PseudoInverse => None,
            _ => Some(NullSpaceTerm {
                // eq. (16): gamma = -kappa grad Xi, at the commanded configuration.
                gamma: -self.index.gradient(x_zmp, delta, &dxzmp, &q) * self.kappa,
                approach: Some(Approach {
                    gradient: dxzmp,
                    error: x_zmp - delta,
                    drift: dxzmp_dpitch * pitch_rate - delta_rate,
                    accel: self.braking_accel,
                }),
            }),
        };

        let joints = JointState {
            q,
            dt,
            qd_prev: SVector::from(self.state.qd_prev),
            null_prev: SVector::from(self.state.null_prev),
        };
        let mut flags = Flags::default();
        let res: Resolution<N> = match self.mode {
            Mode::PseudoInverse | Mode::RedundancyResolution => {
                let v = match self.frame {
                    Frame::Body => vel_d + self.feedback(&(pos_now - pose.ee)),
                    Frame::Earth => {
                        // p_E = R p_b: J qd = R^T (pdot_E + K e_E) - theta' (z_b, -x_b), the
                        // floater's own rotation fed forward (R^T dR/dtheta = [[0, 1], [-1, 0]]).
                        let ee_earth = body_to_earth(pitch, &pose.ee);
                        let w = vel_d + self.feedback(&(pos_now - ee_earth));
                        Vector2::new(c * w.x - s * w.y, s * w.x + c * w.y)
                            - Vector2::new(pose.ee.y, -pose.ee.x) * pitch_rate
                    }
                };
                if !self.reachable(&pos_d, pitch) {
                    flags.0 |= Flags::OUT_OF_REACH;
                }
                redundancy::resolve(
                    &jac,
                    &v,
                    term.as_ref(),
                    &joints,
                    &self.bounds,
                    &self.damping,
                )
            }
            Mode::PitchControl => {
                // Depth task in the earth frame: the reference's z is the EE depth below the
                // floater's CG, z_E = -sin(theta) x_b + cos(theta) z_b. The floater's own pitch
                // rate moves z_E by -theta' x_E; the joints cancel it (feed-forward).
                let ee_earth = body_to_earth(pitch, &pose.ee);
                let mut j1 = SMatrix::<f64, 1, N>::zeros();
                for k in 0..N {
                    j1[(0, k)] = -s * jac[(0, k)] + c * jac[(1, k)];
                }
                let e = SVector::<f64, 1>::new(pos_now.y - ee_earth.y);
                let v =
                    SVector::<f64, 1>::new(vel_d.y + pitch_rate * ee_earth.x) + self.feedback(&e);
                let mount_depth = body_to_earth(pitch, &self.chain.mount).y;
                if (pos_d.y - mount_depth).abs() > self.reach.1 {
                    flags.0 |= Flags::OUT_OF_REACH;
                }
                redundancy::resolve(&j1, &v, term.as_ref(), &joints, &self.bounds, &self.damping)
            }
        };
        flags.0 |= res.flags.0;

        let mut q_next = q + res.qd * dt;
        for i in 0..N {
            q_next[i] = q_next[i].clamp(self.bounds.q_min[i], self.bounds.q_max[i]);
        }
        let q_next: [f64; N] = q_next.into();
        self.poses.advance(&self.chain, &q_next);
        self.state.q_cmd = q_next;
        self.state.qd_prev = res.qd.into();
        self.state.null_prev = res.null.into();
        self.state.time = t1;
        self.state.pitch_integral = self.pitch.integral();
        StepResult {
            qd: res.qd,
            ee_des: pos_d,
            delta,
            flags,
        }
    }

    /// Whether an EE reference (in the trajectory's frame) is within the arm's reach from
    /// joint 1 (squared distances: no square root in the step).
    fn reachable(&self, p: &Vector2<f64>, pitch: f64) -> bool {
        let body = match self.frame {
            Frame::Body => *p,
            Frame::Earth => {
                let (s, c) = sin_cos(pitch);
                Vector2::new(c * p.x - s * p.y, s * p.x + c * p.y)
            }
        };
        let d2 = (body - self.chain.mount).norm_squared();
        let (inner2, outer2) = self.reach_squared;
        d2 <= outer2 && d2 >= inner2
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

    /// The quasi-static x_zmp of a configuration's kinematics at the measured pitch.
    fn x_zmp_of(&self, kin: &Kinematics<N>, inputs: &Inputs<N>) -> f64 {
        quasi_static_x(
            self.total_mass,
            body_to_earth(inputs.pitch_meas, &kin.moment).x,
        )
    }

    /// The outputs at the commanded configuration (with measured pitch and joints).
    fn outputs(&self, step: &StepResult<N>, inputs: &Inputs<N>) -> Outputs<N> {
        let q = &SVector::from(self.state.q_cmd);
        let pos_d = step.ee_des;
        let delta = step.delta;
        let kin = self.poses.cmd();
        let pose = &kin.pose;
        let pitch = inputs.pitch_meas;
        let x_zmp = self.x_zmp_of(kin, inputs);
        let mut scratch = None;
        let measured = self.poses.of(&self.chain, &inputs.q_meas, &mut scratch);
        let x_zmp_meas = self.x_zmp_of(measured, inputs);
        let ee_body = measured.pose.ee;
        let (ee, ee_des, ee_error) = match (self.mode, self.frame) {
            (Mode::PitchControl, _) => {
                // The x of the EE is free in this mode: report the commanded one as "desired";
                // z is the depth in the earth frame.
                let ee = body_to_earth(pitch, &ee_body);
                let cmd = body_to_earth(pitch, &pose.ee);
                (ee, Vector2::new(cmd.x, pos_d.y), (pos_d.y - ee.y).abs())
            }
            (_, Frame::Body) => (ee_body, pos_d, (pos_d - ee_body).norm()),
            (_, Frame::Earth) => {
                let ee = body_to_earth(pitch, &ee_body);
                (ee, pos_d, (pos_d - ee).norm())
            }
        };
        let sigma_min = redundancy::smallest_singular_value(&self.chain.ee_jacobian(pose));
        let sent = q + self.servo_lead.component_mul(&step.qd);
        let sent = SVector::<f64, N>::from_fn(|i, _| {
            sent[i].clamp(self.bounds.q_min[i], self.bounds.q_max[i])
        });
        Outputs {
            q_cmd: sent.into(),
            qd_cmd: step.qd.into(),
            x_zmp,
            x_zmp_meas,
            xi: self.index.total(x_zmp, delta, q),
            delta_x: delta,
            ee: ee.into(),
            ee_des: ee_des.into(),
            ee_error,
            sigma_min,
            pitch_est: inputs.pitch_meas,
            pitch_rate_est: inputs.pitch_rate_meas,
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
        s.pitch_offset = self.pitch.offset();
        s.estimator = self.estimator.state();
        s
    }

    /// Restores a state taken with [`Controller::state`] (from a controller of the same config).
    pub fn set_state(&mut self, state: &ControllerState<N>) {
        self.state = *state;
        self.pitch.set_integral(state.pitch_integral);
        self.pitch.set_offset(state.pitch_offset);
        self.estimator.set_state(state.estimator);
        self.poses = Poses::at(&self.chain, &self.state.q_cmd);
        self.last_reference = (f64::NAN, Vector2::zeros());
    }
}
