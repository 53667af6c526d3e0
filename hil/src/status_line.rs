//! The status line for a person at the rig: the loop stores atomics, a thread of its own prints
//! them twice a second, so that a slow terminal never delays a cycle.

use std::io::Write as _;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Live values for the status line, written by the loop, read by the status thread.
#[derive(Default)]
pub struct Live {
    pub(crate) cycles: AtomicU64,
    pub(crate) overruns: AtomicU64,
    pub(crate) jitter_max_ns: AtomicU64,
    pub(crate) pitch_bits: AtomicU64,
    pub(crate) x_zmp_bits: AtomicU64,
    /// Set when the loop ends.
    pub done: AtomicBool,
}

impl Live {
    /// One line for a person at the rig.
    pub fn line(&self, rate_hz: f64, elapsed: f64) -> String {
        let cycles = self.cycles.load(Ordering::Relaxed);
        format!(
            "t {elapsed:7.2} s  cycles {cycles}  rate {:.0} Hz (set {rate_hz:.0})  jitter max {:.1} us  overruns {}  pitch {:+.2} deg  x_zmp {:+.2} mm",
            if elapsed > 0.0 { cycles as f64 / elapsed } else { 0.0 },
            self.jitter_max_ns.load(Ordering::Relaxed) as f64 / 1e3,
            self.overruns.load(Ordering::Relaxed),
            f64::from_bits(self.pitch_bits.load(Ordering::Relaxed)).to_degrees(),
            f64::from_bits(self.x_zmp_bits.load(Ordering::Relaxed)) * 1e3,
        )
    }
}

/// Prints the live line twice a second until the loop is done (its own thread, so a slow
/// terminal never delays a cycle).
pub fn spawn_status_line(live: Arc<Live>, rate_hz: f64) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        // not the loop's SCHED_FIFO (threads inherit it): a slow terminal must not compete
        let p = libc::sched_param { sched_priority: 0 };
        // SAFETY: pthread_setschedparam on this thread with a valid sched_param.
        unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &p) };
        let start = Instant::now();
        let mut err = std::io::stderr();
        while !live.done.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(500));
            let _ = write!(
                err,
                "\r{}",
                live.line(rate_hz, start.elapsed().as_secs_f64())
            );
            let _ = err.flush();
        }
        let _ = writeln!(err);
    })
}
