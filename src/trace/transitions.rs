//! A trace's records read as a learner lived them: [`Transitions`] walks the records in order
//! and turns each step record into a [`Transition`] (s, a, r, s′, and whether s follows from
//! the previous step or the chain broke), under the config in force at that step.
//!
//! Every reader that feeds a trace into an agent or a model walks it here: `relearn`,
//! `model from-trace` and the dashboard's rebuilt table. So they agree on what breaks a chain
//! and what a segment join resets:
//!
//! - a `resume` (end of a pause) or `reconnect` event: the state was observed afresh, so the
//!   next step's s is its recorded state, not the previous step's s′;
//! - a header record after the first (the join of a resumed run's segments, see
//!   [`super::read_run`]): the same, and exploit-only is off (a resumed run starts learning),
//!   the step numbering may start again (at the checkpoint's step), and the header's config is
//!   in force;
//! - `exploit-on` / `exploit-off`: the steps between them were not learned;
//! - a `config` record: its config is in force from its step on (when following the recorded
//!   changes).
//!
//! The walk is push-based ([`Transitions::walk`], one record at a time) because the dashboard
//! reads files as they grow; [`Transitions::over`] is the iterator over a whole trace.

use super::{ConfigRecord, EventRecord, Record, StepRecord, TraceEvent, TraceHeader};
use nxt_common::configs::ConfigSource;
use nxt_core::task::{Sensors, Task};

/// What the trace's config history made impossible to follow.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TransitionError {
    /// The config in the trace (header or a live change) does not load.
    #[error("the config recorded in {origin} does not load: {message}")]
    RecordedConfig {
        /// Where in the trace.
        origin: String,
        /// The task loader's message.
        message: String,
    },
    /// A recorded live change (or a resumed segment's header) alters the state/action layout,
    /// which the live run refuses.
    #[error("{origin}: the recorded config change alters the layout ({difference}); the run would have refused it, so the trace is damaged")]
    RecordedLayoutChange {
        /// Where in the trace.
        origin: String,
        /// What differs.
        difference: String,
    },
}

/// One step record as a transition of the task in force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<'a> {
    /// The record.
    pub record: &'a StepRecord,
    /// The state the action was taken in: the previous step's s′ when the chain holds, else
    /// the recorded state when it is one of the task's (`None` under another config than the
    /// recorded one, whose states the record does not tell).
    pub state: Option<usize>,
    /// The chain broke before this step: its state was observed outside the step records
    /// (the first step, after a pause, a reconnection or a segment join).
    pub chain_break: bool,
    /// The recorded action.
    pub action: usize,
    /// The reward recomputed from the recorded sensors and wheel deltas.
    pub reward: f64,
    /// The state of the step's end sensors.
    pub next: usize,
    /// False while exploit-only was on: the run did not learn from the step.
    pub learned: bool,
    /// The previous step record's number in this segment, for a reader that checks order.
    pub previous: Option<u64>,
}

/// What one record was, walked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Walked<'a> {
    /// A step.
    Step(Transition<'a>),
    /// A live config change, now in force ([`Transitions::task`]); with the recorded changes
    /// not followed, only seen.
    Config(&'a ConfigRecord),
    /// A resumed segment begins; its header's config is in force (when following the recorded
    /// changes).
    Join(&'a TraceHeader),
    /// An event (the walk has taken what it means for the chain into account).
    Event(&'a EventRecord),
    /// A telegram exchange: nothing for a learner.
    Exchange,
}

/// The walk over a trace's records (see the module doc).
#[derive(Debug, Clone)]
pub struct Transitions {
    task: Task,
    follow_changes: bool,
    exploiting: bool,
    chained: Option<usize>,
    previous: Option<u64>,
}

impl Transitions {
    /// A walk from the start of a trace under `task`. `follow_changes`: the task is the
    /// recorded one, and the recorded config changes (and resumed segments' configs) apply at
    /// their steps; otherwise `task` stays in force throughout and recorded states are not
    /// trusted at a chain break.
    pub fn new(task: Task, follow_changes: bool) -> Self {
        Self {
            task,
            follow_changes,
            exploiting: false,
            chained: None,
            previous: None,
        }
    }

    /// The iterator over `records` (a whole [`super::Trace`]'s), each walked in turn; `file`
    /// names the trace in errors.
    pub fn over<'r, 's>(
        &'s mut self,
        records: &'r [Record],
        file: &'s str,
    ) -> impl Iterator<Item = Result<Walked<'r>, TransitionError>> + 's
    where
        'r: 's,
    {
        records.iter().map(move |r| self.walk(r, file))
    }

    /// The task in force.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The task in force, ending the walk.
    pub fn into_task(self) -> Task {
        self.task
    }

    /// Exploit-only is on at this point of the trace.
    pub fn exploiting(&self) -> bool {
        self.exploiting
    }

    /// Walk one record of `file`. On an error the walk is unchanged (the config in force
    /// stays), so a reader that only warns can go on.
    pub fn walk<'r>(&mut self, rec: &'r Record, file: &str) -> Result<Walked<'r>, TransitionError> {
        Ok(match rec {
            Record::Step(s) => Walked::Step(self.step(s)),
            Record::Event(e) => {
                match e.kind {
                    TraceEvent::ExploitOn => self.exploiting = true,
                    TraceEvent::ExploitOff => self.exploiting = false,
                    TraceEvent::Resume | TraceEvent::Reconnect => self.chained = None,
                    _ => {}
                }
                Walked::Event(e)
            }
            Record::Config(c) => {
                if self.follow_changes {
                    let origin = format!("{file} (config v{} at step {})", c.version, c.step);
                    self.switch(&origin, &c.text)?;
                }
                Walked::Config(c)
            }
            Record::Header(h) => {
                if self.follow_changes {
                    self.switch(&format!("{file} (header of a resumed segment)"), &h.config)?;
                }
                self.chained = None;
                self.previous = None;
                self.exploiting = false;
                Walked::Join(h)
            }
            Record::Exchange(_) => Walked::Exchange,
        })
    }

    fn step<'r>(&mut self, s: &'r StepRecord) -> Transition<'r> {
        let task = &self.task;
        let chain_break = self.chained.is_none();
        // At a chain break the start state was observed outside the step records; the
        // recorded index is only meaningful under the recorded config.
        let state = self
            .chained
            .or((self.follow_changes && s.state < task.n_states()).then_some(s.state));
        let sensors = s.sensors();
        let next = task.state(&sensors, s.action);
        let reward = task.reward(&sensors, s.left_delta, s.right_delta);
        let previous = self.previous.replace(s.step);
        self.chained = Some(next);
        Transition {
            record: s,
            state,
            chain_break,
            action: s.action,
            reward,
            next,
            learned: !self.exploiting,
            previous,
        }
    }

    fn switch(&mut self, origin: &str, text: &str) -> Result<(), TransitionError> {
        let newer = recorded_task(origin, text)?;
        if let Some(difference) = self.task.layout_difference(&newer) {
            return Err(TransitionError::RecordedLayoutChange {
                origin: origin.to_string(),
                difference,
            });
        }
        self.task = newer;
        Ok(())
    }
}

/// The task of a config text recorded in a trace.
pub fn recorded_task(origin: &str, text: &str) -> Result<Task, TransitionError> {
    let src = ConfigSource {
        origin: origin.to_string(),
        path: None,
        text: text.to_string(),
    };
    Task::from_source(&src).map_err(|e| TransitionError::RecordedConfig {
        origin: origin.to_string(),
        message: e.to_string(),
    })
}

impl StepRecord {
    /// The sensors the record holds, as the task reads them.
    pub fn sensors(&self) -> Sensors {
        Sensors {
            left_bumper: self.left_bumper,
            right_bumper: self.right_bumper,
            sonar_cm: self.sonar_cm,
        }
    }
}
