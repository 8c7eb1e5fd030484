//! What a live run changed as it went, for a replay to change again at the same steps: the
//! accepted config edits (`config` records) and the exploit-only toggles (`exploit-on` /
//! `exploit-off` events). Without them a live-tuned run replays under its first config and
//! learns something else. Key type: [`RecordedChanges`].
//!
//! Rejected edits are left out (they changed nothing), and so are pauses: a pause is a matter
//! of wall time, which a replay does not reproduce.

use std::collections::VecDeque;

use super::{Record, Trace, TraceEvent};

/// The recorded changes of one trace, handed out in step order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordedChanges {
    /// (first step under it, complete config text).
    configs: VecDeque<(u64, String)>,
    /// Steps at whose boundary exploit-only was toggled.
    exploit_toggles: VecDeque<u64>,
}

impl RecordedChanges {
    /// The changes `trace` records.
    pub fn from_trace(trace: &Trace) -> Self {
        let mut out = Self::default();
        for rec in &trace.records {
            match rec {
                Record::Config(c) => out.configs.push_back((c.step, c.text.clone())),
                Record::Event(e)
                    if matches!(e.kind, TraceEvent::ExploitOn | TraceEvent::ExploitOff) =>
                {
                    out.exploit_toggles.push_back(e.step)
                }
                _ => {}
            }
        }
        out
    }

    /// True when nothing was changed during the recording.
    pub fn is_empty(&self) -> bool {
        self.configs.is_empty() && self.exploit_toggles.is_empty()
    }

    /// The config to apply at the boundary before `step`, if one was applied there (or at an
    /// earlier step this replay did not stop at: the newest of those).
    pub fn config_at(&mut self, step: u64) -> Option<String> {
        let mut found = None;
        while self.configs.front().is_some_and(|(s, _)| *s <= step) {
            found = self.configs.pop_front().map(|(_, text)| text);
        }
        found
    }

    /// True once for each exploit toggle recorded at the boundary before `step` (or earlier).
    pub fn exploit_toggle_at(&mut self, step: u64) -> bool {
        if self.exploit_toggles.front().is_some_and(|&s| s <= step) {
            self.exploit_toggles.pop_front();
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::{ConfigRecord, EventRecord, TraceHeader};

    fn trace(records: Vec<Record>) -> Trace {
        Trace {
            path: "t.jsonl".into(),
            header: TraceHeader::new("wander1", "", "sim", crate::link::LinkKind::Sim, 1),
            records,
            truncated_line: None,
        }
    }

    #[test]
    fn configs_come_at_their_step_and_toggles_once_each() {
        let t = trace(vec![
            Record::Config(ConfigRecord {
                step: 12,
                version: 2,
                changes: vec![],
                text: "v2".into(),
            }),
            Record::Event(EventRecord {
                step: 20,
                kind: TraceEvent::ExploitOn,
                detail: String::new(),
            }),
            Record::Event(EventRecord {
                step: 20,
                kind: TraceEvent::ExploitOff,
                detail: String::new(),
            }),
            Record::Event(EventRecord {
                step: 25,
                kind: TraceEvent::Pause,
                detail: String::new(),
            }),
            Record::Config(ConfigRecord {
                step: 36,
                version: 3,
                changes: vec![],
                text: "v3".into(),
            }),
        ]);
        let mut c = RecordedChanges::from_trace(&t);
        assert!(!c.is_empty());
        assert_eq!(c.config_at(11), None);
        assert_eq!(c.config_at(12).as_deref(), Some("v2"));
        assert_eq!(c.config_at(12), None);
        assert!(!c.exploit_toggle_at(19));
        assert!(c.exploit_toggle_at(20));
        assert!(c.exploit_toggle_at(20));
        assert!(!c.exploit_toggle_at(20));
        assert_eq!(c.config_at(40).as_deref(), Some("v3"));
        assert!(c.is_empty());
    }
}
