//! Transition counts `[s][a][s′]` and their JSON file (the shape of
//! `configs/models/wander1-counts.json`): `source`, `states`, `actions` and `counts` with one
//! block `"s1"`, `"s2"`, … per state whose row `a` lists how often action `a` led to each s′.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use crate::trace::{Trace, Transitions, Walked};
use nxt_common::configs::{self, ConfigKind};
use nxt_core::task::Task;

/// Why a counts file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The name or file was not found.
    #[error(transparent)]
    Find(#[from] configs::FindError),
    /// Not JSON of the expected shape.
    #[error("{origin}:{line}:{column}: {message}")]
    Json {
        /// File or embedded name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What serde_json said.
        message: String,
    },
    /// Valid JSON but the blocks do not fit the state and action lists.
    #[error("{origin}: {message}")]
    Shape {
        /// File or embedded name.
        origin: String,
        /// What does not fit.
        message: String,
    },
    /// Writing the file failed.
    #[error("cannot write {path}")]
    Write {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// Counts of observed transitions (s, a) → s′.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TransitionCounts {
    /// Where the counts came from (free text).
    pub source: String,
    /// State names, one per state.
    pub states: Vec<String>,
    /// Action names, one per action.
    pub actions: Vec<String>,
    /// `counts[s][a][s′]`.
    pub counts: Vec<Vec<Vec<u64>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    #[serde(default)]
    source: String,
    states: Vec<String>,
    actions: Vec<String>,
    counts: BTreeMap<String, Vec<Vec<u64>>>,
}

impl TransitionCounts {
    /// All-zero counts for these names.
    pub fn zeros(states: Vec<String>, actions: Vec<String>) -> Self {
        let (ns, na) = (states.len(), actions.len());
        Self {
            source: String::new(),
            states,
            actions,
            counts: vec![vec![vec![0; ns]; na]; ns],
        }
    }

    /// Count a list of (s, a, s′) transitions; out-of-range entries are skipped and counted in
    /// the returned second value so the caller can warn.
    pub fn from_transitions(
        states: Vec<String>,
        actions: Vec<String>,
        transitions: impl IntoIterator<Item = (usize, usize, usize)>,
    ) -> (Self, usize) {
        let mut c = Self::zeros(states, actions);
        let mut skipped = 0;
        for (s, a, sp) in transitions {
            if !c.add(s, a, sp) {
                skipped += 1;
            }
        }
        (c, skipped)
    }

    /// Count one transition; false when an index is out of range.
    pub fn add(&mut self, s: usize, a: usize, sp: usize) -> bool {
        match self
            .counts
            .get_mut(s)
            .and_then(|r| r.get_mut(a))
            .and_then(|r| r.get_mut(sp))
        {
            Some(c) => {
                *c += 1;
                true
            }
            None => false,
        }
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.states.len()
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.actions.len()
    }

    /// Total transitions counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().flatten().flatten().sum()
    }

    /// Load shipped or user counts by name (`wander1-counts`) or path.
    pub fn load(name_or_path: &str) -> Result<Self, ModelError> {
        let src = configs::find(ConfigKind::Model, name_or_path)?;
        Self::from_json(&src.text, &src.origin)
    }

    /// Parse the JSON text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self, ModelError> {
        let raw: Raw = serde_json::from_str(text).map_err(|e| ModelError::Json {
            origin: origin.to_string(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })?;
        let shape = |message: String| ModelError::Shape {
            origin: origin.to_string(),
            message,
        };
        let (ns, na) = (raw.states.len(), raw.actions.len());
        if ns == 0 || na == 0 {
            return Err(shape("states and actions must not be empty".into()));
        }
        let mut counts = Vec::with_capacity(ns);
        for s in 0..ns {
            let key = format!("s{}", s + 1);
            let block = raw.counts.get(&key).ok_or_else(|| {
                shape(format!("counts has no block {key:?} ({ns} states listed)"))
            })?;
            if block.len() != na || block.iter().any(|r| r.len() != ns) {
                return Err(shape(format!(
                    "counts.{key} must be {na} rows (actions) of {ns} numbers (next states)"
                )));
            }
            counts.push(block.clone());
        }
        if let Some(extra) = raw.counts.keys().find(|k| {
            k.strip_prefix('s')
                .and_then(|n| n.parse::<usize>().ok())
                .is_none_or(|n| n == 0 || n > ns)
        }) {
            return Err(shape(format!(
                "counts has block {extra:?} but only {ns} states"
            )));
        }
        Ok(Self {
            source: raw.source,
            states: raw.states,
            actions: raw.actions,
            counts,
        })
    }

    /// The JSON text, one row per line like the shipped file.
    pub fn to_json(&self) -> String {
        let q = |s: &str| serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into());
        let list = |v: &[String]| v.iter().map(|s| q(s)).collect::<Vec<_>>().join(", ");
        let mut out = String::from("{\n");
        out += &format!("  \"source\": {},\n", q(&self.source));
        out += &format!("  \"states\": [{}],\n", list(&self.states));
        out += &format!("  \"actions\": [{}],\n", list(&self.actions));
        out += "  \"counts\": {\n";
        let blocks: Vec<String> = self
            .counts
            .iter()
            .enumerate()
            .map(|(s, block)| {
                let rows: Vec<String> = block
                    .iter()
                    .map(|r| {
                        format!(
                            "[{}]",
                            r.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
                        )
                    })
                    .collect();
                format!("    \"s{}\": [{}]", s + 1, rows.join(", "))
            })
            .collect();
        out += &blocks.join(",\n");
        out += "\n  }\n}\n";
        out
    }

    /// Write the JSON file.
    pub fn write_json(&self, path: &Path) -> Result<(), ModelError> {
        std::fs::write(path, self.to_json()).map_err(|source| ModelError::Write {
            path: path.display().to_string(),
            source,
        })
    }

    /// P(s′ | s, a) per row; a row never observed keeps the robot where it is (s′ = s).
    pub fn probabilities(&self) -> Vec<Vec<Vec<f64>>> {
        self.counts
            .iter()
            .enumerate()
            .map(|(s, block)| {
                block
                    .iter()
                    .map(|row| {
                        let total: u64 = row.iter().sum();
                        if total == 0 {
                            (0..row.len())
                                .map(|sp| if sp == s { 1.0 } else { 0.0 })
                                .collect()
                        } else {
                            row.iter().map(|c| *c as f64 / total as f64).collect()
                        }
                    })
                    .collect()
            })
            .collect()
    }
}

/// The (s, a, s′) transitions of a trace, one per step record: s and a as recorded, s′ the
/// task's state of the step's end sensors, which is what the agent learned from. So every step
/// counts, the last one and those before a pause, a reconnect or a resume included.
pub fn transitions_of(trace: &Trace, task: &Task) -> Vec<(usize, usize, usize)> {
    let mut walk = Transitions::new(task.clone(), false);
    walk.over(&trace.records, "")
        .filter_map(|w| match w {
            Ok(Walked::Step(t)) => Some((t.record.state, t.action, t.next)),
            _ => None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_counts_load_and_round_trip() {
        let c = TransitionCounts::load("wander1-counts").unwrap();
        assert_eq!((c.n_states(), c.n_actions()), (4, 4));
        assert_eq!(c.counts[0][0], vec![255, 8, 13, 1]);
        assert_eq!(c.counts[3][3], vec![0, 2, 3, 63]);
        let back = TransitionCounts::from_json(&c.to_json(), "x").unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn from_transitions_counts_and_skips() {
        let names = |n: usize| (0..n).map(|i| format!("x{i}")).collect::<Vec<_>>();
        let (c, skipped) = TransitionCounts::from_transitions(
            names(2),
            names(2),
            [(0, 1, 1), (0, 1, 1), (1, 0, 0), (5, 0, 0)],
        );
        assert_eq!(c.counts[0][1][1], 2);
        assert_eq!(c.total(), 3);
        assert_eq!(skipped, 1);
        let p = c.probabilities();
        assert_eq!(p[0][1], vec![0.0, 1.0]);
        assert_eq!(p[0][0], vec![1.0, 0.0], "unobserved row stays put");
    }

    #[test]
    fn bad_files_say_where() {
        let e = TransitionCounts::from_json("{\n \"states\": [1]\n}", "f.json")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.json:2:"), "{e}");
        let text = r#"{"states": ["a"], "actions": ["x"], "counts": {"s1": [[1, 2]]}}"#;
        let e = TransitionCounts::from_json(text, "f.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("counts.s1 must be 1 rows"), "{e}");
    }
}

#[cfg(test)]
mod trace_tests {
    use super::*;
    use crate::trace::{read_trace, StepRecord, TraceWriter};

    fn step(n: u64, state: usize, action: usize) -> StepRecord {
        StepRecord {
            state,
            action,
            ..StepRecord::sample(n)
        }
    }

    #[test]
    fn every_step_is_a_transition_to_the_state_of_its_end_sensors() {
        let dir = tempfile::tempdir().unwrap();
        let (p, w) = TraceWriter::sample(dir.path(), 1);
        let bumped = |mut s: StepRecord| {
            s.left_bumper = true;
            s
        };
        w.step(&step(0, 0, 3)).unwrap();
        w.step(&bumped(step(1, 1, 2))).unwrap();
        w.event(2, crate::trace::TraceEvent::Pause, "").unwrap();
        w.event(2, crate::trace::TraceEvent::Resume, "").unwrap();
        w.step(&step(2, 2, 1)).unwrap();
        drop(w);
        let t = read_trace(&p).unwrap();
        let src =
            nxt_common::configs::find(nxt_common::configs::ConfigKind::Top, "wander1").unwrap();
        let task = Task::from_source(&src).unwrap();
        let free = task.state(&step(0, 0, 0).sensors(), 0);
        let hit = task.state(&bumped(step(0, 0, 0)).sensors(), 0);
        assert_ne!(free, hit);
        assert_eq!(
            transitions_of(&t, &task),
            vec![(0, 3, free), (1, 2, hit), (2, 1, free)]
        );
    }
}
