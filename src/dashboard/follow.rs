//! [`RunFollower`]: the dashboard's data source for a run directory. It tails `trace.jsonl`
//! and then each `trace.resume-N.jsonl` (in step order) as they grow, and turns every record
//! into [`DashUpdate`]s.
//!
//! The Q-table is rebuilt here ([`Rebuild`]) the way `nxt-learn relearn`
//! ([`crate::trace::relearn::relearn`]) does it: the records go through the same walk,
//! [`crate::trace::Transitions`], into a fresh [`nxt_core::learn::Agent`] with the recorded
//! config, so the table is the run's. A resumed run continues the same agent from the next
//! segment's header on; when the earlier segment went further than the resume point (the run
//! was killed between checkpoints) the history is cut where the history reader cuts it
//! ([`crate::trace::read_run`]) and the table rebuilt from what is left.
//!
//! Only complete lines are read; a line still being written waits for its newline. A bad line
//! becomes a notice on the page, never a panic.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use super::{DashUpdate, Feed, RunInfo, StepUpdate, TableSource, TableView};
use crate::link::LinkKind;
use crate::sim::world::Arena;
use crate::trace::{Record, TraceHeader, Transitions, Walked, FORMAT_VERSION};
use nxt_common::configs::ConfigSource;
use nxt_core::learn::Agent;
use nxt_core::task::Task;

/// How often the files are looked at when nothing new came.
const POLL: Duration = Duration::from_millis(100);

/// Follows one run directory.
#[derive(Debug)]
pub(crate) struct RunFollower {
    dir: PathBuf,
    table: TableSource,
}

impl RunFollower {
    /// Follow `dir` (it may not exist yet: the run is about to create it).
    pub(crate) fn new(dir: PathBuf, table: TableSource) -> Self {
        Self { dir, table }
    }

    /// Read what is there, then keep following until `stop` is set or the feed is gone. Once
    /// `drain` is set (the run is over), read to the end of the last segment, say
    /// [`DashUpdate::Ended`] and return.
    pub(crate) fn run(self, feed: &Feed, stop: &AtomicBool, drain: &AtomicBool) {
        let mut rebuild = Rebuild::new(self.table);
        let mut current: Option<(usize, Tail)> = None;
        let mut waiting_said = false;
        while !stop.load(Ordering::SeqCst) {
            let segments = segments(&self.dir);
            let next_index = current.as_ref().map_or(0, |(i, _)| i + 1);
            let mut got = 0;
            if let Some((_, tail)) = current.as_mut() {
                match tail.read_lines() {
                    Ok(lines) => {
                        got = lines.len();
                        for (number, text) in lines {
                            for u in rebuild.line(&text, &tail.name, number) {
                                if !feed.publish(u) {
                                    return;
                                }
                            }
                        }
                    }
                    Err(e) => {
                        let _ = feed.publish(DashUpdate::Notice(format!(
                            "cannot read {}: {e}",
                            tail.path.display()
                        )));
                        std::thread::sleep(POLL * 10);
                    }
                }
            }
            // A later segment exists only once this one is finished (a resume starts after the
            // run before it ended): move on when it is drained.
            if got == 0 {
                // Read before the segment list: a segment made after it was listed is seen
                // next time round.
                let over = drain.load(Ordering::SeqCst);
                if let Some((_, path)) = segments.get(next_index) {
                    match Tail::open(path) {
                        Ok(t) => {
                            current = Some((next_index, t));
                            continue;
                        }
                        Err(e) => tracing::debug!("dashboard: {e}"),
                    }
                } else if over {
                    let _ = feed.publish(DashUpdate::Ended);
                    return;
                } else if current.is_none() && !waiting_said {
                    waiting_said = true;
                    let _ = feed.publish(DashUpdate::Waiting(format!(
                        "waiting for {} to appear",
                        self.dir.join(crate::trace::FILE_NAME).display()
                    )));
                }
                std::thread::sleep(POLL);
            }
        }
    }
}

/// The trace segments of a run directory in step order: `trace.jsonl` (step 0), then
/// `trace.resume-N.jsonl` by N.
pub(crate) fn segments(dir: &Path) -> Vec<(u64, PathBuf)> {
    crate::trace::segment_files(dir)
}

/// One file read as it grows, complete lines only.
#[derive(Debug)]
struct Tail {
    path: PathBuf,
    name: String,
    file: File,
    offset: u64,
    partial: Vec<u8>,
    line: usize,
}

impl Tail {
    fn open(path: &Path) -> std::io::Result<Tail> {
        Ok(Tail {
            path: path.to_path_buf(),
            name: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            file: File::open(path)?,
            offset: 0,
            partial: Vec::new(),
            line: 0,
        })
    }

    /// The complete lines added since the last call, with their 1-based numbers.
    fn read_lines(&mut self) -> std::io::Result<Vec<(usize, String)>> {
        self.file.seek(SeekFrom::Start(self.offset))?;
        let mut buf = Vec::new();
        // At most 4 MiB at a time, so a long finished trace streams in pieces.
        let n = (&mut self.file).take(4 << 20).read_to_end(&mut buf)?;
        self.offset += n as u64;
        self.partial.extend_from_slice(&buf);
        let mut out = Vec::new();
        let mut start = 0;
        while let Some(i) = self.partial[start..].iter().position(|&b| b == b'\n') {
            self.line += 1;
            let text = String::from_utf8_lossy(&self.partial[start..start + i]).into_owned();
            out.push((self.line, text));
            start += i + 1;
        }
        self.partial.drain(..start);
        Ok(out)
    }
}

/// The Q-table rebuilt from the records, and the records turned into updates.
#[derive(Debug)]
pub(crate) struct Rebuild {
    source: TableSource,
    /// The walk over the records, from the first readable header on.
    walk: Option<Transitions>,
    agent: Option<Agent>,
    /// The learner the run was started with when not its config's (the header's `agent`).
    agent_kind: Option<nxt_core::learn::AgentKind>,
    /// The step the next record should have; a smaller one starts a rollback.
    next_step: u64,
    /// Headers, config changes, events and steps so far, for a rollback.
    history: Vec<Record>,
    counted: Vec<Vec<u64>>,
    rebuilding: bool,
}

impl Rebuild {
    /// Nothing read yet.
    pub(crate) fn new(source: TableSource) -> Self {
        Self {
            source,
            walk: None,
            agent: None,
            agent_kind: None,
            next_step: 0,
            history: Vec::new(),
            counted: Vec::new(),
            rebuilding: false,
        }
    }

    /// One line of `file` (1-based `number`): the updates it makes.
    pub(crate) fn line(&mut self, text: &str, file: &str, number: usize) -> Vec<DashUpdate> {
        if text.trim().is_empty() {
            return Vec::new();
        }
        let value: serde_json::Value = match serde_json::from_str(text) {
            Ok(v) => v,
            Err(e) => {
                return vec![DashUpdate::Notice(format!(
                    "{file}:{number}: not JSON, line skipped: {e}"
                ))]
            }
        };
        // The step record's `gap_us` (the sense-to-act gap).
        let sense_to_act_us = value.get("gap_us").and_then(|v| v.as_u64());
        let record: Record = match serde_json::from_value(value) {
            Ok(r) => r,
            Err(e) => {
                return vec![DashUpdate::Notice(format!(
                    "{file}:{number}: not a trace record, line skipped: {e}"
                ))]
            }
        };
        self.record(record, file, sense_to_act_us)
    }

    /// One record: the updates it makes.
    pub(crate) fn record(
        &mut self,
        rec: Record,
        file: &str,
        sense_to_act_us: Option<u64>,
    ) -> Vec<DashUpdate> {
        if let Record::Step(s) = &rec {
            if s.step < self.next_step && !self.rebuilding {
                self.roll_back(s.step);
            }
        }
        if matches!(rec, Record::Exchange(_)) {
            return Vec::new();
        }
        if let Record::Header(h) = &rec {
            if h.format > FORMAT_VERSION {
                return vec![DashUpdate::Notice(format!(
                    "{file}: trace format {} is newer than this nxt-learn reads ({FORMAT_VERSION})",
                    h.format
                ))];
            }
        }
        let Some(walk) = self.walk.as_mut() else {
            return match rec {
                Record::Header(h) => self.first_header(h, file),
                Record::Step(s) => vec![DashUpdate::Notice(format!(
                    "step {} before a readable header: skipped",
                    s.step
                ))],
                Record::Config(c) => vec![DashUpdate::Config(c)],
                Record::Event(e) => vec![DashUpdate::Event(e)],
                Record::Exchange(_) => Vec::new(),
            };
        };
        if let Record::Step(s) = &rec {
            let task = walk.task();
            if s.action >= task.n_actions() || s.state >= task.n_states() {
                return vec![DashUpdate::Notice(format!(
                    "step {}: state {} / action {} outside task {} ({} states, {} actions): skipped",
                    s.step,
                    s.state,
                    s.action,
                    task.name(),
                    task.n_states(),
                    task.n_actions()
                ))];
            }
        }
        let mut out = Vec::new();
        let learned_as = match walk.walk(&rec, file) {
            Ok(Walked::Step(t)) => {
                // The recorded config is followed, so a chain break has the recorded state.
                let state = t.state.unwrap_or(t.record.state);
                let learned = t.learned && matches!(self.source, TableSource::Relearn);
                if let (true, Some(agent)) = (learned, self.agent.as_mut()) {
                    agent.learn(state, t.action, t.reward, t.next);
                }
                learned.then_some((state, t.action, t.reward, t.next))
            }
            Ok(Walked::Config(_) | Walked::Join(_)) => {
                let params = learning(walk.task(), self.agent_kind);
                if let Some(a) = self.agent.as_mut() {
                    a.set_params(&params);
                }
                None
            }
            Ok(Walked::Event(_) | Walked::Exchange) => None,
            Err(e) => {
                out.push(DashUpdate::Notice(e.to_string()));
                None
            }
        };
        if !self.rebuilding {
            self.history.push(rec.clone());
        }
        match rec {
            Record::Step(s) => {
                self.next_step = s.step + 1;
                if let Some(c) = self
                    .counted
                    .get_mut(s.state)
                    .and_then(|r| r.get_mut(s.action))
                {
                    *c += 1;
                }
                if !self.rebuilding {
                    out.push(DashUpdate::Step(Box::new(StepUpdate {
                        record: s,
                        sense_to_act_us,
                        learned: learned_as.is_some(),
                        table: self.table(),
                        learned_as,
                    })));
                }
            }
            Record::Header(h) => {
                if let Some(walk) = &self.walk {
                    out.push(self.started(&h, walk.task(), file));
                }
            }
            Record::Config(c) => out.push(DashUpdate::Config(c)),
            Record::Event(e) => out.push(DashUpdate::Event(e)),
            Record::Exchange(_) => {}
        }
        if self.rebuilding {
            out.clear();
        }
        out
    }

    fn first_header(&mut self, h: TraceHeader, file: &str) -> Vec<DashUpdate> {
        self.agent_kind = h.agent;
        let task = match recorded_task(&format!("{file} (header)"), &h.config, self.agent_kind) {
            Ok(t) => t,
            Err(e) => return vec![DashUpdate::Notice(e)],
        };
        self.agent = Some(fresh_agent(&task, h.seed));
        self.counted = vec![vec![0; task.n_actions()]; task.n_states()];
        let started = self.started(&h, &task, file);
        self.walk = Some(Transitions::new(task, true));
        if !self.rebuilding {
            self.history.push(Record::Header(h));
        }
        if self.rebuilding {
            return Vec::new();
        }
        vec![started]
    }

    fn started(&self, h: &TraceHeader, task: &Task, file: &str) -> DashUpdate {
        DashUpdate::Started(Box::new(run_info(
            task,
            Segment {
                config_text: &h.config,
                port: &h.link,
                link_kind: h.link_kind,
                file,
                agent: self.agent_kind,
            },
            &self.source,
        )))
    }

    /// The table as it stands.
    pub(crate) fn table(&self) -> TableView {
        match (&self.source, &self.agent) {
            (TableSource::Fixed(q), _) => TableView::fixed(q, &self.counted),
            (TableSource::Relearn, Some(a)) => TableView::of_agent(a),
            (TableSource::Relearn, None) => TableView::default(),
        }
    }

    /// A later segment starts before the steps already learned: cut the history at `step` as
    /// the history reader joins segments ([`crate::trace::read_run`]), and rebuild from it.
    fn roll_back(&mut self, step: u64) {
        let mut keep = std::mem::take(&mut self.history);
        crate::trace::cut_at(&mut keep, step);
        self.walk = None;
        self.agent = None;
        self.next_step = 0;
        self.counted.clear();
        self.rebuilding = true;
        for r in keep.iter().cloned() {
            let _ = self.record(r, "rollback", None);
        }
        self.rebuilding = false;
        self.history = keep;
    }
}

/// What a trace segment's header says besides its task: the file follower reads it from the
/// header, the live observer from the run.
pub(super) struct Segment<'a> {
    /// The config text in force at the segment's start.
    pub config_text: &'a str,
    /// The `--port` as recorded.
    pub port: &'a str,
    /// Transport kind.
    pub link_kind: LinkKind,
    /// The segment's file name.
    pub file: &'a str,
    /// The learner the run was started with when not its config's.
    pub agent: Option<nxt_core::learn::AgentKind>,
}

/// What the page says a segment runs. One function for both sources, so a live page and a
/// followed one start alike.
pub(super) fn run_info(task: &Task, seg: Segment<'_>, source: &TableSource) -> RunInfo {
    let world = (seg.link_kind == LinkKind::Sim)
        .then(|| {
            let name = seg
                .port
                .strip_prefix("sim:")
                .filter(|w| !w.is_empty())
                .unwrap_or(task.default_world());
            Arena::load(name)
                .map_err(|e| tracing::warn!("dashboard: no arena drawing: {e}"))
                .ok()
        })
        .flatten();
    RunInfo {
        task: task.name().to_string(),
        states: task.state_names(),
        actions: task.action_names(),
        config_text: seg.config_text.to_string(),
        port: seg.port.to_string(),
        link_kind: seg.link_kind,
        world,
        exploit_run: matches!(source, TableSource::Fixed(_)),
        segment: seg.file.to_string(),
        agent: seg.agent,
    }
}

/// The learning parameters of `task` for the learner the run was started with.
fn learning(
    task: &Task,
    agent: Option<nxt_core::learn::AgentKind>,
) -> nxt_core::task::params::LearningParams {
    match agent {
        Some(k) => task.learning().with_agent(k),
        None => task.learning().clone(),
    }
}

pub(crate) fn fresh_agent(task: &Task, seed: u64) -> Agent {
    let mut agent = Agent::new(task.n_states(), task.n_actions(), task.learning(), seed);
    agent.set_optimal(task.optimal().cloned());
    agent
}

pub(crate) fn recorded_task(
    origin: &str,
    text: &str,
    agent: Option<nxt_core::learn::AgentKind>,
) -> Result<Task, String> {
    let src = ConfigSource {
        origin: origin.to_string(),
        path: None,
        text: text.to_string(),
    };
    Task::from_source(&src)
        .map_err(|e| e.to_string())
        .and_then(|t| t.with_agent(agent).map_err(|e| e.to_string()))
        .map_err(|e| format!("the config recorded in {origin} does not load: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/wander1/trace.jsonl")
    }

    fn feed_file(r: &mut Rebuild, path: &Path) -> Vec<DashUpdate> {
        let text = std::fs::read_to_string(path).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        text.lines()
            .enumerate()
            .flat_map(|(i, l)| r.line(l, &name, i + 1))
            .collect()
    }

    #[test]
    fn the_rebuilt_table_is_relearn_s() {
        let path = fixture();
        let mut r = Rebuild::new(TableSource::Relearn);
        let updates = feed_file(&mut r, &path);
        let trace = crate::trace::read_trace(&path).unwrap();
        let want = crate::trace::relearn::relearn(&trace, None, None).unwrap();
        let got = r.table();
        assert_eq!(got.q, want.agent.q());
        assert_eq!(got.visits, want.agent.visits());
        assert_eq!(got.policy, want.agent.policy());
        let steps = updates
            .iter()
            .filter(|u| matches!(u, DashUpdate::Step(_)))
            .count();
        assert_eq!(steps as u64, want.steps);
        assert!(matches!(updates.first(), Some(DashUpdate::Started(i)) if i.states.len() == 4));
    }

    #[test]
    fn a_resume_from_an_earlier_checkpoint_rolls_back() {
        let path = fixture();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        // Whole run once; then the same run as "killed after step 120, resumed at 100".
        let mut whole = Rebuild::new(TableSource::Relearn);
        for (i, l) in lines.iter().enumerate() {
            whole.line(l, "trace.jsonl", i + 1);
        }
        let step_of = |l: &str| match serde_json::from_str(l) {
            Ok(crate::trace::Record::Step(s)) => Some(s.step),
            _ => None,
        };
        let mut split = Rebuild::new(TableSource::Relearn);
        for (i, l) in lines.iter().enumerate() {
            if step_of(l).is_some_and(|s| s > 120) {
                break;
            }
            split.line(l, "trace.jsonl", i + 1);
        }
        split.line(lines[0], "trace.resume-100.jsonl", 1);
        for (i, l) in lines.iter().enumerate() {
            if step_of(l).is_some_and(|s| s >= 100) {
                split.line(l, "trace.resume-100.jsonl", i + 1);
            }
        }
        // Steps 100.. are learned once, from a re-observed state at 100, as after a resume.
        assert_eq!(split.table().updates, whole.table().updates);
        assert_eq!(split.table().visits, whole.table().visits);
    }

    #[test]
    fn bad_lines_become_notices() {
        let mut r = Rebuild::new(TableSource::Relearn);
        let u = r.line("{not json", "trace.jsonl", 3);
        assert!(matches!(&u[..], [DashUpdate::Notice(m)] if m.starts_with("trace.jsonl:3:")));
        let u = r.line(r#"{"kind":"step","step":0}"#, "trace.jsonl", 4);
        assert!(matches!(&u[..], [DashUpdate::Notice(_)]));
        let u = r.line(
            r#"{"kind":"step","step":0,"t_us":0,"left_bumper":false,"right_bumper":false,"sonar_cm":1,"left_tacho":0,"right_tacho":0,"left_delta":0,"right_delta":0,"state":0,"action":0,"reward":0.0,"config_version":1,"period_us":1,"observe_us":1}"#,
            "trace.jsonl",
            5,
        );
        assert!(
            matches!(&u[..], [DashUpdate::Notice(m)] if m.contains("before a readable header"))
        );
    }

    #[test]
    fn segments_come_in_step_order() {
        let dir = tempfile::tempdir().unwrap();
        for n in [
            "trace.resume-200.jsonl",
            "trace.jsonl",
            "trace.resume-40.jsonl",
            "x.jsonl",
        ] {
            std::fs::write(dir.path().join(n), "").unwrap();
        }
        let got: Vec<u64> = segments(dir.path()).into_iter().map(|(s, _)| s).collect();
        assert_eq!(got, vec![0, 40, 200]);
    }
}

/// The frames' JSON, pinned: the page's scripts read these keys and numbers.
#[cfg(test)]
mod frame_tests {
    use super::*;
    use crate::dashboard::state::DashState;

    /// The frame of the wander1 fixture, followed to its end with the buttons on. The file
    /// it is compared with was written by the frame code the page was built against.
    fn wander1_frame() -> serde_json::Value {
        let path =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/wander1/trace.jsonl");
        let text = std::fs::read_to_string(path).unwrap();
        let mut r = Rebuild::new(TableSource::Relearn);
        let mut st = DashState::new(true);
        for (i, l) in text.lines().enumerate() {
            for u in r.line(l, "trace.jsonl", i + 1) {
                st.apply(u);
            }
        }
        st.apply(DashUpdate::Notice("a notice".into()));
        st.apply(DashUpdate::Ended);
        serde_json::from_str(&st.frame()).unwrap()
    }

    #[test]
    fn a_dashboard_frame_keeps_its_json() {
        let got = wander1_frame();
        let want: serde_json::Value =
            serde_json::from_str(include_str!("testdata/wander1.frame.json")).unwrap();
        assert_eq!(got, want);
    }
}
