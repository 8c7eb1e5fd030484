//! The fleet page: every brick of a fleet directory on one page (its arena, sensors and
//! sense-to-act gap), with the Q-table once when the bricks share one agent and one per brick
//! when they do not.
//!
//! Each brick is followed as a single run is ([`super::follow::RunFollower`] on its run
//! directory, its own [`DashState`]); one aggregator folds them all into one JSON frame. The
//! shared table is rebuilt from the bricks' traces: every step a brick learned is followed in
//! its trace by the `shared` event of the turn it was learned in (`agent step N, turn T`), so
//! the steps of all bricks are learned in turn order, the order the shared agent learned them.
//! A step is applied once every other brick has recorded a later turn (or ended), so a brick
//! whose trace is behind holds the table back rather than reordering it.
//!
//! The same rules as a run's page: `/` and its assets are public, the frame (`/api/frame`) and
//! its stream (`/events`) need the fleet page's token. It has no buttons: each brick's own
//! page (the fleet run's `--dashboard`) keeps them.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use serde::Serialize;
use tokio::sync::{mpsc as tmpsc, oneshot, watch};

use super::server::{fold_and_publish, page_router, page_runtime, serve_until, Frames, HTML, JS};
use super::state::{DashState, Frame};
use super::{DashUpdate, Feed, TableSource, FEED_CAPACITY};
use crate::run::fleet_file::{FleetFile, FleetFileError, Share};
use nxt_core::learn::Agent;

const FLEET_HTML: &str = include_str!("assets/fleet.html");
const FLEET_JS: &str = include_str!("assets/fleet.js");

/// The longest [`super::Dashboard::finish`] waits for a fleet page's last frame: it has a
/// follower per brick to drain.
const FINISH_WAIT: Duration = Duration::from_secs(10);

/// What to serve.
#[derive(Debug, Clone)]
pub struct FleetPageOptions {
    /// The fleet directory (it holds `fleet.json`).
    pub dir: PathBuf,
    /// Where to listen.
    pub addr: SocketAddr,
}

/// Why the fleet page could not start. The message says what failed; the OS error is its
/// source.
#[derive(Debug, thiserror::Error)]
pub enum FleetStartError {
    /// `fleet.json` could not be read.
    #[error(transparent)]
    File(#[from] FleetFileError),
    /// Binding or a thread, as for a run's page.
    #[error(transparent)]
    Start(#[from] super::StartError),
}

impl super::Dashboard {
    /// The fleet page: read `fleet.json`, bind, start a follower per brick and the server,
    /// and return at once.
    pub fn fleet(opts: FleetPageOptions) -> Result<Self, FleetStartError> {
        const PAGE: &str = "fleet dashboard";
        let file = FleetFile::read(&opts.dir)?;
        if !opts.addr.ip().is_loopback() {
            tracing::warn!(
                "the fleet dashboard listens on {}: anyone who can reach that address can watch the fleet",
                opts.addr
            );
        }
        let (listener, addr) = super::bind_page(PAGE, opts.addr)?;
        let token = super::new_token();
        let stop = Arc::new(AtomicBool::new(false));
        let drain = Arc::new(AtomicBool::new(false));
        let mut receivers = Vec::new();
        let mut followers = Vec::new();
        for b in &file.bricks {
            let (tx, rx) = tmpsc::channel(FEED_CAPACITY);
            receivers.push(rx);
            let feed = Feed { tx };
            let follower =
                super::follow::RunFollower::new(opts.dir.join(&b.name), TableSource::Relearn);
            let (stop, drain) = (stop.clone(), drain.clone());
            followers.push(super::spawn_page_thread(
                PAGE,
                "a brick's follower",
                "nxt-learn-follow",
                move || {
                    super::lower_priority();
                    follower.run(&feed, &stop, &drain)
                },
            )?);
        }
        let first: Arc<str> = Arc::from(FleetState::new(&file).frame());
        let (frames_tx, frames) = watch::channel(first);
        let frames_rx = frames.clone();
        let (shutdown_tx, shutdown_rx) = oneshot::channel();
        let page_token = token.clone();
        let server = super::spawn_page_thread(
            PAGE,
            "the server thread",
            "nxt-learn-fleet-dashboard",
            move || {
                super::lower_priority();
                serve(
                    listener,
                    page_token,
                    file,
                    receivers,
                    (frames_tx, frames_rx),
                    shutdown_rx,
                )
            },
        )?;
        Ok(super::Dashboard {
            addr,
            token,
            page: super::PageThreads {
                shutdown: Some(shutdown_tx),
                stop,
                drain,
                frames,
                server: Some(server),
                followers,
                finish_wait: FINISH_WAIT,
            },
        })
    }
}

/// A learned step: (s, a, r, s′).
type Transition = (usize, usize, f64, usize);

/// The steps of every brick learned in the order of the shared agent's turns.
#[derive(Debug)]
struct SharedTable {
    seed: u64,
    agent: Option<Agent>,
    /// Per brick: the step learned last, until the turn it was learned in is read.
    learned: Vec<Option<Transition>>,
    /// Per brick: steps with their turn, not applied yet.
    queue: Vec<VecDeque<(u64, Transition)>>,
    /// Per brick: the last turn its trace recorded.
    seen: Vec<u64>,
    /// Per brick: its trace recorded the run's stop (its last turn follows it).
    stopped: Vec<bool>,
    ended: Vec<bool>,
    notice: Option<String>,
}

impl SharedTable {
    fn new(bricks: usize, seed: u64) -> Self {
        Self {
            seed,
            agent: None,
            learned: vec![None; bricks],
            queue: vec![VecDeque::new(); bricks],
            seen: vec![0; bricks],
            stopped: vec![false; bricks],
            ended: vec![false; bricks],
            notice: None,
        }
    }

    fn observe(&mut self, i: usize, u: &DashUpdate) {
        match u {
            DashUpdate::Started(info) => {
                if info.segment != crate::trace::FILE_NAME {
                    // A resumed fleet's turns start again from 1: their order across the
                    // resume is not on record.
                    self.notice = Some(format!(
                        "brick {} was resumed: the shared table shown is rebuilt only up to the resume",
                        i + 1
                    ));
                }
                if self.agent.is_none() {
                    match super::follow::recorded_task(
                        "the fleet's first trace",
                        &info.config_text,
                        info.agent,
                    ) {
                        Ok(task) => self.agent = Some(super::follow::fresh_agent(&task, self.seed)),
                        Err(e) => self.notice = Some(e),
                    }
                }
            }
            DashUpdate::Step(s) => self.learned[i] = s.learned_as,
            DashUpdate::Event(e) if e.kind == crate::trace::TraceEvent::Shared => {
                let turn = e
                    .detail
                    .rsplit_once("turn ")
                    .and_then(|(_, n)| n.trim().parse::<u64>().ok());
                if let Some(t) = turn {
                    if self.notice.is_none() {
                        self.seen[i] = t;
                        if let Some(step) = self.learned[i].take() {
                            self.queue[i].push_back((t, step));
                        }
                        // The turn after the stop is the run's last: a finished fleet's
                        // table is whole even when nobody tells the page that it ended.
                        if self.stopped[i] {
                            self.ended[i] = true;
                        }
                    }
                }
            }
            DashUpdate::Event(e) if e.kind == crate::trace::TraceEvent::Stop => {
                self.stopped[i] = true
            }
            DashUpdate::Ended => self.ended[i] = true,
            _ => {}
        }
        self.apply_ready();
    }

    /// Learn every queued step whose turn no brick can still come before.
    fn apply_ready(&mut self) {
        let Some(agent) = self.agent.as_mut() else {
            return;
        };
        loop {
            let next = self
                .queue
                .iter()
                .enumerate()
                .filter_map(|(i, q)| q.front().map(|(t, _)| (*t, i)))
                .min();
            let Some((t, i)) = next else { return };
            let ready = (0..self.seen.len())
                .filter(|&j| j != i)
                .all(|j| self.ended[j] || self.seen[j] > t);
            if !ready {
                return;
            }
            if let Some((_, (s, a, r, s2))) = self.queue[i].pop_front() {
                agent.learn(s, a, r, s2);
            }
        }
    }

    fn view(&self) -> SharedView<'_> {
        let (q, visits, policy, updates) = match &self.agent {
            Some(a) => (a.q(), a.visits(), a.policy(), a.steps()),
            None => (Vec::new(), &[][..], &[][..], 0),
        };
        SharedView {
            q,
            visits,
            policy,
            updates,
            notice: self.notice.as_deref(),
        }
    }
}

/// The shared table as the fleet page shows it.
#[derive(Debug, Serialize)]
struct SharedView<'a> {
    q: Vec<Vec<f64>>,
    visits: &'a [Vec<u64>],
    policy: &'a [usize],
    updates: u64,
    notice: Option<&'a str>,
}

/// One brick on the fleet page: its name in the fleet and its run's view.
#[derive(Debug, Serialize)]
struct BrickView<'a> {
    name: &'a str,
    port: &'a str,
    seed: u64,
    view: Frame<'a>,
}

/// The fleet page's frame, as its scripts read it.
#[derive(Debug, Serialize)]
struct FleetFrame<'a> {
    fleet: bool,
    task: &'a str,
    share: Share,
    bricks: Vec<BrickView<'a>>,
    shared: Option<SharedView<'a>>,
    ended: bool,
}

/// Every brick's view and, shared, the one table.
#[derive(Debug)]
struct FleetState {
    file: FleetFile,
    bricks: Vec<DashState>,
    ended: Vec<bool>,
    shared: Option<SharedTable>,
}

impl FleetState {
    fn new(file: &FleetFile) -> Self {
        let n = file.bricks.len();
        Self {
            file: file.clone(),
            bricks: (0..n).map(|_| DashState::new(false)).collect(),
            ended: vec![false; n],
            shared: (file.share == Share::Experience).then(|| SharedTable::new(n, file.seed)),
        }
    }

    fn apply(&mut self, i: usize, u: DashUpdate) {
        let Some(b) = self.bricks.get_mut(i) else {
            return;
        };
        if let Some(s) = self.shared.as_mut() {
            s.observe(i, &u);
        }
        if matches!(u, DashUpdate::Ended) {
            self.ended[i] = true;
        }
        b.apply(u);
    }

    fn view(&self) -> FleetFrame<'_> {
        // A brick's own rebuild knows only its steps: a shared table is shown once, below.
        let own_tables = self.shared.is_none();
        let bricks = self
            .file
            .bricks
            .iter()
            .zip(&self.bricks)
            .map(|(b, st)| BrickView {
                name: &b.name,
                port: &b.port,
                seed: b.seed,
                view: st.view(own_tables),
            })
            .collect();
        FleetFrame {
            fleet: true,
            task: &self.file.task,
            share: self.file.share,
            bricks,
            shared: self.shared.as_ref().map(SharedTable::view),
            ended: self.ended.iter().all(|e| *e),
        }
    }

    /// The frame as JSON text (plain data: serialising it cannot fail).
    fn frame(&self) -> String {
        serde_json::to_string(&self.view()).unwrap_or_default()
    }
}

fn serve(
    listener: std::net::TcpListener,
    token: String,
    file: FleetFile,
    receivers: Vec<tmpsc::Receiver<DashUpdate>>,
    frames: (watch::Sender<Arc<str>>, watch::Receiver<Arc<str>>),
    shutdown: oneshot::Receiver<()>,
) {
    let Some(rt) = page_runtime("fleet dashboard") else {
        return;
    };
    rt.block_on(async move {
        let (frames_tx, frames_rx) = frames;
        // One channel of (brick, update): a forwarder per brick tags its follower's updates.
        let (tagged_tx, tagged_rx) = tmpsc::channel(FEED_CAPACITY);
        for (i, mut rx) in receivers.into_iter().enumerate() {
            let tx = tagged_tx.clone();
            tokio::spawn(async move {
                while let Some(u) = rx.recv().await {
                    if tx.send((i, u)).await.is_err() {
                        break;
                    }
                }
            });
        }
        drop(tagged_tx);
        tokio::spawn(aggregate(file, tagged_rx, frames_tx));
        let app = fleet_router(Frames::new(frames_rx), Arc::from(token));
        serve_until("fleet dashboard", listener, app, shutdown).await;
    });
}

/// Fold the bricks' updates in and publish a frame at most every
/// [`FRAME_INTERVAL`](super::FRAME_INTERVAL).
async fn aggregate(
    file: FleetFile,
    updates: tmpsc::Receiver<(usize, DashUpdate)>,
    frames: watch::Sender<Arc<str>>,
) {
    let st = FleetState::new(&file);
    fold_and_publish(
        updates,
        st,
        |st, (i, u)| st.apply(i, u),
        |st| Arc::from(st.frame()),
        frames,
    )
    .await;
}

/// The page and its assets are public; the fleet's data needs the page's token.
fn fleet_router(frames: Frames, token: Arc<str>) -> Router {
    page_router(
        Router::new(),
        frames,
        token,
        &[("/", FLEET_HTML, HTML), ("/fleet.js", FLEET_JS, JS)],
    )
}
