//! The live dashboard: a run streamed to browsers.
//!
//! Three parts, joined by a typed update stream ([`DashUpdate`]):
//!
//! * a **source** of updates. A run of this process feeds its page through
//!   [`live::LiveObserver`], one of the run's subscribers ([`crate::run::RunObserver`]): the
//!   table is the running agent's. A run directory of another process (or a finished run, a
//!   replay, which runs one leg per recorded segment, and for now a fleet's bricks and the
//!   Python environment's page) is followed from its files by
//!   [`follow::RunFollower`], which tails `trace.jsonl` (and its `trace.resume-N.jsonl`
//!   segments) and rebuilds the Q-table by feeding the recorded steps to the project's own
//!   [`nxt_core::learn::Agent`], the way `nxt-learn relearn` does. Both make the same updates of
//!   the same run, but for the observation plan, which the trace records before the run's
//!   first event;
//! * the **aggregator** ([`state::DashState`]), which folds updates into what the page shows
//!   and renders one JSON frame at most every [`FRAME_INTERVAL`];
//! * the **server** ([`server`]): axum on its own thread with its own single-threaded tokio
//!   runtime. It serves the page (built into the binary), the frames as Server-Sent Events and
//!   the control buttons.
//!
//! Nothing here can slow the run loop: the live observer never waits for the page (an update
//! it has no room for is dropped and counted), the follower only reads files, and the buttons
//! reach the loop through a channel it polls at step boundaries
//! ([`crate::run::RunConfig::control_sender`]). Clients only ever see the newest
//! frame (a `tokio::sync::watch`), so a slow client skips frames and a client that stops
//! reading costs one idle connection, never a growing queue.
//!
//! Security: loopback unless another address is given explicitly (then a warning); every
//! data and control request needs the run's random token (403 without it); controls are
//! refused from another origin (`Origin`, `Sec-Fetch-Site`); the page puts every string from
//! the files into the DOM as text (`textContent`), never as HTML.

pub mod fleet;
pub(crate) mod follow;
pub(crate) mod live;
pub(crate) mod server;
pub(crate) mod state;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

pub use live::LiveObserver;

use crate::link::LinkKind;
use crate::run::controls::Control;
use crate::run::outputs::QFile;
use crate::sim::world::Arena;
use crate::trace::{ConfigRecord, EventRecord, StepRecord};

/// The address `--dashboard` binds without a value: loopback, any free port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:0";

/// The shortest time between two frames sent to the browsers (coalescing).
pub const FRAME_INTERVAL: Duration = Duration::from_millis(100);

/// The longest [`Dashboard::finish`] waits for a run page's last frame.
const FINISH_WAIT: Duration = Duration::from_secs(5);

/// How many updates may wait between a source and the aggregator.
pub const FEED_CAPACITY: usize = 4096;

/// One thing that happened in the run, in the order it happened.
#[derive(Debug, Clone)]
pub enum DashUpdate {
    /// A trace segment began: the run (or its resumption) and what it runs.
    Started(Box<RunInfo>),
    /// A step was recorded, with the table after it.
    Step(Box<StepUpdate>),
    /// The live config changed.
    Config(ConfigRecord),
    /// A control, a rejected config edit, a reconnection, the stop, …
    Event(EventRecord),
    /// Something the page should say (the follower cannot read a file, …).
    Notice(String),
    /// The run directory has no trace yet: shown until the first segment starts.
    Waiting(String),
    /// The run is over and every line of its trace was read: the last frame.
    Ended,
}

/// What a run segment runs, from its trace header.
#[derive(Debug, Clone)]
pub struct RunInfo {
    /// Task name.
    pub task: String,
    /// State names, by index.
    pub states: Vec<String>,
    /// Action names, by index.
    pub actions: Vec<String>,
    /// The config text in force at the segment's start.
    pub config_text: String,
    /// The `--port` as recorded (`sim:scenario-a`, `usb`, …).
    pub port: String,
    /// Transport kind.
    pub link_kind: LinkKind,
    /// The virtual world, on a sim link.
    pub world: Option<Arena>,
    /// Learning or following a fixed policy.
    pub exploit_run: bool,
    /// The segment's file name (`trace.jsonl`, `trace.resume-40.jsonl`).
    pub segment: String,
    /// The learner the run was started with when not its config's (`--agent`).
    pub agent: Option<nxt_core::learn::AgentKind>,
}

/// One recorded step and the Q-table after it.
#[derive(Debug, Clone)]
pub struct StepUpdate {
    /// The step as recorded.
    pub record: StepRecord,
    /// Sense-to-act time (µs), when the trace records it.
    pub sense_to_act_us: Option<u64>,
    /// Whether this step was learned from (not during exploit-only).
    pub learned: bool,
    /// The table after this step.
    pub table: TableView,
    /// What the agent learned from it, (s, a, r, s′); `None` when the step was not learned.
    pub learned_as: Option<(usize, usize, f64, usize)>,
}

/// The Q-table as the page shows it (its fields are frame keys).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TableView {
    /// Q values, `[state][action]`.
    pub q: Vec<Vec<f64>>,
    /// Visits, `[state][action]`.
    pub visits: Vec<Vec<u64>>,
    /// The greedy action per state.
    pub policy: Vec<usize>,
    /// Updates applied so far.
    pub updates: u64,
}

impl TableView {
    /// A learning agent's tables.
    pub fn of_agent(a: &nxt_core::learn::Agent) -> Self {
        TableView {
            q: a.q(),
            visits: a.visits().to_vec(),
            policy: a.policy().to_vec(),
            updates: a.steps(),
        }
    }

    /// A fixed policy's table with the visits counted while following it.
    pub fn fixed(q: &QFile, visits: &[Vec<u64>]) -> Self {
        TableView {
            q: q.q.clone(),
            visits: visits.to_vec(),
            policy: q.policy.clone(),
            updates: q.steps,
        }
    }
}

/// Where updates go: a bounded channel into the aggregator.
#[derive(Debug, Clone)]
pub struct Feed {
    tx: tokio::sync::mpsc::Sender<DashUpdate>,
}

impl Feed {
    /// Hand over an update without ever waiting; `false` when the aggregator is behind by
    /// [`FEED_CAPACITY`] updates (the update is dropped) or gone. This is what a real-time
    /// caller (the run loop) uses.
    pub fn try_publish(&self, u: DashUpdate) -> bool {
        self.tx.try_send(u).is_ok()
    }

    /// Hand over an update, waiting while the aggregator is behind; `false` when it is gone.
    /// For sources that may wait (the file follower catching up with a long trace). Must not be
    /// called from inside the dashboard's runtime.
    pub fn publish(&self, u: DashUpdate) -> bool {
        self.tx.blocking_send(u).is_ok()
    }
}

/// How the page gets its Q-table for a run directory.
#[derive(Debug, Clone, Default)]
pub enum TableSource {
    /// Rebuild it from the recorded steps (a learning run).
    #[default]
    Relearn,
    /// A fixed policy's table (an `exploit` run: `RUN_DIR/q.json`); visits are counted.
    Fixed(Box<QFile>),
}

/// What to serve.
#[derive(Debug)]
pub struct Options {
    /// The run directory to follow.
    pub run_dir: PathBuf,
    /// Where to listen.
    pub addr: SocketAddr,
    /// The running loop's control queue; `None` when only following files.
    pub controls: Option<mpsc::Sender<Control>>,
    /// Where the table comes from.
    pub table: TableSource,
}

/// Why a dashboard page (a run's or a fleet's) could not start. The message names the page
/// and what failed; the OS error is its source.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The address cannot be bound (in use, or not this machine's).
    #[error("{page}: cannot listen on {addr}")]
    Listen {
        /// `dashboard` or `fleet dashboard`.
        page: &'static str,
        /// The address asked for.
        addr: SocketAddr,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The bound socket refused non-blocking mode.
    #[error("{page}: cannot make the socket non-blocking")]
    NonBlocking {
        /// `dashboard` or `fleet dashboard`.
        page: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The bound socket has no address to report.
    #[error("{page}: no local address")]
    LocalAddr {
        /// `dashboard` or `fleet dashboard`.
        page: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// One of the page's threads (its server, a follower) could not be spawned.
    #[error("{page}: cannot start {what}")]
    Thread {
        /// `dashboard` or `fleet dashboard`.
        page: &'static str,
        /// Which thread: `the server thread`, `the run follower`, `a brick's follower`.
        what: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// Bind a page's address, non-blocking as its server wants it, and the address it got (the
/// port, when 0 was asked). `page` names it in the error.
fn bind_page(
    page: &'static str,
    addr: SocketAddr,
) -> Result<(std::net::TcpListener, SocketAddr), StartError> {
    let listener = std::net::TcpListener::bind(addr).map_err(|source| StartError::Listen {
        page,
        addr,
        source,
    })?;
    listener
        .set_nonblocking(true)
        .map_err(|source| StartError::NonBlocking { page, source })?;
    let bound = listener
        .local_addr()
        .map_err(|source| StartError::LocalAddr { page, source })?;
    Ok((listener, bound))
}

/// A thread of a page, or the error naming it.
fn spawn_page_thread<T: Send + 'static>(
    page: &'static str,
    what: &'static str,
    name: &str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<std::thread::JoinHandle<T>, StartError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(|source| StartError::Thread { page, what, source })
}

/// A running dashboard: a run's page ([`Dashboard::start`], [`Dashboard::live`]) or a fleet's
/// ([`Dashboard::fleet`]). Dropping it stops the server and the followers.
#[derive(Debug)]
pub struct Dashboard {
    /// The address it listens on (the real port when 0 was asked for).
    pub addr: SocketAddr,
    /// The run's token, needed by every data and control request.
    pub token: String,
    page: PageThreads,
}

/// What a live page serves: the run it is handed as a [`LiveObserver`].
#[derive(Debug)]
pub struct LiveOptions<'a> {
    /// Where to listen.
    pub addr: SocketAddr,
    /// The running loop's control queue.
    pub controls: Option<mpsc::Sender<Control>>,
    /// Where the table comes from.
    pub table: TableSource,
    /// The run's `--port`, as its trace header says it.
    pub port: &'a crate::link::LinkSelector,
    /// The learner the run was started with when not its config's (`--agent`).
    pub agent: Option<nxt_core::learn::AgentKind>,
}

const PAGE: &str = "dashboard";

impl Dashboard {
    /// Follow the run directory's files: bind, start the server and the follower on their own
    /// threads, and return at once. For a run of another process, or one that is over.
    pub fn start(opts: Options) -> Result<Dashboard, StartError> {
        let (mut d, feed) = Self::serve(opts.addr, opts.controls)?;
        let follower = follow::RunFollower::new(opts.run_dir, opts.table);
        let (stop, drain) = (d.page.stop.clone(), d.page.drain.clone());
        d.page.followers.push(spawn_page_thread(
            PAGE,
            "the run follower",
            "nxt-learn-follow",
            move || {
                lower_priority();
                follower.run(&feed, &stop, &drain)
            },
        )?);
        Ok(d)
    }

    /// Serve a run of this process: add the returned observer to the run's subscribers
    /// ([`crate::run::learn_observed`]), and the page shows what it sees.
    pub fn live(opts: LiveOptions<'_>) -> Result<(Dashboard, LiveObserver), StartError> {
        let (d, feed) = Self::serve(opts.addr, opts.controls)?;
        let observer = LiveObserver::new(feed, opts.table, opts.port, opts.agent);
        Ok((d, observer))
    }

    /// Bind and start the server (and the aggregator), and the feed into it.
    fn serve(
        addr: SocketAddr,
        controls: Option<mpsc::Sender<Control>>,
    ) -> Result<(Dashboard, Feed), StartError> {
        if !addr.ip().is_loopback() {
            tracing::warn!(
                "the dashboard listens on {addr}: anyone who can reach that address can watch this run (the controls still need the token in the URL)"
            );
        }
        let (listener, addr) = bind_page(PAGE, addr)?;
        let token = new_token();
        let (tx, rx) = tokio::sync::mpsc::channel(FEED_CAPACITY);
        let (shutdown_tx, shutdown_rx) = tokio::sync::oneshot::channel();
        let server = server::Server::new(token.clone(), controls);
        let first: Arc<str> = Arc::from(state::DashState::new(server.has_controls()).frame());
        let (frames_tx, frames) = tokio::sync::watch::channel(first);
        let frames_rx = frames.clone();
        let server_thread = spawn_page_thread(
            PAGE,
            "the server thread",
            "nxt-learn-dashboard",
            move || {
                lower_priority();
                server.run(listener, rx, (frames_tx, frames_rx), shutdown_rx)
            },
        )?;
        let d = Dashboard {
            addr,
            token,
            page: PageThreads {
                shutdown: Some(shutdown_tx),
                stop: Arc::new(AtomicBool::new(false)),
                drain: Arc::new(AtomicBool::new(false)),
                frames,
                server: Some(server_thread),
                followers: Vec::new(),
                finish_wait: FINISH_WAIT,
            },
        };
        Ok((d, Feed { tx }))
    }

    /// The page's address with the token, as printed on start.
    pub fn url(&self) -> String {
        format!("http://{}/?token={}", self.addr, self.token)
    }

    /// The frame the page shows now (JSON).
    pub fn frame(&self) -> Arc<str> {
        self.page.frame()
    }

    /// The run is over: let the source say so (a follower reads the rest of the trace, its
    /// stop event; a live page's observer says it when the run drops it), wait for the last
    /// frame (`"ended": true`: the page shows how the run ended and disables its buttons),
    /// give the browsers a moment to receive it, then stop. Returns that frame. Dropping the
    /// dashboard instead stops it at once, wherever the source was.
    pub fn finish(mut self) -> Arc<str> {
        self.page.finish()
    }

    /// Block until the server ends (it runs until the process is stopped).
    pub fn wait(mut self) {
        self.page.wait();
    }
}

/// A started page's threads and the signals that end them: the run's page and the fleet's
/// stop the same way. Dropping it stops the followers and the server at once.
#[derive(Debug)]
struct PageThreads {
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    /// Tells the followers to stop where they are.
    stop: Arc<AtomicBool>,
    /// Tells the followers to read to the end of their files, then stop.
    drain: Arc<AtomicBool>,
    /// Held to be read: `shutdown` would otherwise take the last frame away unseen.
    frames: tokio::sync::watch::Receiver<Arc<str>>,
    server: Option<std::thread::JoinHandle<()>>,
    /// The file followers; a live page has none (its [`LiveObserver`] runs in the run).
    followers: Vec<std::thread::JoinHandle<()>>,
    /// The longest [`PageThreads::finish`] waits for the last frame.
    finish_wait: Duration,
}

impl PageThreads {
    fn frame(&self) -> Arc<str> {
        self.frames.borrow().clone()
    }

    /// Drain the followers, wait (at most `finish_wait`) for the final frame and for the
    /// event streams to carry it out; returns it. The server stops when this is dropped.
    fn finish(&mut self) -> Arc<str> {
        self.drain.store(true, Ordering::SeqCst);
        for t in self.followers.drain(..) {
            let _ = t.join();
        }
        let deadline = std::time::Instant::now() + self.finish_wait;
        while !state::is_final(&self.frame()) && std::time::Instant::now() < deadline {
            std::thread::sleep(FRAME_INTERVAL / 4);
        }
        // Enough for an event stream to carry the last frame out.
        std::thread::sleep(FRAME_INTERVAL * 3);
        self.frame()
    }

    fn wait(&mut self) {
        if let Some(t) = self.server.take() {
            let _ = t.join();
        }
    }
}

impl Drop for PageThreads {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(s) = self.shutdown.take() {
            let _ = s.send(());
        }
        for t in self.followers.drain(..).chain(self.server.take()) {
            let _ = t.join();
        }
    }
}

/// Run the calling thread at nice 10: on a busy machine the 250 ms loop gets the CPU before
/// the dashboard does (measured: without it, one reading client on a loaded two-core machine
/// cost the loop two overruns in 400 steps). Linux only, where nice is per thread.
pub(crate) fn lower_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: setpriority takes plain integers and touches no memory of ours; `who` = 0
        // is the calling thread on Linux.
        let r = unsafe { nix::libc::setpriority(nix::libc::PRIO_PROCESS, 0, 10) };
        if r != 0 {
            tracing::debug!("dashboard: cannot lower the thread's priority");
        }
    }
}

/// 128 random bits from the OS, as hex.
pub(crate) fn new_token() -> String {
    use rand::RngCore;
    let mut b = [0u8; 16];
    rand::rngs::OsRng.fill_bytes(&mut b);
    hex::encode(b)
}
