//! A fake Xsens MTi on a pseudo-terminal for the IMU freshness tests: it answers the
//! configuration messages and streams MTData2 with PacketCounter, SampleTimeFine (its clock is
//! the host's, in 10 kHz ticks from a chosen start), Euler angles, rate of turn and StatusWord.
//! The test can stall the stream (samples made and queued, then sent at once or at a slow
//! line's pace), repeat a packet, skip counter values, clear the filter-valid bit and stop the
//! sample clock. Every sample made is recorded with the host time it was taken.
#![allow(dead_code)]

use std::collections::VecDeque;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use uvms_hil::xsens::frame::FrameBuf;
use uvms_hil::xsens::messages::{self, mid};
use uvms_hil::xsens::mtdata2::{status, xdi, MtData2Writer};
use uvms_hil::xsens::Decoder;

/// A pseudo-terminal: the master end for the fake, the slave's path for the runner.
pub struct Pty {
    /// The master end.
    pub master: OwnedFd,
    /// Held open so that the master never sees a hang-up between the runner's opens.
    slave: OwnedFd,
    /// The slave's path (`/dev/pts/N`).
    pub path: PathBuf,
}

impl Pty {
    /// openpty(3), the slave in raw mode.
    pub fn open() -> Pty {
        let mut master: libc::c_int = -1;
        let mut slave: libc::c_int = -1;
        // SAFETY: openpty writes two descriptors into the ints we own; the name, termios and
        // winsize pointers may be NULL.
        let r = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(r, 0, "openpty: {}", io::Error::last_os_error());
        // SAFETY: both descriptors were just returned by openpty and are owned by nobody else.
        let (master, slave) =
            unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: ptsname_r writes a NUL-terminated name into the buffer of the given length.
        let r = unsafe { libc::ptsname_r(master.as_raw_fd(), name.as_mut_ptr(), name.len()) };
        assert_eq!(r, 0, "ptsname_r");
        // SAFETY: ptsname_r succeeded, so `name` holds a NUL-terminated string.
        let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        // SAFETY: a zeroed termios is a valid out-parameter; tcgetattr fills it, cfmakeraw and
        // tcsetattr read and change the struct we own, for the descriptor we own.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            assert_eq!(libc::tcgetattr(slave.as_raw_fd(), &mut t), 0);
            libc::cfmakeraw(&mut t);
            assert_eq!(libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t), 0);
        }
        Pty {
            master,
            slave,
            path: PathBuf::from(path),
        }
    }
}

fn wait_readable(fd: RawFd, ms: i32) -> bool {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: poll reads and writes the one pollfd we own.
    let r = unsafe { libc::poll(&mut p, 1, ms) };
    r > 0 && p.revents & libc::POLLIN != 0
}

fn read_fd(fd: RawFd, buf: &mut [u8]) -> usize {
    // SAFETY: read writes at most buf.len() bytes into the buffer we own.
    let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
    if n > 0 {
        n as usize
    } else {
        0
    }
}

fn write_fd(fd: RawFd, mut bytes: &[u8]) {
    while !bytes.is_empty() {
        // SAFETY: write reads at most bytes.len() bytes from the slice.
        let n = unsafe { libc::write(fd, bytes.as_ptr().cast(), bytes.len()) };
        if n <= 0 {
            return;
        }
        bytes = &bytes[n as usize..];
    }
}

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
pub struct FakeImu {
    /// The pty.
    pub pty: Arc<Pty>,
    /// The shared state.
    pub state: Arc<Mutex<ImuState>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl FakeImu {
    /// Streaming at once, every `period`, every stamp sent, the filter valid.
    pub fn start(period: Duration) -> FakeImu {
        let pty = Arc::new(Pty::open());
        let state = Arc::new(Mutex::new(ImuState {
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
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (pty, state, stop) = (pty.clone(), state.clone(), stop.clone());
            std::thread::spawn(move || imu_thread(&pty, &state, &stop, period))
        };
        FakeImu {
            pty,
            state,
            stop,
            thread: Some(thread),
        }
    }

    /// The slave's path.
    pub fn path(&self) -> &Path {
        &self.pty.path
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

impl Drop for FakeImu {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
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

fn answer(fd: RawFd, dec: &mut Decoder, buf: &mut [u8], state: &Mutex<ImuState>) {
    let n = read_fd(fd, buf);
    let mut replies: Vec<FrameBuf> = Vec::new();
    dec.feed(&buf[..n], |f| {
        let mut st = state.lock().unwrap();
        st.received.push(f.mid);
        match f.mid {
            mid::GO_TO_CONFIG => {
                st.measuring = false;
                replies.push(messages::ack(mid::GO_TO_CONFIG));
            }
            mid::SET_OUTPUT_CONFIGURATION if !f.payload.is_empty() => {
                st.config = f
                    .payload
                    .chunks_exact(4)
                    .map(|c| {
                        (
                            u16::from_be_bytes([c[0], c[1]]),
                            u16::from_be_bytes([c[2], c[3]]),
                        )
                    })
                    .collect();
                replies.push(FrameBuf::new(mid::OUTPUT_CONFIGURATION, f.payload).unwrap());
            }
            mid::GO_TO_MEASUREMENT => {
                st.measuring = true;
                replies.push(messages::ack(mid::GO_TO_MEASUREMENT));
            }
            _ => {}
        }
    });
    for r in &replies {
        write_fd(fd, r.as_bytes());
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
            answer(fd, &mut dec, &mut buf, state);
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
