//! `sessions.jsonl`: the fleet's own record of its sessions, one line per process that ran
//! it (the start, then each `--resume FLEET_DIR`).
//!
//! A brick's trace numbers the turns it took at a shared agent, but a resume starts the turn
//! count again and continues from one brick's checkpoint, so the traces alone cannot say how
//! the turns of two sessions interleave, nor how much of the first session the resumed agent
//! had learned. A session line says it: which bricks ran in it (in seat order, each with the
//! trace segment it recorded into) and the update count of the agent it continued from.
//! Every turn of a session comes after every turn of the one before, so with this record
//! the fleet's relearn lays out every update of a resumed shared fleet in the order the agent
//! took them.
//!
//! The file is rewritten whole (atomically) at the start of each session, so a line is never
//! half written by nxt-learn; a damaged or missing record is refused where it is read.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use super::fleet_file::FleetFile;

/// The sessions file's name in a fleet directory.
pub(crate) const SESSIONS_FILE: &str = "sessions.jsonl";

/// One brick of a session.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct SessionBrick {
    /// The brick's name (its run directory).
    pub name: String,
    /// The step its run started or resumed at.
    pub start: u64,
    /// The trace segment it recorded into (a file name in its run directory).
    pub trace: String,
}

/// One session: one process that ran (some of) the fleet's bricks.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct Session {
    /// 1 for the fleet's start, then one more for each resume.
    pub session: u32,
    /// The shared agent's turns were ordered by the virtual clocks (`--speed max`).
    pub ordered: bool,
    /// The shared agent's update count when the session began (0: a new agent).
    pub agent_steps: u64,
    /// The brick whose checkpoint the shared agent was continued from (none: a new agent,
    /// or bricks that learn alone).
    pub agent_from: Option<String>,
    /// The bricks that ran, in seat order.
    pub bricks: Vec<SessionBrick>,
}

use crate::trace::segment_name;

fn path(dir: &Path) -> PathBuf {
    dir.join(SESSIONS_FILE)
}

/// Read `dir/sessions.jsonl`: `None` when there is none (a fleet made before the record was
/// kept), an error naming the line when one does not parse or the numbering has a gap.
pub(crate) fn read(dir: &Path) -> anyhow::Result<Option<Vec<Session>>> {
    let path = path(dir);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let mut sessions = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let s: Session = serde_json::from_str(line).with_context(|| {
            format!(
                "{} line {} is damaged (truncated?): the fleet's sessions are not on record",
                path.display(),
                i + 1
            )
        })?;
        let want = u32::try_from(i + 1).unwrap_or(u32::MAX);
        if s.session != want {
            anyhow::bail!(
                "{} line {} records session {} where session {want} belongs: the record is damaged",
                path.display(),
                i + 1,
                s.session
            );
        }
        sessions.push(s);
    }
    if !text.is_empty() && !text.ends_with('\n') {
        anyhow::bail!(
            "{} ends in the middle of a line: the record is truncated",
            path.display()
        );
    }
    Ok(Some(sessions))
}

/// Add `next` (numbered after the sessions on record) to `dir/sessions.jsonl`.
pub(crate) fn append(
    dir: &Path,
    earlier: &[Session],
    mut next: Session,
) -> anyhow::Result<Session> {
    next.session = u32::try_from(earlier.len() + 1).unwrap_or(u32::MAX);
    let mut text = String::new();
    for s in earlier.iter().chain(std::iter::once(&next)) {
        text.push_str(&serde_json::to_string(s)?);
        text.push('\n');
    }
    let path = path(dir);
    crate::run::checkpoint::write_atomic(&path, text.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(next)
}

/// The sessions on record for a resume of the fleet in `dir`. A fleet without the record
/// whose bricks were never resumed ran one session, which is then written down; one whose
/// bricks were resumed without it cannot have its earlier sessions told, and keeps none.
pub(crate) fn before_resume(dir: &Path, file: &FleetFile) -> anyhow::Result<Option<Vec<Session>>> {
    if let Some(s) = read(dir)? {
        return Ok(Some(s));
    }
    let resumed = file
        .bricks
        .iter()
        .any(|b| crate::trace::segment_files(&dir.join(&b.name)).len() > 1);
    if resumed {
        tracing::warn!(
            "{} has no {SESSIONS_FILE} and its bricks were resumed before: its sessions stay off the record, and a shared agent's relearn will refuse it",
            dir.display()
        );
        return Ok(None);
    }
    let first = append(dir, &[], first_session(file))?;
    Ok(Some(vec![first]))
}

/// The session that starts a fleet: every brick from step 0, a new agent.
pub(crate) fn first_session(file: &FleetFile) -> Session {
    Session {
        session: 1,
        ordered: file.ordered,
        agent_steps: 0,
        agent_from: None,
        bricks: file
            .bricks
            .iter()
            .map(|b| SessionBrick {
                name: b.name.clone(),
                start: 0,
                trace: segment_name(0),
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn session(n: u32) -> Session {
        Session {
            session: n,
            ordered: true,
            agent_steps: 10 * u64::from(n - 1),
            agent_from: (n > 1).then(|| "sim".into()),
            bricks: vec![SessionBrick {
                name: "sim".into(),
                start: 5 * u64::from(n - 1),
                trace: segment_name(5 * u64::from(n - 1)),
            }],
        }
    }

    fn refused(dir: &Path) -> String {
        match read(dir) {
            Ok(s) => panic!("read {s:?}"),
            Err(e) => format!("{e:#}"),
        }
    }

    #[test]
    fn sessions_are_numbered_on_append_and_read_back() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(read(tmp.path()).unwrap_or_else(|e| panic!("{e}")), None);
        let one = append(tmp.path(), &[], session(7)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(one.session, 1);
        let two = append(tmp.path(), std::slice::from_ref(&one), session(2))
            .unwrap_or_else(|e| panic!("{e}"));
        let back = read(tmp.path()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back, Some(vec![one, two.clone()]));
        assert_eq!(two.bricks[0].trace, "trace.resume-5.jsonl");
    }

    #[test]
    fn a_cut_or_renumbered_record_is_refused_with_its_line() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let one = append(tmp.path(), &[], session(1)).unwrap_or_else(|e| panic!("{e}"));
        append(tmp.path(), &[one], session(2)).unwrap_or_else(|e| panic!("{e}"));
        let p = path(tmp.path());
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{e}"));
        // Cut in the second line, then without its newline only.
        std::fs::write(&p, &text[..text.len() - 20]).unwrap_or_else(|e| panic!("{e}"));
        let e = refused(tmp.path());
        assert!(e.contains("line 2 is damaged"), "{e}");
        std::fs::write(&p, text.trim_end()).unwrap_or_else(|e| panic!("{e}"));
        let e = refused(tmp.path());
        assert!(e.contains("truncated"), "{e}");
        let swapped: Vec<&str> = text.lines().rev().collect();
        std::fs::write(&p, swapped.join("\n") + "\n").unwrap_or_else(|e| panic!("{e}"));
        let e = refused(tmp.path());
        assert!(
            e.contains("records session 2 where session 1 belongs"),
            "{e}"
        );
    }
}
