//! # uvms_plant
//!
//! The plant of the Kang et al. (2017) testbed for simulation and hardware-in-the-loop tests of
//! the `uvms_zmp` controller: a floater that surges, heaves and pitches in the body x-z plane,
//! carrying a three-link arm whose joints are driven by position-controlled (Dynamixel-like)
//! servos. Rigid-body dynamics by Lagrange's equations in the frames and signs of
//! `docs/conventions.md`; hydrostatics (weight, buoyancy of every body, the floater's metacentre
//! and waterplane); added mass, linear and quadratic damping; servo, IMU and thruster models; a
//! fixed-step RK4 integrator. The equations and the calibration: `docs/plant.md`.
//!
//! No I/O, no `unsafe`, no allocation in a step.
//!
//! ```
//! use uvms_plant::{Plant, PlantInputs, PlantParams};
//!
//! let params = PlantParams::default();
//! let q0 = [-0.7422, 1.2, 0.9];
//! let mut plant = Plant::at_equilibrium(&params, q0).unwrap(); // floating at rest
//! let inputs = PlantInputs { q_cmd: [-0.70, 1.2, 0.9], ..PlantInputs::default() };
//! for _ in 0..100 {
//!     let out = plant.step(&inputs, 1e-3).unwrap();
//!     assert!(out.pitch.is_finite());
//! }
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod dynamics;
pub mod imu;
pub mod integrator;
pub mod params;
pub mod plant;
pub mod servo;

pub use params::PlantParams;
pub use plant::{Energy, Plant, PlantInputs, PlantOutputs, PlantState, MAX_SUBSTEPS};

use thiserror::Error;

/// Why the plant refused a parameter set, an input or a step.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlantError {
    /// A parameter is out of its domain.
    #[error("plant parameter `{field}`: {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `links\[1\].mass`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An input or a state value is not finite; the plant is unchanged.
    #[error("plant input `{0}` is not finite")]
    NonFinite(&'static str),
    /// The step is not positive and finite; the plant is unchanged.
    #[error("plant step h = {0} s must be positive and finite")]
    BadStep(f64),
    /// The step needs more than [`MAX_SUBSTEPS`] internal steps; the plant is unchanged.
    #[error(
        "step size `h` = {h} s needs {substeps} internal steps of {internal_step} s, more than the {max} one call may take: use shorter communication steps"
    )]
    TooManySubsteps {
        /// The step \[s\].
        h: f64,
        /// The configured internal step \[s\].
        internal_step: f64,
        /// The internal steps it would need.
        substeps: f64,
        /// [`MAX_SUBSTEPS`].
        max: usize,
    },
    /// The floater's mass matrix is not positive definite (degenerate parameters).
    #[error("the floater's mass matrix is not positive definite")]
    Singular,
    /// The state became non-finite during the step; the plant is unchanged.
    #[error("the plant state diverged during the step")]
    Diverged,
    /// No static equilibrium was found.
    #[error("no equilibrium: {0}")]
    NoEquilibrium(&'static str),
}

impl PlantError {
    pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        PlantError::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }
}
