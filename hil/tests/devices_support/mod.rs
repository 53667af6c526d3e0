//! Shared helpers of the devices_* integration tests: pseudo-terminals (openpty), a fake
//! Dynamixel bus and a fake Xsens IMU answering on them (threads written with the crate's own
//! codecs, logging every packet they receive), configurations for them, and where the FMUs are.
#![allow(dead_code)]

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use uvms_hil::config::Config;
use uvms_hil::devices::Report;
use uvms_hil::dynamixel::decoder::StreamDecoder;
use uvms_hil::dynamixel::{fast_sync, packet, Instruction};
use uvms_hil::xsens::frame::FrameBuf;
use uvms_hil::xsens::messages::{self, mid};
use uvms_hil::xsens::mtdata2::{xdi, MtData2Writer};
use uvms_hil::xsens::Decoder;

/// The repository root (hil/..).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("hil/ has a parent")
        .to_path_buf()
}

/// `target/fmu/<file>` in the target directory this test was built in, or the workspace's;
/// panics with what to run when missing.
pub fn project_fmu(file: &str) -> PathBuf {
    find_fmu(file).unwrap_or_else(|| {
        panic!("{file} not found in the target directories' fmu/: run `cargo xtask fmu` first")
    })
}

/// `target/fmu/<file>`, if there is one.
pub fn find_fmu(file: &str) -> Option<PathBuf> {
    let mut dirs = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        if let Some(d) = exe.ancestors().find(|a| a.join("CACHEDIR.TAG").is_file()) {
            dirs.push(d.to_path_buf());
        }
    }
    if let Some(d) = std::env::var_os("CARGO_TARGET_DIR") {
        let d = PathBuf::from(d);
        dirs.push(if d.is_absolute() {
            d
        } else {
            workspace_root().join(d)
        });
    }
    dirs.push(workspace_root().join("target"));
    dirs.into_iter()
        .map(|d| d.join("fmu").join(file))
        .find(|p| p.is_file())
}

/// The controller FMU built by `cargo xtask fmu`.
pub fn controller_fmu() -> PathBuf {
    project_fmu("UvmsZmpController.fmu")
}

/// A pseudo-terminal: the master end for the fake device, the slave's path for the runner.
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

    /// The tty's name (`N` of `/dev/pts/N`), as sysfs would name its device.
    pub fn tty_name(&self) -> String {
        self.path
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned()
    }
}

/// (shared with the other test support modules)
pub fn wait_readable(fd: RawFd, ms: i32) -> bool {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: poll reads and writes the one pollfd we own.
    let r = unsafe { libc::poll(&mut p, 1, ms) };
    r > 0 && p.revents & libc::POLLIN != 0
}

/// (shared with the other test support modules)
pub fn read_fd(fd: RawFd, buf: &mut [u8]) -> usize {
    // SAFETY: read writes at most buf.len() bytes into the buffer we own.
    let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
    if n > 0 {
        n as usize
    } else {
        0
    }
}

/// (shared with the other test support modules)
pub fn write_fd(fd: RawFd, mut bytes: &[u8]) {
    while !bytes.is_empty() {
        // SAFETY: write reads at most bytes.len() bytes from the slice.
        let n = unsafe { libc::write(fd, bytes.as_ptr().cast(), bytes.len()) };
        if n <= 0 {
            return;
        }
        bytes = &bytes[n as usize..];
    }
}

/// What the fake bus received.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// Ping of an ID.
    Ping(u8),
    /// Read.
    Read {
        /// The servo.
        id: u8,
        /// Address.
        addr: u16,
        /// Length.
        len: u16,
    },
    /// Write.
    Write {
        /// The servo.
        id: u8,
        /// Address.
        addr: u16,
        /// Data.
        data: Vec<u8>,
    },
    /// Sync Read or Fast Sync Read.
    SyncRead {
        /// Fast Sync Read.
        fast: bool,
        /// Address.
        addr: u16,
        /// Bytes per servo.
        len: u16,
        /// IDs.
        ids: Vec<u8>,
    },
    /// Sync Write.
    SyncWrite {
        /// Address.
        addr: u16,
        /// (id, value) for 4-byte items, (id, byte) widened for 1-byte ones.
        entries: Vec<(u8, i64)>,
    },
    /// Anything else (instruction byte).
    Other(u8),
}

impl Event {
    /// A Sync Write of Goal Position.
    pub fn is_goal_write(&self) -> bool {
        matches!(self, Event::SyncWrite { addr: 116, .. })
    }

    /// A Write of Torque Enable = 1 (or a Sync Write of it).
    pub fn is_torque_on(&self) -> bool {
        match self {
            Event::Write { addr: 64, data, .. } => data.first() == Some(&1),
            Event::SyncWrite { addr: 64, entries } => entries.iter().any(|e| e.1 == 1),
            _ => false,
        }
    }

    /// A Write of Torque Enable = 0 (or a Sync Write of it).
    pub fn is_torque_off(&self) -> bool {
        match self {
            Event::Write { addr: 64, data, .. } => data.first() == Some(&0),
            Event::SyncWrite { addr: 64, entries } => entries.iter().any(|e| e.1 == 0),
            _ => false,
        }
    }
}

/// One fake X-series servo: its control table.
#[derive(Clone, Debug)]
pub struct FakeServo {
    /// The ID.
    pub id: u8,
    /// The control table (addresses 0..256).
    pub table: [u8; 256],
}

impl FakeServo {
    /// An XM430-W350 (1020), firmware 46, position mode, Return Delay Time 250, at `ticks`.
    pub fn new(id: u8, ticks: i32) -> FakeServo {
        let mut s = FakeServo {
            id,
            table: [0; 256],
        };
        s.table[0..2].copy_from_slice(&1020u16.to_le_bytes());
        s.table[6] = 46;
        s.table[7] = id;
        s.table[8] = 3;
        s.table[9] = 250;
        s.table[11] = 3;
        s.table[48..52].copy_from_slice(&4095i32.to_le_bytes());
        s.table[52..56].copy_from_slice(&0i32.to_le_bytes());
        s.table[68] = 2;
        s.set_i32(116, ticks);
        s.set_i32(132, ticks);
        s
    }

    fn set_i32(&mut self, addr: usize, v: i32) {
        self.table[addr..addr + 4].copy_from_slice(&v.to_le_bytes());
    }

    /// Present Position.
    pub fn present(&self) -> i32 {
        i32::from_le_bytes(self.table[132..136].try_into().unwrap())
    }

    /// Present Velocity (128, 0.229 rpm units) and Present Current (126, raw units).
    pub fn set_velocity_current(&mut self, velocity: i32, current: i16) {
        self.set_i32(128, velocity);
        self.table[126..128].copy_from_slice(&current.to_le_bytes());
    }

    /// `len` bytes from `addr`, Indirect Data (224..252) read through its Indirect Address
    /// (168..224), as on the real servo.
    pub fn read_bytes(&self, addr: usize, len: usize) -> Vec<u8> {
        (addr..addr + len)
            .map(|a| match Self::indirect_target(&self.table, a) {
                Some(t) => self.table[t],
                None => self.table[a],
            })
            .collect()
    }

    fn indirect_target(table: &[u8; 256], a: usize) -> Option<usize> {
        if (224..252).contains(&a) {
            let k = a - 224;
            let t = usize::from(u16::from_le_bytes([table[168 + 2 * k], table[169 + 2 * k]]));
            // an unmapped entry (0) reads as itself
            (t != 0 && t < 256).then_some(t)
        } else {
            None
        }
    }

    /// Realtime Tick (120): the wall clock's milliseconds since the fake started, modulo 32768.
    fn tick(&mut self) {
        let ms = (T0.get_or_init(Instant::now).elapsed().as_millis() % 32768) as u16;
        self.table[120..122].copy_from_slice(&ms.to_le_bytes());
    }

    fn error_byte(&self, error: u8) -> u8 {
        error | if self.table[70] != 0 { 0x80 } else { 0 }
    }

    fn write(&mut self, addr: u16, data: &[u8]) -> u8 {
        let a = usize::from(addr);
        if a + data.len() > 256 {
            return 7;
        }
        if a < 64 && self.table[64] != 0 {
            return 7; // EEPROM with torque on
        }
        if a == 64 && data.first() == Some(&1) && self.table[70] != 0 {
            return 1; // torque cannot come on with a hardware error latched
        }
        for (k, &b) in data.iter().enumerate() {
            let t = Self::indirect_target(&self.table, a + k).unwrap_or(a + k);
            self.table[t] = b;
        }
        if self.table[64] != 0 {
            let goal = i32::from_le_bytes(self.table[116..120].try_into().unwrap());
            self.set_i32(132, goal);
        }
        0
    }
}

static T0: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();

/// The fake bus' state, shared with the test.
#[derive(Debug, Default)]
pub struct BusState {
    /// The servos.
    pub servos: Vec<FakeServo>,
    /// Every packet received, in order.
    pub log: Vec<Event>,
    /// IDs that do not answer Sync Reads.
    pub silent: Vec<u8>,
    /// IDs whose Sync Read replies carry a bad CRC.
    pub corrupt: Vec<u8>,
    /// One servo whose next (plain) Sync Read reply comes this long after the others' (once):
    /// after the runner's timeout, a reply that must not pass for the next cycle's.
    pub late_once: Option<(u8, Duration)>,
}

impl BusState {
    /// The servo with `id`.
    pub fn servo(&mut self, id: u8) -> &mut FakeServo {
        self.servos.iter_mut().find(|s| s.id == id).unwrap()
    }

    /// Raises Hardware Error Status bits on `id` (torque off, as Shutdown does).
    pub fn hardware_error(&mut self, id: u8, bits: u8) {
        let s = self.servo(id);
        s.table[70] = bits;
        s.table[64] = 0;
    }
}

/// A fake device on a pty: its state shared with the test, and the thread that plays it,
/// stopped and joined when the fake is dropped.
pub struct Fake<S> {
    /// The pty.
    pub pty: Arc<Pty>,
    /// The shared state.
    pub state: Arc<Mutex<S>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl<S: Send + 'static> Fake<S> {
    /// Starts `play` in its own thread on a new pty, with `state`; `play` returns once the
    /// flag it is given is set.
    pub fn spawn(
        state: S,
        play: impl FnOnce(&Pty, &Mutex<S>, &AtomicBool) + Send + 'static,
    ) -> Fake<S> {
        let pty = Arc::new(Pty::open());
        let state = Arc::new(Mutex::new(state));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (pty, state, stop) = (pty.clone(), state.clone(), stop.clone());
            std::thread::spawn(move || play(&pty, &state, &stop))
        };
        Fake {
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
}

impl<S> Drop for Fake<S> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A fake Dynamixel bus on a pty, answering in its own thread.
pub type FakeBus = Fake<BusState>;

impl FakeBus {
    /// Servos `ids`, all at `ticks`.
    pub fn start(ids: &[u8], ticks: i32) -> FakeBus {
        let state = BusState {
            servos: ids.iter().map(|&id| FakeServo::new(id, ticks)).collect(),
            ..BusState::default()
        };
        Fake::spawn(state, bus_thread)
    }

    /// Whether every servo's control table satisfies `f`.
    pub fn every_servo(&self, f: impl Fn(&FakeServo) -> bool) -> bool {
        self.state.lock().unwrap().servos.iter().all(f)
    }

    /// A copy of the packets received so far, after `settle` for those in flight.
    pub fn log_after(&self, settle: Duration) -> Vec<Event> {
        std::thread::sleep(settle);
        self.state.lock().unwrap().log.clone()
    }

    /// Every Goal Position written by Sync Write so far, per entry.
    pub fn goals(&self) -> Vec<(u8, i64)> {
        self.state
            .lock()
            .unwrap()
            .log
            .iter()
            .filter_map(|e| match e {
                Event::SyncWrite { addr: 116, entries } => Some(entries.clone()),
                _ => None,
            })
            .flatten()
            .collect()
    }
}

fn bus_thread(pty: &Pty, state: &Mutex<BusState>, stop: &AtomicBool) {
    let fd = pty.master.as_raw_fd();
    let mut dec = StreamDecoder::<4096>::new();
    let mut buf = [0u8; 1024];
    let mut out = Vec::new();
    let mut deferred = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        if !wait_readable(fd, 2) {
            continue;
        }
        let n = read_fd(fd, &mut buf);
        if n == 0 {
            std::thread::sleep(Duration::from_millis(1));
            continue;
        }
        out.clear();
        deferred.clear();
        let mut delay = Duration::ZERO;
        dec.feed(&buf[..n], |item| {
            if let Ok(p) = item {
                let mut st = state.lock().unwrap();
                let start = out.len();
                handle(&mut st, p.id, p.instruction, p.params, &mut out);
                // the late servo's Sync Read reply, moved from `out` to after a pause
                if let Some((id, d)) = st.late_once {
                    if p.instruction == Instruction::SyncRead.code() {
                        if let Some((at, end)) = reply_of(&out[start..], id) {
                            deferred.extend(out.drain(start + at..start + end));
                            delay = d;
                            st.late_once = None;
                        }
                    }
                }
            }
        });
        if !out.is_empty() {
            write_fd(fd, &out);
        }
        if !deferred.is_empty() {
            std::thread::sleep(delay);
            write_fd(fd, &deferred);
        }
    }
}

/// Where the status packet of `id` starts and ends in `out` (unstuffed status packets, as
/// `status_into` writes them: FF FF FD 00, id, length, 0x55, ...; length counts from 0x55 on).
fn reply_of(out: &[u8], id: u8) -> Option<(usize, usize)> {
    let mut at = 0;
    while at + 8 <= out.len() {
        let end = at + 7 + usize::from(u16::from_le_bytes([out[at + 5], out[at + 6]]));
        if out[at + 4] == id && out[at + 7] == 0x55 {
            return Some((at, end.min(out.len())));
        }
        at = end;
    }
    None
}

fn status_into(out: &mut Vec<u8>, id: u8, error: u8, params: &[u8], corrupt: bool) {
    let mut b = [0u8; 256];
    let n = packet::status(&mut b, id, error, params).unwrap();
    if corrupt {
        b[n - 1] ^= 0xFF;
    }
    out.extend_from_slice(&b[..n]);
}

fn handle(st: &mut BusState, id: u8, inst: u8, p: &[u8], out: &mut Vec<u8>) {
    let u16_at = |i: usize| u16::from_le_bytes([p[i], p[i + 1]]);
    for s in &mut st.servos {
        s.tick();
    }
    match Instruction::from_code(inst) {
        Some(Instruction::Ping) => {
            st.log.push(Event::Ping(id));
            if let Some(s) = st.servos.iter().find(|s| s.id == id) {
                let e = s.error_byte(0);
                let t = s.table;
                status_into(out, id, e, &[t[0], t[1], t[6]], false);
            }
        }
        Some(Instruction::Read) => {
            let (addr, len) = (u16_at(0), u16_at(2));
            st.log.push(Event::Read { id, addr, len });
            if let Some(s) = st.servos.iter().find(|s| s.id == id) {
                let (a, l) = (usize::from(addr), usize::from(len));
                if a + l <= 256 {
                    let e = s.error_byte(0);
                    let data = s.read_bytes(a, l);
                    status_into(out, id, e, &data, false);
                } else {
                    status_into(out, id, s.error_byte(7), &[], false);
                }
            }
        }
        Some(Instruction::Write) => {
            let addr = u16_at(0);
            let data = p[2..].to_vec();
            st.log.push(Event::Write {
                id,
                addr,
                data: data.clone(),
            });
            if let Some(s) = st.servos.iter_mut().find(|s| s.id == id) {
                let err = s.write(addr, &data);
                let e = s.error_byte(err);
                if s.table[68] >= 2 {
                    status_into(out, id, e, &[], false);
                }
            }
        }
        Some(Instruction::SyncRead) | Some(Instruction::FastSyncRead) => {
            let fast = inst == Instruction::FastSyncRead.code();
            let (addr, len) = (u16_at(0), u16_at(2));
            let ids = p[4..].to_vec();
            st.log.push(Event::SyncRead {
                fast,
                addr,
                len,
                ids: ids.clone(),
            });
            let (a, l) = (usize::from(addr), usize::from(len));
            if fast {
                let mut blocks: Vec<(u8, u8, Vec<u8>)> = Vec::new();
                let mut cut = None;
                for (k, &i) in ids.iter().enumerate() {
                    if let Some(s) = st.servos.iter().find(|s| s.id == i) {
                        blocks.push((i, s.error_byte(0), s.read_bytes(a, l)));
                        if st.silent.contains(&i) && cut.is_none() {
                            cut = Some(k);
                        }
                    }
                }
                if blocks.is_empty() || cut == Some(0) {
                    return;
                }
                let refs: Vec<(u8, u8, &[u8])> =
                    blocks.iter().map(|(i, e, d)| (*i, *e, &d[..])).collect();
                let mut b = [0u8; 512];
                let mut n = fast_sync::encode_reply(&mut b, l, &refs).unwrap();
                if let Some(k) = cut {
                    // the combined reply stops where the silent servo's block would be
                    n = 8 + k * (l + 4);
                }
                if ids.iter().any(|i| st.corrupt.contains(i)) && cut.is_none() {
                    b[n - 1] ^= 0xFF;
                }
                out.extend_from_slice(&b[..n]);
            } else {
                for &i in &ids {
                    if st.silent.contains(&i) {
                        continue;
                    }
                    if let Some(s) = st.servos.iter().find(|s| s.id == i) {
                        let data = s.read_bytes(a, l);
                        let corrupt = st.corrupt.contains(&i);
                        status_into(out, i, s.error_byte(0), &data, corrupt);
                    }
                }
            }
        }
        Some(Instruction::SyncWrite) => {
            let (addr, len) = (u16_at(0), usize::from(u16_at(2)));
            let mut entries = Vec::new();
            for chunk in p[4..].chunks(len + 1) {
                if chunk.len() != len + 1 {
                    break;
                }
                let v = match len {
                    4 => i64::from(i32::from_le_bytes(chunk[1..5].try_into().unwrap())),
                    1 => i64::from(chunk[1]),
                    _ => 0,
                };
                entries.push((chunk[0], v));
                if let Some(s) = st.servos.iter_mut().find(|s| s.id == chunk[0]) {
                    s.write(addr, &chunk[1..]);
                }
            }
            st.log.push(Event::SyncWrite { addr, entries });
        }
        _ => st.log.push(Event::Other(inst)),
    }
}

/// The fake IMU's state.
#[derive(Debug)]
pub struct ImuState {
    /// In measurement state (streaming).
    pub measuring: bool,
    /// The stream stalls (the device still answers messages).
    pub stalled: bool,
    /// The project's pitch \[rad\] it reports (sent as ENU Euler angles, nose-down positive).
    pub pitch: f64,
    /// The body pitch rate \[rad/s\] (sent as −ω_y).
    pub pitch_rate: f64,
    /// The output configuration received.
    pub config: Vec<(u16, u16)>,
    /// Every message id received.
    pub received: Vec<u8>,
    /// MTData2 packets sent.
    pub sent: u64,
}

/// A fake Xsens MTi on a pty, streaming every `period` in its own thread.
pub type FakeImu = Fake<ImuState>;

impl FakeImu {
    /// Streaming at once, every `period`.
    pub fn start(period: Duration) -> FakeImu {
        let state = ImuState {
            measuring: true,
            stalled: false,
            pitch: 0.05,
            pitch_rate: -0.01,
            config: Vec::new(),
            received: Vec::new(),
            sent: 0,
        };
        Fake::spawn(state, move |pty, state, stop| {
            imu_thread(pty, state, stop, period)
        })
    }
}

/// What a fake IMU's state records of the configuration messages it is sent: every message id
/// received, whether it is measuring (streaming), the output configuration received.
pub trait ImuCommands {
    /// The three, to update.
    fn commands(&mut self) -> (&mut Vec<u8>, &mut bool, &mut Vec<(u16, u16)>);
}

impl ImuCommands for ImuState {
    fn commands(&mut self) -> (&mut Vec<u8>, &mut bool, &mut Vec<(u16, u16)>) {
        (&mut self.received, &mut self.measuring, &mut self.config)
    }
}

/// Reads what is waiting on `fd` and answers GoToConfig, SetOutputConfiguration and
/// GoToMeasurement as an MTi does, recording them in `state`.
pub fn answer_imu_commands<S: ImuCommands>(
    fd: RawFd,
    dec: &mut Decoder,
    buf: &mut [u8],
    state: &Mutex<S>,
) {
    let n = read_fd(fd, buf);
    let mut replies: Vec<FrameBuf> = Vec::new();
    dec.feed(&buf[..n], |f| {
        let mut st = state.lock().unwrap();
        let (received, measuring, config) = st.commands();
        received.push(f.mid);
        match f.mid {
            mid::GO_TO_CONFIG => {
                *measuring = false;
                replies.push(messages::ack(mid::GO_TO_CONFIG));
            }
            mid::SET_OUTPUT_CONFIGURATION if !f.payload.is_empty() => {
                *config = f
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
                *measuring = true;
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
    let mut next = Instant::now();
    let mut counter: u16 = 0;
    while !stop.load(Ordering::Relaxed) {
        if wait_readable(fd, 1) {
            answer_imu_commands(fd, &mut dec, &mut buf, state);
        }
        if Instant::now() >= next {
            next += period;
            let (send, pitch, rate) = {
                let st = state.lock().unwrap();
                (st.measuring && !st.stalled, st.pitch, st.pitch_rate)
            };
            if send {
                counter = counter.wrapping_add(1);
                let mut w = MtData2Writer::new();
                w.u16(xdi::PACKET_COUNTER, counter).unwrap();
                // ENU Euler angles: the Xsens pitch is nose-down positive
                w.euler_deg(xdi::EULER_ANGLES, 0.0, -pitch.to_degrees(), 0.0)
                    .unwrap();
                // upright mounting: starboard is −y
                w.reals(xdi::RATE_OF_TURN, &[0.0, -rate, 0.0]).unwrap();
                write_fd(fd, w.frame().unwrap().as_bytes());
                state.lock().unwrap().sent += 1;
            }
        }
    }
}

/// Settings of a test configuration.
#[derive(Clone, Debug)]
pub struct Setup {
    /// servos.read.
    pub read: &'static str,
    /// servos.max_missed.
    pub max_missed: u32,
    /// servos.max_crc_errors.
    pub max_crc_errors: u32,
    /// servos.crc_window.
    pub crc_window: u32,
    /// servos.timeout_ms.
    pub timeout_ms: f64,
    /// servos.latency_timer.
    pub latency: &'static str,
    /// loop.rate_hz.
    pub rate_hz: f64,
    /// imu.setup.
    pub imu_setup: &'static str,
    /// imu.max_age_ms.
    pub max_age_ms: f64,
    /// safety.on_fault.
    pub on_fault: &'static str,
    /// servos.return_delay_time (TOML text).
    pub return_delay: &'static str,
    /// Joint offsets.
    pub offsets: [i64; 3],
    /// Joint directions.
    pub directions: [i64; 3],
    /// servos.present (TOML text).
    pub present: &'static str,
    /// servos.current_unit_ma.
    pub current_unit_ma: f64,
}

impl Default for Setup {
    fn default() -> Self {
        Setup {
            read: "sync",
            max_missed: 3,
            max_crc_errors: 5,
            crc_window: 100,
            // generous: the fakes are ordinary threads on what may be a loaded two-core machine
            timeout_ms: 45.0,
            latency: "refuse",
            rate_hz: 20.0,
            imu_setup: "configure",
            max_age_ms: 200.0,
            on_fault: "hold",
            return_delay: "0",
            offsets: [2048; 3],
            directions: [1; 3],
            present: r#"["position"]"#,
            current_unit_ma: 2.69,
        }
    }
}

/// The joints' limits of the test configurations.
pub const LIMITS: [(f64, f64); 3] = [(-1.5, 1.5), (-2.5, 2.5), (-2.5, 2.5)];

impl Setup {
    /// The TOML text for ports `bus` and `imu` and the sysfs tree `sysfs`.
    pub fn toml(&self, bus: &Path, imu: &Path, sysfs: &Path) -> String {
        let mut t = format!(
            r#"
[controller]
fmu = "{fmu}"
[controller.parameters]
mode = 1

[loop]
rate_hz = {rate}
fifo_priority = 0

[safety]
on_fault = "{on_fault}"
hold_s = 0.2
"#,
            fmu = find_fmu("UvmsZmpController.fmu")
                .unwrap_or_else(|| workspace_root().join("target/fmu/UvmsZmpController.fmu"))
                .display(),
            rate = self.rate_hz,
            on_fault = self.on_fault,
        );
        for (lo, hi) in LIMITS {
            t += &format!("[[joints]]\nmin = {lo:?}\nmax = {hi:?}\n");
        }
        t += &format!(
            r#"
[servos]
port = "{bus}"
baud = 1000000
read = "{read}"
return_delay_time = {rdt}
latency_timer = "{latency}"
sysfs_root = "{sysfs}"
timeout_ms = {timeout}
max_missed = {missed}
max_crc_errors = {crc}
crc_window = {window}
present = {present}
current_unit_ma = {unit:?}
"#,
            bus = bus.display(),
            read = self.read,
            rdt = self.return_delay,
            latency = self.latency,
            sysfs = sysfs.display(),
            timeout = self.timeout_ms,
            missed = self.max_missed,
            crc = self.max_crc_errors,
            window = self.crc_window,
            present = self.present,
            unit = self.current_unit_ma,
        );
        for i in 0..3 {
            t += &format!(
                "[[servos.joint]]\nid = {}\noffset_ticks = {}\ndirection = {}\n",
                i + 1,
                self.offsets[i],
                self.directions[i]
            );
        }
        t += &format!(
            r#"
[imu]
port = "{imu}"
setup = "{setup}"
output_hz = 100
max_age_ms = {age}
startup_timeout_ms = 2000
sysfs_root = "{sysfs}"
"#,
            imu = imu.display(),
            setup = self.imu_setup,
            age = self.max_age_ms,
            sysfs = sysfs.display(),
        );
        t
    }

    /// The configuration for the fakes.
    pub fn config(&self, bus: &Path, imu: &Path, sysfs: &Path) -> Config {
        let text = self.toml(bus, imu, sysfs);
        Config::from_toml(&text, Path::new("test.toml"), sysfs)
            .unwrap_or_else(|e| panic!("{e}\n{text}"))
    }
}

/// A report that keeps the lines.
pub fn capture() -> (Report, Arc<Mutex<Vec<String>>>) {
    let lines = Arc::new(Mutex::new(Vec::new()));
    let l = lines.clone();
    (
        Box::new(move |line: &str| l.lock().unwrap().push(line.to_string())),
        lines,
    )
}

/// A fake bus with servos 1, 2, 3 at 2048 ticks, a fake IMU streaming every 5 ms, and an
/// empty sysfs tree.
pub struct Rig {
    /// The bus.
    pub bus: FakeBus,
    /// The IMU.
    pub imu: FakeImu,
    /// The sysfs tree (empty: not USB).
    pub sysfs: tempfile::TempDir,
}

impl Rig {
    /// The fakes.
    pub fn new() -> Rig {
        Rig {
            bus: FakeBus::start(&[1, 2, 3], 2048),
            imu: FakeImu::start(Duration::from_millis(5)),
            sysfs: tempfile::tempdir().unwrap(),
        }
    }

    /// The configuration with `setup`.
    pub fn config(&self, setup: &Setup) -> Config {
        setup.config(self.bus.path(), self.imu.path(), self.sysfs.path())
    }

    /// Writes `<sysfs>/bus/usb-serial/devices/<pty>/latency_timer` for the bus' pty.
    pub fn latency_file(&self, value: &str) -> PathBuf {
        let d = self
            .sysfs
            .path()
            .join("bus/usb-serial/devices")
            .join(self.bus.pty.tty_name());
        std::fs::create_dir_all(&d).unwrap();
        let f = d.join("latency_timer");
        std::fs::write(&f, value).unwrap();
        f
    }
}

impl Default for Rig {
    fn default() -> Self {
        Self::new()
    }
}
