//! The FMU log lines of the loop, off the loop: a fixed-size ring the FMU's log callback writes
//! into without allocating, locking or blocking, and a thread without real-time priority that
//! drains it to standard error. A line that finds the ring full is dropped and counted.
//!
//! The ring is a bounded multi-producer queue of fixed slots (a sequence number per slot, as
//! D. Vyukov's bounded MPMC queue): a producer claims a slot by a compare-and-swap on the head,
//! copies its bytes, then publishes the slot by storing its sequence number. The one consumer
//! (the drain thread, behind a mutex on the consumer side only) reads published slots in order.

use std::cell::UnsafeCell;
use std::io::Write as _;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use super::error::Status;
use super::logger::{LogRecord, LogSink};

/// Bytes of text a slot holds: the instance name, the category and the message, each cut to
/// fit (a cut is marked with "...").
pub const SLOT_TEXT: usize = 320;
/// Slots in the ring.
pub const SLOTS: usize = 256;

/// One line, in fixed storage.
#[derive(Clone, Copy)]
pub struct RawLine {
    status: i32,
    lens: [u16; 3],
    text: [u8; SLOT_TEXT],
}

impl Default for RawLine {
    fn default() -> Self {
        RawLine {
            status: 0,
            lens: [0; 3],
            text: [0; SLOT_TEXT],
        }
    }
}

impl RawLine {
    /// A line from its parts, each cut so that the three fit.
    pub fn new(instance: &[u8], status: i32, category: &[u8], message: &[u8]) -> RawLine {
        let mut l = RawLine {
            status,
            ..RawLine::default()
        };
        // the instance and the category get at most 48 bytes each, the message the rest
        let parts = [instance, category, message];
        let caps = [48, 48, SLOT_TEXT];
        let mut at = 0;
        for (k, (p, cap)) in parts.iter().zip(caps).enumerate() {
            let room = cap.min(SLOT_TEXT - at);
            let n = p.len().min(room);
            l.text[at..at + n].copy_from_slice(&p[..n]);
            if n < p.len() && n >= 3 {
                l.text[at + n - 3..at + n].copy_from_slice(b"...");
            }
            l.lens[k] = n as u16;
            at += n;
        }
        l
    }

    fn part(&self, k: usize) -> &[u8] {
        let start: usize = self.lens[..k].iter().map(|&n| usize::from(n)).sum();
        &self.text[start..start + usize::from(self.lens[k])]
    }

    /// The line as a record (allocates: for the drain thread and error paths only).
    pub fn record(&self, fallback_instance: &str) -> LogRecord {
        let s = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        let instance = self.part(0);
        LogRecord {
            instance: if instance.is_empty() {
                fallback_instance.to_owned()
            } else {
                s(instance)
            },
            status: Status::from_raw(self.status),
            category: s(self.part(1)),
            message: s(self.part(2)),
        }
    }
}

struct Slot {
    seq: AtomicUsize,
    line: UnsafeCell<RawLine>,
}

/// The ring.
pub struct LogRing {
    slots: Box<[Slot]>,
    head: AtomicUsize,
    tail: Mutex<usize>,
    written: AtomicU64,
    dropped: AtomicU64,
}

// SAFETY: a slot's line is written only by the producer that claimed it (the CAS on `head`
// gives each position to one producer) before it publishes the slot (Release on `seq`), and read
// only by the one consumer (behind `tail`'s mutex) after it sees the publication (Acquire), and
// the slot is handed back (Release on `seq`) only after the read: no two threads touch a line at
// once.
unsafe impl Sync for LogRing {}

impl LogRing {
    /// An empty ring of [`SLOTS`] slots (allocated here, once).
    pub fn new() -> Arc<LogRing> {
        let slots = (0..SLOTS)
            .map(|i| Slot {
                seq: AtomicUsize::new(i),
                line: UnsafeCell::new(RawLine::default()),
            })
            .collect();
        Arc::new(LogRing {
            slots,
            head: AtomicUsize::new(0),
            tail: Mutex::new(0),
            written: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        })
    }

    /// Puts a line in, or drops and counts it when the ring is full. Never allocates, locks or
    /// waits.
    pub fn push(&self, line: &RawLine) -> bool {
        let mut pos = self.head.load(Ordering::Relaxed);
        loop {
            let slot = &self.slots[pos % SLOTS];
            let seq = slot.seq.load(Ordering::Acquire);
            if seq == pos {
                match self.head.compare_exchange_weak(
                    pos,
                    pos + 1,
                    Ordering::Relaxed,
                    Ordering::Relaxed,
                ) {
                    Ok(_) => {
                        // SAFETY: the CAS gave this position to this producer alone, and the
                        // consumer does not read the slot before `seq` says pos + 1 (see the
                        // Sync impl).
                        unsafe { *slot.line.get() = *line };
                        slot.seq.store(pos + 1, Ordering::Release);
                        self.written.fetch_add(1, Ordering::Relaxed);
                        return true;
                    }
                    Err(now) => pos = now,
                }
            } else if seq < pos {
                // the slot still holds a line of the previous lap: full
                self.dropped.fetch_add(1, Ordering::Relaxed);
                return false;
            } else {
                pos = self.head.load(Ordering::Relaxed);
            }
        }
    }

    /// Takes every published line, oldest first, into `f`; returns how many.
    pub fn drain(&self, mut f: impl FnMut(&RawLine)) -> usize {
        let mut tail = self.tail.lock().unwrap_or_else(PoisonError::into_inner);
        let mut n = 0;
        loop {
            let slot = &self.slots[*tail % SLOTS];
            if slot.seq.load(Ordering::Acquire) != *tail + 1 {
                return n;
            }
            // SAFETY: published (seq == tail + 1) and not yet handed back: only this consumer
            // reads it (see the Sync impl).
            let line = unsafe { *slot.line.get() };
            slot.seq.store(*tail + SLOTS, Ordering::Release);
            *tail += 1;
            n += 1;
            f(&line);
        }
    }

    /// Lines put in so far.
    pub fn written(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }

    /// Lines dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// A [`LogSink`] that goes through a [`LogRing`]: the FMU host writes its lines into the ring
/// without allocating ([`LogSink::ring`]); [`RingSink::spawn_drain`] prints them.
#[derive(Clone)]
pub struct RingSink(pub Arc<LogRing>);

impl LogSink for RingSink {
    fn log(&self, r: &LogRecord) {
        let line = RawLine::new(
            r.instance.as_bytes(),
            status_raw(r.status),
            r.category.as_bytes(),
            r.message.as_bytes(),
        );
        self.0.push(&line);
    }

    fn ring(&self) -> Option<&LogRing> {
        Some(&self.0)
    }
}

fn status_raw(s: Status) -> i32 {
    match s {
        Status::Ok => 0,
        Status::Warning => 1,
        Status::Discard => 2,
        Status::Error => 3,
        Status::Fatal => 4,
        Status::Pending => 5,
        Status::Unknown(v) => v,
    }
}

/// The drain thread's handle: [`finish`](Drain::finish) prints what is left and says how many
/// lines were dropped.
pub struct Drain {
    ring: Arc<LogRing>,
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

fn print(ring: &LogRing) {
    let mut err = std::io::stderr().lock();
    ring.drain(|l| {
        let _ = writeln!(err, "fmu: {}", l.record("?"));
    });
}

impl RingSink {
    /// A sink with a new ring.
    pub fn new() -> RingSink {
        RingSink(LogRing::new())
    }

    /// A thread with the default scheduler (not the loop's SCHED_FIFO) that prints the ring's
    /// lines to standard error every 20 ms.
    pub fn spawn_drain(&self) -> Drain {
        let ring = self.0.clone();
        let done = Arc::new(AtomicBool::new(false));
        let thread = {
            let (ring, done) = (ring.clone(), done.clone());
            std::thread::spawn(move || {
                let p = libc::sched_param { sched_priority: 0 };
                // SAFETY: pthread_setschedparam on this thread with a valid sched_param.
                unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &p) };
                while !done.load(Ordering::Relaxed) {
                    print(&ring);
                    std::thread::sleep(Duration::from_millis(20));
                }
            })
        };
        Drain {
            ring,
            done,
            thread: Some(thread),
        }
    }
}

impl Default for RingSink {
    fn default() -> Self {
        RingSink::new()
    }
}

impl Drain {
    /// Stops the thread, prints the rest; returns (lines written, lines dropped).
    pub fn finish(mut self) -> (u64, u64) {
        self.stop();
        (self.ring.written(), self.ring.dropped())
    }

    fn stop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        print(&self.ring);
    }
}

impl Drop for Drain {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_come_out_in_order_and_a_full_ring_drops_and_counts() {
        let ring = LogRing::new();
        for i in 0..(SLOTS + 10) {
            let msg = format!("line {i}");
            ring.push(&RawLine::new(b"inst", 1, b"cat", msg.as_bytes()));
        }
        assert_eq!(ring.written(), SLOTS as u64);
        assert_eq!(ring.dropped(), 10);
        let mut got = Vec::new();
        assert_eq!(ring.drain(|l| got.push(l.record("x"))), SLOTS);
        assert_eq!(got[0].message, "line 0");
        assert_eq!(got[SLOTS - 1].message, format!("line {}", SLOTS - 1));
        assert_eq!(got[0].status, Status::Warning);
        assert_eq!(
            (got[0].instance.as_str(), got[0].category.as_str()),
            ("inst", "cat")
        );
        // room again
        assert!(ring.push(&RawLine::new(b"", 0, b"", b"again")));
        ring.drain(|l| assert_eq!(l.record("fallback").instance, "fallback"));
    }

    #[test]
    fn long_parts_are_cut_and_marked() {
        let long = vec![b'x'; 1000];
        let l = RawLine::new(&long, 0, &long, &long).record("");
        assert_eq!(l.instance.len(), 48);
        assert!(l.instance.ends_with("..."));
        assert_eq!(l.message.len(), SLOT_TEXT - 96);
        assert!(l.message.ends_with("..."));
    }

    #[test]
    fn producers_on_threads_lose_nothing_while_there_is_room() {
        let ring = LogRing::new();
        let mut seen = 0;
        std::thread::scope(|s| {
            for t in 0..4 {
                let ring = &ring;
                s.spawn(move || {
                    for i in 0..50 {
                        let m = format!("{t}:{i}");
                        while !ring.push(&RawLine::new(b"", 0, b"", m.as_bytes())) {
                            std::thread::yield_now();
                        }
                    }
                });
            }
            while seen < 200 {
                seen += ring.drain(|_| {});
            }
        });
        assert_eq!(seen, 200);
    }
}
