//! Xsens MTi codec: the MT Low-Level Communication Protocol ("Xbus") over a serial port.
//!
//! Pure: bytes in, values and bytes out. No I/O, no `unsafe`, and no heap allocation at all —
//! every buffer is fixed-capacity and lives in the struct that uses it — so the runner can call
//! it from its real-time loop.
//!
//! - [`frame`]: framing (preamble 0xFA, bus id 0xFF, MID, standard or extended length,
//!   checksum), encode and strict decode.
//! - [`decoder`]: the streaming decoder for a non-blocking port: push byte chunks, pop
//!   checksum-verified frames; skips garbage, resynchronises, bounded memory.
//! - [`mtdata2`]: the MTData2 measurement message (0x36): packet counter, sample time, Euler
//!   angles, quaternion, acceleration, rate of turn, status word, in SI units.
//! - [`messages`]: message ids and the configuration messages (GoToConfig, SetOutputConfiguration,
//!   GoToMeasurement, ReqDID, WakeUp/WakeUpAck, Reset) and their replies (acks, DeviceID, Error).
//! - [`mapping`]: Xsens sensor frame → this project's pitch (positive nose-up about body y) and
//!   pitch rate, for a configurable mounting.
//! - [`handshake`]: the start-up sequence as a tick-driven state machine ("configured" or
//!   "verified").
//! - [`freshness`]: how fresh a sample is, from its packet counter, SampleTimeFine and status
//!   word: repeats and gaps, the sample's time on the host clock, the filter-valid bit.
//!
//! # Sources
//!
//! Cited in the item documentation by these tags:
//!
//! - **\[LL\]** Xsens, *MT Low Level Communication Protocol Documentation*, document MT0101P
//!   (MTi 1/10/100/600-series, revision 2019.A); sections cited by name ("Message structure",
//!   "MTData2", "Error", "Data identifier").
//! - **\[LL-ex\]** Xsens/Movella online MTi documentation, *MT low level communication protocol
//!   example* (mtidocs.movella.com/mt-low-level-communication-protocol-example): a host–MTi-G-710
//!   session byte by byte, the source of most golden vectors in `hil/tests/xsens_golden.rs`.
//! - **\[UM\]** Xsens, *MTi User Manual*, document MT0605P revision E: §4.13 status byte and
//!   status word, §5.3.1 message structure, §5.3.2 message usage (acknowledge = MID + 1, the
//!   ReqDID example), §5.3.3 MTData2, §5.7.1 big-endian binary data.
//! - **\[RM\]** Xsens, *MTi Family Reference Manual*, document MT1600P revision 2019.A, §4.2.3
//!   orientation data (ENU default, Z-Y'-X'' Euler sequence, right-handed rotations).
//! - **\[FMT\]** Fairchild, *FMT1000-series data sheet* rev. 1.0 (an Xsens-made module speaking the
//!   same Xbus protocol), §6.1 message structure: the extended length form and its 2048-byte
//!   limit.
//! - The Xsens SDK sources published with Xsens' ROS driver (`xsdataidentifier.h`,
//!   `xsmessage.c`, `xsresultvalue.h`) for the XDI masks, the fixed-point layouts and the
//!   numeric error codes.
#![forbid(unsafe_code)]

pub mod decoder;
pub mod frame;
pub mod freshness;
pub mod handshake;
pub mod mapping;
pub mod messages;
pub mod mtdata2;

pub use decoder::{Decoder, DecoderStats};
pub use frame::{Frame, FrameBuf};
pub use freshness::{Freshness, FreshnessStats, Refusal, Stamp, Taken, TimeSource, Verdict};
pub use handshake::{Handshake, HandshakeError, Outcome, Stage, Step, Timing};
pub use mapping::{BodyPitch, Mounting, SensorAxis};
pub use messages::{ErrorCode, Message, OutputConfig};
pub use mtdata2::MtData2;
