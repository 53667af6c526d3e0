//! The loop thread's real-time set-up (SCHED_FIFO, mlockall), its absolute sleeps and its CPU
//! time.

/// Asks for SCHED_FIFO and locks memory; returns the warnings (not permitted, for example).
pub fn realtime_setup(priority: i32) -> Vec<String> {
    let mut warnings = Vec::new();
    if priority == 0 {
        return warnings;
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads `param`, a valid struct on the stack; pid 0 = this thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        warnings.push(format!(
            "warning: SCHED_FIFO priority {priority} not set ({}); running with the default scheduler (give the binary CAP_SYS_NICE or run it as root for real-time priority)",
            std::io::Error::last_os_error()
        ));
    }
    // SAFETY: mlockall takes flags only.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        warnings.push(format!(
            "warning: mlockall failed ({}); pages may be swapped out (raise RLIMIT_MEMLOCK or give CAP_IPC_LOCK)",
            std::io::Error::last_os_error()
        ));
    }
    warnings
}

/// This thread's user and system CPU time so far \[s\].
pub(crate) fn thread_usage() -> (f64, f64) {
    // SAFETY: an all-zero rusage is a valid value of the plain C struct getrusage fills.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage writes the rusage we own.
    unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) };
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    (s(u.ru_utime), s(u.ru_stime))
}

pub(crate) fn sleep_until_ns(deadline: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: clock_nanosleep reads `ts`; the remaining-time pointer may be NULL with
        // TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            break;
        }
    }
}
