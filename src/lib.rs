//! # uvms_zmp
//!
//! The controller of Kang et al. (2017), "Experimental study of dynamic stability of underwater
//! vehicle-manipulator system using zero moment point", as a pure library: kinematics of a planar
//! chain on a pitching floater, the zero moment point (eqs. (10)-(12)), the performance indices
//! (13)-(15), redundancy resolution by the gradient projection method (8), (9), (16) and the
//! pseudo-inverse baseline (17), cubic trajectories (18)-(20), the pitch-control use of the ZMP
//! (section V.2), and the kinematic reference simulation of section IV.
//!
//! No I/O, no `unsafe`, no allocation inside a controller step. Conventions (frames, signs,
//! units): `docs/conventions.md`.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod config;
pub mod controller;
pub mod kinematics;
pub mod performance;
pub mod pitch_control;
pub mod pitch_estimator;
pub mod redundancy;
pub mod simulation;
pub mod trajectory;
pub mod trig;
pub mod zmp;

pub use config::{Config, ConfigError, Mode};
pub use controller::{Controller, Inputs, Outputs, TestbedController};
