//! `nxt-learn relearn --trace FLEET_DIR`: relearn every brick of a fleet directory. Bricks
//! that learned alone are relearned one by one, each as its own run
//! ([`crate::trace::relearn::relearn`]); a shared agent is relearned once from every brick's
//! steps in the order of its turns, which each brick's trace numbers in its `shared` events
//! (a step is learned in the turn whose event follows it). A resumed shared fleet is relearned
//! session by session as `sessions.jsonl` ([`super::sessions`]) records them; without that
//! record, or with one that does not cover every trace segment, it is refused. Either way the
//! result is the recorded config's, and with it each `q.json` comes out as the run wrote it.

use std::path::{Path, PathBuf};

use anyhow::Context;

use super::{sessions, FleetFile, Share};
use crate::dashboard::follow::Rebuild;
use crate::dashboard::{DashUpdate, TableSource};
use crate::run::outputs::{QFile, RunFiles};

/// A learned step: (s, a, r, s′).
type Transition = (usize, usize, f64, usize);

/// One `q.json` relearned.
#[derive(Debug)]
pub struct Relearned {
    /// Whose: a brick's name, or `shared`.
    pub name: String,
    /// Where it was written.
    pub out: PathBuf,
    /// The `q.json` it is compared with (a brick's own, or the one the shared agent saved
    /// last).
    pub compared: PathBuf,
    /// The table relearned.
    pub q: QFile,
    /// It is the compared `q.json`, byte for byte.
    pub same: bool,
}

/// Relearn the fleet in `dir`, writing `q.relearn.json` into each brick's directory (alone)
/// or into the fleet directory (shared).
pub fn relearn(dir: &Path) -> anyhow::Result<Vec<Relearned>> {
    let file = FleetFile::read(dir)?;
    match file.share {
        Share::None => file
            .bricks
            .iter()
            .map(|b| {
                let bdir = dir.join(&b.name);
                let trace = crate::trace::read_run(&bdir)
                    .with_context(|| format!("cannot relearn brick {}", b.name))?;
                let r = crate::trace::relearn::relearn(&trace, None, None)
                    .with_context(|| format!("cannot relearn brick {}", b.name))?;
                let q = QFile::new(&r.task, &r.agent, trace.header.seed);
                write(
                    b.name.clone(),
                    &bdir.join("q.relearn.json"),
                    &RunFiles(&bdir).q(),
                    q,
                )
            })
            .collect(),
        Share::Experience => Ok(vec![shared(dir, &file)?]),
    }
}

/// The shared agent relearned: session by session ([`super::sessions`]), each continuing from
/// as many of the updates before it as the agent it resumed had learned, and within a
/// session the learned steps of its bricks in the order of their turns.
fn shared(dir: &Path, file: &FleetFile) -> anyhow::Result<Relearned> {
    let sessions = on_record(dir, file)?;
    let mut updates: Vec<Transition> = Vec::new();
    let mut task = None;
    for s in &sessions {
        let kept = usize::try_from(s.agent_steps).unwrap_or(usize::MAX);
        if kept > updates.len() {
            anyhow::bail!(
                "session {} continued from an agent of {} updates (brick {}'s checkpoint), but the sessions before it recorded {}: a trace is missing or cut short",
                s.session,
                s.agent_steps,
                s.agent_from.as_deref().unwrap_or("?"),
                updates.len()
            );
        }
        // What the agent learned after the checkpoint it resumed from, it forgot.
        updates.truncate(kept);
        let mut turns: Vec<Turn> = Vec::new();
        for b in &s.bricks {
            let path = dir.join(&b.name).join(&b.trace);
            let trace = crate::trace::read_trace(&path).with_context(|| {
                format!(
                    "cannot relearn brick {} (session {} recorded into {})",
                    b.name, s.session, b.trace
                )
            })?;
            if task.is_none() {
                task = Some(recorded_task(&path, &trace.header)?);
            }
            turns.extend(learned_turns(&path, trace)?);
        }
        turns.sort_by_key(|t| t.turn);
        for t in turns {
            updates.push(t.learned);
            if t.agent_step != updates.len() as u64 {
                anyhow::bail!(
                    "{}: turn {} of session {} records the agent's update {}, but the turns on record before it make it update {}: a trace is cut short or damaged",
                    t.trace.display(),
                    t.turn,
                    s.session,
                    t.agent_step,
                    updates.len()
                );
            }
        }
    }
    let task = task.context("a fleet without bricks")?;
    let mut last_saved: Option<(u64, PathBuf)> = None;
    for b in &file.bricks {
        let q = RunFiles(&dir.join(&b.name)).q();
        if let Some(saved) = std::fs::read(&q)
            .ok()
            .and_then(|t| serde_json::from_slice::<QFile>(&t).ok())
        {
            if last_saved.as_ref().is_none_or(|(n, _)| saved.steps > *n) {
                last_saved = Some((saved.steps, q));
            }
        }
    }
    let mut agent = crate::dashboard::follow::fresh_agent(&task, file.seed);
    for (s, a, r, s2) in updates {
        agent.learn(s, a, r, s2);
    }
    agent.flush();
    let compared = last_saved.map_or_else(|| RunFiles(dir).q(), |(_, p)| p);
    // The q.json names the seed of the brick that saved it.
    let seed = std::fs::read(&compared)
        .ok()
        .and_then(|t| serde_json::from_slice::<QFile>(&t).ok())
        .map_or(file.seed, |q| q.seed);
    let q = QFile::new(&task, &agent, seed);
    write("shared".into(), &dir.join("q.relearn.json"), &compared, q)
}

/// The fleet's sessions, checked against its bricks' trace segments: every segment must be
/// one a session recorded into. A fleet from before the record was kept counts as one
/// session if no brick of it was resumed.
fn on_record(dir: &Path, file: &FleetFile) -> anyhow::Result<Vec<sessions::Session>> {
    let record = dir.join(sessions::SESSIONS_FILE);
    let list = match sessions::read(dir)? {
        Some(s) => s,
        None => {
            if let Some(b) = file
                .bricks
                .iter()
                .find(|b| crate::trace::segment_files(&dir.join(&b.name)).len() > 1)
            {
                anyhow::bail!(
                    "brick {} was resumed, but {} is missing: without the record of which bricks each session ran and which agent it continued from, the turns across a resume cannot be put in order",
                    b.name,
                    record.display()
                );
            }
            vec![sessions::first_session(file)]
        }
    };
    for b in &file.bricks {
        for (_, seg) in crate::trace::segment_files(&dir.join(&b.name)) {
            let name = seg
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let claimed = list.iter().any(|s| {
                s.bricks
                    .iter()
                    .any(|sb| sb.name == b.name && sb.trace == name)
            });
            if !claimed {
                anyhow::bail!(
                    "{} was recorded in no session of {}: the record is cut short (or the segment is not this fleet's), so its turns cannot be placed",
                    seg.display(),
                    record.display()
                );
            }
        }
    }
    Ok(list)
}

/// A step a brick's turn taught the shared agent.
struct Turn {
    /// The turn's number in its session.
    turn: u64,
    /// The agent's update count after it, as the trace recorded it.
    agent_step: u64,
    learned: Transition,
    trace: PathBuf,
}

/// The task a brick's trace header records, with the learner it ran.
fn recorded_task(
    path: &Path,
    header: &crate::trace::TraceHeader,
) -> anyhow::Result<nxt_core::task::Task> {
    let src = nxt_common::configs::ConfigSource {
        origin: format!("the header of {}", path.display()),
        path: None,
        text: header.config.clone(),
    };
    Ok(nxt_core::task::Task::from_source(&src)?.with_agent(header.agent)?)
}

/// The steps one trace segment's turns taught the agent: a step is learned in the turn whose
/// `shared` event (`agent step N, turn T`) follows it.
fn learned_turns(path: &Path, trace: crate::trace::Trace) -> anyhow::Result<Vec<Turn>> {
    let mut rebuild = Rebuild::new(TableSource::Relearn);
    let mut learned = None;
    let mut turns = Vec::new();
    let header = crate::trace::Record::Header(trace.header.clone());
    for rec in std::iter::once(header).chain(trace.records) {
        for u in rebuild.record(rec, &path.display().to_string(), None) {
            match u {
                DashUpdate::Step(s) => learned = s.learned_as,
                DashUpdate::Event(e) if e.kind == crate::trace::TraceEvent::Shared => {
                    let (agent_step, turn) = e
                        .detail
                        .strip_prefix("agent step ")
                        .and_then(|d| d.split_once(", turn "))
                        .and_then(|(a, t)| Some((a.parse().ok()?, t.trim().parse().ok()?)))
                        .with_context(|| {
                            format!(
                                "{}: a shared event that does not say its turn ({:?})",
                                path.display(),
                                e.detail
                            )
                        })?;
                    if let Some(t) = learned.take() {
                        turns.push(Turn {
                            turn,
                            agent_step,
                            learned: t,
                            trace: path.to_path_buf(),
                        });
                    }
                }
                DashUpdate::Notice(n) => tracing::warn!("{n}"),
                _ => {}
            }
        }
    }
    Ok(turns)
}

fn write(name: String, out: &Path, compared: &Path, q: QFile) -> anyhow::Result<Relearned> {
    let mut text = serde_json::to_string_pretty(&q).context("cannot encode q.json")?;
    text.push('\n');
    crate::run::checkpoint::write_atomic(out, text.as_bytes())
        .with_context(|| format!("cannot write {}", out.display()))?;
    let same = std::fs::read(compared).is_ok_and(|b| b == text.as_bytes());
    Ok(Relearned {
        name,
        out: out.to_path_buf(),
        compared: compared.to_path_buf(),
        q,
        same,
    })
}
