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
//! store. The file grows by doubling (`ftruncate`, `posix_fallocate` and a new mapping); with a
//! known duration it is sized once, at start-up, so the loop never grows it. A growth is a rare stall of the loop
//! (at 1 kHz and 40 columns, the first after 2^k minutes), and counts as an overrun if it
//! makes one.

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Read, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

const MAGIC: &[u8; 8] = b"UVMSCLG1";
/// Records a log without a known length starts with (about a minute at 1 kHz).
const DEFAULT_CAPACITY: u64 = 65_536;
/// The most records reserved at start-up, whatever the duration (about 17 minutes at 1 kHz,
/// 380 MB at 45 columns): a longer run grows the file. (With `mlockall` in force a mapping is
/// locked and populated when it is made.)
const MAX_INITIAL_CAPACITY: u64 = 1 << 20;

/// The file's length for `capacity` records of `columns` values after `data` header bytes, if
/// it fits in a `u64` and in this machine's address space.
fn file_len(data: usize, columns: usize, capacity: u64) -> Option<(u64, usize)> {
    let record = 8u64.checked_mul(columns as u64 + 1)?;
    let len = record.checked_mul(capacity)?.checked_add(data as u64)?;
    Some((len, usize::try_from(len).ok()?))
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

/// A mapping of the whole file, read-write and shared (the stores go to the page cache).
struct Mapping {
    ptr: *mut u8,
    len: usize,
}

impl Mapping {
    fn new(file: &File, len: usize) -> io::Result<Mapping> {
        // SAFETY: a fresh shared mapping of `len` bytes of a file we opened read-write and
        // sized to at least `len`; the kernel picks the address; the result is checked.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        Ok(Mapping {
            ptr: ptr.cast(),
            len,
        })
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: `ptr`/`len` are the mapping `new` made, unmapped once, here; no reference
        // into it outlives `self` (the writer hands out none).
        unsafe { libc::munmap(self.ptr.cast(), self.len) };
    }
}

/// The writer the loop holds. One record a cycle with [`CycleLog::record`]: no allocation and,
/// unless the file must grow, no system call.
pub struct CycleLog {
    file: File,
    path: PathBuf,
    map: Mapping,
    columns: usize,
    data: usize,
    capacity: u64,
    records: u64,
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
        let (len, size) = file_len(data, columns.len(), capacity)
            .ok_or_else(|| err(path, "the log's size does not fit this machine"))?;
        reserve(&file, len)
            .map_err(|e| err(path, format!("cannot reserve {len} bytes for the log: {e}")))?;
        let map = Mapping::new(&file, size).map_err(|e| err(path, e))?;
        // SAFETY: the mapping is `len >= h.len()` bytes long and nothing else refers to it.
        unsafe { std::ptr::copy_nonoverlapping(h.as_ptr(), map.ptr, h.len()) };
        Ok(CycleLog {
            file,
            path: path.to_path_buf(),
            map,
            columns: columns.len(),
            data,
            capacity,
            records: 0,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Records so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    fn grow(&mut self) -> Result<(), LogError> {
        let capacity = self.capacity.saturating_mul(2);
        let (len, size) = file_len(self.data, self.columns, capacity)
            .ok_or_else(|| err(&self.path, "the log cannot grow further on this machine"))?;
        reserve(&self.file, len).map_err(|e| {
            err(
                &self.path,
                format!("cannot grow the log to {len} bytes: {e}"),
            )
        })?;
        self.map = Mapping::new(&self.file, size).map_err(|e| err(&self.path, e))?;
        self.capacity = capacity;
        Ok(())
    }

    /// Appends one record; `values` must have the log's number of columns.
    pub fn record(&mut self, values: &[f64]) -> Result<(), LogError> {
        if values.len() != self.columns {
            return Err(err(
                &self.path,
                format!(
                    "a record of {} values for {} columns",
                    values.len(),
                    self.columns
                ),
            ));
        }
        if self.records == self.capacity {
            self.grow()?;
        }
        let at = self.data + self.records as usize * 8 * (self.columns + 1);
        // SAFETY: the record `at .. at + 8 (n + 1)` lies inside the mapping (records <
        // capacity, and the file and the mapping hold `capacity` records), 8-byte aligned
        // (mmap returns a page-aligned address, `data` and the record size are multiples of
        // 8); this writer is the mapping's only user, so no reference aliases the stores.
        unsafe {
            let dst = self.map.ptr.add(at).cast::<u64>();
            for (i, v) in values.iter().enumerate() {
                dst.add(i).write(v.to_bits().to_le());
            }
            // the commit word last: a reader never takes a record whose values are not there
            let commit = &*dst.add(self.columns).cast::<AtomicU64>();
            commit.store((self.records + 1).to_le(), Ordering::Release);
        }
        self.records += 1;
        Ok(())
    }

    /// A start-up that did not go ahead: the file removed (it has no record).
    pub fn discard(self) {
        let CycleLog { map, path, .. } = self;
        drop(map);
        let _ = std::fs::remove_file(path);
    }

    /// The orderly end: the file truncated to its records. Returns the path.
    pub fn finish(self) -> Result<PathBuf, LogError> {
        let len = self.data as u64 + self.records * 8 * (self.columns as u64 + 1);
        let CycleLog {
            file, path, map, ..
        } = self;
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
        for i in 0..5 {
            let i = f64::from(i);
            log.record(&[i, -i * 0.1, f64::NAN]).unwrap();
        }
        assert!(log.record(&[1.0]).is_err());
        let len_before = std::fs::metadata(&p).unwrap().len();
        log.finish().unwrap();
        let d = read(&p).unwrap();
        assert_eq!(d.columns, cols(3));
        assert_eq!(d.rows(), 5);
        assert_eq!(d.row(4)[1], -0.4);
        assert!(d.row(4)[2].is_nan());
        // truncated to the five records (room for eight was there after two growths)
        let len = std::fs::metadata(&p).unwrap().len();
        assert!(len < len_before);
        assert_eq!(len, 16 + 9 + 7 + 5 * 32);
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
        assert_eq!(log.capacity, MAX_INITIAL_CAPACITY);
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
