//! The start-up handshake as a pure state machine, timed in calls, never in sleeps.
//!
//! Two ways to start, for the runner to report which one it did:
//!
//! - **configure** ([`Handshake::configure`]): GoToConfig → SetOutputConfiguration →
//!   GoToMeasurement, each awaiting its acknowledge (MID + 1, \[UM\] §5.3.2), exactly the sequence
//!   of the example in \[LL-ex\]; then the MTData2 stream is checked to carry every configured
//!   XDI ([`Handshake::configure_checking`]: every XDI of a list, the other outputs optional).
//!   Outcome [`Outcome::Configured`].
//! - **verify** ([`Handshake::verify`]): nothing is sent; the device keeps the configuration it
//!   stored, and the handshake only checks that the incoming MTData2 stream carries every XDI
//!   the runner's config maps (e.g. 0x1020 packet counter, 0x2030 Euler angles, 0x8020 rate of
//!   turn). Outcome [`Outcome::Verified`]. For a device someone configured with MT Manager and
//!   that must not be reconfigured.
//!
//! XDIs are compared exactly, format nibble included: the pitch mapping depends on the
//! reference frame (ENU/NED/NWU) the XDI names, so "Euler angles in NED" is not "Euler angles".
//!
//! Use, once per control tick (the handshake never blocks, so the loop keeps its rate):
//!
//! ```
//! use uvms_hil::xsens::{Decoder, Handshake, OutputConfig, Step, Timing};
//! use uvms_hil::xsens::mtdata2::xdi;
//! let outputs = [
//!     OutputConfig { xdi: xdi::PACKET_COUNTER, frequency: 0xFFFF },
//!     OutputConfig { xdi: xdi::EULER_ANGLES, frequency: 100 },
//!     OutputConfig { xdi: xdi::RATE_OF_TURN, frequency: 100 },
//! ];
//! let mut hs = Handshake::configure(&outputs, Timing::default()).unwrap();
//! let mut decoder = Decoder::new();
//! let bytes_read: &[u8] = &[]; // from the non-blocking port
//! decoder.feed(bytes_read, |frame| hs.on_frame(&frame));
//! match hs.poll() {
//!     Step::Send(bytes) => assert_eq!(bytes, [0xFA, 0xFF, 0x30, 0x00, 0xD1]), // GoToConfig
//!     Step::Pending | Step::Done(_) | Step::Failed(_) => unreachable!(),
//! }
//! ```
//!
//! Why resend: a device that is streaming at a high rate may miss a request, and an
//! acknowledge can be lost on a noisy line (see [`decoder`](super::decoder)); every request
//! here is idempotent, so it is resent every
//! [`Timing::resend_after`] polls until its acknowledge arrives or [`Timing::stage_timeout`]
//! polls have passed. A WakeUp (0x3E) seen while configuring is answered with WakeUpAck, which
//! keeps a device that has just powered up in config state (the following GoToConfig is then
//! acknowledged at once). An Error message (0x42) at any point fails the handshake with its code.

use super::frame::{Frame, FrameBuf};
use super::messages::{self, ack_of, mid, ErrorCode, OutputConfig};
use super::mtdata2::{self, XdiList, MAX_LISTED_ITEMS};
use thiserror::Error;

/// Most outputs a handshake handles (as many as an [`XdiList`] holds).
pub const MAX_OUTPUTS: usize = MAX_LISTED_ITEMS;

/// Time limits, in calls of [`Handshake::poll`] (the runner's control ticks).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Timing {
    /// Resend an unacknowledged request after this many polls (0: never resend).
    pub resend_after: u32,
    /// Fail a stage whose acknowledge has not come after this many polls.
    pub stage_timeout: u32,
    /// Fail the stream check if not every required XDI has been seen after this many polls.
    pub verify_timeout: u32,
}

impl Default for Timing {
    /// 0.1 s resend, 1 s per stage, 2 s for the stream check — at a 1 kHz loop.
    fn default() -> Self {
        Self {
            resend_after: 100,
            stage_timeout: 1000,
            verify_timeout: 2000,
        }
    }
}

/// Where the handshake is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// GoToConfig sent, awaiting GoToConfigAck (0x31).
    GoToConfig,
    /// SetOutputConfiguration sent, awaiting OutputConfiguration (0xC1).
    SetOutputConfiguration,
    /// GoToMeasurement sent, awaiting GoToMeasurementAck (0x11).
    GoToMeasurement,
    /// Watching the MTData2 stream for the required XDIs.
    Verify,
}

/// How the handshake ended well.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The output configuration was written and the stream carries it.
    Configured {
        /// MTData2 packets decoded during the stream check.
        packets: u32,
        /// Whether the device echoed the configuration exactly in its OutputConfiguration
        /// reply (it may adjust frequencies it cannot meet).
        echo_matched: bool,
    },
    /// The stream carries every required XDI; nothing was written.
    Verified {
        /// MTData2 packets decoded during the stream check.
        packets: u32,
    },
}

impl Outcome {
    /// "configured" or "verified", for the runner's report.
    pub const fn label(&self) -> &'static str {
        match self {
            Self::Configured { .. } => "configured",
            Self::Verified { .. } => "verified",
        }
    }
}

/// How the handshake failed.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
pub enum HandshakeError {
    /// A stage ran out of time; for [`Stage::Verify`], `missing` lists the XDIs never seen.
    #[error("Xsens start-up: no reply in time at stage {stage:?} (XDIs never seen: {:04X?})", missing.as_slice())]
    Timeout {
        /// The stage.
        stage: Stage,
        /// Required XDIs not seen (empty for the acknowledge stages).
        missing: XdiList,
    },
    /// The device answered with an Error message.
    #[error("Xsens start-up: device reported {code} at stage {stage:?}")]
    Device {
        /// The stage.
        stage: Stage,
        /// The error code.
        code: ErrorCode,
    },
}

/// Why a handshake could not be set up.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
pub enum SetupError {
    /// Nothing to configure or verify.
    #[error("the handshake needs at least one output")]
    NoOutputs,
    /// More outputs than [`MAX_OUTPUTS`].
    #[error("{count} outputs given, the handshake handles at most {max}")]
    TooManyOutputs {
        /// Outputs given.
        count: usize,
        /// The limit.
        max: usize,
    },
}

/// What the runner must do after a [`Handshake::poll`].
#[derive(Debug, PartialEq, Eq)]
pub enum Step<'a> {
    /// Write these bytes to the port.
    Send(&'a [u8]),
    /// Nothing to do this tick.
    Pending,
    /// Finished; the runner may start its loop.
    Done(Outcome),
    /// Failed; the runner must not start.
    Failed(HandshakeError),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    Configure,
    Verify,
}

/// The start-up state machine (see the module documentation).
#[derive(Clone, Debug)]
pub struct Handshake {
    mode: Mode,
    stage: Stage,
    timing: Timing,
    outputs: [OutputConfig; MAX_OUTPUTS],
    n_outputs: usize,
    required: XdiList,
    seen: XdiList,
    packets: u32,
    bad_packets: u32,
    echo_matched: bool,
    stage_ticks: u32,
    since_send: u32,
    send_request: bool,
    send_wake_up_ack: bool,
    tx: FrameBuf,
    result: Option<Result<Outcome, HandshakeError>>,
}

fn check_count(count: usize) -> Result<(), SetupError> {
    if count == 0 {
        return Err(SetupError::NoOutputs);
    }
    if count > MAX_OUTPUTS {
        return Err(SetupError::TooManyOutputs {
            count,
            max: MAX_OUTPUTS,
        });
    }
    Ok(())
}

impl Handshake {
    fn base(mode: Mode, stage: Stage, timing: Timing) -> Self {
        Self {
            mode,
            stage,
            timing,
            outputs: [OutputConfig {
                xdi: 0,
                frequency: 0,
            }; MAX_OUTPUTS],
            n_outputs: 0,
            required: XdiList::new(),
            seen: XdiList::new(),
            packets: 0,
            bad_packets: 0,
            echo_matched: false,
            stage_ticks: 0,
            since_send: 0,
            send_request: false,
            send_wake_up_ack: false,
            tx: FrameBuf::empty(mid::GO_TO_CONFIG),
            result: None,
        }
    }

    /// Writes `outputs` to the device, then checks the stream carries them.
    pub fn configure(outputs: &[OutputConfig], timing: Timing) -> Result<Self, SetupError> {
        check_count(outputs.len())?;
        let mut hs = Self::base(Mode::Configure, Stage::GoToConfig, timing);
        hs.outputs[..outputs.len()].copy_from_slice(outputs);
        hs.n_outputs = outputs.len();
        for o in outputs {
            hs.required.insert(o.xdi);
        }
        hs.send_request = true;
        Ok(hs)
    }

    /// Writes `outputs` to the device, then checks the stream carries every XDI of `required`.
    /// The outputs not in `required` are asked for but may be missing from the stream.
    pub fn configure_checking(
        outputs: &[OutputConfig],
        required: &[u16],
        timing: Timing,
    ) -> Result<Self, SetupError> {
        check_count(required.len())?;
        let mut hs = Self::configure(outputs, timing)?;
        hs.required = XdiList::new();
        for &x in required {
            hs.required.insert(x);
        }
        Ok(hs)
    }

    /// Sends nothing; checks the stream carries every XDI of `required`.
    pub fn verify(required: &[u16], timing: Timing) -> Result<Self, SetupError> {
        check_count(required.len())?;
        let mut hs = Self::base(Mode::Verify, Stage::Verify, timing);
        for &x in required {
            hs.required.insert(x);
        }
        Ok(hs)
    }

    /// The current stage.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// XDIs seen so far in the stream check.
    pub fn seen(&self) -> &XdiList {
        &self.seen
    }

    /// XDIs the stream check requires.
    pub fn required(&self) -> &XdiList {
        &self.required
    }

    /// MTData2 payloads that failed to decode during the stream check.
    pub fn bad_packets(&self) -> u32 {
        self.bad_packets
    }

    /// The result, once finished.
    pub fn result(&self) -> Option<Result<Outcome, HandshakeError>> {
        self.result
    }

    fn outputs(&self) -> &[OutputConfig] {
        &self.outputs[..self.n_outputs]
    }

    fn enter(&mut self, stage: Stage) {
        self.stage = stage;
        self.stage_ticks = 0;
        self.since_send = 0;
        self.send_request = stage != Stage::Verify;
    }

    fn request(&self) -> FrameBuf {
        match self.stage {
            Stage::GoToConfig => messages::go_to_config(),
            Stage::SetOutputConfiguration => messages::set_output_configuration(self.outputs())
                // Cannot fail: 1..=32 entries were checked at construction.
                .unwrap_or_else(|_| messages::go_to_config()),
            Stage::GoToMeasurement => messages::go_to_measurement(),
            Stage::Verify => messages::go_to_measurement(),
        }
    }

    fn echo_matches(&self, payload: &[u8]) -> bool {
        payload.len() == 4 * self.n_outputs
            && messages::output_configuration(payload)
                .map(|entries| entries.zip(self.outputs()).all(|(a, b)| a == *b))
                .unwrap_or(false)
    }

    /// Hands the handshake one decoded frame (call for every frame, in order).
    pub fn on_frame(&mut self, frame: &Frame<'_>) {
        if self.result.is_some() {
            return;
        }
        let configuring = self.mode == Mode::Configure && self.stage != Stage::Verify;
        match frame.mid {
            mid::ERROR => {
                let code = messages::parse_error(frame.payload).unwrap_or(ErrorCode::Other(0));
                self.result = Some(Err(HandshakeError::Device {
                    stage: self.stage,
                    code,
                }));
            }
            mid::WAKE_UP if configuring => self.send_wake_up_ack = true,
            m if m == ack_of(mid::GO_TO_CONFIG) && self.stage == Stage::GoToConfig => {
                self.enter(Stage::SetOutputConfiguration);
            }
            mid::OUTPUT_CONFIGURATION if self.stage == Stage::SetOutputConfiguration => {
                self.echo_matched = self.echo_matches(frame.payload);
                self.enter(Stage::GoToMeasurement);
            }
            m if m == ack_of(mid::GO_TO_MEASUREMENT) && self.stage == Stage::GoToMeasurement => {
                self.enter(Stage::Verify);
            }
            mid::MTDATA2 if self.stage == Stage::Verify => match mtdata2::parse(frame.payload) {
                Ok(packet) => {
                    self.packets = self.packets.saturating_add(1);
                    for &x in packet.xdis.as_slice() {
                        if self.required.contains(x) {
                            self.seen.insert(x);
                        }
                    }
                    if self.required.missing_from(&self.seen).is_empty() {
                        self.result = Some(Ok(match self.mode {
                            Mode::Configure => Outcome::Configured {
                                packets: self.packets,
                                echo_matched: self.echo_matched,
                            },
                            Mode::Verify => Outcome::Verified {
                                packets: self.packets,
                            },
                        }));
                    }
                }
                Err(_) => self.bad_packets = self.bad_packets.saturating_add(1),
            },
            _ => {}
        }
    }

    /// One tick: what to do now. Call once per control tick, after feeding that tick's frames.
    pub fn poll(&mut self) -> Step<'_> {
        if let Some(result) = self.result {
            return match result {
                Ok(outcome) => Step::Done(outcome),
                Err(e) => Step::Failed(e),
            };
        }
        self.stage_ticks = self.stage_ticks.saturating_add(1);
        self.since_send = self.since_send.saturating_add(1);
        let limit = match self.stage {
            Stage::Verify => self.timing.verify_timeout,
            _ => self.timing.stage_timeout,
        };
        if self.stage_ticks > limit {
            let e = HandshakeError::Timeout {
                stage: self.stage,
                missing: if self.stage == Stage::Verify {
                    self.required.missing_from(&self.seen)
                } else {
                    XdiList::new()
                },
            };
            self.result = Some(Err(e));
            return Step::Failed(e);
        }
        if self.send_wake_up_ack {
            self.send_wake_up_ack = false;
            self.tx = messages::wake_up_ack();
            return Step::Send(self.tx.as_bytes());
        }
        let resend = self.stage != Stage::Verify
            && self.timing.resend_after > 0
            && self.since_send > self.timing.resend_after;
        if self.send_request || resend {
            self.send_request = false;
            self.since_send = 0;
            self.tx = self.request();
            return Step::Send(self.tx.as_bytes());
        }
        Step::Pending
    }
}
