//! The pty server: the virtual brick behind a pseudo-terminal, speaking Bluetooth framing
//! (2-byte little-endian length prefix) in real time, so any NXT client that opens a serial
//! device (nxt-python's devfile backend, nxt-learn's bluetooth link) can drive it.
//!
//! Owns the pseudo-terminal (nix `openpty`, raw mode by `cfmakeraw`), the optional symlink to
//! the slave (removed again on drop), and the serving loop: bytes from the master go through the
//! protocol's [`Reassembler`] (which resynchronises after garbage), each telegram reaches the
//! brick after the link model's request delay on the wall clock, and each reply is written after
//! the return delay with a **single `write()`** (nxt-python reads a reply body with one
//! `read()`). The brick itself is [`crate::sim::firmware`]'s; timing and faults are
//! [`crate::sim::link_model`]'s. Key types: [`PtyServer`], [`ServeOptions`]; [`serve`] runs
//! the loop until a stop flag is raised or a time limit passes.
//!
//! Clients may close and reopen the slave: the server keeps its own slave descriptor open, so
//! the master never sees a hang-up and the raw settings survive. A reply the client closed
//! before reading stays queued in the tty for the next opener unless that one flushes input
//! (nxt-python's `tty.setraw` does, with TCSAFLUSH). EIO/HUP on the master (which that
//! descriptor should prevent) are handled by waiting.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
use nxt_protocol::framing::{self, Reassembler, BT_MAX_LEN};

use crate::link::expects_reply;
use crate::sim::firmware::bt_uart::BtUart;
use crate::sim::firmware::{Interface, VirtualBrick};
use crate::sim::link_model::{
    Fault, FaultPlan, LinkModel, LinkModelKind, ReplyFate, BACK_TO_BACK_HOLD,
};

/// Why the pty server could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    /// The OS refused a pseudo-terminal operation.
    #[error("{what}: {source}")]
    Os {
        /// What we were doing.
        what: String,
        /// The error number.
        #[source]
        source: Errno,
    },
    /// The `--link` symlink could not be made.
    #[error("cannot make the symlink {path}: {source} (is something else at that path?)")]
    Link {
        /// The symlink path.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

fn os(what: impl Into<String>) -> impl FnOnce(Errno) -> PtyError {
    let what = what.into();
    move |source| PtyError::Os { what, source }
}

/// An open pseudo-terminal pair in raw mode, with an optional symlink to its slave.
#[derive(Debug)]
pub struct PtyServer {
    master: std::fs::File,
    /// Held so the master never sees a hang-up between clients.
    _slave: OwnedFd,
    slave_path: PathBuf,
    link: Option<PathBuf>,
}

impl PtyServer {
    /// Open a pseudo-terminal, make it raw, and point `link` (if given) at its slave.
    pub fn open(link: Option<&Path>) -> Result<Self, PtyError> {
        let pty = nix::pty::openpty(None, None).map_err(os("openpty"))?;
        let slave_path = nix::unistd::ttyname(pty.slave.as_fd()).map_err(os("ttyname"))?;
        let mut t = tcgetattr(pty.slave.as_fd()).map_err(os("tcgetattr on the pty"))?;
        cfmakeraw(&mut t);
        tcsetattr(pty.slave.as_fd(), SetArg::TCSANOW, &t).map_err(os("tcsetattr on the pty"))?;
        let flags =
            fcntl(pty.master.as_raw_fd(), FcntlArg::F_GETFL).map_err(os("fcntl F_GETFL"))?;
        let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
        fcntl(pty.master.as_raw_fd(), FcntlArg::F_SETFL(flags))
            .map_err(os("fcntl F_SETFL O_NONBLOCK"))?;
        let link = match link {
            Some(p) => {
                // Replace a stale symlink from an earlier run, never a real file.
                if p.symlink_metadata()
                    .is_ok_and(|m| m.file_type().is_symlink())
                {
                    let _ = std::fs::remove_file(p);
                }
                std::os::unix::fs::symlink(&slave_path, p).map_err(|source| PtyError::Link {
                    path: p.to_path_buf(),
                    source,
                })?;
                Some(p.to_path_buf())
            }
            None => None,
        };
        Ok(Self {
            master: std::fs::File::from(pty.master),
            _slave: pty.slave,
            slave_path,
            link,
        })
    }

    /// The slave device clients open (`/dev/pts/N`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The symlink made to the slave, if any.
    pub fn link_path(&self) -> Option<&Path> {
        self.link.as_deref()
    }
}

impl Drop for PtyServer {
    fn drop(&mut self) {
        if let Some(p) = &self.link {
            // Only remove the link if it still points at our slave.
            if std::fs::read_link(p).is_ok_and(|t| t == self.slave_path) {
                let _ = std::fs::remove_file(p);
            }
        }
    }
}

/// How to serve.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Transport timing to imitate (bluetooth is what a serial client expects).
    pub link_model: LinkModelKind,
    /// Faults to inject, counted per telegram received.
    pub faults: Vec<Fault>,
    /// Seed of the link model's jitter.
    pub seed: u64,
    /// Stop after this long (wall clock); `None` = until the stop flag.
    pub exit_after: Option<Duration>,
}

/// What a serving run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Telegrams received.
    pub telegrams: u64,
    /// Replies written.
    pub replies: u64,
    /// Runs of garbage skipped by the reassembler.
    pub garbage_runs: u64,
}

/// Serve `brick` on `server` until `stop` is raised or `opts.exit_after` passes.
pub fn serve(
    server: &mut PtyServer,
    mut brick: VirtualBrick,
    opts: &ServeOptions,
    stop: &AtomicBool,
) -> Result<ServeStats, PtyError> {
    let start = Instant::now();
    let mut model = LinkModel::new(opts.link_model, opts.seed);
    let faults = FaultPlan::new(&opts.faults);
    if faults.drops_back_to_back() {
        brick.set_bt_uart(BtUart::held(BACK_TO_BACK_HOLD));
    }
    let mut reasm = Reassembler::with_max_len(BT_MAX_LEN);
    // (brick telegram id, telegram number) of the telegrams whose reply may come.
    let mut awaiting: VecDeque<(u64, u64)> = VecDeque::new();
    let mut outgoing: VecDeque<(Duration, Vec<u8>)> = VecDeque::new();
    let mut stats = ServeStats::default();
    let mut buf = [0u8; 1024];
    let mut lost = false;
    loop {
        let now = start.elapsed();
        if stop.load(Ordering::Relaxed) || opts.exit_after.is_some_and(|d| now >= d) {
            return Ok(stats);
        }
        if !lost && faults.disconnected(now, true) {
            tracing::warn!("injected disconnect: the virtual brick stops answering");
            lost = true;
        }
        write_due(&mut server.master, &mut outgoing, now, &mut stats);
        brick.run_until(now);
        collect_replies(
            &mut brick,
            &mut awaiting,
            &faults,
            &mut model,
            &mut outgoing,
            lost,
        );
        let wait = next_wait(&brick, &outgoing, now);
        let mut fds = [PollFd::new(server.master.as_fd(), PollFlags::POLLIN)];
        let timeout = PollTimeout::try_from(wait).unwrap_or(PollTimeout::ZERO);
        match poll(&mut fds, timeout) {
            Ok(0) | Err(Errno::EINTR) => continue,
            Ok(_) => {}
            Err(e) => return Err(os("poll on the pty master")(e)),
        }
        let revents = fds[0].revents().unwrap_or(PollFlags::empty());
        if revents.contains(PollFlags::POLLHUP) && !revents.contains(PollFlags::POLLIN) {
            // No client on the slave: wait for the next one.
            std::thread::sleep(Duration::from_millis(10));
            continue;
        }
        match server.master.read(&mut buf) {
            Ok(0) => std::thread::sleep(Duration::from_millis(10)),
            Ok(n) if !lost => {
                reasm.handle_bytes(&buf[..n]);
                let at = start.elapsed();
                while let Some(item) = reasm.poll_telegram() {
                    match item {
                        Ok(t) => {
                            stats.telegrams += 1;
                            let n = stats.telegrams;
                            let wants_reply = expects_reply(&t) && t.len() >= 2;
                            if !wants_reply {
                                faults.warn_if_inapplicable(n, &t);
                            }
                            let arrive = model.arrival(brick.now().max(at));
                            let id = brick.receive(arrive, Interface::Bluetooth, t);
                            if wants_reply {
                                awaiting.push_back((id, n));
                            }
                        }
                        Err(e) => {
                            stats.garbage_runs += 1;
                            tracing::warn!("pty: {e}");
                        }
                    }
                }
            }
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            // EIO: the slave side is closed; a client may come back.
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

/// How long poll may sleep: until the next reply is due, the next queued telegram's pass, or
/// 20 ms (to notice the stop flag).
fn next_wait(
    brick: &VirtualBrick,
    outgoing: &VecDeque<(Duration, Vec<u8>)>,
    now: Duration,
) -> Duration {
    let mut wait = Duration::from_millis(20);
    if let Some((due, _)) = outgoing.front() {
        wait = wait.min(due.saturating_sub(now));
    }
    if brick.pending(Interface::Bluetooth) > 0 {
        wait = wait.min(Duration::from_millis(1));
    }
    wait
}

/// Turn the brick's replies into framed writes due after the return delay, in order.
fn collect_replies(
    brick: &mut VirtualBrick,
    awaiting: &mut VecDeque<(u64, u64)>,
    faults: &FaultPlan,
    model: &mut LinkModel,
    outgoing: &mut VecDeque<(Duration, Vec<u8>)>,
    lost: bool,
) {
    if brick.is_asleep() {
        awaiting.clear();
    }
    while let Some(r) = brick.poll_reply_full() {
        // By id: a reply the brick's UART dropped leaves its telegram's entry behind, and the
        // entries before this reply's are those.
        while awaiting.front().is_some_and(|&(id, _)| id < r.id) {
            awaiting.pop_front();
        }
        let n = match awaiting.front() {
            Some(&(id, n)) if id == r.id => {
                awaiting.pop_front();
                n
            }
            _ => 0,
        };
        if lost {
            continue;
        }
        let mut reply = r.bytes;
        let extra = match faults.on_reply(n, &mut reply) {
            ReplyFate::Drop => continue,
            ReplyFate::Deliver { extra } => extra,
        };
        let mut due =
            r.produced + Duration::from_millis(1) + r.queued + model.reply_delay() + extra;
        // Replies leave in order even when the jitter would reorder them.
        if let Some((last, _)) = outgoing.back() {
            due = due.max(*last);
        }
        match framing::framed(&reply) {
            Ok(f) => outgoing.push_back((due, f)),
            Err(e) => tracing::warn!("pty: cannot frame a reply: {e}"),
        }
    }
}

/// Write every reply that is due, each with a single `write()`.
fn write_due(
    master: &mut std::fs::File,
    outgoing: &mut VecDeque<(Duration, Vec<u8>)>,
    now: Duration,
    stats: &mut ServeStats,
) {
    while outgoing.front().is_some_and(|(due, _)| *due <= now) {
        let Some((_, f)) = outgoing.pop_front() else {
            break;
        };
        match master.write(&f) {
            Ok(n) if n == f.len() => stats.replies += 1,
            Ok(n) => {
                // A pty takes 4 KiB at once, so this means the client stopped reading.
                tracing::warn!("pty: short write ({n} of {} bytes); finishing it", f.len());
                let _ = master.write_all(&f[n..]);
                stats.replies += 1;
            }
            Err(e) => tracing::warn!("pty: reply lost: {e}"),
        }
    }
}
