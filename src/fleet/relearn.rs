//! `nxt-learn relearn --trace FLEET_DIR`: relearn every brick of a fleet directory. Bricks
//! that learned alone are relearned one by one, each as its own run
//! ([`crate::cmd::relearn::relearn`]); a shared agent is relearned once from every brick's
//! steps in the order of its turns, which each brick's trace numbers in its `shared` events
//! (a step is learned in the turn whose event follows it). Either way the result is the
//! recorded config's, and with it each `q.json` comes out as the run wrote it.

use std::path::{Path, PathBuf};

use anyhow::Context;

use super::{FleetFile, Share};
use crate::dashboard::follow::Rebuild;
use crate::dashboard::{DashUpdate, TableSource};
use crate::run::outputs::QFile;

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
                let r = crate::cmd::relearn::relearn(&trace, None, None)
                    .with_context(|| format!("cannot relearn brick {}", b.name))?;
                let q = crate::cmd::relearn::q_file(&r, trace.header.seed);
                write(
                    b.name.clone(),
                    &bdir.join("q.relearn.json"),
                    &bdir.join("q.json"),
                    q,
                )
            })
            .collect(),
        Share::Experience => Ok(vec![shared(dir, &file)?]),
    }
}

fn shared(dir: &Path, file: &FleetFile) -> anyhow::Result<Relearned> {
    // (turn, (s, a, r, s′)) of every learned step; the turns number the steps of all bricks.
    let mut steps: Vec<(u64, Transition)> = Vec::new();
    let mut task = None;
    let mut last_saved: Option<(u64, PathBuf)> = None;
    for b in &file.bricks {
        let bdir = dir.join(&b.name);
        let segments = crate::trace::segment_files(&bdir);
        if segments.len() > 1 {
            anyhow::bail!(
                "brick {} was resumed; a shared fleet relearns only an uninterrupted run (its bricks' turns across a resume are not on record)",
                b.name
            );
        }
        let path = bdir.join(crate::trace::FILE_NAME);
        let trace = crate::trace::read_trace(&path)
            .with_context(|| format!("cannot relearn brick {}", b.name))?;
        if task.is_none() {
            let src = crate::configs::ConfigSource {
                origin: format!("the header of {}", path.display()),
                path: None,
                text: trace.header.config.clone(),
            };
            let t = crate::task::Task::from_source(&src)?
                .with_agent(trace.header.agent)
                .map_err(anyhow::Error::msg)?;
            task = Some(t);
        }
        let mut rebuild = Rebuild::new(TableSource::Relearn);
        let mut learned = None;
        let header = crate::trace::Record::Header(trace.header.clone());
        for rec in std::iter::once(header).chain(trace.records) {
            for u in rebuild.record(rec, &path.display().to_string(), None) {
                match u {
                    DashUpdate::Step(s) => learned = s.learned_as,
                    DashUpdate::Event(e) if e.kind == crate::trace::TraceEvent::Shared => {
                        let turn = e
                            .detail
                            .rsplit_once("turn ")
                            .and_then(|(_, n)| n.trim().parse::<u64>().ok())
                            .with_context(|| {
                                format!("{}: a shared event without its turn", path.display())
                            })?;
                        if let Some(t) = learned.take() {
                            steps.push((turn, t));
                        }
                    }
                    DashUpdate::Notice(n) => tracing::warn!("{n}"),
                    _ => {}
                }
            }
        }
        let q = bdir.join("q.json");
        if let Some(saved) = std::fs::read(&q)
            .ok()
            .and_then(|t| serde_json::from_slice::<QFile>(&t).ok())
        {
            if last_saved.as_ref().is_none_or(|(n, _)| saved.steps > *n) {
                last_saved = Some((saved.steps, q));
            }
        }
    }
    let task = task.context("a fleet without bricks")?;
    steps.sort_by_key(|s| s.0);
    let mut agent = crate::learn::Agent::new(
        task.n_states(),
        task.n_actions(),
        task.learning(),
        file.seed,
    );
    agent.set_optimal(task.optimal().cloned());
    for (_, (s, a, r, s2)) in steps {
        agent.learn(s, a, r, s2);
    }
    agent.flush();
    let compared = last_saved.map_or_else(|| dir.join("q.json"), |(_, p)| p);
    // The q.json names the seed of the brick that saved it.
    let seed = std::fs::read(&compared)
        .ok()
        .and_then(|t| serde_json::from_slice::<QFile>(&t).ok())
        .map_or(file.seed, |q| q.seed);
    let q = QFile::new(&task, &agent, seed);
    write("shared".into(), &dir.join("q.relearn.json"), &compared, q)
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
