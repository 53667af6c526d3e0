//! The per-cycle log: fixed-size binary records in a memory-mapped file while the loop runs,
//! converted to CSV when it ends (and by `uvms-hil log-csv` after a crash).
//!
//! Why binary and mapped: a CSV row costs the loop its float formatting (several µs for the
//! ~40 columns, most of the runner's own time a cycle) and a `write(2)`. A record here is a
//! copy of the values into the page cache and one release store: no formatting, no system
//! call. The durability is the same as one `write(2)` a cycle: a stored record is in the page
//! cache, which the kernel writes out whatever becomes of the process (a panic, an abort,
//! SIGKILL), so a crash loses at most the cycle in progress. Like the `write(2)` before, it is
//! not an `fsync`: a power cut can lose what the kernel had not written yet.
//!
//! # Format (little-endian; `docs/hil.md` has it too)
//!
//! | offset | size | what |
//! |---|---|---|
//! | 0 | 8 | magic `UVMSCLG1` |
//! | 8 | 4 | `u32` number of columns `n` |
//! | 12 | 4 | `u32` length `L` of the names |
//! | 16 | `L` | the column names, UTF-8, one `\n` after each |
//! | `16 + L` | to a multiple of 8 | zero padding |
//! | data | `8 (n + 1)` each | records |
//!
//! A record is `n` `f64` values, then a `u64` commit word equal to the record's index plus one,
//! stored last (with release ordering). A reader takes records while the commit word matches:
//! the zeros after the last record (the file is sized ahead) and a record torn by a crash end
//! the log. An orderly end truncates the file to its records.
//!
//! The file's blocks are allocated before they are mapped (`posix_fallocate`): a full disk is
//! then an error at start-up or at a growth (a fault, and the safe stop), never a SIGBUS on a
//! store. With a known duration the file is sized once, at start-up. Without one it grows by
//! doubling, ahead of the loop: the mapping sits at the start of a large reserved range of
//! address space (`PROT_NONE`), so a growth maps the file's new part right after the old one
//! (`MAP_FIXED`) and the records never move; a thread of its own ([`CycleLog::spawn_grower`])
//! does it (`ftruncate`, `posix_fallocate`, `mmap`, and with `mlockall` the page faults) when
//! the log is three quarters full. Only if that thread has not kept up does the loop grow the
//! file itself, counted ([`CycleLog::grown_in_loop`]).

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Read, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

const MAGIC: &[u8; 8] = b"UVMSCLG1";
/// Records a log without a known length starts with (about a minute at 1 kHz).
const DEFAULT_CAPACITY: u64 = 65_536;
/// The most records reserved at start-up, whatever the duration (about 17 minutes at 1 kHz,
/// 380 MB at 45 columns): a longer run grows the file. (With `mlockall` in force a mapping is
/// locked and populated when it is made.)
const MAX_INITIAL_CAPACITY: u64 = 1 << 20;

/// Page size the file's lengths are multiples of (so that each growth maps at a page boundary).
const PAGE: u64 = 4096;
/// Address space reserved for the mapping (the file grows into it without moving): 1 TiB, or
/// less where the system refuses that much (a finite RLIMIT_MEMLOCK under `mlockall`).
const RESERVE: usize = 1 << 40;

/// The file's length for at least `capacity` records of `columns` values after `data` header
/// bytes, rounded up to whole pages, and the records it then holds, if it fits in a `u64` and
/// in this machine's address space.
fn file_len(data: usize, columns: usize, capacity: u64) -> Option<(u64, usize, u64)> {
    let record = 8u64.checked_mul(columns as u64 + 1)?;
    let len = record.checked_mul(capacity)?.checked_add(data as u64)?;
    let len = len.checked_add(PAGE - 1)? / PAGE * PAGE;
    let holds = (len - data as u64) / record;
    Some((len, usize::try_from(len).ok()?, holds))
}

/// A log error, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {what}")]
pub struct LogError {
    /// The log file.
    pub path: PathBuf,
    /// What went wrong.
    pub what: String,
    /// The I/O error's kind, when it was one.
    pub kind: Option<io::ErrorKind>,
}

fn err(path: &Path, what: impl std::fmt::Display) -> LogError {
    LogError {
        path: path.to_path_buf(),
        what: what.to_string(),
        kind: None,
    }
}

fn io_err(path: &Path, e: io::Error) -> LogError {
    LogError {
        kind: Some(e.kind()),
        ..err(path, e)
    }
}

/// The header's bytes and the offset of the first record.
fn header(columns: &[String]) -> (Vec<u8>, usize) {
    let mut names = Vec::new();
    for c in columns {
        names.extend_from_slice(c.as_bytes());
        names.push(b'\n');
    }
    let mut h = Vec::with_capacity(16 + names.len() + 8);
    h.extend_from_slice(MAGIC);
    h.extend_from_slice(&(columns.len() as u32).to_le_bytes());
    h.extend_from_slice(&(names.len() as u32).to_le_bytes());
    h.extend_from_slice(&names);
    while h.len() % 8 != 0 {
        h.push(0);
    }
    let data = h.len();
    (h, data)
}

/// Sizes `file` to `len` bytes with its blocks allocated: a store into a mapped page of a file
/// whose blocks the filesystem cannot allocate is a SIGBUS, which would kill the runner without
/// its safe stop; reserved up front, a full disk is an error here instead (at start-up, or when
/// the log grows: a fault, and the safe stop).
fn reserve(file: &File, len: u64) -> io::Result<()> {
    file.set_len(len)?;
    let len =
        libc::off_t::try_from(len).map_err(|_| io::Error::from(io::ErrorKind::InvalidInput))?;
    // SAFETY: posix_fallocate on a descriptor we own, integer arguments only.
    match unsafe { libc::posix_fallocate(file.as_raw_fd(), 0, len) } {
        0 => Ok(()),
        e => Err(io::Error::from_raw_os_error(e)),
    }
}

/// The file mapped read-write and shared (the stores go to the page cache) at the start of a
/// reserved range of address space, so that it can grow in place.
struct Mapping {
    base: *mut u8,
    reserved: usize,
}

// SAFETY: the mapping is plain memory; the writer stores records only below the published
// capacity and the grower maps only above it (see CycleLog), so the two threads never touch the
// same bytes, and the base address never changes.
unsafe impl Send for Mapping {}
// SAFETY: as above.
unsafe impl Sync for Mapping {}

impl Mapping {
    /// Reserves the address space and maps the file's first `len` bytes at its start.
    fn new(file: &File, len: usize) -> io::Result<Mapping> {
        let mut reserved = RESERVE.max(len);
        let base = loop {
            // SAFETY: an anonymous PROT_NONE reservation, no file, the kernel picks the address;
            // the result is checked.
            let p = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    reserved,
                    libc::PROT_NONE,
                    libc::MAP_PRIVATE | libc::MAP_ANONYMOUS | libc::MAP_NORESERVE,
                    -1,
                    0,
                )
            };
            if p != libc::MAP_FAILED {
                break p.cast::<u8>();
            }
            if reserved <= len {
                return Err(io::Error::last_os_error());
            }
            reserved = (reserved / 16).max(len);
        };
        let m = Mapping { base, reserved };
        m.map(file, 0, len)?;
        Ok(m)
    }

    /// Maps the file's bytes `from .. to` (page multiples, inside the reservation) at the same
    /// offsets from the base.
    fn map(&self, file: &File, from: usize, to: usize) -> io::Result<()> {
        if to > self.reserved {
            return Err(io::Error::other(
                "the log outgrew its reserved address space",
            ));
        }
        let offset = libc::off_t::try_from(from)
            .map_err(|_| io::Error::from(io::ErrorKind::InvalidInput))?;
        // SAFETY: `from .. to` lies inside our reservation (checked), page-aligned (every length
        // is a page multiple); MAP_FIXED replaces only reserved PROT_NONE pages, never a page
        // the writer uses (it stores below `from`); the file is at least `to` bytes long.
        let p = unsafe {
            libc::mmap(
                self.base.add(from).cast(),
                to - from,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED | libc::MAP_FIXED,
                file.as_raw_fd(),
                offset,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        Ok(())
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: `base`/`reserved` are the range `new` reserved (with the file's mappings in
        // it), unmapped once, here; no reference into it outlives `self`.
        unsafe { libc::munmap(self.base.cast(), self.reserved) };
    }
}

/// What the writer and the grower share.
struct Shared {
    file: File,
    path: PathBuf,
    map: Mapping,
    columns: usize,
    data: usize,
    /// Records the mapped file holds (published after each growth).
    capacity: AtomicU64,
    /// Bytes of the file mapped (guarded by the mutex for a growth).
    mapped: Mutex<usize>,
    /// Set by the writer when the log is three quarters full.
    want: AtomicBool,
    /// Set when the writer is done: the grower ends.
    done: AtomicBool,
    /// A growth's error, said by the next record that needs the room.
    error: Mutex<Option<String>>,
}

impl Shared {
    /// Doubles the file and maps the new part (the grower's work, or the writer's when the
    /// grower is late); nothing if another growth already made room for `records`.
    fn grow(&self, records: u64) -> Result<(), LogError> {
        let mut mapped = self.mapped.lock().unwrap_or_else(PoisonError::into_inner);
        let capacity = self.capacity.load(Ordering::Acquire);
        if records < capacity.saturating_sub(capacity / 4) {
            return Ok(());
        }
        let (len, size, holds) = file_len(self.data, self.columns, capacity.saturating_mul(2))
            .ok_or_else(|| err(&self.path, "the log cannot grow further on this machine"))?;
        reserve(&self.file, len).map_err(|e| {
            err(
                &self.path,
                format!("cannot grow the log to {len} bytes: {e}"),
            )
        })?;
        self.map
            .map(&self.file, *mapped, size)
            .map_err(|e| err(&self.path, e))?;
        *mapped = size;
        self.capacity.store(holds, Ordering::Release);
        Ok(())
    }
}

/// The writer the loop holds. One record a cycle with [`CycleLog::record`]: no allocation and
/// no system call (unless the grower has not kept up).
pub struct CycleLog {
    shared: Arc<Shared>,
    records: u64,
    /// A copy of the published capacity, refreshed when the records reach it.
    capacity: u64,
    grown_in_loop: u64,
    /// The records the run will have, when known: no growth is asked for below it.
    expected: Option<u64>,
}

impl CycleLog {
    /// Creates (or replaces) the file with room for `expected` records (a default when
    /// unknown) and writes the header.
    pub fn create(
        path: &Path,
        columns: &[String],
        expected: Option<u64>,
    ) -> Result<CycleLog, LogError> {
        if columns.is_empty() {
            return Err(err(path, "a log needs at least one column"));
        }
        if let Some(c) = columns.iter().find(|c| c.contains('\n')) {
            return Err(err(path, format!("a column name with a line break: {c:?}")));
        }
        // Not truncated before the lock: another runner's live log (the same log.path) must
        // not shrink under its mapping, where its next store would be a SIGBUS.
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| err(path, e))?;
        // SAFETY: flock on a descriptor we own, integer arguments only; the lock goes with the
        // descriptor when the file is closed.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            return Err(err(
                path,
                format!(
                    "in use by another uvms-hil (or locked: {}); give this run another log.path",
                    io::Error::last_os_error()
                ),
            ));
        }
        file.set_len(0).map_err(|e| err(path, e))?;
        let (h, data) = header(columns);
        let capacity = expected
            .unwrap_or(DEFAULT_CAPACITY)
            .clamp(1, MAX_INITIAL_CAPACITY);
        let (len, size, holds) = file_len(data, columns.len(), capacity)
            .ok_or_else(|| err(path, "the log's size does not fit this machine"))?;
        reserve(&file, len)
            .map_err(|e| err(path, format!("cannot reserve {len} bytes for the log: {e}")))?;
        let map = Mapping::new(&file, size).map_err(|e| err(path, e))?;
        // SAFETY: the mapping is `len >= h.len()` bytes long and nothing else refers to it.
        unsafe { std::ptr::copy_nonoverlapping(h.as_ptr(), map.base, h.len()) };
        Ok(CycleLog {
            shared: Arc::new(Shared {
                file,
                path: path.to_path_buf(),
                map,
                columns: columns.len(),
                data,
                capacity: AtomicU64::new(holds),
                mapped: Mutex::new(size),
                want: AtomicBool::new(false),
                done: AtomicBool::new(false),
                error: Mutex::new(None),
            }),
            records: 0,
            capacity: holds,
            grown_in_loop: 0,
            expected,
        })
    }

    /// A thread with the default scheduler that grows the file ahead of the writer (module
    /// doc); it ends when the log is finished or discarded.
    pub fn spawn_grower(&self) -> std::thread::JoinHandle<()> {
        let shared = self.shared.clone();
        std::thread::spawn(move || {
            let p = libc::sched_param { sched_priority: 0 };
            // SAFETY: pthread_setschedparam on this thread with a valid sched_param.
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &p) };
            while !shared.done.load(Ordering::Acquire) {
                std::thread::sleep(Duration::from_millis(10));
                if shared.want.swap(false, Ordering::AcqRel) {
                    let records = shared.capacity.load(Ordering::Acquire);
                    if let Err(e) = shared.grow(records.saturating_sub(records / 4)) {
                        *shared.error.lock().unwrap_or_else(PoisonError::into_inner) = Some(e.what);
                    }
                }
            }
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.shared.path
    }

    /// Records so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Growths the writer had to do itself, inside a cycle, because the grower was late (or
    /// there was none).
    pub fn grown_in_loop(&self) -> u64 {
        self.grown_in_loop
    }

    /// Appends one record; `values` must have the log's number of columns.
    pub fn record(&mut self, values: &[f64]) -> Result<(), LogError> {
        let columns = self.shared.columns;
        if values.len() != columns {
            return Err(err(
                &self.shared.path,
                format!("a record of {} values for {columns} columns", values.len()),
            ));
        }
        if self.records == self.capacity {
            self.capacity = self.shared.capacity.load(Ordering::Acquire);
            if self.records == self.capacity {
                if let Some(e) = self
                    .shared
                    .error
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .take()
                {
                    return Err(err(&self.shared.path, e));
                }
                self.shared.grow(self.records)?;
                self.grown_in_loop += 1;
                self.capacity = self.shared.capacity.load(Ordering::Acquire);
            }
        }
        if self.records >= self.capacity - self.capacity / 4
            && self.expected.is_none_or(|e| e > self.capacity)
        {
            self.shared.want.store(true, Ordering::Release);
        }
        let at = self.shared.data + self.records as usize * 8 * (columns + 1);
        // SAFETY: the record `at .. at + 8 (n + 1)` lies inside the mapped file (records <
        // capacity, which the mapping holds, published with Release after it was mapped),
        // 8-byte aligned (the base is page-aligned, `data` and the record size are multiples
        // of 8); this writer is the only one storing below the capacity, so no reference
        // aliases the stores.
        unsafe {
            let dst = self.shared.map.base.add(at).cast::<u64>();
            for (i, v) in values.iter().enumerate() {
                dst.add(i).write(v.to_bits().to_le());
            }
            // the commit word last: a reader never takes a record whose values are not there
            let commit = &*dst.add(columns).cast::<AtomicU64>();
            commit.store((self.records + 1).to_le(), Ordering::Release);
        }
        self.records += 1;
        Ok(())
    }

    fn close(self) -> Result<Shared, LogError> {
        self.shared.done.store(true, Ordering::Release);
        let mut shared = self.shared;
        // the grower holds its clone for at most one sleep more
        loop {
            match Arc::try_unwrap(shared) {
                Ok(s) => return Ok(s),
                Err(again) => {
                    shared = again;
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
        }
    }

    /// A start-up that did not go ahead: the file removed (it has no record).
    pub fn discard(self) {
        if let Ok(Shared { map, path, .. }) = self.close() {
            drop(map);
            let _ = std::fs::remove_file(path);
        }
    }

    /// The orderly end: the file truncated to its records. Returns the path.
    pub fn finish(self) -> Result<PathBuf, LogError> {
        let records = self.records;
        let Shared {
            file,
            path,
            map,
            data,
            columns,
            ..
        } = self.close()?;
        let len = data as u64 + records * 8 * (columns as u64 + 1);
        drop(map);
        file.set_len(len).map_err(|e| err(&path, e))?;
        Ok(path)
    }
}

/// A log read back: the columns and the records (row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct LogData {
    /// Column names.
    pub columns: Vec<String>,
    /// `rows × columns` values.
    pub values: Vec<f64>,
}

impl LogData {
    /// Number of records.
    pub fn rows(&self) -> usize {
        self.values.len() / self.columns.len().max(1)
    }

    /// Record `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        let n = self.columns.len();
        &self.values[i * n..(i + 1) * n]
    }
}

/// The most bytes of column names a header may claim (a bound on what garbage can allocate).
const MAX_NAMES_LEN: usize = 1 << 20;

/// A log read as a stream: the header, then one record at a time up to the first whose commit
/// word does not match (the end of an orderly log, or what a crash left). Memory: one record.
pub struct Reader<R: Read> {
    input: R,
    columns: Vec<String>,
    record: Vec<u8>,
    index: u64,
}

impl<R: Read> Reader<R> {
    /// Reads the header; a header that is not this format is an error (in words).
    pub fn new(mut input: R) -> Result<Reader<R>, String> {
        let not_a_log = || "not a uvms-hil cycle log (no UVMSCLG1 header)".to_string();
        let mut head = [0u8; 16];
        input.read_exact(&mut head).map_err(|_| not_a_log())?;
        if &head[..8] != MAGIC {
            return Err(not_a_log());
        }
        let u32_at = |i: usize| u32::from_le_bytes(head[i..i + 4].try_into().unwrap()) as usize;
        let (n, names_len) = (u32_at(8), u32_at(12));
        if n == 0 || names_len > MAX_NAMES_LEN {
            return Err(format!(
                "a header of {n} columns and {names_len} name bytes"
            ));
        }
        // the names and the padding to a multiple of 8
        let mut names = vec![0u8; (16 + names_len).div_ceil(8) * 8 - 16];
        input.read_exact(&mut names).map_err(|_| {
            format!("a header of {n} columns and {names_len} name bytes, cut short")
        })?;
        let names =
            std::str::from_utf8(&names[..names_len]).map_err(|e| format!("column names: {e}"))?;
        let columns: Vec<String> = names
            .strip_suffix('\n')
            .unwrap_or(names)
            .split('\n')
            .map(String::from)
            .collect();
        if columns.len() != n {
            return Err(format!(
                "the header says {n} columns and names {}",
                columns.len()
            ));
        }
        Ok(Reader {
            input,
            record: vec![0; 8 * (n + 1)],
            columns,
            index: 0,
        })
    }

    /// The column names.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// The next record's values into `out` (one per column); `false` at the end.
    pub fn next_into(&mut self, out: &mut [f64]) -> io::Result<bool> {
        match self.input.read_exact(&mut self.record) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(false),
            Err(e) => return Err(e),
        }
        let n = self.columns.len();
        let word = |k: usize| u64::from_le_bytes(self.record[8 * k..8 * k + 8].try_into().unwrap());
        if word(n) != self.index + 1 {
            return Ok(false);
        }
        for (k, o) in out.iter_mut().enumerate().take(n) {
            *o = f64::from_bits(word(k));
        }
        self.index += 1;
        Ok(true)
    }
}

/// Reads a whole log into memory ([`Reader`] streams it).
pub fn read(path: &Path) -> Result<LogData, LogError> {
    let file = File::open(path).map_err(|e| err(path, e))?;
    collect(io::BufReader::new(file)).map_err(|what| err(path, what))
}

/// [`read`] on bytes.
pub fn parse(bytes: &[u8]) -> Result<LogData, String> {
    collect(bytes)
}

fn collect(input: impl Read) -> Result<LogData, String> {
    let mut r = Reader::new(input)?;
    let mut row = vec![0.0; r.columns().len()];
    let mut values = Vec::new();
    while r.next_into(&mut row).map_err(|e| e.to_string())? {
        values.extend_from_slice(&row);
    }
    Ok(LogData {
        columns: r.columns.clone(),
        values,
    })
}

/// Writes `data` as CSV: a header line of the names, one line a record, each value the
/// shortest text that reads back to the same `f64`.
pub fn write_csv(data: &LogData, out: impl Write) -> io::Result<()> {
    let mut w = BufWriter::new(out);
    writeln!(w, "{}", data.columns.join(","))?;
    for i in 0..data.rows() {
        for (k, v) in data.row(i).iter().enumerate() {
            if k > 0 {
                w.write_all(b",")?;
            }
            write!(w, "{v}")?;
        }
        w.write_all(b"\n")?;
    }
    w.flush()
}

/// Streams the binary log `bin` as CSV into `out` (one record in memory at a time); returns
/// the number of records. Meant for a log whose writer has stopped: a live log's record may be
/// read before its values are all stored.
/// `out_name` names the output in errors; a write error keeps its `io::Error` kind (`kind`).
pub fn convert_into(bin: &Path, out: impl Write, out_name: &Path) -> Result<usize, LogError> {
    let file = File::open(bin).map_err(|e| err(bin, e))?;
    let mut r = Reader::new(io::BufReader::new(file)).map_err(|what| err(bin, what))?;
    let mut w = BufWriter::new(out);
    let mut row = vec![0.0; r.columns().len()];
    let mut rows = 0;
    let write_err = |e: io::Error| io_err(out_name, e);
    writeln!(w, "{}", r.columns().join(",")).map_err(write_err)?;
    while r.next_into(&mut row).map_err(|e| err(bin, e))? {
        for (k, v) in row.iter().enumerate() {
            if k > 0 {
                w.write_all(b",").map_err(write_err)?;
            }
            write!(w, "{v}").map_err(write_err)?;
        }
        w.write_all(b"\n").map_err(write_err)?;
        rows += 1;
    }
    w.flush().map_err(write_err)?;
    Ok(rows)
}

/// Converts the binary log `bin` to the CSV `csv` ([`convert_into`]); returns the number of
/// records.
pub fn convert(bin: &Path, csv: &Path) -> Result<usize, LogError> {
    // the input is checked before the output is created or truncated
    Reader::new(io::BufReader::new(
        File::open(bin).map_err(|e| err(bin, e))?,
    ))
    .map_err(|what| err(bin, what))?;
    let file = File::create(csv).map_err(|e| err(csv, e))?;
    convert_into(bin, file, csv)
}

/// Where the binary log of a CSV log path goes: the same name with `.bin` for its extension.
pub fn binary_path(csv: &Path) -> PathBuf {
    csv.with_extension("bin")
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cols(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("c{i}")).collect()
    }

    #[test]
    fn round_trip_with_growth_and_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        let mut log = CycleLog::create(&p, &cols(3), Some(2)).unwrap();
        for i in 0..300 {
            let i = f64::from(i);
            log.record(&[i, -i * 0.1, f64::NAN]).unwrap();
        }
        assert!(log.record(&[1.0]).is_err());
        // a known duration of 2 records, passed: no grower, the writer grew it (a page holds
        // 127 records of 4 words, two pages 255)
        assert_eq!(log.grown_in_loop(), 2);
        let len_before = std::fs::metadata(&p).unwrap().len();
        log.finish().unwrap();
        let d = read(&p).unwrap();
        assert_eq!(d.columns, cols(3));
        assert_eq!(d.rows(), 300);
        assert_eq!(d.row(4)[1], -0.4);
        assert!(d.row(4)[2].is_nan());
        // truncated to the 300 records (room for 511 was there)
        let len = std::fs::metadata(&p).unwrap().len();
        assert!(len < len_before);
        assert_eq!(len, 16 + 9 + 7 + 300 * 32);
    }

    #[test]
    fn the_grower_keeps_ahead_of_the_writer() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        // no duration: the default capacity, then growth ahead by the grower thread
        let mut log = CycleLog::create(&p, &cols(2), None).unwrap();
        let grower = log.spawn_grower();
        let first = log.capacity;
        let mut i = 0u64;
        while i < 3 * first {
            log.record(&[i as f64, -(i as f64)]).unwrap();
            i += 1;
            if i.is_multiple_of(1000) {
                // a loop's pace, compressed: the grower gets its turn
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        }
        assert_eq!(
            log.grown_in_loop(),
            0,
            "the writer never grew the file itself"
        );
        assert!(log.capacity >= 4 * first, "{} vs {first}", log.capacity);
        log.finish().unwrap();
        grower.join().unwrap();
        let d = read(&p).unwrap();
        assert_eq!(d.rows() as u64, 3 * first);
        assert_eq!(d.row(2 * first as usize + 7)[1], -((2 * first + 7) as f64));
    }

    #[test]
    fn what_a_crash_leaves_reads_up_to_the_last_record() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        let mut log = CycleLog::create(&p, &cols(2), Some(100)).unwrap();
        for i in 0..7 {
            log.record(&[f64::from(i), 1.0]).unwrap();
        }
        // no finish: the file keeps its 100-record size with zeros after the 7
        std::mem::forget(log);
        let d = read(&p).unwrap();
        assert_eq!(d.rows(), 7);
        // a torn record (values written, the commit word not) ends the log too
        let mut bytes = std::fs::read(&p).unwrap();
        let data: usize = 16 + 6;
        let data = data.div_ceil(8) * 8;
        bytes[data + 7 * 24..data + 7 * 24 + 8].copy_from_slice(&9.0f64.to_le_bytes());
        assert_eq!(parse(&bytes).unwrap().rows(), 7);
    }

    #[test]
    fn a_huge_duration_is_capped_and_a_live_log_is_not_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        // u64::MAX records would overflow the size: the reservation is capped, the log works
        let mut log = CycleLog::create(&p, &cols(2), Some(u64::MAX)).unwrap();
        assert!(
            (MAX_INITIAL_CAPACITY..MAX_INITIAL_CAPACITY + 4096).contains(&log.capacity),
            "{}",
            log.capacity
        );
        log.record(&[1.0, 2.0]).unwrap();
        // a second writer of the same file is refused, and the first one's log is intact
        let e = CycleLog::create(&p, &cols(2), Some(10))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("in use by another uvms-hil"), "{e}");
        log.record(&[3.0, 4.0]).unwrap();
        log.finish().unwrap();
        assert_eq!(read(&p).unwrap().values, vec![1.0, 2.0, 3.0, 4.0]);
        // once it is closed the path is free again; discard removes the file
        let log = CycleLog::create(&p, &cols(2), Some(10)).unwrap();
        log.discard();
        assert!(!p.exists());
        // a column name with a line break would make the header unreadable
        assert!(CycleLog::create(&p, &["a\nb".to_string()], None).is_err());
        assert_eq!(file_len(24, usize::MAX / 8, 2), None);
    }

    #[test]
    fn streamed_csv_equals_the_in_memory_one() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        let mut log = CycleLog::create(&p, &cols(3), Some(3)).unwrap();
        for i in 0..7 {
            let x = f64::from(i) * 0.1;
            log.record(&[x, -x, 1e-9 * x]).unwrap();
        }
        log.finish().unwrap();
        let mut streamed = Vec::new();
        assert_eq!(
            convert_into(&p, &mut streamed, Path::new("mem")).unwrap(),
            7
        );
        let mut whole = Vec::new();
        write_csv(&read(&p).unwrap(), &mut whole).unwrap();
        assert_eq!(streamed, whole);
        // the output's errors name the output and keep their kind
        struct Closed;
        impl Write for Closed {
            fn write(&mut self, _: &[u8]) -> io::Result<usize> {
                Err(io::ErrorKind::BrokenPipe.into())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let e = convert_into(&p, Closed, Path::new("pipe")).unwrap_err();
        assert_eq!(
            (e.path.as_path(), e.kind),
            (Path::new("pipe"), Some(io::ErrorKind::BrokenPipe))
        );
    }

    #[test]
    fn csv_is_the_shortest_round_trip_text() {
        let d = LogData {
            columns: vec!["t".into(), "x".into()],
            values: vec![0.001, 0.1 + 0.2, 2.0, -1.5e-7],
        };
        let mut out = Vec::new();
        write_csv(&d, &mut out).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "t,x\n0.001,0.30000000000000004\n2,-0.00000015\n"
        );
        assert_eq!(binary_path(Path::new("a/b.csv")), Path::new("a/b.bin"));
    }

    #[test]
    fn refuses_what_is_not_a_log() {
        assert!(parse(b"hello").is_err());
        assert!(parse(b"UVMSCLG1\x02\0\0\0\xff\0\0\0").is_err());
        assert!(parse(b"UVMSCLG1\x02\0\0\0\x02\0\0\0a\n").is_err()); // 2 columns, 1 name
    }

    proptest! {
        // The reader never panics and never takes a record past a bad commit word, whatever
        // the bytes after a valid header.
        #[test]
        fn parse_survives_arbitrary_bytes(tail in proptest::collection::vec(any::<u8>(), 0..400)) {
            let (mut bytes, _) = header(&cols(2));
            bytes.extend_from_slice(&tail);
            let d = parse(&bytes).unwrap();
            for i in 0..d.rows() {
                let at = 24 + i * 24 + 16;
                let w = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
                prop_assert_eq!(w, i as u64 + 1);
            }
        }

        #[test]
        fn parse_of_garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = parse(&bytes);
        }
    }
}
