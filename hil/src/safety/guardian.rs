//! The guardian: a second process, started before Torque Enable, that holds a duplicate of the
//! servo port and a page of memory shared with the runner, and switches the torque off when the
//! runner cannot: it died (SIGKILL, a crash the handlers did not catch: its end of a pipe
//! closes) or it stopped (SIGSTOP, a hang the stall watchdog could not act on: its heartbeat
//! stops for twice `safety.stall_ms`). Then it kills the runner, so that a stopped one cannot
//! resume sending goals, says what it did on standard error and exits.
//!
//! The loop's side is [`SharedState`]: atomics in the shared page, stored at the start and the
//! end of every phase of a cycle (no system call). The guardian ignores SIGINT, SIGTERM,
//! SIGHUP and SIGQUIT: a Ctrl-C reaches the whole process group, and the runner's orderly stop
//! is what must answer it.

use std::io;
use std::os::fd::RawFd;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use crate::config::OnFault;
use crate::io_meter::monotonic_ns;

/// Where the loop is (stored before each phase).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Phase {
    /// Start-up, not armed.
    Idle = 0,
    /// Between cycles, waiting for the deadline.
    Sleep = 1,
    /// Reading the devices.
    Read = 2,
    /// In the FMU's step.
    Step = 3,
    /// Writing the goals.
    Write = 4,
    /// Logging the cycle.
    Log = 5,
    /// The orderly stop is under way (not watched: it has its own bounds).
    Stopping = 6,
    /// The run is over: nothing to watch.
    Finished = 7,
}

impl Phase {
    fn from_u32(v: u32) -> Phase {
        match v {
            1 => Phase::Sleep,
            2 => Phase::Read,
            3 => Phase::Step,
            4 => Phase::Write,
            5 => Phase::Log,
            6 => Phase::Stopping,
            7 => Phase::Finished,
            _ => Phase::Idle,
        }
    }

    /// Where the loop is, for a message.
    pub fn describe(self) -> &'static str {
        match self {
            Phase::Idle => "starting up",
            Phase::Sleep => "waiting for its deadline",
            Phase::Read => "reading the devices",
            Phase::Step => "in the FMU's step",
            Phase::Write => "writing the goals",
            Phase::Log => "logging",
            Phase::Stopping => "stopping",
            Phase::Finished => "finished",
        }
    }
}

/// The page the loop and the guardian share.
#[repr(C)]
pub struct SharedState {
    magic: AtomicU64,
    phase: AtomicU32,
    _pad: AtomicU32,
    /// CLOCK_MONOTONIC when the current phase began \[ns\].
    since_ns: AtomicU64,
    /// Cycles completed.
    cycles: AtomicU64,
}

const MAGIC: u64 = 0x5556_4d53_4841_5244; // "UVMSHARD"

impl SharedState {
    /// The loop enters `phase` now.
    #[inline]
    pub fn enter(&self, phase: Phase) {
        self.enter_at(phase, monotonic_ns());
    }

    /// The loop enters `phase` at `now_ns` (CLOCK_MONOTONIC), a time it has just read.
    #[inline]
    pub fn enter_at(&self, phase: Phase, now_ns: u64) {
        self.since_ns.store(now_ns, Ordering::Relaxed);
        self.phase.store(phase as u32, Ordering::Release);
    }

    /// A cycle is complete.
    #[inline]
    pub fn cycle_done(&self, cycles: u64) {
        self.cycles.store(cycles, Ordering::Relaxed);
    }

    /// Whether the run is over.
    pub fn is_finished(&self) -> bool {
        Phase::from_u32(self.phase.load(Ordering::Acquire)) == Phase::Finished
    }

    /// The phase, how long it has lasted \[ns\] and the cycle, when a watched phase (a cycle's,
    /// or the wait between two) has lasted longer than `bound_ns`.
    pub fn stalled_for(&self, bound_ns: u64) -> Option<(Phase, u64, u64)> {
        let phase = Phase::from_u32(self.phase.load(Ordering::Acquire));
        if matches!(phase, Phase::Idle | Phase::Stopping | Phase::Finished) {
            return None;
        }
        let since = self.since_ns.load(Ordering::Relaxed);
        let ns = monotonic_ns().saturating_sub(since);
        (ns > bound_ns).then(|| (phase, ns, self.cycles.load(Ordering::Relaxed)))
    }

    fn phase(&self) -> Phase {
        Phase::from_u32(self.phase.load(Ordering::Acquire))
    }
}

/// The shared page, mapped from a memfd (the guardian maps the same file).
pub struct SharedPage {
    fd: RawFd,
    ptr: *mut SharedState,
}

// SAFETY: the page holds atomics only; every access goes through them.
unsafe impl Send for SharedPage {}
// SAFETY: as above.
unsafe impl Sync for SharedPage {}

impl SharedPage {
    /// A new page in a memfd.
    pub fn create() -> io::Result<SharedPage> {
        // SAFETY: memfd_create reads the NUL-terminated name.
        let fd = unsafe { libc::memfd_create(c"uvms-hil-guardian".as_ptr(), libc::MFD_CLOEXEC) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: ftruncate on the descriptor just created.
        if unsafe { libc::ftruncate(fd, 4096) } != 0 {
            let e = io::Error::last_os_error();
            // SAFETY: closing our own descriptor.
            unsafe { libc::close(fd) };
            return Err(e);
        }
        let page = Self::map(fd)?;
        page.get().magic.store(MAGIC, Ordering::Release);
        Ok(page)
    }

    /// Maps the page of `fd` (the guardian's side).
    pub fn map(fd: RawFd) -> io::Result<SharedPage> {
        // SAFETY: a shared mapping of 4096 bytes of a file at least that long; the result is
        // checked against MAP_FAILED.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                4096,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        Ok(SharedPage { fd, ptr: p.cast() })
    }

    /// The state in the page.
    pub fn get(&self) -> &SharedState {
        // SAFETY: the mapping is page-aligned, 4096 bytes (more than SharedState), zero-filled
        // by ftruncate (a valid value of every atomic), and lives as long as `self`.
        unsafe { &*self.ptr }
    }

    /// Leaks the page for the rest of the process (the stall watchdog and the signal paths
    /// read it until `_exit`).
    pub fn leak(self) -> &'static SharedState {
        let p = self.ptr;
        std::mem::forget(self);
        // SAFETY: the mapping is never unmapped after this.
        unsafe { &*p }
    }

    /// The memfd.
    pub fn fd(&self) -> RawFd {
        self.fd
    }
}

impl Drop for SharedPage {
    fn drop(&mut self) {
        // SAFETY: unmapping and closing what `create`/`map` made; nothing refers to it after.
        unsafe {
            libc::munmap(self.ptr.cast(), 4096);
            libc::close(self.fd);
        }
    }
}

/// What the guardian needs, passed on its command line.
#[derive(Clone, Debug)]
pub struct GuardianSpec {
    /// The stall bound \[ms\] (the guardian acts at twice it).
    pub stall_ms: f64,
    /// Torque off at once, or hold for `hold_s` first.
    pub on_death: OnFault,
    /// The hold's length \[s\].
    pub hold_s: f64,
    /// The torque-off packet.
    pub packet: Vec<u8>,
    /// The bus, for messages.
    pub label: String,
}

/// The runner's handle on its guardian.
pub struct Guardian {
    child: Child,
    pipe_w: RawFd,
}

fn cloexec(fd: RawFd, on: bool) -> io::Result<()> {
    // SAFETY: fcntl on a descriptor this process owns.
    let r = unsafe { libc::fcntl(fd, libc::F_SETFD, if on { libc::FD_CLOEXEC } else { 0 }) };
    if r != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Parses the guardian's `--packet` argument (two lower-case hex digits a byte).
pub fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

impl Guardian {
    /// Starts `uvms-hil guardian` (this executable) with the port `bus_fd`, the shared page and
    /// a pipe whose write end only this process holds.
    pub fn spawn(bus_fd: RawFd, page: &SharedPage, spec: &GuardianSpec) -> io::Result<Guardian> {
        let mut fds = [0 as libc::c_int; 2];
        // SAFETY: pipe2 writes two descriptors into `fds`.
        if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
            return Err(io::Error::last_os_error());
        }
        let (pipe_r, pipe_w) = (fds[0], fds[1]);
        // duplicates the child inherits (the originals stay close-on-exec)
        // SAFETY: dup of descriptors this process owns.
        let (bus, shm) = unsafe { (libc::dup(bus_fd), libc::dup(page.fd())) };
        let inherit = [bus, shm, pipe_r];
        for fd in inherit {
            if fd < 0 {
                return Err(io::Error::last_os_error());
            }
            cloexec(fd, false)?;
        }
        let exe = std::env::current_exe()?;
        let child = Command::new(exe)
            .arg("guardian")
            .arg(format!("--bus-fd={bus}"))
            .arg(format!("--state-fd={shm}"))
            .arg(format!("--pipe-fd={pipe_r}"))
            .arg(format!("--parent={}", std::process::id()))
            .arg(format!("--stall-ms={}", spec.stall_ms))
            .arg(format!(
                "--on-death={}",
                match spec.on_death {
                    OnFault::Hold => "hold",
                    OnFault::TorqueOff => "torque_off",
                }
            ))
            .arg(format!("--hold-s={}", spec.hold_s))
            .arg(format!("--packet={}", hex(&spec.packet)))
            .arg(format!("--label={}", spec.label))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn();
        // the parent's copies of what the child inherited
        for fd in inherit {
            // SAFETY: closing duplicates this process made above.
            unsafe { libc::close(fd) };
        }
        let child = child.inspect_err(|_| {
            // SAFETY: closing our write end.
            unsafe { libc::close(pipe_w) };
        })?;
        Ok(Guardian { child, pipe_w })
    }

    /// The guardian's pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The orderly end: the run is over (the page says so), then the pipe closed; waits for
    /// the guardian to exit (at most a second, then it is killed).
    pub fn finish(mut self, state: &SharedState) {
        state.enter(Phase::Finished);
        self.close_and_wait();
    }

    fn close_and_wait(&mut self) {
        if self.pipe_w >= 0 {
            // SAFETY: closing our write end once.
            unsafe { libc::close(self.pipe_w) };
            self.pipe_w = -1;
        }
        for _ in 0..100 {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Guardian {
    fn drop(&mut self) {
        // not finished: the guardian sees the pipe close while the phase is still a cycle's,
        // and acts
        self.close_and_wait();
    }
}

/// The arguments of `uvms-hil guardian`.
#[derive(Clone, Debug)]
pub struct GuardianArgs {
    /// The servo port.
    pub bus_fd: RawFd,
    /// The shared page.
    pub state_fd: RawFd,
    /// The pipe's read end.
    pub pipe_fd: RawFd,
    /// The runner.
    pub parent: i32,
    /// What to do.
    pub spec: GuardianSpec,
}

/// The guardian's main: watches until the run is over (exit 0) or the runner dies or stops
/// (the torque-off sent, the runner killed, exit 4).
pub fn run_guardian(a: &GuardianArgs) -> u8 {
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP, libc::SIGQUIT] {
        // SAFETY: setting a signal's disposition to SIG_IGN.
        unsafe { libc::signal(sig, libc::SIG_IGN) };
    }
    let page = match SharedPage::map(a.state_fd) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("uvms-hil guardian: cannot map the shared state: {e}");
            return super::emergency::EXIT_REFUSED;
        }
    };
    let state = page.get();
    if state.magic.load(Ordering::Acquire) != MAGIC {
        eprintln!("uvms-hil guardian: the shared state is not the runner's");
        return super::emergency::EXIT_REFUSED;
    }
    let bound_ns = (2.0 * a.spec.stall_ms * 1e6) as u64;
    let why = loop {
        let mut p = libc::pollfd {
            fd: a.pipe_fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: poll reads and writes the one pollfd on this stack frame.
        let r = unsafe { libc::poll(&mut p, 1, 5) };
        if r > 0 {
            // the write end closed: the runner ended, in order or not
            if state.is_finished() {
                return super::emergency::EXIT_OK;
            }
            break format!(
                "the runner (pid {}) died while {} (cycle {})",
                a.parent,
                state.phase().describe(),
                state.cycles.load(Ordering::Relaxed)
            );
        }
        if let Some((phase, ns, cycle)) = state.stalled_for(bound_ns) {
            break format!(
                "the runner (pid {}) has been {} for {:.0} ms in cycle {cycle} (stopped or hung; twice safety.stall_ms = {:.0} ms)",
                a.parent,
                phase.describe(),
                ns as f64 * 1e-6,
                2.0 * a.spec.stall_ms
            );
        }
    };
    // a stopped runner must not resume: kill it first
    // SAFETY: kill(2) with a pid and a signal number.
    unsafe { libc::kill(a.parent, libc::SIGKILL) };
    if a.spec.on_death == OnFault::Hold {
        eprintln!(
            "uvms-hil guardian: {why}; holding {} s (the servos' Bus Watchdog stops them), then torque off",
            a.spec.hold_s
        );
        std::thread::sleep(Duration::from_secs_f64(a.spec.hold_s));
    }
    // a packet cut short by the death may leave a servo mid-packet: three times, 5 ms apart
    for _ in 0..3 {
        super::emergency::write_fd(a.bus_fd, &a.spec.packet);
        std::thread::sleep(Duration::from_millis(5));
    }
    eprintln!(
        "uvms-hil guardian: {why}: the runner killed, the torque-off packet sent to {} (unconfirmed); exit 4",
        a.spec.label
    );
    super::emergency::EXIT_EMERGENCY
}
