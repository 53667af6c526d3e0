//! Generic FMI 2.0 Co-Simulation export layer.
//!
//! A model implements [`Model`] (a variable table plus init/step/get/set/state functions, all
//! safe Rust); this crate does everything FMI: the 34 exported functions (in `src/exports.rs`,
//! `include!`d by each model's cdylib crate), the state machine ([`state_machine`]), logging through
//! the importer's callback ([`logging`]), the panic and NULL-pointer boundary ([`api`]),
//! FMU-state serialization ([`state_blob`]), resource-location parsing ([`resources`]) and
//! modelDescription.xml plus GUID generation ([`xml`]). See `fmu/README.md` for the design.
//!
//! Binding a model: the model crate (an rlib) implements [`Model`]; a cdylib-only crate named
//! after the `modelIdentifier` holds nothing but the exports:
//! ```text
//! #[allow(non_snake_case)]
//! mod fmi2_exports {
//!     type Model = my_model_crate::MyModel;
//!     include!("../../../fmi2/src/exports.rs");
//! }
//! ```
#![deny(unsafe_op_in_unsafe_fn)]

pub mod api;
pub mod ffi;
pub mod instance;
pub mod logging;
pub mod model;
pub mod param;
pub mod resources;
pub mod state_blob;
pub mod state_machine;
pub mod xml;

pub use logging::{Category, Logger};
pub use model::*;
pub use param::RealParam;
pub use state_blob::{StateError, StateReader, StateWriter};

/// Path of the exports file relative to this crate's root, for tools (cbindgen in xtask).
pub const EXPORTS_FILE: &str = "src/exports.rs";
