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

use crate::sim::firmware::bt_uart::BtUart;
use crate::sim::firmware::{Interface, VirtualBrick};
use crate::sim::link_model::{
    Fault, FaultPlan, LinkModel, LinkModelKind, ReplyFate, BACK_TO_BACK_HOLD,
};
use nxt_protocol::opcode::expects_reply;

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
    /// The `--link` symlink points at a pty that is still there: most likely another server's.
    #[error(
        "{path} points at {target}, which is still open (another virtual-brick serving there?): stop that server or pick another --link; if nothing serves there any more, remove {path}"
    )]
    LinkInUse {
        /// The symlink path.
        path: PathBuf,
        /// Where it points.
        target: PathBuf,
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
                // Replace a stale symlink from an earlier run (its pty is gone with the server
                // that made it), never a real file, nor a link to a pty still there: a live
                // server would stay running, unreachable.
                if p.symlink_metadata()
                    .is_ok_and(|m| m.file_type().is_symlink())
                {
                    if let Ok(target) = std::fs::read_link(p) {
                        if live_pty(&target) {
                            return Err(PtyError::LinkInUse {
                                path: p.to_path_buf(),
                                target,
                            });
                        }
                    }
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

/// True when `target` is a pty whose master is still held. On Linux a pty vanishes from
/// /dev/pts when its last master closes; elsewhere (macOS keeps its /dev/ttys* nodes) a
/// slave without a master cannot be opened.
fn live_pty(target: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    let exists = std::fs::metadata(target).is_ok_and(|m| m.file_type().is_char_device());
    if cfg!(target_os = "linux") || !exists {
        return exists;
    }
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(nix::libc::O_NOCTTY | nix::libc::O_NONBLOCK)
        .open(target)
        .is_ok()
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

/// Most telegrams the server holds for the brick (in transit or waiting for their pass) before
/// it stops reading the master. The firmware's Bluetooth receiver is a DMA ring of 2 × 128
/// bytes (FW `src/d_bt.r` lines 35-36, `SIZE_OF_INBUF`/`NO_OF_INBUFFERS`) behind a USART in
/// hardware-handshake mode (`AT91C_US_USMODE_HWHSH`, `d_bt.r` line 88): when it is full, RTS
/// holds the sender and nothing is lost. Not reading the master is the pty's RTS: the client's
/// writes block once the tty buffer is full, and memory stays bounded.
const MAX_PENDING: usize = 64;
/// Bytes taken from the master per read: the firmware ring's size, so one read cannot push the
/// queue far past [`MAX_PENDING`].
const READ_CHUNK: usize = 256;
/// How long a reply whose write was cut short may take to finish before the client counts as
/// lost (it stopped reading) and the tty is flushed, so no torn frame is left on the wire.
const LOST_AFTER: Duration = Duration::from_secs(1);

/// A reply partly written to the master.
#[derive(Debug)]
struct Partial {
    frame: Vec<u8>,
    written: usize,
    since: Duration,
}

/// The per-client state of the byte stream, all of it discarded when a client opens or closes
/// the slave: the firmware restarts its stream receiver on every new connection
/// (`SETBtDataState` → `dBtInitReceive(.., STREAM_MODE)`, FW `src/c_comm.c` lines 68-72, which
/// zeroes `MsgIn` and `FullRxLength` in `BTInitReceiver`, `src/d_bt.r` lines 141-150).
#[derive(Debug)]
struct Stream {
    reasm: Reassembler,
    /// (brick telegram id, telegram number counted from 1 over the whole run) of the
    /// telegrams whose reply may come.
    awaiting: VecDeque<(u64, u64)>,
    outgoing: VecDeque<(Duration, Vec<u8>)>,
    partial: Option<Partial>,
    /// Replies to telegrams up to this brick id belong to an earlier client; they are dropped.
    stale_up_to: u64,
    /// The brick id of the last telegram this client sent.
    last_id: u64,
}

impl Stream {
    fn new() -> Self {
        Self {
            reasm: Reassembler::with_max_len(BT_MAX_LEN),
            awaiting: VecDeque::new(),
            outgoing: VecDeque::new(),
            partial: None,
            stale_up_to: 0,
            last_id: 0,
        }
    }
}

/// The most reads that take what a client wrote before it closed the slave, so that a client
/// that never stops writing cannot hold the server there.
const CLOSING_READS: usize = 65;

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
    // Brick time counts from the server's start, like the disconnect fault's time.
    brick.jam_wheels_at(faults.stall_at());
    brick.set_battery_drain(faults.drains_battery());
    let mut stream = Stream::new();
    let mut stats = ServeStats::default();
    let mut buf = [0u8; READ_CHUNK];
    let mut lost = false;
    let watch = ClientWatch::new(&server.slave_path);
    loop {
        let now = start.elapsed();
        if stop.load(Ordering::Relaxed) || opts.exit_after.is_some_and(|d| now >= d) {
            return Ok(stats);
        }
        if !lost && faults.disconnected(now, true) {
            tracing::warn!("injected disconnect: the virtual brick stops answering");
            lost = true;
        }
        if !write_due(&mut server.master, &mut stream, now, &mut stats) {
            tracing::warn!(
                "pty: the client stopped reading ({} s with a reply half written); \
                 discarding what it has not read",
                LOST_AFTER.as_secs()
            );
            reset_stream(server, &mut stream);
        }
        brick.run_until(now);
        collect_replies(&mut brick, &mut stream, &faults, &mut model, lost);
        let wait = next_wait(&brick, &stream, now);
        // While the brick's queue is full, leave the bytes in the tty (the RTS rule above).
        let full = brick.pending(Interface::Bluetooth) >= MAX_PENDING;
        let mut events = PollFlags::empty();
        if !full {
            events |= PollFlags::POLLIN;
        }
        if stream.partial.is_some() {
            events |= PollFlags::POLLOUT;
        }
        let mut fds = vec![PollFd::new(server.master.as_fd(), events)];
        if let Some(fd) = watch.as_ref().map(ClientWatch::fd) {
            fds.push(PollFd::new(fd, PollFlags::POLLIN));
        }
        let timeout = PollTimeout::try_from(wait).unwrap_or(PollTimeout::ZERO);
        match poll(&mut fds, timeout) {
            Ok(0) | Err(Errno::EINTR) => continue,
            Ok(_) => {}
            Err(e) => return Err(os("poll on the pty master")(e)),
        }
        let revents = fds[0].revents().unwrap_or(PollFlags::empty());
        let watched = fds
            .get(1)
            .and_then(|f| f.revents())
            .is_some_and(|r| r.contains(PollFlags::POLLIN));
        drop(fds);
        // Open/close events before the master's bytes: what a new client writes comes after
        // its open, so the reset must not take it.
        let change = if watched {
            watch.as_ref().and_then(ClientWatch::change)
        } else {
            None
        };
        let reads = match change {
            // What the leaving client wrote before it closed is still its stream: take it (as
            // the brick would have), then forget the stream.
            Some(ClientChange::Closed) => CLOSING_READS,
            Some(ClientChange::Opened) => 0,
            None => usize::from(revents.contains(PollFlags::POLLIN)),
        };
        for _ in 0..reads {
            if !read_requests(
                server,
                &mut brick,
                &mut stream,
                &mut model,
                &faults,
                &mut stats,
                &mut buf,
                start,
                lost,
            ) {
                break;
            }
        }
        if change.is_some() {
            tracing::debug!("pty: a client opened or closed the slave; stream state reset");
            reset_stream(server, &mut stream);
            continue;
        }
        if reads == 0 && revents.contains(PollFlags::POLLHUP) {
            // No client on the slave: wait for the next one.
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Take what the master has (at most one firmware ring's worth) and hand complete telegrams
/// to the brick; true if bytes came (there may be more).
#[allow(clippy::too_many_arguments)]
fn read_requests(
    server: &mut PtyServer,
    brick: &mut VirtualBrick,
    stream: &mut Stream,
    model: &mut LinkModel,
    faults: &FaultPlan,
    stats: &mut ServeStats,
    buf: &mut [u8],
    start: Instant,
    lost: bool,
) -> bool {
    match server.master.read(buf) {
        Ok(0) => {
            std::thread::sleep(Duration::from_millis(10));
            false
        }
        Ok(n) if !lost => {
            stream.reasm.handle_bytes(&buf[..n]);
            let at = start.elapsed();
            while let Some(item) = stream.reasm.poll_telegram() {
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
                        stream.last_id = id;
                        if wants_reply {
                            stream.awaiting.push_back((id, n));
                        }
                    }
                    Err(e) => {
                        stats.garbage_runs += 1;
                        tracing::warn!("pty: {e}");
                    }
                }
            }
            true
        }
        Ok(_) => true,
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => false,
        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => true,
        // EIO: the slave side is closed; a client may come back.
        Err(_) => {
            std::thread::sleep(Duration::from_millis(10));
            false
        }
    }
}

/// Forget the current client's stream: a partial length prefix, requests not yet answered,
/// replies not yet written, and (flushed from the tty) replies written but not read.
fn reset_stream(server: &PtyServer, stream: &mut Stream) {
    let stale_up_to = stream.stale_up_to.max(stream.last_id);
    *stream = Stream::new();
    stream.stale_up_to = stale_up_to;
    stream.last_id = stale_up_to;
    if let Err(e) =
        nix::sys::termios::tcflush(server._slave.as_fd(), nix::sys::termios::FlushArg::TCIFLUSH)
    {
        tracing::warn!("pty: cannot flush the slave's unread replies: {e}");
    }
}

/// What happened on the slave last.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ClientChange {
    Opened,
    Closed,
}

/// Notices clients opening and closing the slave (inotify: a pty master hears nothing while
/// the server holds its own slave descriptor). Linux only; elsewhere the stream is not reset on
/// reopen, and a client should flush its input when it opens the port (nxt-learn's does).
#[cfg(target_os = "linux")]
struct ClientWatch(nix::sys::inotify::Inotify);

#[cfg(target_os = "linux")]
impl ClientWatch {
    fn new(slave: &Path) -> Option<Self> {
        use nix::sys::inotify::{AddWatchFlags, InitFlags, Inotify};
        let ino = Inotify::init(InitFlags::IN_NONBLOCK | InitFlags::IN_CLOEXEC)
            .map_err(|e| tracing::warn!("pty: no inotify ({e}); reopens are not noticed"))
            .ok()?;
        let mask = AddWatchFlags::IN_OPEN
            | AddWatchFlags::IN_CLOSE_WRITE
            | AddWatchFlags::IN_CLOSE_NOWRITE;
        ino.add_watch(slave, mask)
            .map_err(|e| tracing::warn!("pty: cannot watch {} ({e})", slave.display()))
            .ok()?;
        Some(Self(ino))
    }

    fn fd(&self) -> std::os::fd::BorrowedFd<'_> {
        self.0.as_fd()
    }

    /// Drain the events; the last change seen, if any.
    fn change(&self) -> Option<ClientChange> {
        use nix::sys::inotify::AddWatchFlags;
        let mut last = None;
        while let Ok(events) = self.0.read_events() {
            if events.is_empty() {
                break;
            }
            for e in events {
                if e.mask.contains(AddWatchFlags::IN_OPEN) {
                    last = Some(ClientChange::Opened);
                } else if e
                    .mask
                    .intersects(AddWatchFlags::IN_CLOSE_WRITE | AddWatchFlags::IN_CLOSE_NOWRITE)
                {
                    last = Some(ClientChange::Closed);
                }
            }
        }
        last
    }
}

#[cfg(not(target_os = "linux"))]
struct ClientWatch;

#[cfg(not(target_os = "linux"))]
impl ClientWatch {
    fn new(_slave: &Path) -> Option<Self> {
        None
    }

    fn fd(&self) -> std::os::fd::BorrowedFd<'_> {
        unreachable!("no ClientWatch is made off Linux")
    }

    fn change(&self) -> Option<ClientChange> {
        None
    }
}

/// How long poll may sleep: until the next reply is due, the next queued telegram's pass, or
/// 20 ms (to notice the stop flag).
fn next_wait(brick: &VirtualBrick, stream: &Stream, now: Duration) -> Duration {
    let mut wait = Duration::from_millis(20);
    if let Some((due, _)) = stream.outgoing.front() {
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
    stream: &mut Stream,
    faults: &FaultPlan,
    model: &mut LinkModel,
    lost: bool,
) {
    if brick.is_asleep() {
        stream.awaiting.clear();
    }
    while let Some(r) = brick.poll_reply_full() {
        if r.id <= stream.stale_up_to {
            continue;
        }
        // By id: a reply the brick's UART dropped leaves its telegram's entry behind, and the
        // entries before this reply's are those.
        while stream.awaiting.front().is_some_and(|&(id, _)| id < r.id) {
            stream.awaiting.pop_front();
        }
        let n = match stream.awaiting.front() {
            Some(&(id, n)) if id == r.id => {
                stream.awaiting.pop_front();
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
        if let Some((last, _)) = stream.outgoing.back() {
            due = due.max(*last);
        }
        match framing::framed(&reply) {
            Ok(f) => stream.outgoing.push_back((due, f)),
            Err(e) => tracing::warn!("pty: cannot frame a reply: {e}"),
        }
    }
}

/// Write every reply that is due, each with a single `write()` when the tty has room. A reply
/// that finds no room at all is dropped, as the firmware drops a reply finding both DMA output
/// buffers busy (`BTSendMsg`, FW `src/d_bt.r` lines 192-212: nothing is queued when
/// `AVAILOutBuf` is short). A reply cut short is finished on later passes; false if it has
/// waited [`LOST_AFTER`] (the caller then treats the client as lost).
fn write_due(
    master: &mut std::fs::File,
    stream: &mut Stream,
    now: Duration,
    stats: &mut ServeStats,
) -> bool {
    if let Some(p) = &mut stream.partial {
        match master.write(&p.frame[p.written..]) {
            Ok(n) => p.written += n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted
                ) => {}
            Err(e) => {
                tracing::warn!("pty: the rest of a reply is lost: {e}");
                return false;
            }
        }
        if p.written < p.frame.len() {
            return now.saturating_sub(p.since) < LOST_AFTER;
        }
        stream.partial = None;
        stats.replies += 1;
    }
    while stream.outgoing.front().is_some_and(|(due, _)| *due <= now) {
        let Some((_, f)) = stream.outgoing.pop_front() else {
            break;
        };
        match master.write(&f) {
            Ok(n) if n == f.len() => stats.replies += 1,
            Ok(n) => {
                // A pty takes 4 KiB at once, so this means the client stopped reading.
                tracing::warn!("pty: short write ({n} of {} bytes); finishing it", f.len());
                stream.partial = Some(Partial {
                    frame: f,
                    written: n,
                    since: now,
                });
                return true;
            }
            Err(e) => tracing::warn!("pty: reply dropped (the client is not reading): {e}"),
        }
    }
    true
}
