//! What a run reports: how the loop ended, the timing histograms, the counters, the stop, and
//! the lines printed at the end.

use std::fmt::Write as _;

use crate::cycle::Fault;

/// A histogram of durations \[ns\] in log-linear bins: exact below 128 ns, then 128 bins per
/// power of two, so a quantile is within 1/128 (0.8 %) of the true value at any size, from a
/// 2 µs cycle to a 100 ms stall, in 60 KB allocated once.
pub struct Histogram {
    bins: Vec<u64>,
    count: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl Histogram {
    const SUB: u64 = 128;
    const BINS: usize = (Self::SUB + 57 * Self::SUB) as usize;

    /// An empty histogram (allocated here, not per sample).
    pub fn new() -> Self {
        Histogram {
            bins: vec![0; Self::BINS],
            count: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }

    /// The bin of `ns`.
    fn bin(ns: u64) -> usize {
        if ns < Self::SUB {
            return ns as usize;
        }
        let e = 63 - u64::from(ns.leading_zeros()); // >= 7
        let mantissa = ns >> (e - 7); // 128..=255
        (Self::SUB + (e - 7) * Self::SUB + (mantissa - Self::SUB)) as usize
    }

    /// The largest value in bin `i` \[ns\].
    fn upper(i: usize) -> u64 {
        let i = i as u64;
        if i < Self::SUB {
            return i;
        }
        let shift = (i - Self::SUB) / Self::SUB;
        let mantissa = Self::SUB + (i - Self::SUB) % Self::SUB;
        ((mantissa + 1) << shift).wrapping_sub(1) // the last bin ends at u64::MAX
    }

    /// Adds one duration.
    pub fn add(&mut self, ns: u64) {
        self.bins[Self::bin(ns)] += 1;
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
    }

    /// The `p`-quantile (0..=1): the upper edge of its bin, at most the largest value \[s\].
    pub fn quantile(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let want = ((p * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += c;
            if seen >= want {
                return Self::upper(i).min(self.max_ns) as f64 * 1e-9;
            }
        }
        self.max_ns as f64 * 1e-9
    }

    /// The largest duration \[s\].
    pub fn max(&self) -> f64 {
        self.max_ns as f64 * 1e-9
    }

    /// The mean \[s\].
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64 * 1e-9
        }
    }
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

/// How the loop ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// The configured duration ran out.
    Finished,
    /// Ctrl-C or SIGTERM.
    Stopped,
    /// A fault, after the safe stop.
    Fault(Fault),
}

/// The summary printed at the end.
pub struct Summary {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that ended after the next deadline.
    pub overruns: u64,
    /// Deadlines skipped (a late cycle's next step covers them).
    pub skipped: u64,
    /// Cycles whose goals the speed and acceleration limits clamped.
    pub limited: u64,
    /// The largest tracking error |q_meas − q_cmd| seen \[rad\].
    pub worst_tracking: f64,
    /// How the stop went: `None` when it was carried out (and confirmed where the devices
    /// confirm), else why not.
    pub stop_error: Option<Fault>,
    /// What the stop did, in words.
    pub stop_did: String,
    /// The controller FMU's log lines: printed, and dropped because the ring was full.
    pub fmu_log: (u64, u64),
    /// Wake-up jitter (time after the deadline).
    pub jitter: Histogram,
    /// Read, step and write durations.
    pub read: Histogram,
    /// FMU step durations.
    pub step: Histogram,
    /// Device write durations.
    pub write: Histogram,
    /// Wall-clock time of the loop \[s\].
    pub wall: f64,
    /// Simulated time at the end \[s\].
    pub t_end: f64,
    /// How it ended.
    pub ending: Ending,
    /// Whether the loop kept real time.
    pub realtime: bool,
    /// The devices' extra values after the last cycle, by name (the servo bus's missed replies
    /// and CRC errors, for example: the retries of the run).
    pub devices: Vec<(String, f64)>,
    /// The runner's own time per cycle: the wall time from the wake-up to the stored log
    /// record, minus the devices' system calls (module doc).
    pub own: Histogram,
    /// `own` without the controller FMU's step (fmi2SetReal, fmi2DoStep, fmi2Get*: the `step`
    /// column): the runner's code alone (the devices' codecs and drivers, the checks, the log);
    /// in SIL the plant FMU's step too.
    pub runner: Histogram,
    /// The time in the devices' system calls per cycle (their waits for replies included).
    pub io: Histogram,
    /// The devices' system calls over the run.
    pub io_calls: u64,
    /// The loop thread's user and system CPU time over the run \[s\] (getrusage; the kernel
    /// samples it at its tick, so it is an estimate).
    pub user_sys: (f64, f64),
    /// The binary log's records and the time its conversion to CSV took \[s\].
    pub log: (u64, f64),
    /// Why the CSV was not written, if it was not (the binary log still has the records).
    pub log_error: Option<String>,
    /// Growths of the binary log the loop did itself (its grower thread was late).
    pub log_grown_in_loop: u64,
}

impl Summary {
    /// The lines printed at the end.
    pub fn report(&self) -> String {
        let us = |s: f64| s * 1e6;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "cycles {}  overruns {} (deadlines skipped {})  goals limited {}  worst tracking error {:.4} rad  simulated {:.3} s in {:.3} s wall ({:.1}x real time)",
            self.cycles,
            self.overruns,
            self.skipped,
            self.limited,
            self.worst_tracking,
            self.t_end,
            self.wall,
            if self.wall > 0.0 {
                self.t_end / self.wall
            } else {
                f64::INFINITY
            }
        );
        if self.realtime {
            let _ = writeln!(
                out,
                "jitter p50 {:.1} us  p99 {:.1} us  max {:.1} us",
                us(self.jitter.quantile(0.5)),
                us(self.jitter.quantile(0.99)),
                us(self.jitter.max())
            );
        } else {
            let _ = writeln!(out, "jitter: none (as fast as possible, no deadlines)");
        }
        let _ = writeln!(
            out,
            "read mean {:.2} us max {:.1} us; step mean {:.2} us max {:.1} us; write mean {:.2} us max {:.1} us",
            us(self.read.mean()),
            us(self.read.max()),
            us(self.step.mean()),
            us(self.step.max()),
            us(self.write.mean()),
            us(self.write.max())
        );
        let per = |x: f64| {
            if self.cycles > 0 {
                us(x) / self.cycles as f64
            } else {
                0.0
            }
        };
        let _ = writeln!(
            out,
            "runner own time per cycle (device system calls excluded): p50 {:.2} us  mean {:.2} us  p99 {:.1} us  max {:.1} us",
            us(self.own.quantile(0.5)),
            us(self.own.mean()),
            us(self.own.quantile(0.99)),
            us(self.own.max())
        );
        // no device system call at all: the SIL plant, whose step is then in the rest
        let sil = self.io_calls == 0;
        let _ = writeln!(
            out,
            "of it without the controller FMU's step ({}): p50 {:.2} us  mean {:.2} us  p99 {:.1} us",
            if sil {
                "the loop, the log and the SIL plant FMU's step"
            } else {
                "the runner's code alone"
            },
            us(self.runner.quantile(0.5)),
            us(self.runner.mean()),
            us(self.runner.quantile(0.99)),
        );
        let cpu = format!(
            "the loop thread's CPU: user {:.2} us and system {:.2} us a cycle (getrusage, sampled by the kernel tick: an estimate)",
            per(self.user_sys.0),
            per(self.user_sys.1)
        );
        if sil {
            let _ = writeln!(out, "device system calls: none; {cpu}");
        } else {
            let _ = writeln!(
                out,
                "device system calls per cycle: {:.2} calls, time p50 {:.1} us  mean {:.1} us (their waits included); {cpu}",
                self.io_calls as f64 / self.cycles.max(1) as f64,
                us(self.io.quantile(0.5)),
                us(self.io.mean()),
            );
        }
        if !self.devices.is_empty() {
            let list: Vec<String> = self
                .devices
                .iter()
                .map(|(n, v)| format!("{n} {v}"))
                .collect();
            let _ = writeln!(out, "devices at the end: {}", list.join(", "));
        }
        if self.fmu_log != (0, 0) {
            let _ = writeln!(
                out,
                "fmu log: {} lines, {} dropped (the ring was full)",
                self.fmu_log.0, self.fmu_log.1
            );
        }
        match &self.log_error {
            None => {
                let _ = writeln!(
                    out,
                    "log: {} records, the CSV written from the binary log in {:.1} ms after the loop{}",
                    self.log.0,
                    self.log.1 * 1e3,
                    if self.log_grown_in_loop > 0 {
                        format!(
                            "; the binary log grew inside a cycle {} times (its grower was late)",
                            self.log_grown_in_loop
                        )
                    } else {
                        String::new()
                    }
                );
            }
            Some(e) => {
                let _ = writeln!(
                    out,
                    "log: {} records in the binary log; the CSV was not written ({e}): uvms-hil log-csv writes it",
                    self.log.0
                );
            }
        }
        let _ = write!(
            out,
            "ending: {}; stop: {}",
            match &self.ending {
                Ending::Finished => "finished".to_string(),
                Ending::Stopped => "stopped (signal)".to_string(),
                Ending::Fault(f) => format!("fault: {f}"),
            },
            match &self.stop_error {
                None => format!("{} (done)", self.stop_did),
                Some(f) => format!("{} FAILED: {f}", self.stop_did),
            }
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::Histogram;
    use proptest::prelude::*;

    #[test]
    fn bins_cover_every_value_in_order() {
        assert_eq!(Histogram::bin(u64::MAX), Histogram::BINS - 1);
        for i in 0..Histogram::BINS {
            assert_eq!(Histogram::bin(Histogram::upper(i)), i);
            if i + 1 < Histogram::BINS {
                assert_eq!(Histogram::bin(Histogram::upper(i) + 1), i + 1);
            }
        }
    }

    proptest! {
        // A quantile is the true one (of the sorted samples) to within 1/128 above it, never
        // below it, and never above the largest sample.
        #[test]
        fn quantile_is_within_a_bin(
            mut v in proptest::collection::vec(0u64..200_000_000, 1..300),
            p in 0.0f64..=1.0,
        ) {
            let mut h = Histogram::new();
            for &x in &v {
                h.add(x);
            }
            v.sort_unstable();
            let k = ((p * v.len() as f64).ceil() as usize).max(1) - 1;
            let exact = v[k] as f64 * 1e-9;
            let q = h.quantile(p);
            prop_assert!(q >= exact - 1e-18, "{q} < {exact}");
            prop_assert!(q <= exact * (1.0 + 1.0 / 128.0) + 1e-18, "{q} vs {exact}");
            prop_assert!(q <= h.max());
            prop_assert_eq!(h.max(), *v.last().unwrap() as f64 * 1e-9);
        }
    }
}
