//! uvms-hil: the hardware-in-the-loop runner's library.
//!
//! - [`dynamixel`]: ROBOTIS Dynamixel Protocol 2.0 codec (pure: bytes in, bytes out).
//! - [`xsens`]: Xsens MTi MTData2 codec (pure).
//! - [`fmu_host`]: loads any FMI 2.0 Co-Simulation FMU (unzip, modelDescription.xml, dlopen).
//! - [`config`]: the runner's TOML configuration, validated field by field.
//! - [`cycle`]: the fixed-rate read -> step -> write loop over a [`cycle::Devices`] trait.
//! - [`controller_io`]: the controller FMU in the loop, its variables resolved by name.
//! - [`summary`]: how a run ended, its timing histograms and counters, the lines printed.
//! - [`status_line`]: the live line for a person at the rig, printed by its own thread.
//! - [`realtime`]: SCHED_FIFO, mlockall, the absolute sleeps.
//! - [`cycle_log`]: the per-cycle log, binary records in a memory-mapped file, and its CSV.
//! - [`io_meter`]: the time the loop thread spends in device system calls.
//! - [`safety`]: every monitor, the typed fault, the emergency stop paths and the guardian
//!   process (`docs/hil.md`, "Safety", has the table of hazards).
//! - [`sil`]: the SIL mode's devices, a plant FMU in this process.
//! - [`devices`]: the testbed's devices behind the `Servos` and `AttitudeSensor` traits: serial
//!   ports, latency timers, the Dynamixel servo bus,
//!   the Xsens IMU.
#![deny(unsafe_op_in_unsafe_fn)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod config;
pub mod controller_io;
pub mod cycle;
pub mod cycle_log;
pub mod devices;
pub mod dynamixel;
pub mod fmu_host;
pub mod io_meter;
pub mod realtime;
pub mod safety;
pub mod sil;
pub mod status_line;
pub mod summary;
pub mod xsens;
