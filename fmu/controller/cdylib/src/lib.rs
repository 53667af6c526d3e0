//! `UvmsZmpController.so`: the 34 FMI 2.0 Co-Simulation functions, `#[no_mangle]` under their
//! standard names, bound to the controller model of `uvms_zmp_fmu`.
//!
//! Only this crate defines them, and it is a cdylib only: the model crate is an rlib without
//! exports, so tests, xtask or an in-process host can link the models of several FMUs into one
//! program (the same symbols from two crates would not link). `cargo xtask fmu` zips this
//! library as `binaries/linux64/UvmsZmpController.so`.

#![allow(non_snake_case)] // the library name is the modelIdentifier, UvmsZmpController

/// The exports, written once in the layer; each forwards to `fmi2_export::api`.
mod fmi2_exports {
    type Model = uvms_zmp_fmu::UvmsZmp;
    include!("../../../fmi2/src/exports.rs");
}
