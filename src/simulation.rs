//! The reference simulation: ideal joint servos (`q_meas = q_cmd` of the previous step, so no
//! servo lead: `controller.servo_lead` is taken as zero here), a fixed step (1 kHz by default), and the floater's pitch either held (the paper's Section IV) or moved
//! by the hydrostatic pitch model of `[simulation.hydrostatic]` (its Section V.2). It runs the
//! same [`Controller`] the FMU wraps, so its figures are what the FMU must reproduce.

use nalgebra::{Matrix3, SVector, Vector2, Vector3};

use crate::config::{Config, ConfigError, Frame, Mode, PitchModel};
use crate::controller::{Controller, Inputs, Outputs};
use crate::kinematics::{body_to_earth, Chain};
use crate::redundancy::Flags;
use crate::trajectory::OutAndBack;
use crate::zmp::{self, BodyState};

/// One recorded instant; the fields are the CSV columns of [`CSV_COLUMNS`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// Time \[s\].
    pub t: f64,
    /// Joint angles (= commands, ideal servos) \[rad\].
    pub q: [f64; 3],
    /// Joint rates \[rad/s\].
    pub qd: [f64; 3],
    /// Joint accelerations: the change of the commanded rates over the step, over the step
    /// \[rad/s^2\].
    pub qdd: [f64; 3],
    /// EE reference (x, z), in the trajectory's frame \[m\].
    pub ee_des: [f64; 2],
    /// EE position (x, z), in the trajectory's frame \[m\].
    pub ee: [f64; 2],
    /// `|ee_des - ee|` (pitch feedback: the depth error) \[m\].
    pub tracking_error: f64,
    /// Quasi-static ZMP x, the controller's output \[m\].
    pub x_zmp: f64,
    /// Full eq. (11) with link and floater accelerations (backward differences) \[m\].
    pub x_zmp_dynamic: f64,
    /// ZMP target \[m\].
    pub delta_x: f64,
    /// Index (15) \[1\].
    pub xi: f64,
    /// Smallest singular value of J \[m\].
    pub sigma_min: f64,
    /// Floater pitch, positive nose-up \[rad\].
    pub pitch: f64,
    /// Floater pitch rate \[rad/s\].
    pub pitch_rate: f64,
    /// Pitch setpoint (pitch-feedback mode; 0 otherwise) \[rad\].
    pub pitch_ref: f64,
    /// Controller status bits.
    pub status: u32,
}

/// The figures of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Largest EE tracking error over the run \[m\].
    pub max_tracking_error: f64,
    /// First time x_zmp changes sign (linear interpolation), if it does \[s\].
    pub x_zmp_zero_crossing: Option<f64>,
    /// x_zmp at the start \[m\].
    pub initial_x_zmp: f64,
    /// x_zmp at the end \[m\].
    pub final_x_zmp: f64,
    /// `|x_zmp - Delta_x|` at the end \[m\].
    pub final_zmp_error: f64,
    /// First time `|x_zmp - Delta_x|` is within 2 mm, if it is \[s\].
    pub time_to_2mm: Option<f64>,
    /// Largest excursion of `x_zmp - Delta_x` to the side opposite to its start \[m\].
    pub opposite_excursion: f64,
    /// Smallest and largest `|x_zmp - Delta_x|` over 2 s to 6 s (the paper's Fig. 10 window) \[m\].
    pub band_2_6_s: (f64, f64),
    /// Largest `|qd_i| / qd_max_i` \[1\].
    pub max_speed_ratio: f64,
    /// Largest `|qdd_i| / qdd_max_i` \[1\].
    pub max_accel_ratio: f64,
    /// Smallest distance of any joint to its limits \[rad\].
    pub min_limit_margin: f64,
    /// Every joint inside its position, speed and acceleration limits at every step.
    pub limits_respected: bool,
    /// Largest `|x_zmp - x_zmp_dynamic|`: what the quasi-static reduction neglects \[m\].
    pub max_dynamic_zmp_difference: f64,
    /// Largest `|pitch|` \[rad\].
    pub max_abs_pitch: f64,
    /// The status bits seen during the run (OR).
    pub status_seen: u32,
}

/// A whole run.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// The method.
    pub mode: Mode,
    /// One row per step, and one at t = 0.
    pub rows: Vec<Row>,
    /// The figures.
    pub summary: Summary,
}

/// The start configuration of `config`'s simulation: `simulation.q0` if given (its EE must sit on
/// the trajectory's start point), else solved from the start point with `simulation.q1` on the
/// `simulation.elbow` branch. An earth-frame start is turned into the body frame with the
/// initial pitch.
pub fn start_configuration(config: &Config) -> Result<[f64; 3], ConfigError> {
    let chain = Chain::<3>::from_config(config)?;
    let sim = &config.simulation;
    let t = &config.trajectory;
    let start = Vector2::from(t.start);
    let start_body = match t.frame {
        Frame::Body => start,
        Frame::Earth => {
            let (s, c) = sim.pitch.sin_cos();
            Vector2::new(c * start.x - s * start.y, s * start.x + c * start.y)
        }
    };
    let invalid = |field: &str, reason: String| ConfigError::Invalid {
        field: field.into(),
        reason,
    };
    let q0 = match &sim.q0 {
        Some(q0) => {
            let q0 = [q0[0], q0[1], q0[2]];
            let ee0 = chain.forward(&SVector::from(q0)).ee;
            if (ee0 - start_body).norm() > 1e-6 {
                return Err(invalid(
                    "simulation.q0",
                    format!(
                        "puts the EE at ({:.6}, {:.6}) m (body frame), not on the trajectory start ({:.6}, {:.6}) m; leave q0 out to solve it from simulation.q1",
                        ee0.x, ee0.y, start_body.x, start_body.y
                    ),
                ));
            }
            q0
        }
        None => {
            let mut q = chain
                .configuration_with_q1(&start_body, sim.q1, sim.elbow.sign())
                .ok_or_else(|| {
                    invalid(
                        "simulation.q1",
                        format!(
                            "with joint 1 at {} rad, the trajectory start ({}, {}) m is out of reach of joints 2 and 3; choose another q1 or give simulation.q0",
                            sim.q1, start_body.x, start_body.y
                        ),
                    )
                })?;
            // Joint 2's angle into (-pi, pi].
            let pi = std::f64::consts::PI;
            q[1] = (q[1] + pi).rem_euclid(2.0 * pi) - pi;
            for (i, qi) in q.iter().enumerate() {
                let l = &config.links[i];
                if *qi < l.q_min || *qi > l.q_max {
                    return Err(invalid(
                        "simulation.q1",
                        format!(
                            "with joint 1 at {} rad the start needs joint {} at {qi:.4} rad, outside its limits [{:.4}, {:.4}]; choose another q1 or elbow",
                            sim.q1,
                            i + 1,
                            l.q_min,
                            l.q_max
                        ),
                    ));
                }
            }
            q
        }
    };
    Ok(q0)
}

/// The hydrostatic pitch model of `config` (see [`crate::config::HydrostaticConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchPlant {
    inertia: f64,
    damping: f64,
    stiffness: f64,
    buoyancy_x: f64,
    weight: f64,
    /// Pitch \[rad\].
    pub theta: f64,
    /// Pitch rate \[rad/s\].
    pub omega: f64,
}

impl PitchPlant {
    /// At rest at `simulation.pitch`.
    pub fn new(config: &Config) -> Self {
        let h = &config.simulation.hydrostatic;
        let total_mass = config.floater.mass
            + config.links.iter().map(|l| l.mass).sum::<f64>()
            + config.payload.mass;
        let weight = config.gravity * total_mass;
        PitchPlant {
            inertia: h.inertia,
            damping: h.damping,
            stiffness: h.stiffness.unwrap_or(weight * config.pitch_control.k_ff),
            buoyancy_x: h.buoyancy_x.unwrap_or(config.controller.delta_x),
            weight,
            theta: config.simulation.pitch,
            omega: 0.0,
        }
    }

    /// The pitch at which the floater balances with the ZMP at `x_zmp` (small angles) \[rad\].
    pub fn equilibrium(&self, x_zmp: f64) -> f64 {
        -self.weight * (x_zmp - self.buoyancy_x) / self.stiffness
    }

    /// One semi-implicit Euler step of `I theta'' = -k_r theta - c theta' - g M (x_zmp - x_b)`;
    /// returns the pitch acceleration \[rad/s^2\].
    pub fn step(&mut self, x_zmp: f64, dt: f64) -> f64 {
        let moment = -self.stiffness * self.theta
            - self.damping * self.omega
            - self.weight * (x_zmp - self.buoyancy_x);
        let alpha = moment / self.inertia;
        self.omega += alpha * dt;
        self.theta += self.omega * dt;
        alpha
    }
}

/// Runs the simulation of `config` with the control law `mode` (the config's own mode ignored).
pub fn run(config: &Config, mode: Mode) -> Result<Run, ConfigError> {
    let mut config = config.clone();
    config.controller.mode = mode;
    config.validate()?;
    // Ideal servos follow the command exactly: a lead would only move them ahead of the model.
    config
        .controller
        .servo_lead
        .iter_mut()
        .for_each(|l| *l = 0.0);
    let chain = Chain::<3>::from_config(&config)?;
    let sim = config.simulation.clone();
    let q0 = start_configuration(&config)?;
    let mut ctrl = Controller::<3>::new(&config)?;
    let mut plant = PitchPlant::new(&config);
    let t = &config.trajectory;
    let pitch_schedule = OutAndBack::new(
        t.start_time,
        t.duration,
        SVector::from([0.0]),
        SVector::from([sim.pitch_ref]),
        t.return_time,
    );
    let pitch_ref_at = |time: f64| match mode {
        Mode::PitchControl => pitch_schedule.sample(time).pos[0],
        _ => 0.0,
    };
    let mut inputs = Inputs::<3> {
        q_meas: q0,
        pitch_meas: plant.theta,
        pitch_ref: pitch_ref_at(0.0),
        ..Inputs::default()
    };
    let steps = (sim.t_end / sim.dt).round() as usize;
    let mut rows = Vec::with_capacity(steps + 1);
    let first = *ctrl
        .initialize(0.0, &inputs)
        .expect("finite inputs from a validated config");
    let frame = config.trajectory.frame;
    let floater_inertia = config.floater.mass
        * (config.floater.length.powi(2) + config.floater.height.powi(2))
        / 12.0;

    let record = |time: f64,
                  o: &Outputs<3>,
                  qd_prev: &[f64; 3],
                  pitch: [f64; 3],
                  pitch_ref: f64,
                  dt: f64| {
        let q = SVector::from(o.q_cmd);
        let qdd: [f64; 3] = core::array::from_fn(|i| (o.qd_cmd[i] - qd_prev[i]) / dt);
        // The EE of the commanded joints (where ideal servos are at the end of the step), in the
        // trajectory's frame at the step's pitch.
        let ee_body = chain.forward(&q).ee;
        let ee = match (mode, frame) {
            (Mode::PitchControl, _) | (_, Frame::Earth) => body_to_earth(pitch[0], &ee_body),
            (_, Frame::Body) => ee_body,
        };
        let tracking_error = match mode {
            Mode::PitchControl => (o.ee_des[1] - ee.y).abs(),
            _ => (Vector2::from(o.ee_des) - ee).norm(),
        };
        Row {
            t: time,
            q: o.q_cmd,
            qd: o.qd_cmd,
            qdd,
            ee_des: o.ee_des,
            ee: ee.into(),
            tracking_error,
            x_zmp: o.x_zmp,
            x_zmp_dynamic: dynamic_x_zmp(
                &chain,
                (config.floater.mass, floater_inertia),
                config.gravity,
                &q,
                &SVector::from(o.qd_cmd),
                &SVector::from(qdd),
                pitch,
            ),
            delta_x: o.delta_x,
            xi: o.xi,
            sigma_min: o.sigma_min,
            pitch: pitch[0],
            pitch_rate: pitch[1],
            pitch_ref,
            status: o.status,
        }
    };
    rows.push(record(
        0.0,
        &first,
        &[0.0; 3],
        [plant.theta, 0.0, 0.0],
        inputs.pitch_ref,
        sim.dt,
    ));
    for k in 0..steps {
        let time = k as f64 * sim.dt;
        let prev = *ctrl.last_outputs();
        inputs.q_meas = prev.q_cmd;
        inputs.pitch_meas = plant.theta;
        inputs.pitch_rate_meas = plant.omega;
        inputs.pitch_ref = pitch_ref_at(time);
        let out = *ctrl
            .advance(time, sim.dt, &inputs)
            .expect("finite inputs and step from a validated config");
        let alpha = match sim.pitch_model {
            PitchModel::Fixed => 0.0,
            // The plant responds to the arm as commanded (ideal servos) at the current pitch.
            PitchModel::Hydrostatic => plant.step(out.x_zmp, sim.dt),
        };
        rows.push(record(
            (k + 1) as f64 * sim.dt,
            &out,
            &prev.qd_cmd,
            [plant.theta, plant.omega, alpha],
            inputs.pitch_ref,
            sim.dt,
        ));
    }
    let summary = summarize(&config, &rows);
    Ok(Run {
        mode,
        rows,
        summary,
    })
}

/// The full ZMP of eq. (11) for the pitching floater (mass and pitch inertia about its CG) and the
/// moving chain (links and payload); `pitch` is `[theta, theta', theta'']`.
pub fn dynamic_x_zmp(
    chain: &Chain<3>,
    floater: (f64, f64),
    g: f64,
    q: &SVector<f64, 3>,
    qd: &SVector<f64, 3>,
    qdd: &SVector<f64, 3>,
    pitch: [f64; 3],
) -> f64 {
    let (links, payload) = chain.point_motion(q, qd, qdd, pitch);
    let lift = |p: &Vector2<f64>| Vector3::new(p.x, 0.0, p.y);
    let mut floater_inertia = Matrix3::zeros();
    floater_inertia[(1, 1)] = floater.1;
    let mut bodies = [BodyState {
        mass: floater.0,
        pos: Vector3::zeros(),
        acc: Vector3::zeros(),
        inertia: floater_inertia,
        omega: Vector3::new(0.0, pitch[1], 0.0),
        omega_dot: Vector3::new(0.0, pitch[2], 0.0),
    }; 5];
    for (i, m) in links.iter().enumerate() {
        let mut inertia = Matrix3::zeros();
        inertia[(1, 1)] = chain.links[i].inertia;
        bodies[i + 1] = BodyState {
            mass: chain.links[i].mass,
            pos: lift(&m.pos),
            acc: lift(&m.acc),
            inertia,
            omega: Vector3::new(0.0, m.omega, 0.0),
            omega_dot: Vector3::new(0.0, m.omega_dot, 0.0),
        };
    }
    let mut inertia = Matrix3::zeros();
    inertia[(1, 1)] = chain.payload_inertia;
    bodies[4] = BodyState {
        mass: chain.payload_mass,
        pos: lift(&payload.pos),
        acc: lift(&payload.acc),
        inertia,
        omega: Vector3::new(0.0, payload.omega, 0.0),
        omega_dot: Vector3::new(0.0, payload.omega_dot, 0.0),
    };
    zmp::zmp(&bodies, &[], g).map(|p| p[0]).unwrap_or(f64::NAN)
}

fn summarize(config: &Config, rows: &[Row]) -> Summary {
    let first = rows.first().expect("at least the initial row");
    let last = rows.last().expect("at least the initial row");
    let mut crossing = None;
    for w in rows.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if crossing.is_none() && a.x_zmp != 0.0 && a.x_zmp.signum() != b.x_zmp.signum() {
            let f = a.x_zmp / (a.x_zmp - b.x_zmp);
            crossing = Some(a.t + f * (b.t - a.t));
        }
    }
    let err = |r: &Row| r.x_zmp - r.delta_x;
    let side = err(first).signum();
    let mut max_speed_ratio: f64 = 0.0;
    let mut max_accel_ratio: f64 = 0.0;
    let mut min_margin = f64::INFINITY;
    let mut status = 0;
    let mut band = (f64::INFINITY, 0.0f64);
    for r in rows {
        for i in 0..3 {
            let l = &config.links[i];
            max_speed_ratio = max_speed_ratio.max(r.qd[i].abs() / l.qd_max);
            max_accel_ratio = max_accel_ratio.max(r.qdd[i].abs() / l.qdd_max);
            min_margin = min_margin.min(r.q[i] - l.q_min).min(l.q_max - r.q[i]);
        }
        status |= r.status;
        if (2.0..=6.0).contains(&r.t) {
            band = (band.0.min(err(r).abs()), band.1.max(err(r).abs()));
        }
    }
    Summary {
        max_tracking_error: rows.iter().map(|r| r.tracking_error).fold(0.0, f64::max),
        x_zmp_zero_crossing: crossing,
        initial_x_zmp: first.x_zmp,
        final_x_zmp: last.x_zmp,
        final_zmp_error: err(last).abs(),
        time_to_2mm: rows.iter().find(|r| err(r).abs() <= 2e-3).map(|r| r.t),
        opposite_excursion: rows
            .iter()
            .map(|r| (-side * err(r)).max(0.0))
            .fold(0.0, f64::max),
        band_2_6_s: if band.0.is_finite() {
            band
        } else {
            (f64::NAN, f64::NAN)
        },
        max_speed_ratio,
        max_accel_ratio,
        min_limit_margin: min_margin,
        limits_respected: min_margin >= 0.0
            && max_speed_ratio <= 1.0 + 1e-9
            && max_accel_ratio <= 1.0 + 1e-6,
        // Skip the first step, where the backward difference starts from rest.
        max_dynamic_zmp_difference: rows
            .iter()
            .skip(2)
            .map(|r| (r.x_zmp - r.x_zmp_dynamic).abs())
            .fold(0.0, f64::max),
        max_abs_pitch: rows.iter().map(|r| r.pitch.abs()).fold(0.0, f64::max),
        status_seen: status & !Flags::INPUT_REFUSED,
    }
}

/// The CSV columns: name, unit, meaning. Names are the FMU's variables where the quantity is
/// the same (`q_cmd_1`, `x_zmp`, `controller_status`, ...).
pub const CSV_COLUMNS: &[(&str, &str, &str)] = &[
    ("method", "", "PI, RR or pitch (the control law)"),
    ("t", "s", "time"),
    (
        "q_cmd_1",
        "rad",
        "joint 1 angle (commanded = measured: ideal servos)",
    ),
    ("q_cmd_2", "rad", "joint 2 angle"),
    ("q_cmd_3", "rad", "joint 3 angle"),
    ("qd_cmd_1", "rad/s", "joint 1 rate"),
    ("qd_cmd_2", "rad/s", "joint 2 rate"),
    ("qd_cmd_3", "rad/s", "joint 3 rate"),
    (
        "qdd_cmd_1",
        "rad/s2",
        "joint 1 acceleration (change of qd_cmd_1 over the step / step)",
    ),
    ("qdd_cmd_2", "rad/s2", "joint 2 acceleration"),
    ("qdd_cmd_3", "rad/s2", "joint 3 acceleration"),
    ("ee_x_des", "m", "EE reference x, in the trajectory's frame"),
    (
        "ee_z_des",
        "m",
        "EE reference z (down), in the trajectory's frame",
    ),
    (
        "ee_x",
        "m",
        "EE x of the commanded joints, in the trajectory's frame",
    ),
    ("ee_z", "m", "EE z (down), in the trajectory's frame"),
    (
        "ee_error",
        "m",
        "|EE reference - EE| (pitch feedback: the depth error)",
    ),
    (
        "x_zmp",
        "m",
        "quasi-static ZMP x from the floater's CG, earth frame: what RR minimises",
    ),
    (
        "x_zmp_dynamic",
        "m",
        "full eq. (11) ZMP x with the link and floater accelerations",
    ),
    ("zmp_target", "m", "the ZMP target Delta_x"),
    ("xi", "1", "performance index, eq. (15)"),
    (
        "sigma_min",
        "m",
        "smallest singular value of the EE Jacobian",
    ),
    ("pitch", "rad", "floater pitch, positive nose-up"),
    ("pitch_rate", "rad/s", "floater pitch rate"),
    (
        "pitch_ref",
        "rad",
        "pitch setpoint (pitch-feedback mode; 0 otherwise)",
    ),
    ("controller_status", "", "status bits (docs/conventions.md)"),
];

/// The CSV header line: the names of [`CSV_COLUMNS`].
pub fn csv_header() -> String {
    CSV_COLUMNS
        .iter()
        .map(|c| c.0)
        .collect::<Vec<_>>()
        .join(",")
}

impl Row {
    /// One CSV line (no newline) for the method named `method`, in the order of [`CSV_COLUMNS`].
    pub fn csv(&self, method: &str) -> String {
        format!(
            "{method},{:.6},{:.12},{:.12},{:.12},{:.12},{:.12},{:.12},{:.9},{:.9},{:.9},{:.12},{:.12},{:.12},{:.12},{:.12e},{:.12e},{:.12e},{:.12},{:.12e},{:.12e},{:.12},{:.12},{:.12},{}",
            self.t,
            self.q[0], self.q[1], self.q[2],
            self.qd[0], self.qd[1], self.qd[2],
            self.qdd[0], self.qdd[1], self.qdd[2],
            self.ee_des[0], self.ee_des[1], self.ee[0], self.ee[1],
            self.tracking_error, self.x_zmp, self.x_zmp_dynamic, self.delta_x, self.xi,
            self.sigma_min, self.pitch, self.pitch_rate, self.pitch_ref, self.status
        )
    }
}

/// Short name of a method for tables and files.
pub fn method_name(mode: Mode) -> &'static str {
    match mode {
        Mode::PseudoInverse => "PI",
        Mode::RedundancyResolution => "RR",
        Mode::PitchControl => "pitch",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_names_every_column_of_a_row() {
        let row = Row {
            t: 0.0,
            q: [0.0; 3],
            qd: [0.0; 3],
            qdd: [0.0; 3],
            ee_des: [0.0; 2],
            ee: [0.0; 2],
            tracking_error: 0.0,
            x_zmp: 0.0,
            x_zmp_dynamic: 0.0,
            delta_x: 0.0,
            xi: 0.0,
            sigma_min: 0.0,
            pitch: 0.0,
            pitch_rate: 0.0,
            pitch_ref: 0.0,
            status: 0,
        };
        assert_eq!(
            row.csv("RR").split(',').count(),
            csv_header().split(',').count()
        );
    }

    #[test]
    fn the_default_start_is_the_documented_one() {
        let q0 = start_configuration(&Config::default()).unwrap();
        for i in 0..3 {
            assert!(
                (q0[i] - crate::config::DEFAULT_Q0[i]).abs() < 1e-12,
                "{q0:?}"
            );
        }
    }
}
