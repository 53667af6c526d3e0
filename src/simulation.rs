//! The kinematic reference simulation of section IV: ideal joint servos (`q_meas = q_cmd`), the
//! floater held at a fixed pitch, a fixed step (1 kHz by default). It runs the same
//! [`Controller`] the FMU wraps, so its figures are what the FMU must reproduce.

use nalgebra::{Matrix3, SVector, Vector2, Vector3};

use crate::config::{Config, ConfigError, Mode};
use crate::controller::{Controller, Inputs};
use crate::kinematics::Chain;
use crate::redundancy::Flags;
use crate::zmp::{self, BodyState};

/// One recorded instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// Time \[s\].
    pub t: f64,
    /// Joint angles (= commands, ideal servos) \[rad\].
    pub q: [f64; 3],
    /// Joint rates \[rad/s\].
    pub qd: [f64; 3],
    /// EE reference (x, z), body frame \[m\].
    pub ee_des: [f64; 2],
    /// EE position (x, z), body frame \[m\].
    pub ee: [f64; 2],
    /// `|ee_des - ee|` \[m\].
    pub tracking_error: f64,
    /// Quasi-static ZMP x, the controller's output \[m\].
    pub x_zmp: f64,
    /// Full eq. (11) with link accelerations (backward differences of the rates) \[m\].
    pub x_zmp_dynamic: f64,
    /// ZMP target \[m\].
    pub delta_x: f64,
    /// Index (15) \[1\].
    pub xi: f64,
    /// Smallest singular value of J \[m\].
    pub sigma_min: f64,
    /// Controller status bits.
    pub status: u32,
}

/// The figures the paper's section IV is about, for one method.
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
    /// Largest `|qd_i| / qd_max_i` \[1\].
    pub max_speed_ratio: f64,
    /// Smallest distance of any joint to its limits \[rad\].
    pub min_limit_margin: f64,
    /// Every joint inside its position and speed limits at every step.
    pub limits_respected: bool,
    /// Largest `|x_zmp - x_zmp_dynamic|`: what the quasi-static reduction neglects \[m\].
    pub max_dynamic_zmp_difference: f64,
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

/// Runs the simulation of `config` with the control law `mode` (the config's own mode ignored).
pub fn run(config: &Config, mode: Mode) -> Result<Run, ConfigError> {
    let mut config = config.clone();
    config.controller.mode = mode;
    config.validate()?;
    let chain = Chain::<3>::from_config(&config)?;
    let sim = &config.simulation;
    let q0: [f64; 3] = [sim.q0[0], sim.q0[1], sim.q0[2]];
    let start = Vector2::from(config.trajectory.start);
    let ee0 = chain.forward(&SVector::from(q0)).ee;
    if (ee0 - start).norm() > 1e-6 {
        return Err(ConfigError::Invalid {
            field: "simulation.q0".into(),
            reason: format!(
                "puts the EE at ({:.6}, {:.6}) m, not on the trajectory start ({}, {}) m",
                ee0.x, ee0.y, start.x, start.y
            ),
        });
    }
    let mut ctrl = Controller::<3>::new(&config)?;
    let mut inputs = Inputs::<3> {
        q_meas: q0,
        pitch_meas: sim.pitch,
        ..Inputs::default()
    };
    let steps = (sim.t_end / sim.dt).round() as usize;
    let mut rows = Vec::with_capacity(steps + 1);
    let first = *ctrl
        .initialize(0.0, &inputs)
        .expect("finite inputs from a validated config");

    let record = |t: f64, o: &crate::controller::Outputs<3>, qd_prev: &[f64; 3], dt: f64| {
        let q = SVector::from(o.q_cmd);
        let ee = chain.forward(&q).ee;
        let ee_des = Vector2::from(o.ee_des);
        let qdd = SVector::from_fn(|i, _| (o.qd_cmd[i] - qd_prev[i]) / dt);
        Row {
            t,
            q: o.q_cmd,
            qd: o.qd_cmd,
            ee_des: o.ee_des,
            ee: ee.into(),
            tracking_error: (ee_des - ee).norm(),
            x_zmp: o.x_zmp,
            x_zmp_dynamic: dynamic_x_zmp(
                &chain,
                config.floater.mass,
                config.gravity,
                &q,
                &SVector::from(o.qd_cmd),
                &qdd,
                sim.pitch,
            ),
            delta_x: o.delta_x,
            xi: o.xi,
            sigma_min: o.sigma_min,
            status: o.status,
        }
    };
    rows.push(record(0.0, &first, &[0.0; 3], sim.dt));
    for k in 0..steps {
        let t = k as f64 * sim.dt;
        let prev = *ctrl.last_outputs();
        inputs.q_meas = prev.q_cmd;
        let out = *ctrl
            .advance(t, sim.dt, &inputs)
            .expect("finite inputs from a validated config");
        rows.push(record((k + 1) as f64 * sim.dt, &out, &prev.qd_cmd, sim.dt));
    }
    let summary = summarize(&config, &rows);
    Ok(Run {
        mode,
        rows,
        summary,
    })
}

/// The full ZMP of eq. (11) for the floater at rest and the moving chain (links and payload).
pub fn dynamic_x_zmp(
    chain: &Chain<3>,
    floater_mass: f64,
    g: f64,
    q: &SVector<f64, 3>,
    qd: &SVector<f64, 3>,
    qdd: &SVector<f64, 3>,
    pitch: f64,
) -> f64 {
    let (links, payload) = chain.point_motion(q, qd, qdd, [pitch, 0.0, 0.0]);
    let lift = |p: &Vector2<f64>| Vector3::new(p.x, 0.0, p.y);
    let mut bodies = [BodyState::at_rest(floater_mass, Vector3::zeros()); 5];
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
    let mut max_speed_ratio: f64 = 0.0;
    let mut min_margin = f64::INFINITY;
    let mut status = 0;
    for r in rows {
        for i in 0..3 {
            let l = &config.links[i];
            max_speed_ratio = max_speed_ratio.max(r.qd[i].abs() / l.qd_max);
            min_margin = min_margin.min(r.q[i] - l.q_min).min(l.q_max - r.q[i]);
        }
        status |= r.status;
    }
    Summary {
        max_tracking_error: rows.iter().map(|r| r.tracking_error).fold(0.0, f64::max),
        x_zmp_zero_crossing: crossing,
        initial_x_zmp: first.x_zmp,
        final_x_zmp: last.x_zmp,
        final_zmp_error: (last.x_zmp - last.delta_x).abs(),
        max_speed_ratio,
        min_limit_margin: min_margin,
        limits_respected: min_margin >= 0.0 && max_speed_ratio <= 1.0 + 1e-9,
        // Skip the first step, where the backward difference starts from rest.
        max_dynamic_zmp_difference: rows
            .iter()
            .skip(2)
            .map(|r| (r.x_zmp - r.x_zmp_dynamic).abs())
            .fold(0.0, f64::max),
        status_seen: status & !Flags::INPUT_REFUSED,
    }
}

/// CSV header matching [`Row::csv`].
pub const CSV_HEADER: &str = "method,t,q_1,q_2,q_3,qd_1,qd_2,qd_3,ee_x_des,ee_z_des,ee_x,ee_z,tracking_error,x_zmp,x_zmp_dynamic,delta_x,xi,sigma_min,status";

impl Row {
    /// One CSV line (no newline) for the method named `method`.
    pub fn csv(&self, method: &str) -> String {
        format!(
            "{method},{:.6},{:.12},{:.12},{:.12},{:.12},{:.12},{:.12},{:.12},{:.12},{:.12},{:.12},{:.12e},{:.12e},{:.12e},{:.12},{:.12e},{:.12e},{}",
            self.t,
            self.q[0], self.q[1], self.q[2],
            self.qd[0], self.qd[1], self.qd[2],
            self.ee_des[0], self.ee_des[1], self.ee[0], self.ee[1],
            self.tracking_error, self.x_zmp, self.x_zmp_dynamic, self.delta_x, self.xi, self.sigma_min, self.status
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
