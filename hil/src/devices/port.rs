//! A serial port opened for the runner: exclusive, raw, the baud rate set; reads that wait at
//! most until a deadline, and a non-blocking drain.
//!
//! Over the `serialport` crate's `TTYPort`: it opens the port with `O_NOCTTY`, takes `TIOCEXCL`
//! and an exclusive `flock` (so a second runner, or a terminal program, cannot share the bus),
//! and sets raw mode. The descriptor is then made non-blocking and the per-cycle I/O is plain
//! `read(2)` / `write(2)` on it: a wait for a reply is one `ppoll` until the deadline and one
//! `read`; the IMU is drained by one `read` that returns what is queued; a write is one
//! `write`. (Through `TTYPort`'s `Read`/`Write` each of those was a `poll` more, and the drain
//! an `ioctl(FIONREAD)` more: three system calls for one.) None of this allocates, a timeout
//! included. Each of those calls is timed by [`io_meter`], so that the loop can tell its own
//! time from its I/O.

use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serialport::{ClearBuffer, SerialPort, TTYPort};

use crate::cycle::Fault;
use crate::io_meter;

/// An open serial port.
pub struct Port {
    tty: TTYPort,
    path: PathBuf,
}

impl std::fmt::Debug for Port {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Port").field("path", &self.path).finish()
    }
}

/// Why a port would not open, in words for a person at the rig.
fn open_hint(e: &serialport::Error, path: &Path) -> String {
    let busy = matches!(e.kind(), serialport::ErrorKind::NoDevice)
        || e.description.contains("busy")
        || e.description.contains("lock");
    let missing =
        matches!(e.kind(), serialport::ErrorKind::Io(io::ErrorKind::NotFound)) || !path.exists();
    if missing {
        format!(
            "cannot open {}: no such port (is the adapter plugged in? `ls /dev/serial/by-id/`)",
            path.display()
        )
    } else if busy {
        format!(
            "cannot open {}: busy, another program has it open ({}; `fuser -v {}` names it)",
            path.display(),
            e.description,
            path.display()
        )
    } else {
        format!("cannot open {}: {}", path.display(), e.description)
    }
}

impl Port {
    /// Opens `path` at `baud` for the device `what` (named in the error with the port).
    pub fn open(what: &str, path: &Path, baud: u32) -> Result<Port, Fault> {
        let name = path.to_string_lossy();
        let tty = serialport::new(name, baud)
            .timeout(Duration::ZERO)
            .exclusive(true)
            .open_native()
            .map_err(|e| Fault::new(what, open_hint(&e, path)))?;
        // bytes that arrived before the raw mode and the baud rate were in force are noise
        let _ = tty.clear(ClearBuffer::Input);
        // Non-blocking: every read and write below is one system call that never waits; the
        // waits are this module's `ppoll`s, bounded by a deadline.
        let fd = tty.as_raw_fd();
        // SAFETY: fcntl on a descriptor we own, with integer arguments only.
        let set = unsafe {
            let flags = libc::fcntl(fd, libc::F_GETFL);
            flags >= 0 && libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) == 0
        };
        if !set {
            return Err(Fault::new(
                what,
                format!(
                    "cannot make {} non-blocking: {}",
                    path.display(),
                    io::Error::last_os_error()
                ),
            ));
        }
        Ok(Port {
            tty,
            path: path.to_path_buf(),
        })
    }

    /// The path it was opened with.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads what arrives before `deadline` (at least one byte, as soon as there is one), or
    /// returns 0 when the deadline passes first: one `ppoll`, then one `read(2)`.
    pub fn read_until(&mut self, buf: &mut [u8], deadline: Instant) -> io::Result<usize> {
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Ok(0);
            }
            if !wait_for(self.fd(), libc::POLLIN, deadline - now)? {
                continue;
            }
            match raw_read(self.fd(), buf)? {
                0 => continue, // woken, but nothing there (another reader, a hang-up race)
                n => return Ok(n),
            }
        }
    }

    /// Reads what is queued now, without waiting (0 when nothing is): one `read(2)` on the
    /// non-blocking descriptor.
    pub fn read_available(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        raw_read(self.fd(), buf)
    }

    /// Discards everything queued now; returns how many bytes that was.
    pub fn discard_input(&mut self, scratch: &mut [u8]) -> io::Result<usize> {
        let mut total = 0;
        // bounded: a babbling device cannot keep the cycle here
        for _ in 0..16 {
            let n = self.read_available(scratch)?;
            if n == 0 {
                break;
            }
            total += n;
        }
        Ok(total)
    }

    /// Writes all of `bytes`, waiting at most `timeout` for room in the output buffer: one
    /// `write(2)` when there is room, as there is on every cycle.
    pub fn write_all(&mut self, bytes: &[u8], timeout: Duration) -> io::Result<()> {
        let deadline = Instant::now() + timeout;
        let mut rest = bytes;
        while !rest.is_empty() {
            let fd = self.fd();
            // SAFETY: `rest` is a live slice of `rest.len()` bytes; the descriptor is ours.
            let r =
                io_meter::timed(|| unsafe { libc::write(fd, rest.as_ptr().cast(), rest.len()) });
            if r > 0 {
                rest = &rest[r as usize..];
                continue;
            }
            let e = io::Error::last_os_error();
            match e.raw_os_error() {
                Some(libc::EINTR) => continue,
                Some(libc::EAGAIN) => {
                    let now = Instant::now();
                    if now >= deadline || !wait_for(self.fd(), libc::POLLOUT, deadline - now)? {
                        return Err(io::ErrorKind::TimedOut.into());
                    }
                }
                _ if r == 0 => return Err(io::ErrorKind::WriteZero.into()),
                _ => return Err(e),
            }
        }
        Ok(())
    }

    /// The descriptor (the emergency paths write to it; the guardian gets a duplicate).
    pub fn raw_fd(&self) -> RawFd {
        self.fd()
    }

    fn fd(&self) -> RawFd {
        self.tty.as_raw_fd()
    }
}

/// One `read(2)` on a non-blocking descriptor: the bytes read, 0 when none are queued.
fn raw_read(fd: RawFd, buf: &mut [u8]) -> io::Result<usize> {
    loop {
        // SAFETY: `buf` is a live, writable slice of `buf.len()` bytes; the descriptor is ours.
        let r = io_meter::timed(|| unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) });
        if r >= 0 {
            return Ok(r as usize);
        }
        let e = io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EINTR) => continue,
            Some(libc::EAGAIN) => return Ok(0),
            _ => return Err(e),
        }
    }
}

/// Waits at most `timeout` for `fd` to be ready for `events` (or hung up, or in error: the
/// call that follows says which); `false` when the time ran out or a signal came. Allocates
/// nothing.
fn wait_for(fd: RawFd, events: libc::c_short, timeout: Duration) -> io::Result<bool> {
    let mut p = libc::pollfd {
        fd,
        events,
        revents: 0,
    };
    #[cfg(target_os = "linux")]
    let r = {
        let ts = libc::timespec {
            tv_sec: timeout.as_secs().min(3600) as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        // SAFETY: ppoll reads `ts` and reads and writes the one pollfd, both live on this
        // stack frame for the call; a NULL signal mask leaves the thread's mask as it is.
        io_meter::timed(|| unsafe { libc::ppoll(&mut p, 1, &ts, std::ptr::null()) })
    };
    #[cfg(not(target_os = "linux"))]
    let r = {
        let ms = timeout.as_micros().div_ceil(1000).min(3_600_000) as libc::c_int;
        // SAFETY: poll reads and writes the one pollfd, live on this stack frame for the call.
        io_meter::timed(|| unsafe { libc::poll(&mut p, 1, ms) })
    };
    if r < 0 {
        let e = io::Error::last_os_error();
        return if e.kind() == io::ErrorKind::Interrupted {
            Ok(false)
        } else {
            Err(e)
        };
    }
    Ok(r > 0)
}
