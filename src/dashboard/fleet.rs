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
//! whose trace is behind holds the table back rather than reordering it. A resumed fleet's
//! turns are numbered again from 1 in each session; `sessions.jsonl` says which trace segment
//! belongs to which session and how many updates the agent a session continued from had, so
//! the table is rebuilt session by session as relearn does.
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
use crate::run::fleet_sessions::Session;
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
        let state = FleetState::new(&file, &opts.dir);
        let first: Arc<str> = Arc::from(state.frame());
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
                    state,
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

/// Where a turn stands in the shared agent's order: (session, turn). Every turn of a session
/// comes after every turn of the session before (`sessions.jsonl`).
type TurnKey = (u32, u64);

/// The steps of every brick learned in the order of the shared agent's turns, session by
/// session as the fleet's `sessions.jsonl` records them.
#[derive(Debug)]
struct SharedTable {
    dir: PathBuf,
    names: Vec<String>,
    seed: u64,
    task: Option<nxt_core::task::Task>,
    agent: Option<Agent>,
    /// Every update applied, in order; a session that continued from an earlier agent keeps
    /// only as many as that agent had.
    updates: Vec<Transition>,
    /// The record as last read (`None`: a fleet made before it was kept).
    sessions: Option<Vec<Session>>,
    /// The session of the updates applied last (0: none yet).
    session: u32,
    /// Per brick: the session of the trace segment being read (0: none yet).
    current: Vec<u32>,
    /// Per brick: the step learned last, until the turn it was learned in is read.
    learned: Vec<Option<Transition>>,
    /// Per brick: steps with their turn, not applied yet.
    queue: Vec<VecDeque<(TurnKey, Transition)>>,
    /// Per brick: the last turn its trace recorded.
    seen: Vec<TurnKey>,
    /// Per brick: its segment recorded the run's stop (its last turn follows it).
    stopped: Vec<bool>,
    /// Per brick: its segment (or its whole run) is over.
    ended: Vec<bool>,
    notice: Option<String>,
}

impl SharedTable {
    fn new(dir: PathBuf, file: &FleetFile) -> Self {
        let n = file.bricks.len();
        Self {
            dir,
            names: file.bricks.iter().map(|b| b.name.clone()).collect(),
            seed: file.seed,
            task: None,
            agent: None,
            updates: Vec::new(),
            sessions: None,
            session: 0,
            current: vec![0; n],
            learned: vec![None; n],
            queue: vec![VecDeque::new(); n],
            seen: vec![(0, 0); n],
            stopped: vec![false; n],
            ended: vec![false; n],
            notice: None,
        }
    }

    fn observe(&mut self, i: usize, u: &DashUpdate) {
        match u {
            DashUpdate::Started(info) => self.segment_started(i, info),
            DashUpdate::Step(s) => self.learned[i] = s.learned_as,
            DashUpdate::Event(e) if e.kind == crate::trace::TraceEvent::Shared => {
                if let Some(t) = crate::trace::shared_turn(&e.detail) {
                    if self.notice.is_none() {
                        let key = (self.current[i], t);
                        self.seen[i] = key;
                        if let Some(step) = self.learned[i].take() {
                            self.queue[i].push_back((key, step));
                        }
                        // The turn after the stop is the segment's last: a finished fleet's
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

    /// Brick `i` began reading a trace segment: place it in its session.
    fn segment_started(&mut self, i: usize, info: &super::RunInfo) {
        if self.task.is_none() {
            match super::follow::recorded_task(
                "the fleet's first trace",
                &info.config_text,
                info.agent,
            ) {
                Ok(task) => {
                    self.agent = Some(super::follow::fresh_agent(&task, self.seed));
                    self.task = Some(task);
                }
                Err(e) => self.notice = Some(e),
            }
        }
        // A session's line is written before its traces, so the record read now holds it.
        match crate::run::fleet_sessions::read(&self.dir) {
            Ok(record) => self.sessions = record,
            Err(e) => self.notice = Some(format!("{e:#}")),
        }
        let session = match &self.sessions {
            Some(list) => session_of(list, &self.names[i], &info.segment),
            // Without the record only the first session can be placed.
            None => (info.segment == crate::trace::FILE_NAME).then_some(1),
        };
        match session {
            Some(s) => {
                self.current[i] = s;
                self.seen[i] = (s, 0);
                self.stopped[i] = false;
                self.ended[i] = false;
            }
            None if self.notice.is_none() => {
                self.notice = Some(format!(
                    "brick {} was resumed into {}, which {} does not place: the shared table shown is rebuilt only up to the resume",
                    i + 1,
                    info.segment,
                    crate::run::fleet_sessions::SESSIONS_FILE
                ));
            }
            None => {}
        }
    }

    /// Brick `j` can take no turn before `key` any more.
    fn past(&self, j: usize, key: TurnKey) -> bool {
        if self.seen[j] > key {
            return true;
        }
        let now = self.current[j];
        if now != 0 && !self.ended[j] {
            return false;
        }
        // Between segments (or before its first): what matters is the next session it runs.
        let next = self.sessions.as_ref().and_then(|list| {
            list.iter()
                .filter(|s| s.session > now)
                .find(|s| s.bricks.iter().any(|b| b.name == self.names[j]))
                .map(|s| s.session)
        });
        match next {
            Some(s) => s > key.0,
            // No later session on record: done once it read a segment or its run ended.
            None => now != 0 || self.ended[j],
        }
    }

    /// Learn every queued step whose turn no brick can still come before.
    fn apply_ready(&mut self) {
        if self.agent.is_none() {
            return;
        }
        loop {
            let next = self
                .queue
                .iter()
                .enumerate()
                .filter_map(|(i, q)| q.front().map(|(k, _)| (*k, i)))
                .min();
            let Some((key, i)) = next else { return };
            if !(0..self.seen.len())
                .filter(|&j| j != i)
                .all(|j| self.past(j, key))
            {
                return;
            }
            if key.0 != self.session && !self.enter_session(key.0) {
                return;
            }
            if let (Some(agent), Some((_, t))) = (self.agent.as_mut(), self.queue[i].pop_front()) {
                agent.learn(t.0, t.1, t.2, t.3);
                self.updates.push(t);
            }
        }
    }

    /// The first update of `session`: the agent it continued from had only the first
    /// `agent_steps` updates, so the table is rebuilt from those.
    fn enter_session(&mut self, session: u32) -> bool {
        let kept = self
            .sessions
            .as_ref()
            .and_then(|list| list.iter().find(|s| s.session == session))
            .map_or(self.updates.len() as u64, |s| s.agent_steps);
        let Ok(kept) = usize::try_from(kept) else {
            return false;
        };
        if kept > self.updates.len() {
            self.notice = Some(format!(
                "session {session} continued from an agent of {kept} updates, but the traces before it record {}: the shared table shown stops there",
                self.updates.len()
            ));
            return false;
        }
        if kept < self.updates.len() {
            self.updates.truncate(kept);
            if let Some(task) = &self.task {
                let mut agent = super::follow::fresh_agent(task, self.seed);
                for &(s, a, r, s2) in &self.updates {
                    agent.learn(s, a, r, s2);
                }
                self.agent = Some(agent);
            }
        }
        self.session = session;
        true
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

/// The session that recorded brick `name`'s trace segment `segment`.
fn session_of(list: &[Session], name: &str, segment: &str) -> Option<u32> {
    list.iter()
        .find(|s| {
            s.bricks
                .iter()
                .any(|b| b.name == name && b.trace == segment)
        })
        .map(|s| s.session)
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
    fn new(file: &FleetFile, dir: &std::path::Path) -> Self {
        let n = file.bricks.len();
        Self {
            file: file.clone(),
            bricks: (0..n).map(|_| DashState::new(false)).collect(),
            ended: vec![false; n],
            shared: (file.share == Share::Experience)
                .then(|| SharedTable::new(dir.to_path_buf(), file)),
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
    state: FleetState,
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
        tokio::spawn(aggregate(state, tagged_rx, frames_tx));
        let app = fleet_router(Frames::new(frames_rx), Arc::from(token));
        serve_until("fleet dashboard", listener, app, shutdown).await;
    });
}

/// Fold the bricks' updates in and publish a frame at most every
/// [`FRAME_INTERVAL`](super::FRAME_INTERVAL).
async fn aggregate(
    st: FleetState,
    updates: tmpsc::Receiver<(usize, DashUpdate)>,
    frames: watch::Sender<Arc<str>>,
) {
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::run::fleet_file::FleetBrick;
    use crate::run::fleet_sessions::SessionBrick;
    use crate::trace::{EventRecord, TraceEvent};

    const RESUMED: &str = "trace.resume-2.jsonl";

    /// A shared fleet of bricks `a` and `b`, both in session 1 (`trace.jsonl`), then the
    /// bricks `resumed` in session 2 ([`RESUMED`]), continued from an agent of `agent_steps`.
    fn table(dir: &std::path::Path, agent_steps: u64, resumed: &[&str]) -> SharedTable {
        let first: Vec<(&str, &str)> = ["a", "b"].map(|b| (b, crate::trace::FILE_NAME)).to_vec();
        let second: Vec<(&str, &str)> = resumed.iter().map(|b| (*b, RESUMED)).collect();
        let lines: Vec<String> = [(0, first), (agent_steps, second)]
            .iter()
            .enumerate()
            .map(|(i, (agent_steps, bricks))| {
                let s = Session {
                    session: i as u32 + 1,
                    ordered: false,
                    agent_steps: *agent_steps,
                    agent_from: None,
                    bricks: bricks
                        .iter()
                        .map(|(name, trace)| SessionBrick {
                            name: (*name).into(),
                            start: 0,
                            trace: (*trace).into(),
                        })
                        .collect(),
                };
                serde_json::to_string(&s).unwrap() + "\n"
            })
            .collect();
        std::fs::write(dir.join("sessions.jsonl"), lines.concat()).unwrap();
        let bricks = ["a", "b"].map(|name| FleetBrick {
            name: name.into(),
            port: "sim".into(),
            seed: 1,
        });
        let file = FleetFile {
            format: 1,
            nxt_learn: String::new(),
            task: "wander1".into(),
            seed: 1,
            share: Share::Experience,
            ordered: false,
            bricks: bricks.to_vec(),
        };
        SharedTable::new(dir.to_path_buf(), &file)
    }

    fn started(t: &mut SharedTable, i: usize, segment: &str) {
        let task = nxt_core::task::Task::load("wander1").unwrap();
        let info = crate::dashboard::RunInfo {
            task: "wander1".into(),
            states: Vec::new(),
            actions: Vec::new(),
            config_text: task.source_text().to_string(),
            port: "sim".into(),
            link_kind: crate::link::LinkKind::Sim,
            world: None,
            exploit_run: false,
            segment: segment.into(),
            agent: None,
        };
        t.observe(i, &DashUpdate::Started(Box::new(info)));
    }

    /// Brick `i` learned `step` in turn `turn` of its session.
    fn turn(t: &mut SharedTable, i: usize, step: Transition, turn: u64) {
        t.learned[i] = Some(step);
        let detail = format!("agent step 0, turn {turn}");
        t.observe(
            i,
            &DashUpdate::Event(EventRecord::new(0, TraceEvent::Shared, detail)),
        );
    }

    fn stop(t: &mut SharedTable, i: usize) {
        t.observe(
            i,
            &DashUpdate::Event(EventRecord::new(0, TraceEvent::Stop, "")),
        );
    }

    const T: [Transition; 5] = [
        (0, 1, 0.5, 2),
        (1, 2, -0.1, 3),
        (2, 3, 1.0, 0),
        (3, 0, 0.2, 1),
        (0, 2, 0.7, 1),
    ];

    /// Session 1 of both bricks: a, b, then each stops and takes its last turn (T[0..4]).
    fn session_one(t: &mut SharedTable) {
        started(t, 0, crate::trace::FILE_NAME);
        started(t, 1, crate::trace::FILE_NAME);
        turn(t, 0, T[0], 1);
        turn(t, 1, T[1], 2);
        stop(t, 0);
        turn(t, 0, T[2], 3);
        stop(t, 1);
        turn(t, 1, T[3], 4);
        assert_eq!(t.updates, T[..4].to_vec());
    }

    /// [`session_one`], then brick a alone resumed into session 2 from an agent of
    /// `agent_steps` updates.
    fn a_resumed_alone(dir: &std::path::Path, agent_steps: u64) -> SharedTable {
        let mut t = table(dir, agent_steps, &["a"]);
        session_one(&mut t);
        started(&mut t, 0, RESUMED);
        t
    }

    #[test]
    fn a_session_continued_from_an_earlier_agent_forgets_what_that_agent_had_not_learned() {
        let dir = tempfile::tempdir().unwrap();
        // Brick a's checkpoint held 3 updates: b's last turn came after it.
        let mut t = a_resumed_alone(dir.path(), 3);
        turn(&mut t, 0, T[4], 1);
        assert!(t.notice.is_none(), "{:?}", t.notice);
        assert_eq!(t.updates, vec![T[0], T[1], T[2], T[4]]);
        let task = nxt_core::task::Task::load("wander1").unwrap();
        let mut want = super::super::follow::fresh_agent(&task, 1);
        for (s, a, r, s2) in [T[0], T[1], T[2], T[4]] {
            want.learn(s, a, r, s2);
        }
        assert_eq!(t.agent.as_ref().unwrap().q(), want.q());
        assert_eq!(t.agent.as_ref().unwrap().steps(), 4);
    }

    #[test]
    fn a_session_continued_from_more_updates_than_the_traces_hold_stops_the_table() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = a_resumed_alone(dir.path(), 5);
        turn(&mut t, 0, T[4], 1);
        turn(&mut t, 0, T[0], 2);
        let notice = t.notice.clone().unwrap_or_default();
        assert!(notice.contains("agent of 5 updates"), "{notice}");
        let nothing_of_session_2 = T[..4].to_vec();
        assert_eq!(t.updates, nothing_of_session_2);
        assert_eq!(t.agent.as_ref().unwrap().steps(), 4);
    }

    #[test]
    fn a_later_session_waits_for_every_turn_of_the_one_before() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = table(dir.path(), 2, &["a", "b"]);
        // Brick a's follower reads both its segments before b's reads anything.
        started(&mut t, 0, crate::trace::FILE_NAME);
        turn(&mut t, 0, T[0], 1);
        stop(&mut t, 0);
        started(&mut t, 0, RESUMED);
        turn(&mut t, 0, T[2], 1);
        assert!(t.updates.is_empty(), "b has not been read: {:?}", t.updates);
        started(&mut t, 1, crate::trace::FILE_NAME);
        turn(&mut t, 1, T[1], 2);
        assert_eq!(t.updates, vec![T[0], T[1]]);
        stop(&mut t, 1);
        turn(&mut t, 1, T[3], 3);
        assert_eq!(
            t.updates,
            vec![T[0], T[1], T[3]],
            "a's session 2 waits: b runs in it too"
        );
        started(&mut t, 1, RESUMED);
        turn(&mut t, 1, T[4], 2);
        // Session 2 continued from an agent of 2 updates (T[3] came after its checkpoint);
        // a's turn 1 comes before b's turn 2, which waits for a's next.
        assert_eq!(t.updates, vec![T[0], T[1], T[2]]);
        assert!(t.notice.is_none(), "{:?}", t.notice);
    }
}
