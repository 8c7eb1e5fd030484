//! Where a run's config edits come from ([`ConfigFeed`]): the task config file watched for
//! live tuning ([`ConfigWatcher`]), or a recording's accepted edits, which a replay makes again
//! at their steps ([`RecordedChanges`]). The run asks its one feed at every step boundary.
//!
//! The file is watched by
//! two sources of "the file may have changed", both checked only at step boundaries by the run
//! loop so a change is always applied between two steps:
//! - a `notify` watcher (on the file's directory, so editors that replace the file by rename
//!   are seen) that sets a flag from its own thread;
//! - a cheap poll of the file's (modification time, length) at every boundary, which is what
//!   makes tests on the virtual clock deterministic (they write the file at a chosen step and
//!   the very next boundary sees it) and covers file systems where notify is silent.
//!
//! The watcher only reports new text; parsing and validating it is the run loop's job (it
//! knows the task).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::SystemTime;

use crate::trace::RecordedChanges;

/// A source of config edits. Asked at the boundary before `step` (and, for a resumed segment,
/// before its first step, for an edit made while the run was stopped), it gives the complete
/// new config text, or `None` when there is no news. The run validates what it is given.
pub(crate) trait ConfigFeed: Send {
    /// The config to apply before `step`, if it changed.
    fn edit_before(&mut self, step: u64) -> Option<String>;
}

/// The file as it is now, when it changed since the last look.
impl ConfigFeed for ConfigWatcher {
    fn edit_before(&mut self, _step: u64) -> Option<String> {
        self.poll()
    }
}

/// The edit the recording applied at `step`'s boundary (the newest, when the replay did not
/// stop at the boundaries of several).
impl ConfigFeed for RecordedChanges {
    fn edit_before(&mut self, step: u64) -> Option<String> {
        self.config_at(step)
    }
}

/// Reports new contents of one file.
pub(crate) struct ConfigWatcher {
    path: PathBuf,
    last_text: String,
    last_stamp: Option<(SystemTime, u64)>,
    dirty: Arc<AtomicBool>,
    /// The file was gone at the last poll (said once, until it is back).
    gone: bool,
    // Held only to keep the notify thread alive.
    _notify: Option<notify::RecommendedWatcher>,
}

impl std::fmt::Debug for ConfigWatcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ConfigWatcher")
            .field("path", &self.path)
            .field("notify", &self._notify.is_some())
            .finish()
    }
}

fn stamp(path: &Path) -> Option<(SystemTime, u64)> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.modified().ok()?, m.len()))
}

impl ConfigWatcher {
    /// Watch `path`, whose current content is `current_text` (changes are reported relative to
    /// it). `use_notify` false gives the poll alone (tests, virtual clock).
    pub(crate) fn new(path: &Path, current_text: &str, use_notify: bool) -> Self {
        let dirty = Arc::new(AtomicBool::new(false));
        let notify = if use_notify {
            start_notify(path, dirty.clone())
        } else {
            None
        };
        Self {
            path: path.to_path_buf(),
            last_text: current_text.to_string(),
            last_stamp: stamp(path),
            dirty,
            gone: false,
            _notify: notify,
        }
    }

    /// The new text if the file changed since the last call (or since `new`); `None` when it
    /// did not, or when it cannot be read right now (an editor mid-save: try again next step).
    /// A file that is gone is said once (a warning) until it is back: until then nobody can
    /// tune the run live.
    pub(crate) fn poll(&mut self) -> Option<String> {
        let notified = self.dirty.swap(false, Ordering::SeqCst);
        let now = stamp(&self.path);
        let gone = now.is_none() && !self.path.exists();
        if gone != self.gone {
            self.gone = gone;
            if gone {
                tracing::warn!(
                    "{} is gone (deleted or renamed): the run goes on with its current config; put the file back to tune it live again",
                    self.path.display()
                );
            } else {
                tracing::warn!("{} is back: edits to it apply again", self.path.display());
            }
        }
        if !notified && now == self.last_stamp {
            return None;
        }
        let text = std::fs::read_to_string(&self.path).ok()?;
        self.last_stamp = now;
        if text == self.last_text {
            return None;
        }
        self.last_text = text.clone();
        Some(text)
    }
}

fn start_notify(path: &Path, dirty: Arc<AtomicBool>) -> Option<notify::RecommendedWatcher> {
    use notify::Watcher;
    let name = path.file_name()?.to_os_string();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut w = notify::recommended_watcher(move |res: notify::Result<notify::Event>| {
        if let Ok(ev) = res {
            if ev
                .paths
                .iter()
                .any(|p| p.file_name() == Some(name.as_os_str()))
            {
                dirty.store(true, Ordering::SeqCst);
            }
        }
    })
    .map_err(|e| tracing::debug!("config watch unavailable ({e}); polling at step boundaries"))
    .ok()?;
    w.watch(&dir, notify::RecursiveMode::NonRecursive)
        .map_err(|e| tracing::debug!("cannot watch {}: {e}; polling instead", dir.display()))
        .ok()?;
    Some(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poll_reports_each_new_content_once() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("task.toml");
        std::fs::write(&p, "a = 1\n").unwrap();
        let mut w = ConfigWatcher::new(&p, "a = 1\n", false);
        assert_eq!(w.poll(), None);
        std::fs::write(&p, "a = 22\n").unwrap();
        assert_eq!(w.poll().as_deref(), Some("a = 22\n"));
        assert_eq!(w.poll(), None);
        // Same text written again: no change to report.
        std::fs::write(&p, "a = 22\n").unwrap();
        assert_eq!(w.poll(), None);
        std::fs::remove_file(&p).unwrap();
        assert_eq!(w.poll(), None);
        assert!(w.gone, "a deleted file is noticed");
        std::fs::write(&p, "a = 22\n").unwrap();
        assert_eq!(w.poll(), None);
        assert!(!w.gone);
    }
}
