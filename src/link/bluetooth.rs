//! The Bluetooth link: a paired NXT reached through a serial device file (`/dev/rfcomm0` after
//! `rfcomm bind`, a Windows COM port, `/dev/tty.NXT-DevB-1` on macOS) or any tty speaking the
//! same framing, such as the virtual brick's pty (`nxt-learn virtual-brick --pty`).
//!
//! Owns the byte stream: every telegram goes out behind its 2-byte little-endian length in one
//! `write_all`; replies are reassembled from however the OS chunks them (a short read is
//! normal) with `nxt_protocol`'s framing `Reassembler`, which also resynchronises after
//! garbage. A frame that is not the reply we wait for (wrong opcode: a late reply to an earlier
//! request) is skipped with a warning. The whole read has one deadline (`OpenOptions::timeout`)
//! after which the exchange fails with [`LinkError::Timeout`]. Typed operations are
//! [`crate::brick`]'s.
//!
//! Pipelining ([`Link::exchange_pipelined`]: several telegrams out before any reply is read) is
//! implemented but **off unless `OpenOptions::pipeline` is `Some(true)`**: the firmware queues
//! telegrams in order (reference Part II §7), but whether the BlueCore/RFCOMM path keeps the
//! replies is unverified on hardware. At most [`MAX_OUTSTANDING`] replies are outstanding.
//!
//! Blocking: an exchange blocks the calling thread for at most the timeout, never longer. On
//! unix the descriptor is non-blocking (`O_NONBLOCK`): serialport polls and then reads, and
//! another process reading the same tty (ModemManager probing an rfcomm port) can take the
//! bytes between the two, which left a blocking `read` waiting forever past `--timeout`. Now
//! such a read returns `EAGAIN` and the loop checks the deadline again within `POLL` (20 ms). Writes
//! are bounded the same way; on Windows the port's own COMMTIMEOUTS bound both. Key type:
//! [`BluetoothLink`].

use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nxt_protocol::framing::{self, Reassembler};

use super::{expects_reply, Link, LinkError, LinkKind, OpenOptions};

/// The baud rate asked for; a virtual SPP port ignores it.
const BAUD: u32 = 115_200;
/// Longest telegram we accept from the brick: a Bluetooth READ IO MAP reply (9 + 119 bytes).
const MAX_REPLY: u16 = framing::BT_MAX_LEN;
/// Most replies outstanding in a pipelined group. The brick has two reply slots and drops a
/// reply finding both busy (`d_bt.r` `BTSendMsg`; modelled in `sim::firmware::bt_uart`); it
/// makes one reply per 1 ms pass and a reply takes (n + 2) × 21.7 µs at 460.8 kbaud, so the
/// observation's three (≤ 1 ms each) are safe unless the radio holds CTS, while three 119-byte
/// replies in a row would lose the third. `nxt-learn doctor`'s probe tests the real brick.
pub const MAX_OUTSTANDING: usize = 3;
/// How long one `read` call may block before we check the deadline again.
const POLL: Duration = Duration::from_millis(20);

/// A serial device carrying length-prefixed NXT telegrams.
pub struct BluetoothLink {
    port: Box<dyn serialport::SerialPort>,
    path: PathBuf,
    timeout: Duration,
    pipeline: bool,
    reassembler: Reassembler,
    frame_buf: Vec<u8>,
}

impl std::fmt::Debug for BluetoothLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BluetoothLink")
            .field("path", &self.path)
            .field("timeout", &self.timeout)
            .field("pipeline", &self.pipeline)
            .finish()
    }
}

/// The hint for a path that does not exist.
pub fn not_found_hint(path: &Path) -> String {
    format!(
        "no serial device {}: pair the brick first, then on Linux `sudo rfcomm bind 0 00:16:53:xx:xx:xx` \
         gives /dev/rfcomm0; on Windows use the paired brick's outgoing COM port (COM5); on macOS \
         /dev/tty.NXT-DevB-1 (run `nxt-learn list`, or try --port sim to run without a robot)",
        path.display()
    )
}

/// Map an error from opening the serial device.
fn open_error(e: serialport::Error, path: &Path) -> LinkError {
    match e.kind() {
        serialport::ErrorKind::NoDevice => LinkError::Busy(format!(
            "port busy or brick not paired (tried {}): close other programs using it and check the pairing",
            path.display()
        )),
        serialport::ErrorKind::Io(ErrorKind::NotFound) => LinkError::NotFound(not_found_hint(path)),
        serialport::ErrorKind::Io(ErrorKind::PermissionDenied) => {
            LinkError::PermissionDenied(format!(
                "permission denied opening {}: add yourself to the dialout group (sudo usermod -aG dialout $USER, then log in again)",
                path.display()
            ))
        }
        _ => LinkError::Io {
            what: format!(
                "opening {} (is the brick on, paired and in range?)",
                path.display()
            ),
            cause: std::io::Error::other(e.description),
        },
    }
}

/// Open the serial device at `path`.
pub fn open(path: &Path, opts: &OpenOptions) -> Result<Box<dyn Link>, LinkError> {
    Ok(Box::new(BluetoothLink::open(path, opts)?))
}

impl BluetoothLink {
    /// Open and configure the serial device at `path` (8N1, no flow control, raw).
    pub fn open(path: &Path, opts: &OpenOptions) -> Result<Self, LinkError> {
        // serialport reports a missing file as an opaque error on some systems; say it plainly.
        if !path.exists() && !looks_like_com_port(path) {
            return Err(LinkError::NotFound(not_found_hint(path)));
        }
        // The OS would say "Not a typewriter" (ENOTTY) once the file is open.
        if std::fs::metadata(path).is_ok_and(|m| m.is_file() || m.is_dir()) {
            return Err(LinkError::NotFound(format!(
                "{} is a {}, not a serial port: give the Bluetooth serial device (e.g. /dev/rfcomm0, COM5) or a virtual-brick --link",
                path.display(),
                if path.is_dir() { "directory" } else { "regular file" }
            )));
        }
        let port = open_port(path)?;
        let _ = port.clear(serialport::ClearBuffer::All);
        tracing::info!(path = %path.display(), "opened bluetooth/serial link");
        Ok(Self {
            port,
            path: path.to_path_buf(),
            timeout: opts.timeout,
            pipeline: opts.pipeline.unwrap_or(false),
            reassembler: Reassembler::with_max_len(MAX_REPLY),
            frame_buf: Vec::with_capacity(MAX_REPLY as usize + 2),
        })
    }

    fn io_error(&self, what: &str, e: std::io::Error) -> LinkError {
        match e.kind() {
            ErrorKind::BrokenPipe
            | ErrorKind::ConnectionReset
            | ErrorKind::ConnectionAborted
            | ErrorKind::NotConnected
            | ErrorKind::UnexpectedEof => {
                LinkError::Disconnected(format!("{} ({what}): {e}", self.path.display()))
            }
            // EIO is what a tty gives when the other end (rfcomm, pty master) went away.
            _ if e.raw_os_error() == Some(5) => {
                LinkError::Disconnected(format!("{} ({what}): {e}", self.path.display()))
            }
            _ => LinkError::Io {
                what: format!("{what} on {}", self.path.display()),
                cause: e,
            },
        }
    }

    fn send(&mut self, telegram: &[u8]) -> Result<(), LinkError> {
        self.frame_buf.clear();
        framing::frame(telegram, &mut self.frame_buf)
            .map_err(|e| LinkError::Garbled(e.to_string()))?;
        let bytes = std::mem::take(&mut self.frame_buf);
        let res = self.write_frame(&bytes, deadline_after(self.timeout));
        self.frame_buf = bytes;
        res
    }

    /// Write all of `bytes` or fail by `deadline`. No `flush`: serialport's is `tcdrain`, which
    /// waits without bound for a peer that stopped reading, and the bytes go out without it.
    fn write_frame(&mut self, bytes: &[u8], deadline: Instant) -> Result<(), LinkError> {
        let mut done = 0;
        while done < bytes.len() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                // The frame is torn on the wire; the next exchange's `discard_stale` and the
                // brick's own resynchronisation deal with the rest.
                return Err(LinkError::Timeout {
                    timeout: self.timeout,
                    what: format!(
                        "sending ({done} of {} bytes written) on {}",
                        bytes.len(),
                        self.path.display()
                    ),
                });
            }
            let _ = self.port.set_timeout(left.min(POLL));
            match self.port.write(&bytes[done..]) {
                Ok(0) => {
                    return Err(LinkError::Disconnected(format!(
                        "{} (sending): the device accepts no more bytes",
                        self.path.display()
                    )))
                }
                Ok(n) => done += n,
                Err(e) if try_again(&e) => {}
                Err(e) => return Err(self.io_error("sending", e)),
            }
        }
        Ok(())
    }

    /// Wait until the reply to `request` is reassembled or `deadline` passes.
    fn receive(&mut self, request: &[u8], deadline: Instant) -> Result<Vec<u8>, LinkError> {
        let opcode = request.get(1).copied().unwrap_or(0);
        let mut buf = [0u8; 256];
        loop {
            while let Some(frame) = self.reassembler.poll_telegram() {
                match frame {
                    Ok(t) if answers(request, &t) => return Ok(t),
                    Ok(t) => tracing::warn!(
                        path = %self.path.display(),
                        got = %hex::encode(&t),
                        "skipping a frame that is not the reply to opcode 0x{opcode:02X}"
                    ),
                    Err(e) => tracing::warn!(
                        path = %self.path.display(),
                        "resynchronising the serial stream: {e}"
                    ),
                }
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(LinkError::Timeout {
                    timeout: self.timeout,
                    what: format!("reply to opcode 0x{opcode:02X} on {}", self.path.display()),
                });
            }
            let _ = self.port.set_timeout(left.min(POLL));
            match self.port.read(&mut buf) {
                Ok(0) => {}
                Ok(n) => self.reassembler.handle_bytes(&buf[..n]),
                Err(e) if try_again(&e) => {}
                Err(e) => return Err(self.io_error("reading", e)),
            }
        }
    }

    /// Drop whatever a timed-out exchange left behind, so its late reply is not taken for the
    /// next one.
    fn discard_stale(&mut self) {
        let _ = self.port.clear(serialport::ClearBuffer::Input);
        self.reassembler = Reassembler::with_max_len(MAX_REPLY);
    }
}

/// True when `reply` can be the answer to `request`: same opcode, and for READ/WRITE IO MAP
/// the same module id (the reply echoes it), so that when the brick drops the reply to one of
/// two pipelined IO map reads the other's reply is not taken for it.
fn answers(request: &[u8], reply: &[u8]) -> bool {
    if reply.len() < 3 || reply[0] != 0x02 || Some(&reply[1]) != request.get(1) {
        return false;
    }
    match (request.first(), request.get(1)) {
        (Some(0x01), Some(0x94 | 0x95)) => match (request.get(2..6), reply.get(3..7)) {
            (Some(want), Some(got)) => want == got,
            // A reply too short to echo the id is an error reply; let the decoder judge it.
            _ => true,
        },
        _ => true,
    }
}

/// `timeout` from now; a timeout too long for the platform's `Instant` waits "forever" (a year)
/// rather than panicking on overflow.
fn deadline_after(timeout: Duration) -> Instant {
    let now = Instant::now();
    now.checked_add(timeout)
        .or_else(|| now.checked_add(Duration::from_secs(365 * 24 * 3600)))
        .unwrap_or(now)
}

/// Open the port, on unix with `O_NONBLOCK` set again after serialport cleared it (see the
/// module comment for why a blocking descriptor can hang past the deadline).
#[cfg(unix)]
fn open_port(path: &Path) -> Result<Box<dyn serialport::SerialPort>, LinkError> {
    use std::os::fd::AsRawFd;

    use nix::fcntl::{fcntl, FcntlArg, OFlag};

    let port = serialport::new(path.to_string_lossy(), BAUD)
        .timeout(POLL)
        .open_native()
        .map_err(|e| open_error(e, path))?;
    let fd = port.as_raw_fd();
    let flags = fcntl(fd, FcntlArg::F_GETFL)
        .map(OFlag::from_bits_truncate)
        .and_then(|f| fcntl(fd, FcntlArg::F_SETFL(f | OFlag::O_NONBLOCK)));
    if let Err(e) = flags {
        return Err(LinkError::Io {
            what: format!("making {} non-blocking", path.display()),
            cause: std::io::Error::from(e),
        });
    }
    Ok(Box::new(port))
}

#[cfg(not(unix))]
fn open_port(path: &Path) -> Result<Box<dyn serialport::SerialPort>, LinkError> {
    serialport::new(path.to_string_lossy(), BAUD)
        .timeout(POLL)
        .open()
        .map_err(|e| open_error(e, path))
}

fn looks_like_com_port(path: &Path) -> bool {
    let s = path.to_string_lossy().to_ascii_uppercase();
    s.starts_with("COM") || s.starts_with(r"\\.\COM")
}

impl Link for BluetoothLink {
    fn exchange(&mut self, telegram: &[u8]) -> Result<Option<Vec<u8>>, LinkError> {
        if !expects_reply(telegram) {
            self.send(telegram)?;
            return Ok(None);
        }
        self.discard_stale();
        self.send(telegram)?;
        let deadline = deadline_after(self.timeout);
        self.receive(telegram, deadline).map(Some)
    }

    fn exchange_overlapped(
        &mut self,
        telegrams: &[Vec<u8>],
    ) -> Result<Vec<Option<Vec<u8>>>, LinkError> {
        self.discard_stale();
        let mut replies = Vec::with_capacity(telegrams.len());
        // Send in groups holding at most MAX_OUTSTANDING reply-required telegrams, then read
        // that group's replies in order.
        let mut rest = telegrams;
        while !rest.is_empty() {
            let mut take = 0;
            let mut waiting = 0;
            while take < rest.len() && (waiting < MAX_OUTSTANDING || !expects_reply(&rest[take])) {
                if expects_reply(&rest[take]) {
                    waiting += 1;
                }
                take += 1;
            }
            let (group, tail) = rest.split_at(take);
            for t in group {
                self.send(t)?;
            }
            let deadline = deadline_after(self.timeout);
            for t in group {
                if expects_reply(t) {
                    replies.push(Some(self.receive(t, deadline)?));
                } else {
                    replies.push(None);
                }
            }
            rest = tail;
        }
        Ok(replies)
    }

    fn can_pipeline(&self) -> bool {
        self.pipeline
    }

    fn kind(&self) -> LinkKind {
        LinkKind::Bluetooth
    }

    fn describe(&self) -> String {
        format!("bt {}", self.path.display())
    }
}

/// Serial devices that may be a paired NXT: `/dev/rfcomm*` (Linux), `/dev/tty.NXT*` and
/// `/dev/*-DevB*` (macOS). Windows COM ports cannot be told apart here and are not listed.
pub fn candidates() -> Vec<PathBuf> {
    let Ok(dir) = std::fs::read_dir("/dev") else {
        return Vec::new();
    };
    let mut found: Vec<PathBuf> = dir
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                n.starts_with("rfcomm") || n.starts_with("tty.NXT") || n.contains("-DevB")
            })
        })
        .collect();
    found.sort();
    found
}

/// A port's read or write that timed out or was interrupted: the loop around it tries
/// again until its own deadline.
fn try_again(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_path_says_how_to_pair() {
        let opts = OpenOptions::new(crate::clock::WallClock::shared());
        let e = BluetoothLink::open(Path::new("/dev/nxt-learn-no-such-port"), &opts).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, LinkError::NotFound(_)), "{e:?}");
        assert!(msg.contains("/dev/nxt-learn-no-such-port"), "{msg}");
        assert!(msg.contains("rfcomm bind"), "{msg}");
        assert!(msg.contains("COM"), "{msg}");
    }

    #[test]
    fn io_map_replies_are_matched_by_module_id() {
        let read_output = [0x01, 0x94, 0x01, 0x00, 0x02, 0x00, 0x20, 0x00, 0x24, 0x00];
        let input_reply = [0x02, 0x94, 0x00, 0x01, 0x00, 0x03, 0x00, 0x1B, 0x00];
        let output_reply = [0x02, 0x94, 0x00, 0x01, 0x00, 0x02, 0x00, 0x24, 0x00];
        assert!(!answers(&read_output, &input_reply));
        assert!(answers(&read_output, &output_reply));
        assert!(answers(&[0x00, 0x0B], &[0x02, 0x0B, 0x00, 0x10, 0x20]));
        assert!(!answers(&[0x00, 0x0B], &[0x02, 0x10, 0x00]));
    }

    #[test]
    fn busy_port_names_the_path() {
        let e = open_error(
            serialport::Error::new(serialport::ErrorKind::NoDevice, "busy"),
            Path::new("/dev/rfcomm0"),
        );
        assert!(e
            .to_string()
            .contains("port busy or brick not paired (tried /dev/rfcomm0)"));
    }
}
