//! The start-up handshake against a simulated MTi on a noisy, chunked link.

use proptest::prelude::*;
use uvms_hil::xsens::frame::FrameBuf;
use uvms_hil::xsens::handshake::{
    Handshake, HandshakeError, Outcome, SetupError, Stage, Step, Timing, MAX_OUTPUTS,
};
use uvms_hil::xsens::messages::{self, mid, ErrorCode, OutputConfig};
use uvms_hil::xsens::mtdata2::{xdi, MtData2Writer, Precision};
use uvms_hil::xsens::Decoder;

const TIMING: Timing = Timing {
    resend_after: 5,
    stage_timeout: 50,
    verify_timeout: 50,
};

fn outputs() -> Vec<OutputConfig> {
    vec![
        OutputConfig {
            xdi: xdi::PACKET_COUNTER,
            frequency: 0xFFFF,
        },
        OutputConfig {
            xdi: xdi::EULER_ANGLES,
            frequency: 100,
        },
        OutputConfig {
            xdi: xdi::RATE_OF_TURN,
            frequency: 100,
        },
    ]
}

/// A crude MTi: config/measurement state, output configuration, MTData2 once per tick.
struct SimDevice {
    decoder: Decoder,
    measuring: bool,
    outputs: Vec<OutputConfig>,
    counter: u16,
    out: Vec<u8>,
    ignore_go_to_config: u32,
    reject_output_config: bool,
    alter_echo: bool,
    received: Vec<u8>,
    /// Emit the Euler item only every `euler_every` packets.
    euler_every: u16,
    /// Outputs taken into the configuration but never sent.
    never_sent: Vec<u16>,
}

impl SimDevice {
    fn new(measuring: bool, outputs: Vec<OutputConfig>) -> Self {
        Self {
            decoder: Decoder::new(),
            measuring,
            outputs,
            counter: 0,
            out: Vec::new(),
            ignore_go_to_config: 0,
            reject_output_config: false,
            alter_echo: false,
            received: Vec::new(),
            euler_every: 1,
            never_sent: Vec::new(),
        }
    }

    fn receive(&mut self, bytes: &[u8]) {
        let mut frames = Vec::new();
        self.decoder
            .feed(bytes, |f| frames.push((f.mid, f.payload.to_vec())));
        for (m, payload) in frames {
            self.received.push(m);
            match m {
                mid::GO_TO_CONFIG if self.ignore_go_to_config > 0 => self.ignore_go_to_config -= 1,
                mid::GO_TO_CONFIG => {
                    self.measuring = false;
                    self.out.extend(messages::ack(m).as_bytes());
                }
                mid::SET_OUTPUT_CONFIGURATION if !self.measuring => {
                    if self.reject_output_config {
                        self.out.extend(
                            messages::error_message(ErrorCode::InvalidParameter).as_bytes(),
                        );
                        continue;
                    }
                    self.outputs = messages::output_configuration(&payload).unwrap().collect();
                    let mut echo = payload.clone();
                    if self.alter_echo {
                        echo[3] ^= 1;
                    }
                    self.out.extend(
                        FrameBuf::new(mid::OUTPUT_CONFIGURATION, &echo)
                            .unwrap()
                            .as_bytes(),
                    );
                }
                mid::GO_TO_MEASUREMENT => {
                    self.measuring = true;
                    self.out.extend(messages::ack(m).as_bytes());
                }
                mid::WAKE_UP_ACK => self.measuring = false,
                _ => {}
            }
        }
    }

    fn tick(&mut self) {
        if !self.measuring {
            return;
        }
        self.counter = self.counter.wrapping_add(1);
        let mut w = MtData2Writer::new();
        for o in &self.outputs {
            if self.never_sent.contains(&o.xdi) {
                continue;
            }
            match o.xdi & xdi::TYPE_MASK {
                xdi::PACKET_COUNTER => {
                    w.u16(o.xdi, self.counter).unwrap();
                }
                xdi::EULER_ANGLES if self.counter.is_multiple_of(self.euler_every) => {
                    w.euler_deg(o.xdi, 1.0, -2.0, 3.0).unwrap();
                }
                xdi::EULER_ANGLES => {}
                xdi::SAMPLE_TIME_FINE | xdi::STATUS_WORD => {
                    w.u32(o.xdi, u32::from(self.counter) * 100).unwrap();
                }
                _ => {
                    let n = 3 * Precision::of(o.xdi).size();
                    w.item(o.xdi, &vec![0u8; n]).unwrap();
                }
            }
        }
        self.out.extend(w.frame().unwrap().as_bytes());
    }
}

/// Runs the handshake against `dev` for at most `ticks` ticks; the link appends `noise()` to
/// every tick's device transmission, and each tick the host reads what arrived in reads of at most
/// `chunk` bytes. Returns the result and the number of ticks it took.
fn run(
    hs: &mut Handshake,
    dev: &mut SimDevice,
    ticks: u32,
    noise: &mut dyn FnMut() -> Vec<u8>,
    chunk: usize,
) -> (Result<Outcome, HandshakeError>, u32) {
    let mut host = Decoder::new();
    for t in 1..=ticks {
        dev.tick();
        let mut line = std::mem::take(&mut dev.out);
        line.extend(noise());
        for read in line.chunks(chunk) {
            host.feed(read, |f| hs.on_frame(&f));
        }
        match hs.poll() {
            Step::Send(bytes) => {
                let bytes = bytes.to_vec();
                dev.receive(&bytes);
            }
            Step::Pending => {}
            Step::Done(o) => return (Ok(o), t),
            Step::Failed(e) => return (Err(e), t),
        }
    }
    panic!(
        "handshake still running after {ticks} ticks at {:?}",
        hs.stage()
    );
}

#[test]
fn configure_then_check_stream() {
    // The device starts in measurement, streaming an old configuration without Euler angles.
    let old = vec![OutputConfig {
        xdi: xdi::PACKET_COUNTER,
        frequency: 0xFFFF,
    }];
    let mut dev = SimDevice::new(true, old);
    let mut hs = Handshake::configure(&outputs(), TIMING).unwrap();
    let (r, _) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    let outcome = r.unwrap();
    assert_eq!(
        outcome,
        Outcome::Configured {
            packets: 1,
            echo_matched: true
        }
    );
    assert_eq!(outcome.label(), "configured");
    assert_eq!(dev.outputs, outputs());
    assert_eq!(
        dev.received,
        [
            mid::GO_TO_CONFIG,
            mid::SET_OUTPUT_CONFIGURATION,
            mid::GO_TO_MEASUREMENT
        ]
    );
    // Finished: stays finished, ignores further frames.
    assert_eq!(hs.poll(), Step::Done(outcome));
    hs.on_frame(&messages::error_message(ErrorCode::DeviceError).frame());
    assert_eq!(hs.poll(), Step::Done(outcome));
}

/// The runner's configuration: the stamps with every packet, the orientation and the rate.
fn stamped_outputs() -> Vec<OutputConfig> {
    let every = |xdi| OutputConfig {
        xdi,
        frequency: 0xFFFF,
    };
    let mut o = vec![every(xdi::PACKET_COUNTER), every(xdi::SAMPLE_TIME_FINE)];
    o.extend_from_slice(&outputs()[1..]);
    o.push(every(xdi::STATUS_WORD));
    o
}

const CHECKED: [u16; 3] = [xdi::PACKET_COUNTER, xdi::EULER_ANGLES, xdi::RATE_OF_TURN];

#[test]
fn configure_checking_waits_for_its_list_only() {
    // a device that takes SampleTimeFine and the StatusWord into its configuration but never
    // sends them
    let mut dev = SimDevice::new(true, outputs());
    dev.never_sent = vec![xdi::SAMPLE_TIME_FINE, xdi::STATUS_WORD];
    let mut hs = Handshake::configure_checking(&stamped_outputs(), &CHECKED, TIMING).unwrap();
    let (r, _) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    assert_eq!(
        r,
        Ok(Outcome::Configured {
            packets: 1,
            echo_matched: true
        })
    );
    assert_eq!(dev.outputs, stamped_outputs());
    assert_eq!(hs.required().as_slice(), CHECKED);

    // the plain configure waits for every output and names the two missing
    let mut dev = SimDevice::new(true, outputs());
    dev.never_sent = vec![xdi::SAMPLE_TIME_FINE, xdi::STATUS_WORD];
    let mut hs = Handshake::configure(&stamped_outputs(), TIMING).unwrap();
    let (r, _) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    match r {
        Err(HandshakeError::Timeout {
            stage: Stage::Verify,
            missing,
        }) => assert_eq!(
            missing.as_slice(),
            [xdi::SAMPLE_TIME_FINE, xdi::STATUS_WORD]
        ),
        other => panic!("{other:?}"),
    }

    // a device that sends them: configured, and no packet failed to parse
    let mut dev = SimDevice::new(true, outputs());
    let mut hs = Handshake::configure_checking(&stamped_outputs(), &CHECKED, TIMING).unwrap();
    let (r, _) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    assert!(r.is_ok(), "{r:?}");
    assert_eq!(hs.bad_packets(), 0);

    assert_eq!(
        Handshake::configure_checking(&stamped_outputs(), &[], TIMING).unwrap_err(),
        SetupError::NoOutputs
    );
}

/// Line noise: up to `max_len` bytes per tick from a xorshift generator, one in four a 0xFA or a
/// 0xFF so that false frame headers are common.
fn noise_source(mut state: u64, max_len: u64) -> impl FnMut() -> Vec<u8> {
    move || {
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let n = next() % (max_len + 1);
        (0..n)
            .map(|_| match next() % 8 {
                0 => 0xFA,
                1 => 0xFF,
                r => (r * 37) as u8 ^ (next() >> 56) as u8,
            })
            .collect()
    }
}

proptest! {
    /// Line noise (with false preambles) and arbitrary chunking do not disturb the handshake.
    /// (A false header can swallow an acknowledge when its 8-bit checksum happens to match —
    /// the protocol's limit — which is one reason the requests are resent.)
    #[test]
    fn configure_over_noisy_link(
        seed in 1u64..u64::MAX,
        max_len in 0u64..16,
        chunk in 1usize..400,
    ) {
        let mut dev = SimDevice::new(true, outputs());
        let mut hs = Handshake::configure(&outputs(), Timing {
            resend_after: 20,
            stage_timeout: 2000,
            verify_timeout: 2000,
        }).unwrap();
        let (r, _) = run(&mut hs, &mut dev, 5000, &mut noise_source(seed, max_len), chunk);
        prop_assert!(matches!(r, Ok(Outcome::Configured { echo_matched: true, .. })), "{:?}", r);
    }
}

#[test]
fn go_to_config_is_resent_until_acknowledged() {
    let mut dev = SimDevice::new(true, outputs());
    dev.ignore_go_to_config = 3;
    let mut hs = Handshake::configure(&outputs(), TIMING).unwrap();
    let (r, _) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    assert!(r.is_ok());
    let n = dev
        .received
        .iter()
        .filter(|&&m| m == mid::GO_TO_CONFIG)
        .count();
    assert_eq!(n, 4);
}

#[test]
fn silent_device_times_out() {
    let mut hs = Handshake::configure(&outputs(), TIMING).unwrap();
    let mut sends = 0;
    let mut polls = 0;
    let err = loop {
        polls += 1;
        match hs.poll() {
            Step::Send(b) => {
                assert_eq!(b, messages::go_to_config().as_bytes());
                sends += 1;
            }
            Step::Pending => {}
            Step::Done(o) => panic!("{o:?}"),
            Step::Failed(e) => break e,
        }
    };
    assert_eq!(
        err,
        HandshakeError::Timeout {
            stage: Stage::GoToConfig,
            missing: Default::default()
        }
    );
    assert_eq!(polls, TIMING.stage_timeout + 1);
    // Sent at poll 1, then every `resend_after + 1` polls.
    assert_eq!(
        sends,
        1 + (TIMING.stage_timeout - 1) / (TIMING.resend_after + 1)
    );
    assert!(err.to_string().contains("GoToConfig"));
}

#[test]
fn device_error_fails_with_its_code() {
    let mut dev = SimDevice::new(false, outputs());
    dev.reject_output_config = true;
    let mut hs = Handshake::configure(&outputs(), TIMING).unwrap();
    let (r, _) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    let e = r.unwrap_err();
    assert_eq!(
        e,
        HandshakeError::Device {
            stage: Stage::SetOutputConfiguration,
            code: ErrorCode::InvalidParameter
        }
    );
    assert!(e.to_string().contains("0x21"), "{e}");
}

#[test]
fn altered_echo_is_reported() {
    let mut dev = SimDevice::new(false, outputs());
    dev.alter_echo = true;
    let mut hs = Handshake::configure(&outputs(), TIMING).unwrap();
    let (r, _) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    assert!(matches!(
        r,
        Ok(Outcome::Configured {
            echo_matched: false,
            ..
        })
    ));
}

#[test]
fn wake_up_is_answered() {
    let mut dev = SimDevice::new(false, outputs());
    dev.out.extend(messages::wake_up().as_bytes());
    let mut hs = Handshake::configure(&outputs(), TIMING).unwrap();
    let (r, _) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    assert!(r.is_ok());
    // WakeUpAck goes first: the device expects it promptly after its WakeUp.
    assert_eq!(dev.received[..2], [mid::WAKE_UP_ACK, mid::GO_TO_CONFIG]);
}

#[test]
fn verify_sends_nothing() {
    let mut dev = SimDevice::new(true, outputs());
    dev.euler_every = 3;
    let required: Vec<u16> = outputs().iter().map(|o| o.xdi).collect();
    let mut hs = Handshake::verify(&required, TIMING).unwrap();
    assert_eq!(hs.stage(), Stage::Verify);
    let (r, _) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    // Euler angles come in every third packet only: the check collects across packets.
    assert_eq!(r, Ok(Outcome::Verified { packets: 3 }));
    assert!(dev.received.is_empty());
    assert_eq!(hs.seen().len(), 3);
}

#[test]
fn verify_compares_the_format_nibble() {
    // The device streams Euler angles in NED; the runner's config maps ENU (0x2030).
    let streamed = vec![
        OutputConfig {
            xdi: xdi::PACKET_COUNTER,
            frequency: 0xFFFF,
        },
        OutputConfig {
            xdi: xdi::EULER_ANGLES | xdi::COORD_NED,
            frequency: 100,
        },
    ];
    let mut dev = SimDevice::new(true, streamed);
    let mut hs = Handshake::verify(&[xdi::PACKET_COUNTER, xdi::EULER_ANGLES], TIMING).unwrap();
    let (r, t) = run(&mut hs, &mut dev, 500, &mut Vec::new, usize::MAX);
    match r {
        Err(HandshakeError::Timeout { stage, missing }) => {
            assert_eq!(stage, Stage::Verify);
            assert_eq!(missing.as_slice(), [xdi::EULER_ANGLES]);
            let text = HandshakeError::Timeout { stage, missing }.to_string();
            assert!(text.contains("2030"), "{text}");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(t, TIMING.verify_timeout + 1);
}

#[test]
fn verify_counts_undecodable_packets() {
    let mut hs = Handshake::verify(&[xdi::PACKET_COUNTER], TIMING).unwrap();
    let bad = FrameBuf::new(mid::MTDATA2, &[0x10, 0x20, 0x05, 0x00]).unwrap();
    hs.on_frame(&bad.frame());
    assert_eq!(hs.bad_packets(), 1);
    assert_eq!(hs.poll(), Step::Pending);
    let mut w = MtData2Writer::new();
    w.u16(xdi::PACKET_COUNTER, 7).unwrap();
    hs.on_frame(&w.frame().unwrap().frame());
    assert_eq!(hs.poll(), Step::Done(Outcome::Verified { packets: 1 }));
    assert_eq!(hs.result(), Some(Ok(Outcome::Verified { packets: 1 })));
    assert_eq!(Outcome::Verified { packets: 1 }.label(), "verified");
}

#[test]
fn setup_errors() {
    assert_eq!(
        Handshake::configure(&[], TIMING).unwrap_err(),
        SetupError::NoOutputs
    );
    assert_eq!(
        Handshake::verify(&[], TIMING).unwrap_err(),
        SetupError::NoOutputs
    );
    let many = vec![
        OutputConfig {
            xdi: 0x1020,
            frequency: 1
        };
        MAX_OUTPUTS + 1
    ];
    assert_eq!(
        Handshake::configure(&many, TIMING).unwrap_err(),
        SetupError::TooManyOutputs {
            count: MAX_OUTPUTS + 1,
            max: MAX_OUTPUTS
        }
    );
    assert_eq!(
        messages::set_output_configuration(&[]).unwrap_err(),
        messages::MessageError::EmptyOutputConfiguration
    );
}
