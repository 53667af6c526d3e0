//! FMU log lines: the callback environment, the C shim binding and the Rust sinks.
//!
//! Each instance gets its own [`LogEnv`], boxed (a stable address), passed to fmi2Instantiate as
//! the `componentEnvironment`. The FMU calls the variadic C shim `uvms_hil_fmi2_logger`
//! (hil/csrc/fmi2_log_shim.c) with that pointer; the shim formats the message and calls
//! [`on_fmu_log`] with it, which forwards a [`LogRecord`] to the instance's [`LogSink`] and keeps
//! the most recent ones so that a failing call can attach them to its error.

use std::collections::VecDeque;
use std::ffi::{c_char, c_int, c_void, CStr};
use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use super::error::Status;
use super::log_ring::{LogRing, RawLine};

/// One line an FMU logged, formatted.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LogRecord {
    /// The instance name the FMU passed (or the host's name for the instance if it passed NULL).
    pub instance: String,
    pub status: Status,
    pub category: String,
    pub message: String,
}

impl fmt::Display for LogRecord {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "[{} {}] {}: {}",
            self.status, self.category, self.instance, self.message
        )
    }
}

/// Where the log lines of an instance go (the runner's log). Called from whatever thread the FMU
/// logs on, possibly during any FMU call; it must not call back into the FMU.
pub trait LogSink: Send + Sync {
    fn log(&self, record: &LogRecord);
    /// The ring this sink drains, if it is one: the host then writes each line into it without
    /// allocating, locking or waiting ([`super::log_ring`]), instead of calling `log`.
    fn ring(&self) -> Option<&LogRing> {
        None
    }
}

impl<F: Fn(&LogRecord) + Send + Sync> LogSink for F {
    fn log(&self, record: &LogRecord) {
        self(record)
    }
}

/// Writes every record to stderr (the default sink).
#[derive(Clone, Copy, Debug, Default)]
pub struct StderrSink;

impl LogSink for StderrSink {
    fn log(&self, record: &LogRecord) {
        eprintln!("fmu: {record}");
    }
}

/// Keeps every record in memory (tests, or a runner that writes them out later).
#[derive(Debug, Default)]
pub struct MemorySink {
    records: Mutex<Vec<LogRecord>>,
}

impl MemorySink {
    pub fn new() -> Arc<MemorySink> {
        Arc::new(MemorySink::default())
    }

    /// A copy of the records so far.
    pub fn records(&self) -> Vec<LogRecord> {
        self.records
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// The records so far, removed.
    pub fn take(&self) -> Vec<LogRecord> {
        std::mem::take(&mut *self.records.lock().unwrap_or_else(PoisonError::into_inner))
    }
}

impl LogSink for MemorySink {
    fn log(&self, record: &LogRecord) {
        self.records
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(record.clone());
    }
}

/// The non-variadic callback the C shim calls with the formatted message.
pub(crate) type ShimCallback = unsafe extern "C" fn(
    env: *mut c_void,
    instance_name: *const c_char,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
);

/// fmi2CallbackLogger: `void (*)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
/// fmi2String, ...)`.
pub(crate) type Fmi2Logger = unsafe extern "C" fn(
    env: *mut c_void,
    instance_name: *const c_char,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
    ...
);

extern "C" {
    /// The variadic logger of hil/csrc/fmi2_log_shim.c (compiled by hil/build.rs).
    pub(crate) fn uvms_hil_fmi2_logger(
        env: *mut c_void,
        instance_name: *const c_char,
        status: c_int,
        category: *const c_char,
        message: *const c_char,
        ...
    );
}

/// Must match UVMS_HIL_LOG_ENV_MAGIC of the C shim.
pub(crate) const LOG_ENV_MAGIC: u64 = 0x5556_4d53_4849_4c01;

/// How many of the most recent records an instance keeps for its next error.
const RECENT_CAPACITY: usize = 64;

/// The componentEnvironment of one instance. The C shim reads the first two fields, so the
/// layout is `#[repr(C)]` and they must stay first (see `struct uvms_hil_log_env`).
#[repr(C)]
pub(crate) struct LogEnv {
    callback: ShimCallback,
    magic: u64,
    /// The host's name of the instance, used when the FMU passes a NULL instance name.
    instance: String,
    sink: Arc<dyn LogSink>,
    /// The records since the start of the current FMU call (at most RECENT_CAPACITY, the newest).
    recent: Mutex<VecDeque<LogRecord>>,
    /// The same for a ring sink, in fixed storage (no allocation in the FMU's call).
    recent_raw: Mutex<RecentRaw>,
    /// Whether `recent` may hold records (set under its lock): a call that logged nothing
    /// before costs the next call one load instead of a lock, twice a cycle per FMU call.
    has_recent: AtomicBool,
}

/// The newest [`RECENT_CAPACITY`] lines of the current call, in a fixed ring.
struct RecentRaw {
    lines: Box<[RawLine]>,
    start: usize,
    len: usize,
}

impl RecentRaw {
    fn push(&mut self, line: RawLine) {
        let cap = self.lines.len();
        let at = (self.start + self.len) % cap;
        self.lines[at] = line;
        if self.len == cap {
            self.start = (self.start + 1) % cap;
        } else {
            self.len += 1;
        }
    }

    fn clear(&mut self) {
        self.start = 0;
        self.len = 0;
    }

    fn take(&mut self, instance: &str) -> Vec<LogRecord> {
        let cap = self.lines.len();
        let out = (0..self.len)
            .map(|k| self.lines[(self.start + k) % cap].record(instance))
            .collect();
        self.clear();
        out
    }
}

impl LogEnv {
    pub(crate) fn new(instance: &str, sink: Arc<dyn LogSink>) -> Box<LogEnv> {
        Box::new(LogEnv {
            callback: on_fmu_log,
            magic: LOG_ENV_MAGIC,
            instance: instance.to_owned(),
            sink,
            recent: Mutex::new(VecDeque::with_capacity(RECENT_CAPACITY)),
            recent_raw: Mutex::new(RecentRaw {
                lines: vec![RawLine::default(); RECENT_CAPACITY].into_boxed_slice(),
                start: 0,
                len: 0,
            }),
            has_recent: AtomicBool::new(false),
        })
    }

    /// The pointer handed to the FMU as componentEnvironment.
    pub(crate) fn as_environment(&self) -> *mut c_void {
        self as *const LogEnv as *mut c_void
    }

    /// Forgets the records of the previous call (keeps the allocation).
    pub(crate) fn begin_call(&self) {
        if !self.has_recent.load(Ordering::Acquire) {
            return;
        }
        let mut recent = self.recent.lock().unwrap_or_else(PoisonError::into_inner);
        recent.clear();
        // (the FMU logs on the calling thread: nobody else holds it now)
        if let Ok(mut raw) = self.recent_raw.try_lock() {
            raw.clear();
        }
        self.has_recent.store(false, Ordering::Release);
    }

    /// The records of the current call, removed.
    pub(crate) fn take_recent(&self) -> Vec<LogRecord> {
        let mut out: Vec<LogRecord> = self
            .recent
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .drain(..)
            .collect();
        out.extend(
            self.recent_raw
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take(&self.instance),
        );
        out
    }

    /// A line into the ring sink and the fixed recent buffer: no allocation, no waiting (a
    /// recent buffer held by another thread skips the line there; the ring has it).
    fn record_raw(&self, ring: &LogRing, line: RawLine) {
        ring.push(&line);
        if let Ok(mut raw) = self.recent_raw.try_lock() {
            raw.push(line);
            self.has_recent.store(true, Ordering::Release);
        }
    }

    fn record(&self, record: LogRecord) {
        self.sink.log(&record);
        let mut recent = self.recent.lock().unwrap_or_else(PoisonError::into_inner);
        if recent.len() == RECENT_CAPACITY {
            recent.pop_front();
        }
        recent.push_back(record);
        self.has_recent.store(true, Ordering::Release);
    }
}

/// # Safety
/// `text` is NULL or a NUL-terminated string valid for the duration of the call.
unsafe fn lossy(text: *const c_char, fallback: &str) -> String {
    if text.is_null() {
        fallback.to_owned()
    } else {
        // SAFETY: non-NULL, and the caller guarantees a NUL-terminated string alive for the call.
        unsafe { CStr::from_ptr(text) }
            .to_string_lossy()
            .into_owned()
    }
}

/// Called by the C shim with the formatted message.
///
/// # Safety
/// `env` is a `LogEnv` that outlives the call (the shim checked the magic number of the pointer the
/// FMU passed back; the host keeps the box alive until after fmi2FreeInstance); the strings are
/// NULL or NUL-terminated and valid for the call.
unsafe extern "C" fn on_fmu_log(
    env: *mut c_void,
    instance_name: *const c_char,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
) {
    if env.is_null() || !env.cast::<LogEnv>().is_aligned() {
        return;
    }
    // SAFETY: non-NULL and aligned; the caller guarantees it is a live LogEnv. Only shared
    // references are made (the FMU may log from several threads; LogEnv is Sync).
    let env = unsafe { &*(env as *const LogEnv) };
    // A panicking sink must not unwind into the FMU's C frames.
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        if let Some(ring) = env.sink.ring() {
            let bytes = |p: *const c_char, fallback: &'static [u8]| -> &[u8] {
                if p.is_null() {
                    fallback
                } else {
                    // SAFETY: non-NULL, and the caller guarantees a NUL-terminated string
                    // alive for the call; the slice does not outlive it.
                    unsafe { CStr::from_ptr(p) }.to_bytes()
                }
            };
            let instance = if instance_name.is_null() {
                env.instance.as_bytes()
            } else {
                bytes(instance_name, b"")
            };
            let line = RawLine::new(
                instance,
                status,
                bytes(category, b""),
                bytes(message, b"(the FMU passed a NULL message)"),
            );
            env.record_raw(ring, line);
            return;
        }
        // SAFETY: the caller guarantees NULL or valid NUL-terminated strings for the call.
        let (instance, category, message) = unsafe {
            (
                lossy(instance_name, &env.instance),
                lossy(category, ""),
                lossy(message, ""),
            )
        };
        env.record(LogRecord {
            instance,
            status: Status::from_raw(status),
            category,
            message,
        });
    }));
}

/// The shim as an fmi2CallbackLogger.
pub(crate) fn fmi2_logger() -> Fmi2Logger {
    uvms_hil_fmi2_logger
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Calls the C shim like an FMU would, with real format arguments.
    #[test]
    fn the_shim_formats_the_arguments_and_reaches_the_instance_sink() {
        let sink = MemorySink::new();
        let env = LogEnv::new("host-name", sink.clone());
        let other_sink = MemorySink::new();
        let other = LogEnv::new("other", other_sink.clone());
        let long = "x".repeat(5000);
        let long_c = std::ffi::CString::new(long.clone()).unwrap();
        // SAFETY: the environments are live LogEnvs; every string is NUL-terminated, and each
        // variadic argument matches its conversion (c_int for %d, f64 for %g, char* for %s).
        unsafe {
            let log = fmi2_logger();
            log(
                env.as_environment(),
                c"inst".as_ptr(),
                0,
                c"logEvents".as_ptr(),
                c"step %d at t = %g: %s".as_ptr(),
                42 as c_int,
                0.25f64,
                c"ok".as_ptr(),
            );
            log(
                env.as_environment(),
                std::ptr::null(),
                3,
                c"logStatusError".as_ptr(),
                c"%s|%5.2f%%".as_ptr(),
                long_c.as_ptr(),
                99.5f64,
            );
            log(
                other.as_environment(),
                c"o".as_ptr(),
                1,
                std::ptr::null(),
                c"plain".as_ptr(),
            );
            log(
                env.as_environment(),
                c"inst".as_ptr(),
                0,
                c"c".as_ptr(),
                std::ptr::null(),
            );
        }
        let got = sink.take();
        assert_eq!(got.len(), 3);
        assert_eq!(got[0].message, "step 42 at t = 0.25: ok");
        assert_eq!(got[0].instance, "inst");
        assert_eq!(got[0].category, "logEvents");
        assert_eq!(got[0].status, Status::Ok);
        assert_eq!(
            got[1].message,
            format!("{long}|99.50%"),
            "long message, heap path"
        );
        assert_eq!(got[1].instance, "host-name", "NULL instance name");
        assert_eq!(got[1].status, Status::Error);
        assert_eq!(got[2].message, "(the FMU passed a NULL message)");
        let o = other_sink.take();
        assert_eq!(
            o.len(),
            1,
            "the other instance's sink got only its own line"
        );
        assert_eq!(o[0].message, "plain");
        assert_eq!(o[0].status, Status::Warning);
        assert_eq!(o[0].category, "");
        // the recent buffer holds the records since begin_call
        assert_eq!(env.take_recent().len(), 3);
        env.begin_call();
        assert!(env.take_recent().is_empty());
    }

    #[test]
    fn a_foreign_environment_does_not_crash() {
        let mut not_an_env = [0u64; 4];
        // SAFETY: the pointer is valid memory (zeros: the magic check fails, the shim writes to
        // stderr); NULL is handled too; the format has no conversions.
        unsafe {
            let log = fmi2_logger();
            log(
                not_an_env.as_mut_ptr().cast(),
                c"i".as_ptr(),
                0,
                c"c".as_ptr(),
                c"lost?".as_ptr(),
            );
            log(
                std::ptr::null_mut(),
                c"i".as_ptr(),
                0,
                c"c".as_ptr(),
                c"no env %d".as_ptr(),
                7 as c_int,
            );
        }
    }

    #[test]
    fn recent_keeps_the_newest() {
        let env = LogEnv::new("i", Arc::new(|_: &LogRecord| {}));
        for i in 0..(RECENT_CAPACITY + 5) {
            env.record(LogRecord {
                instance: "i".into(),
                status: Status::Ok,
                category: "c".into(),
                message: i.to_string(),
            });
        }
        let r = env.take_recent();
        assert_eq!(r.len(), RECENT_CAPACITY);
        assert_eq!(r.last().unwrap().message, (RECENT_CAPACITY + 4).to_string());
        assert_eq!(r[0].message, "5");
    }
}
