//! The paths that stop the arm when the loop cannot: the torque-off packet encoded before the
//! motion starts, sent from a signal handler (a second SIGINT, SIGTERM, SIGHUP or SIGQUIT; a
//! fatal signal: SIGSEGV, SIGBUS, SIGILL, SIGFPE, SIGABRT) or from the stall watchdog thread (a
//! cycle that has not ended after `safety.stall_ms`, for example an FMU that never returns
//! from `fmi2DoStep`), and then `_exit` with [`EXIT_EMERGENCY`].
//!
//! A handler can reach only statics and do only async-signal-safe things: the packet and the
//! port's descriptor are set once before Torque Enable ([`arm`]); the handler does one
//! `write(2)` to the port, one to standard error, then `_exit(2)`.

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU32, AtomicU8, Ordering};
use std::sync::OnceLock;
use std::time::Duration;

use crate::config::OnFault;

use super::guardian::{Phase, SharedState};

/// Exit status: the run ended and its stop was carried out.
pub const EXIT_OK: u8 = 0;
/// Exit status: a fault after the motion was enabled; the safe stop was carried out.
pub const EXIT_FAULT: u8 = 1;
/// Exit status: a refusal before anything moved.
pub const EXIT_REFUSED: u8 = 2;
/// Exit status: the safe stop itself failed or was not confirmed (a torque-off without its
/// reply, a hold that could not be sent).
pub const EXIT_STOP_FAILED: u8 = 3;
/// Exit status: an emergency stop (a second signal, a fatal signal, a stalled cycle): the
/// torque-off packet was sent without confirmation, and the process ended at once.
pub const EXIT_EMERGENCY: u8 = 4;

/// The packet and where it goes, set once per process by [`arm`].
struct Armed {
    packet: [u8; 64],
    len: usize,
    label: [u8; 128],
    label_len: usize,
}

static ARMED: OnceLock<Armed> = OnceLock::new();
/// The servo port's descriptor (−1: none).
static FD: AtomicI32 = AtomicI32::new(-1);
/// 0: nothing moves yet; 1: torque off on an emergency; 2: hold (send nothing; the servos'
/// Bus Watchdog stops them and the guardian switches the torque off after the hold).
static ACTION: AtomicU8 = AtomicU8::new(0);
/// Set by the first SIGINT / SIGTERM / SIGHUP / SIGQUIT: the loop ends its cycle and stops in
/// order.
pub static STOP: AtomicBool = AtomicBool::new(false);
/// Set by the stall watchdog before a hold: the loop must send nothing more (it parks itself
/// before its next write; the watchdog ends the process).
pub static FROZEN: AtomicBool = AtomicBool::new(false);
/// The signal that set [`STOP`] (0: none).
pub static STOP_SIGNAL: AtomicU32 = AtomicU32::new(0);

/// Arms the emergency paths: `packet` (a Sync Write of Torque Enable = 0) goes to `fd` on an
/// emergency, if `on_death` is torque off. Call before Torque Enable, once.
pub fn arm(fd: i32, packet: &[u8], on_death: OnFault, label: &str) {
    let mut a = Armed {
        packet: [0; 64],
        len: packet.len().min(64),
        label: [0; 128],
        label_len: label.len().min(128),
    };
    a.packet[..a.len].copy_from_slice(&packet[..a.len]);
    a.label[..a.label_len].copy_from_slice(&label.as_bytes()[..a.label_len]);
    let _ = ARMED.set(a);
    FD.store(fd, Ordering::SeqCst);
    ACTION.store(
        match on_death {
            OnFault::TorqueOff => 1,
            OnFault::Hold => 2,
        },
        Ordering::SeqCst,
    );
}

/// Disarms them (after the orderly stop: the servos are stopped, nothing more to send).
pub fn disarm() {
    ACTION.store(0, Ordering::SeqCst);
}

/// Writes all of `bytes` to `fd`, async-signal-safe: on EAGAIN (the non-blocking port full) a
/// 200 µs wait and again, at most 1000 times (a stuck port must not hang the exit); other errors
/// end it.
pub(crate) fn write_fd(fd: i32, bytes: &[u8]) {
    let mut rest = bytes;
    let mut tries = 0;
    while !rest.is_empty() {
        // SAFETY: write(2) reads `rest`, a live slice, for its length; it is async-signal-safe.
        let r = unsafe { libc::write(fd, rest.as_ptr().cast(), rest.len()) };
        if r <= 0 {
            tries += 1;
            if r < 0
                && tries < 1000
                && std::io::Error::last_os_error().raw_os_error() == Some(libc::EAGAIN)
            {
                let ts = libc::timespec {
                    tv_sec: 0,
                    tv_nsec: 200_000,
                };
                // SAFETY: nanosleep reads `ts`; the remainder pointer may be NULL.
                unsafe { libc::nanosleep(&ts, std::ptr::null_mut()) };
                continue;
            }
            return;
        }
        rest = &rest[r as usize..];
    }
}

fn say(parts: &[&[u8]]) {
    for p in parts {
        write_fd(libc::STDERR_FILENO, p);
    }
}

/// Sends the torque-off packet if armed for it; async-signal-safe. Returns what was done, for
/// the message.
fn send_torque_off() -> &'static [u8] {
    let fd = FD.load(Ordering::SeqCst);
    match (ACTION.load(Ordering::SeqCst), ARMED.get()) {
        (1, Some(a)) if fd >= 0 => {
            // twice: a packet cut short by the death may have left a servo mid-packet
            write_fd(fd, &a.packet[..a.len]);
            write_fd(fd, &a.packet[..a.len]);
            b"the torque-off packet sent to "
        }
        (2, Some(_)) => b"holding (safety.on_death = \"hold\"; the Bus Watchdog stops the servos, the guardian switches the torque off after safety.hold_s) on ",
        _ => b"nothing was moving on ",
    }
}

fn label() -> &'static [u8] {
    ARMED
        .get()
        .map_or(b"the servos", |a| &a.label[..a.label_len])
}

fn signal_name(sig: i32) -> &'static [u8] {
    match sig {
        libc::SIGINT => b"SIGINT",
        libc::SIGTERM => b"SIGTERM",
        libc::SIGHUP => b"SIGHUP",
        libc::SIGQUIT => b"SIGQUIT",
        libc::SIGSEGV => b"SIGSEGV",
        libc::SIGBUS => b"SIGBUS",
        libc::SIGILL => b"SIGILL",
        libc::SIGFPE => b"SIGFPE",
        libc::SIGABRT => b"SIGABRT",
        _ => b"a signal",
    }
}

extern "C" fn on_stop_signal(sig: libc::c_int) {
    if STOP.swap(true, Ordering::SeqCst) {
        // the second: no more waiting for the cycle
        let done = send_torque_off();
        say(&[
            b"\nuvms-hil: emergency stop (a second ",
            signal_name(sig),
            b"): ",
            done,
            label(),
            b" (unconfirmed); exit 4\n",
        ]);
        // SAFETY: _exit is async-signal-safe and ends the process at once.
        unsafe { libc::_exit(i32::from(EXIT_EMERGENCY)) };
    }
    STOP_SIGNAL.store(sig as u32, Ordering::SeqCst);
}

extern "C" fn on_fatal_signal(sig: libc::c_int) {
    let done = send_torque_off();
    say(&[
        b"\nuvms-hil: emergency stop (",
        signal_name(sig),
        b" in the runner or its FMU): ",
        done,
        label(),
        b" (unconfirmed); exit 4\n",
    ]);
    // SAFETY: _exit is async-signal-safe and ends the process at once.
    unsafe { libc::_exit(i32::from(EXIT_EMERGENCY)) };
}

fn install(sig: i32, handler: extern "C" fn(libc::c_int), flags: i32) {
    // SAFETY: the handlers are async-signal-safe (atomics, write(2), _exit); the sigaction
    // struct is zeroed, then its handler, flags and empty mask set, as sigaction(2) requires.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = handler as usize;
        sa.sa_flags = flags;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(sig, &sa, std::ptr::null_mut());
    }
}

/// The handlers: SIGINT, SIGTERM, SIGHUP, SIGQUIT stop in order the first time and at once the
/// second; the fatal signals at once, on an alternate stack (a stack overflow is one).
pub fn install_signal_handlers() {
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP, libc::SIGQUIT] {
        install(sig, on_stop_signal, 0);
    }
    // an alternate stack for this thread (the loop's), leaked: it lives as long as the process
    let stack: &'static mut [u8] = Box::leak(vec![0u8; 64 * 1024].into_boxed_slice());
    let ss = libc::stack_t {
        ss_sp: stack.as_mut_ptr().cast(),
        ss_flags: 0,
        ss_size: stack.len(),
    };
    // SAFETY: `ss` describes a live, leaked buffer of that size; sigaltstack copies it.
    unsafe { libc::sigaltstack(&ss, std::ptr::null_mut()) };
    for sig in [
        libc::SIGSEGV,
        libc::SIGBUS,
        libc::SIGILL,
        libc::SIGFPE,
        libc::SIGABRT,
    ] {
        install(sig, on_fatal_signal, libc::SA_ONSTACK);
    }
}

/// The stall watchdog: a thread that reads the loop's heartbeat every 5 ms and, when a
/// cycle has not ended `stall` after it began (or the loop has not begun one for that long),
/// sends the torque-off packet (or holds for `hold`, then sends it), says where the loop
/// hung, naming `fmu` when it was in its step, and ends the process with [`EXIT_EMERGENCY`].
pub fn spawn_stall_watchdog(
    state: &'static SharedState,
    stall: Duration,
    hold: Duration,
    fmu: String,
    fifo_priority: i32,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        if fifo_priority > 0 {
            // above the loop, so that a loop spinning at SCHED_FIFO cannot starve it
            let p = libc::sched_param {
                sched_priority: (fifo_priority + 1).min(99),
            };
            // SAFETY: pthread_setschedparam on this thread with a valid sched_param.
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) };
        }
        let stall_ns = stall.as_nanos() as u64;
        loop {
            std::thread::sleep(Duration::from_millis(5));
            match state.stalled_for(stall_ns) {
                None if state.is_finished() => return,
                None => continue,
                Some((phase, ns, cycle)) => {
                    let hold_first = ACTION.load(Ordering::SeqCst) == 2;
                    FROZEN.store(true, Ordering::SeqCst);
                    if hold_first {
                        std::thread::sleep(hold);
                        ACTION.store(1, Ordering::SeqCst);
                    }
                    let done = send_torque_off();
                    let where_ = match phase {
                        Phase::Step => format!("in fmi2DoStep of {fmu}"),
                        other => other.describe().to_string(),
                    };
                    eprintln!(
                        "\nuvms-hil: emergency stop: cycle {cycle} has been {where_} for {:.0} ms (safety.stall_ms = {:.0}): {}{} (unconfirmed){}; exit 4",
                        ns as f64 * 1e-6,
                        stall.as_secs_f64() * 1e3,
                        String::from_utf8_lossy(done),
                        String::from_utf8_lossy(label()),
                        if hold_first { ", after the hold" } else { "" }
                    );
                    // SAFETY: _exit ends the process at once; the loop thread is stuck.
                    unsafe { libc::_exit(i32::from(EXIT_EMERGENCY)) };
                }
            }
        }
    })
}
