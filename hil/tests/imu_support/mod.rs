//! A fake Xsens MTi on a pseudo-terminal for the IMU freshness tests: it answers the
//! configuration messages and streams MTData2 with PacketCounter, SampleTimeFine (its clock is
//! the host's, in 10 kHz ticks from a chosen start), Euler angles, rate of turn and StatusWord.
//! The test can stall the stream (samples made and queued, then sent at once or at a slow
//! line's pace), repeat a packet, skip counter values, clear the filter-valid bit and stop the
//! sample clock. Every sample made is recorded with the host time it was taken.
#![allow(dead_code)]

use std::collections::VecDeque;
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use uvms_hil::xsens::frame::FrameBuf;
use uvms_hil::xsens::mtdata2::{status, xdi, MtData2Writer};
use uvms_hil::xsens::Decoder;

pub use crate::devices_support::Pty;
use crate::devices_support::{answer_imu_commands, wait_readable, write_fd, Fake, ImuCommands};

/// One sample the fake made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Made {
    /// Its PacketCounter.
    pub counter: u16,
    /// Its SampleTimeFine.
    pub sample_time: u32,
    /// When it was taken, on the host clock.
    pub taken: Instant,
    /// Its StatusWord's Filter Valid bit.
    pub filter_valid: bool,
}

/// How the samples held by a stall leave when it ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Release {
    /// In one write.
    AtOnce,
    /// One packet every so often, oldest first, the new samples queued behind them: a line
    /// slower than the burst.
    Paced(Duration),
}

/// The fake's state, shared with the test.
#[derive(Debug)]
pub struct ImuState {
    /// In measurement state (streaming).
    pub measuring: bool,
    /// SampleTimeFine in every packet.
    pub send_sample_time: bool,
    /// StatusWord in every packet.
    pub send_status: bool,
    /// The Filter Valid bit of the samples made.
    pub filter_valid: bool,
    /// The sample clock stands still (the samples keep the last SampleTimeFine); when it runs
    /// again it goes on from there, as the twin's plant clock does in lock-step.
    pub clock_held: bool,
    /// Samples are made and queued, not sent.
    pub stalled: bool,
    /// How the queue leaves.
    pub release: Release,
    /// The next this many packets go out twice.
    pub repeat_next: u32,
    /// The next this many counter values are used up without a packet.
    pub skip_next: u16,
    /// The output configuration received.
    pub config: Vec<(u16, u16)>,
    /// Every message id received.
    pub received: Vec<u8>,
    /// Every sample made, in order.
    pub made: Vec<Made>,
    /// Every packet written: the index of its sample in `made`, and when.
    pub written: Vec<(usize, Instant)>,
}

impl ImuState {
    /// The latest sample made with `counter`.
    pub fn made_with(&self, counter: u16) -> Option<Made> {
        self.made
            .iter()
            .rev()
            .find(|m| m.counter == counter)
            .copied()
    }

    /// The index in `made` of the newest sample written before `t`.
    pub fn newest_written_before(&self, t: Instant) -> Option<usize> {
        self.written.iter().filter(|w| w.1 <= t).map(|w| w.0).max()
    }
}

/// The counter's first value: it wraps a few samples in.
pub const FIRST_COUNTER: u16 = u16::MAX - 5;
/// SampleTimeFine at the fake's start: it wraps 0.3 s in.
pub const FIRST_SAMPLE_TIME: u32 = u32::MAX - 3_000;

/// A fake MTi on a pty, making a sample every `period` in its own thread.
pub type FakeImu = Fake<ImuState>;

impl FakeImu {
    /// Streaming at once, every `period`, every stamp sent, the filter valid.
    pub fn start(period: Duration) -> FakeImu {
        let state = ImuState {
            measuring: true,
            send_sample_time: true,
            send_status: true,
            filter_valid: true,
            clock_held: false,
            stalled: false,
            release: Release::AtOnce,
            repeat_next: 0,
            skip_next: 0,
            config: Vec::new(),
            received: Vec::new(),
            made: Vec::new(),
            written: Vec::new(),
        };
        Fake::spawn(state, move |pty, state, stop| {
            imu_thread(pty, state, stop, period)
        })
    }

    /// Changes the state.
    pub fn set(&self, f: impl FnOnce(&mut ImuState)) {
        f(&mut self.state.lock().unwrap());
    }

    /// A look at the state.
    pub fn get<T>(&self, f: impl FnOnce(&ImuState) -> T) -> T {
        f(&self.state.lock().unwrap())
    }
}

fn packet(m: &Made, st: &ImuState) -> FrameBuf {
    let mut w = MtData2Writer::new();
    w.u16(xdi::PACKET_COUNTER, m.counter).unwrap();
    if st.send_sample_time {
        w.u32(xdi::SAMPLE_TIME_FINE, m.sample_time).unwrap();
    }
    // ENU Euler angles: the Xsens pitch is nose-down positive; the project pitch 0.05 rad
    w.euler_deg(xdi::EULER_ANGLES, 0.0, -0.05f64.to_degrees(), 0.0)
        .unwrap();
    // upright mounting: starboard is −y; the project pitch rate −0.01 rad/s
    w.reals(xdi::RATE_OF_TURN, &[0.0, 0.01, 0.0]).unwrap();
    if st.send_status {
        let valid = if m.filter_valid {
            status::FILTER_VALID
        } else {
            0
        };
        w.u32(xdi::STATUS_WORD, status::SELF_TEST | valid).unwrap();
    }
    w.frame().unwrap()
}

impl ImuCommands for ImuState {
    fn commands(&mut self) -> (&mut Vec<u8>, &mut bool, &mut Vec<(u16, u16)>) {
        (&mut self.received, &mut self.measuring, &mut self.config)
    }
}

fn imu_thread(pty: &Pty, state: &Mutex<ImuState>, stop: &AtomicBool, period: Duration) {
    let fd = pty.master.as_raw_fd();
    let mut dec = Decoder::new();
    let mut buf = [0u8; 1024];
    let t0 = Instant::now();
    let mut next = t0;
    let mut counter = FIRST_COUNTER.wrapping_sub(1);
    // the sample clock's time stood still so far, and since when it stands
    let mut paused = Duration::ZERO;
    let mut held_since: Option<Instant> = None;
    let mut queue: VecDeque<usize> = VecDeque::new();
    let mut next_paced = t0;
    while !stop.load(Ordering::Relaxed) {
        if wait_readable(fd, 1) {
            answer_imu_commands(fd, &mut dec, &mut buf, state);
        }
        let now = Instant::now();
        let mut st = state.lock().unwrap();
        if now >= next {
            next += period;
            if st.measuring {
                counter = counter.wrapping_add(1).wrapping_add(st.skip_next);
                st.skip_next = 0;
                let taken = Instant::now();
                match (st.clock_held, held_since) {
                    (true, None) => held_since = Some(taken),
                    (false, Some(h)) => {
                        paused += taken - h;
                        held_since = None;
                    }
                    _ => {}
                }
                let clock = held_since.unwrap_or(taken) - t0 - paused;
                let ticks = (clock.as_nanos() / 100_000) as u32;
                let m = Made {
                    counter,
                    sample_time: FIRST_SAMPLE_TIME.wrapping_add(ticks),
                    taken,
                    filter_valid: st.filter_valid,
                };
                st.made.push(m);
                queue.push_back(st.made.len() - 1);
            }
        }
        if st.stalled {
            continue;
        }
        let mut out = Vec::new();
        let mut sent = Vec::new();
        match st.release {
            Release::AtOnce => sent.extend(queue.drain(..)),
            Release::Paced(d) => {
                if now >= next_paced {
                    if let Some(i) = queue.pop_front() {
                        sent.push(i);
                        next_paced = now + d;
                    }
                }
            }
        }
        for &i in &sent {
            let copies = if st.repeat_next > 0 {
                st.repeat_next -= 1;
                2
            } else {
                1
            };
            let frame = packet(&st.made[i], &st);
            for _ in 0..copies {
                out.extend_from_slice(frame.as_bytes());
            }
        }
        if out.is_empty() {
            continue;
        }
        drop(st);
        write_fd(fd, &out);
        let at = Instant::now();
        let mut st = state.lock().unwrap();
        st.written.extend(sent.iter().map(|&i| (i, at)));
    }
}
