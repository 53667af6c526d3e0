//! How long this thread spent in device system calls: the split of a cycle into the runner's
//! own work and its I/O.
//!
//! Every `read(2)`, `write(2)` and `ppoll(2)` of a device port ([`crate::devices::Port`]) is
//! timed with [`timed`]: two readings of CLOCK_MONOTONIC around the call, which on Linux are
//! served by the vDSO without entering the kernel (tens of nanoseconds, counted as the
//! runner's own time). The totals are per thread (the loop thread does all of the devices'
//! I/O), so the loop reads them once a cycle with [`snapshot`] and takes the difference; the
//! devices need no interface for it and the SIL plant, which makes no system call, shows 0.
//!
//! A thread-local pair of counters is not global mutable state in the sense that matters: each
//! thread sees only its own, and two runners in two threads do not see each other's.

use std::cell::Cell;

/// Time in device system calls and their number, since the thread started.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IoTotals {
    /// Nanoseconds inside the calls (waits included: a `ppoll` waiting for a reply counts).
    pub ns: u64,
    /// Calls made.
    pub calls: u64,
}

impl IoTotals {
    /// `self - earlier`, saturating.
    pub fn since(self, earlier: IoTotals) -> IoTotals {
        IoTotals {
            ns: self.ns.saturating_sub(earlier.ns),
            calls: self.calls.saturating_sub(earlier.calls),
        }
    }
}

thread_local! {
    static TOTALS: Cell<IoTotals> = const { Cell::new(IoTotals { ns: 0, calls: 0 }) };
}

/// CLOCK_MONOTONIC \[ns\] (the vDSO's on Linux: no system call).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Runs `call` (one system call) and adds its duration and one call to this thread's totals.
/// The call's `errno` survives: the clock reading after it does not set `errno` when it
/// succeeds (CLOCK_MONOTONIC always does), and the thread-local counters make no system call,
/// so `io::Error::last_os_error()` after `timed` is the call's.
#[inline]
pub fn timed<R>(call: impl FnOnce() -> R) -> R {
    let t0 = monotonic_ns();
    let r = call();
    let dt = monotonic_ns().saturating_sub(t0);
    TOTALS.with(|t| {
        let mut v = t.get();
        v.ns += dt;
        v.calls += 1;
        t.set(v);
    });
    r
}

/// This thread's totals so far.
pub fn snapshot() -> IoTotals {
    TOTALS.with(Cell::get)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_calls_and_time_per_thread() {
        let before = snapshot();
        let r = timed(|| {
            std::thread::sleep(std::time::Duration::from_millis(2));
            7
        });
        assert_eq!(r, 7);
        let d = snapshot().since(before);
        assert_eq!(d.calls, 1);
        assert!(d.ns >= 2_000_000, "{d:?}");
        // another thread starts from zero and does not touch this one's
        std::thread::spawn(|| {
            assert_eq!(snapshot(), IoTotals::default());
            timed(|| ());
            assert_eq!(snapshot().calls, 1);
        })
        .join()
        .unwrap();
        assert_eq!(snapshot().since(before).calls, 1);
    }
}
