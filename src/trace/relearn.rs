//! Relearning a recorded run: its observations and actions fed through a fresh agent, possibly
//! with another config (same states and actions) or number representation. States and rewards
//! are recomputed by [`Task`] from the recorded sensors and wheel deltas; actions are the
//! recorded ones, so the agent's own exploration (and its seed) never matters. With the
//! recorded config the walk follows the recorded live changes and skips learning while
//! exploiting, so the result is the run's own table. `nxt-learn relearn` and the fleet's
//! relearning use it; the dashboard's rebuilt table is tested against it.

use crate::trace::{recorded_task, StepRecord, Trace, TransitionError, Transitions, Walked};
use nxt_core::learn::Agent;
use nxt_core::task::params::{AgentKind, Arithmetic};
use nxt_core::task::Task;

/// Why a trace could not be relearned.
#[derive(Debug, thiserror::Error)]
pub enum RelearnError {
    /// The config history in the trace cannot be followed.
    #[error(transparent)]
    Recorded(#[from] TransitionError),
    /// A recorded action does not exist in the task used for relearning.
    #[error("step {step}: the recording took action {action} but task {task} has {n} actions; relearn needs a config with the same actions as the recording")]
    ActionOutOfRange {
        /// The step.
        step: u64,
        /// The recorded action (0-based).
        action: usize,
        /// The task's name.
        task: String,
        /// How many actions it has.
        n: usize,
    },
    /// `--config` has other states or actions than the recording.
    #[error("--config {config} does not fit the recording ({recorded} recorded): {difference}; relearn needs the same states and actions (change rewards or learning parameters only)")]
    LayoutDiffers {
        /// The config given.
        config: String,
        /// The recorded task's name.
        recorded: String,
        /// What differs.
        difference: String,
    },
    /// A step record repeats or goes back within a segment.
    #[error("{path}: step {step} recorded after step {previous} with no resumed segment in between (a duplicated or damaged record)")]
    StepOrder {
        /// The trace.
        path: String,
        /// This record's step.
        step: u64,
        /// The previous record's step.
        previous: u64,
    },
    /// The trace has no step records.
    #[error("{0} has no step records: nothing to learn from")]
    NoSteps(String),
    /// The learning parameters with the overrides (`--arithmetic`, `--agent`) do not fit.
    #[error("{0}")]
    Params(String),
}

/// What [`relearn`] produced.
#[derive(Debug, Clone)]
pub struct Relearned {
    /// The agent after the last step.
    pub agent: Agent,
    /// The task in force at the end.
    pub task: Task,
    /// Step records read.
    pub steps: u64,
    /// Live config changes applied (0 with an explicit config).
    pub config_changes: usize,
    /// Steps not learned because their start state cannot be recomputed under another config
    /// (the first step, and the first after a pause or reconnection).
    pub unknown_start: u64,
}

/// Re-learn from `trace`. `config` replaces the recorded config (and its live changes);
/// `arithmetic` overrides the number representation.
///
/// Step k's transition is (state, recorded action, reward and next state recomputed from
/// step k's sensors); its state is the previous step's next state, or at the start and after
/// a pause or reconnection the recorded state (recorded config only: under another config
/// that step is not learned, see [`Relearned::unknown_start`]).
pub fn relearn(
    trace: &Trace,
    config: Option<Task>,
    arithmetic: Option<Arithmetic>,
) -> Result<Relearned, RelearnError> {
    relearn_with(trace, config, arithmetic, None)
}

/// [`relearn`] by another learner than the run's (`--agent`); `None` = the one the run was
/// learned by (its header's `agent`, else its config's).
pub fn relearn_with(
    trace: &Trace,
    config: Option<Task>,
    arithmetic: Option<Arithmetic>,
    agent: Option<AgentKind>,
) -> Result<Relearned, RelearnError> {
    let agent_kind = agent.or(trace.header.agent);
    let follow_changes = config.is_none();
    let recorded = recorded_task(
        &format!("{} (header)", trace.path.display()),
        &trace.header.config,
    )?;
    let task = match config {
        Some(t) => {
            if let Some(difference) = recorded.layout_difference(&t) {
                return Err(RelearnError::LayoutDiffers {
                    config: t.name().to_string(),
                    recorded: recorded.name().to_string(),
                    difference,
                });
            }
            t
        }
        None => recorded,
    };
    let params = |t: &Task| {
        let mut p = t.learning().clone();
        if let Some(a) = arithmetic {
            p.arithmetic = a;
        }
        if let Some(k) = agent_kind {
            p.agent = k;
        }
        p
    };
    if let Err((field, msg)) = params(&task).validate() {
        return Err(RelearnError::Params(format!("learning.{field} {msg}")));
    }
    let mut agent = Agent::new(
        task.n_states(),
        task.n_actions(),
        &params(&task),
        trace.header.seed,
    );
    agent.set_optimal(task.optimal().cloned());

    let mut steps = 0u64;
    let mut config_changes = 0usize;
    let mut unknown_start = 0u64;
    let file = trace.path.display().to_string();
    let mut walk = Transitions::new(task, follow_changes);
    for rec in &trace.records {
        match walk.walk(rec, &file)? {
            Walked::Step(t) => {
                let s = t.record;
                if let Some(p) = t.previous.filter(|p| s.step <= *p) {
                    return Err(RelearnError::StepOrder {
                        path: file,
                        step: s.step,
                        previous: p,
                    });
                }
                check_action(s, walk.task())?;
                match t.state {
                    Some(state) if t.learned => agent.learn(state, t.action, t.reward, t.next),
                    Some(_) => {}
                    None => unknown_start += 1,
                }
                steps += 1;
            }
            Walked::Config(_) if follow_changes => {
                agent.set_params(&params(walk.task()));
                config_changes += 1;
            }
            Walked::Join(_) if follow_changes => agent.set_params(&params(walk.task())),
            Walked::Config(_) | Walked::Join(_) | Walked::Event(_) | Walked::Exchange => {}
        }
    }
    let task = walk.into_task();
    if steps == 0 {
        return Err(RelearnError::NoSteps(trace.path.display().to_string()));
    }
    agent.flush();
    Ok(Relearned {
        agent,
        task,
        steps,
        config_changes,
        unknown_start,
    })
}

fn check_action(s: &StepRecord, task: &Task) -> Result<(), RelearnError> {
    if s.action < task.n_actions() {
        Ok(())
    } else {
        Err(RelearnError::ActionOutOfRange {
            step: s.step,
            action: s.action,
            task: task.name().to_string(),
            n: task.n_actions(),
        })
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::link::LinkKind;
    use crate::trace::{read_trace, StepRecord, Trace, TraceHeader, TraceWriter};
    use nxt_common::configs::ConfigSource;
    use nxt_core::learn::Agent;

    fn step(n: u64, left: bool, dl: i32, action: usize) -> StepRecord {
        StepRecord {
            left_bumper: left,
            left_delta: dl,
            right_delta: dl,
            action,
            ..StepRecord::sample(n)
        }
    }

    fn wander1() -> Task {
        Task::load("wander1").unwrap()
    }

    /// Why relearn refuses a trace of `steps`.
    fn refusal(steps: &[StepRecord]) -> String {
        let dir = tempfile::tempdir().unwrap();
        let trace = write(dir.path(), steps, None);
        relearn(&trace, None, None).unwrap_err().to_string()
    }

    /// Steps 0..n driving on in the open (the same step over and over).
    fn driving(n: u64) -> Vec<StepRecord> {
        (0..n).map(|n| step(n, false, 200, 3)).collect()
    }

    /// A trace of wander1 with its own config and seed 4.
    fn writer(path: &Path) -> TraceWriter {
        let h = TraceHeader::new("wander1", wander1().source_text(), "sim", LinkKind::Sim, 4);
        TraceWriter::create(path, &h).unwrap()
    }

    fn write(dir: &Path, steps: &[StepRecord], exploit_at: Option<u64>) -> Trace {
        let p = dir.join("trace.jsonl");
        let w = writer(&p);
        for s in steps {
            if exploit_at == Some(s.step) {
                w.event(s.step, crate::trace::TraceEvent::ExploitOn, "")
                    .unwrap();
            }
            w.step(s).unwrap();
        }
        drop(w);
        read_trace(&p).unwrap()
    }

    #[test]
    fn follows_recorded_actions_with_recomputed_states_and_rewards() {
        let dir = tempfile::tempdir().unwrap();
        let steps: Vec<StepRecord> = (0..40)
            .map(|n| {
                step(
                    n,
                    n % 5 == 4,
                    if n % 3 == 0 { 0 } else { 200 },
                    (n % 4) as usize,
                )
            })
            .collect();
        let trace = write(dir.path(), &steps, None);
        let got = relearn(&trace, None, None).unwrap();

        let task = wander1();
        let mut want = Agent::new(task.n_states(), task.n_actions(), task.learning(), 4);
        want.set_optimal(task.optimal().cloned());
        let mut s = 0;
        for r in &steps {
            let sens = r.sensors();
            let next = task.state(&sens, r.action);
            want.learn(
                s,
                r.action,
                task.reward(&sens, r.left_delta, r.right_delta),
                next,
            );
            s = next;
        }
        want.flush();
        assert_eq!(got.steps, 40);
        assert_eq!(got.agent.q(), want.q());
        assert_eq!(got.agent.visits(), want.visits());
    }

    #[test]
    fn exploit_steps_are_not_learned_and_bad_actions_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let steps = driving(10);
        let trace = write(dir.path(), &steps, Some(6));
        let got = relearn(&trace, None, None).unwrap();
        assert_eq!(got.steps, 10);
        assert_eq!(got.agent.steps(), 6);

        let e = refusal(&[step(0, false, 0, 9)]);
        assert!(e.contains("step 0: the recording took action 9"), "{e}");
    }

    #[test]
    fn another_config_skips_steps_whose_start_state_is_unknown() {
        let dir = tempfile::tempdir().unwrap();
        let steps = driving(10);
        let trace = write(dir.path(), &steps, None);
        let got = relearn(&trace, Some(wander1()), None).unwrap();
        assert_eq!(got.unknown_start, 1);
        assert_eq!(got.agent.steps(), 9);
        let same = relearn(&trace, None, None).unwrap();
        assert_eq!(same.unknown_start, 0);
        assert_eq!(same.agent.steps(), 10);
    }

    #[test]
    fn recorded_config_changes_apply_from_their_step() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("trace.jsonl");
        let t = wander1();
        let w = writer(&p);
        let faster = t.source_text().replacen("alpha = 0.02", "alpha = 0.5", 1);
        assert_ne!(
            faster,
            t.source_text(),
            "wander1.toml changed: update this test"
        );
        for n in 0..6 {
            if n == 3 {
                w.config_change(3, 2, &["learning.alpha 0.02 → 0.5".into()], &faster)
                    .unwrap();
            }
            w.step(&step(n, false, 200, 3)).unwrap();
        }
        drop(w);
        let trace = read_trace(&p).unwrap();
        let got = relearn(&trace, None, None).unwrap();
        assert_eq!(got.config_changes, 1);
        assert_eq!(
            got.agent.params(),
            Task::from_source(&ConfigSource {
                origin: "x".into(),
                path: None,
                text: faster,
            })
            .unwrap()
            .learning()
        );
        let mut want = Agent::new(t.n_states(), t.n_actions(), t.learning(), 4);
        for n in 0..6 {
            if n == 3 {
                want.set_params(got.agent.params());
            }
            let sens = step(n, false, 200, 3).sensors();
            let next = t.state(&sens, 3);
            want.learn(next, 3, t.reward(&sens, 200, 200), next);
        }
        assert_eq!(got.agent.q(), want.q(), "alpha 0.5 applies from step 3 on");
        // With an explicit config the recorded change is ignored.
        let fixed = relearn(&trace, Some(wander1()), None).unwrap();
        assert_eq!(fixed.config_changes, 0);
        assert_eq!(fixed.agent.params(), wander1().learning());
    }

    #[test]
    fn fixed_point_arithmetic_can_be_chosen() {
        let dir = tempfile::tempdir().unwrap();
        let steps = driving(20);
        let trace = write(dir.path(), &steps, None);
        let got = relearn(&trace, None, Some(Arithmetic::Fixed { fp: 10_000 })).unwrap();
        assert!(got.agent.q_fixed().is_some());
        let q = crate::run::outputs::QFile::new(&got.task, &got.agent, 4);
        assert_eq!(q.steps, 20);
        assert_eq!(q.policy.len(), wander1().n_states());
    }

    /// A config with other actions or states is refused, naming the
    /// difference; one differing only in rewards is accepted.
    #[test]
    fn another_config_must_have_the_recorded_states_and_actions() {
        let dir = tempfile::tempdir().unwrap();
        let steps = driving(10);
        let trace = write(dir.path(), &steps, None);
        let e = relearn(&trace, Some(Task::load("wander3").unwrap()), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("states differ: 4 (no contact"), "{e}");
        assert!(e.contains("vs 16"), "{e}");
        let w1 = wander1().source_text().to_string();
        let faster_turns = w1.replacen("left = -80", "left = -60", 1);
        let other = |text: &str| {
            Task::from_source(&ConfigSource {
                origin: "other.toml".into(),
                path: None,
                text: text.to_string(),
            })
            .unwrap()
        };
        let e = relearn(&trace, Some(other(&faster_turns)), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("actions differ"), "{e}");
        assert!(e.contains("left turn (-60, 80)"), "{e}");
        let rewards = w1.replacen("forward = 1.0", "forward = 2.0", 1);
        assert!(relearn(&trace, Some(other(&rewards)), None).is_ok());
    }

    /// A duplicated step record is refused, not learned twice.
    #[test]
    fn a_duplicated_step_record_is_refused() {
        let mut steps = driving(10);
        steps.insert(5, step(4, false, 200, 3));
        let e = refusal(&steps);
        assert!(e.contains("step 4 recorded after step 4"), "{e}");
    }

    /// A resumed run starts learning (exploit-only is off after a resume), so the steps of
    /// a segment that follows one ended in exploit-only are learned. Relearn used to carry
    /// the exploit flag over the join and left them out, unlike the run.
    #[test]
    fn a_resumed_segment_learns_after_an_exploit_only_end() {
        let dir = tempfile::tempdir().unwrap();
        let first = driving(10);
        write(dir.path(), &first, Some(6));
        let w = writer(&dir.path().join("trace.resume-10.jsonl"));
        for n in 10..20 {
            w.step(&step(n, false, 200, 3)).unwrap();
        }
        drop(w);
        let trace = crate::trace::read_run(dir.path()).unwrap();
        let got = relearn(&trace, None, None).unwrap();
        assert_eq!(got.steps, 20);
        assert_eq!(got.agent.steps(), 6 + 10);
    }

    /// The end of a pause is no segment join: a step recorded again after it is refused as
    /// any repeated step is.
    #[test]
    fn a_step_repeated_after_a_pause_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("trace.jsonl");
        let w = writer(&p);
        for n in 0..5 {
            w.step(&step(n, false, 200, 3)).unwrap();
        }
        w.event(5, crate::trace::TraceEvent::Pause, "").unwrap();
        w.event(5, crate::trace::TraceEvent::Resume, "").unwrap();
        w.step(&step(4, false, 200, 3)).unwrap();
        drop(w);
        let e = relearn(&read_trace(&p).unwrap(), None, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("step 4 recorded after step 4"), "{e}");
    }

    /// A recorded live change that alters the layout is refused.
    #[test]
    fn a_recorded_layout_change_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("trace.jsonl");
        let w = writer(&p);
        let w3 = Task::load("wander3").unwrap().source_text().to_string();
        for n in 0..6 {
            if n == 3 {
                w.config_change(3, 2, &["states".into()], &w3).unwrap();
            }
            w.step(&step(n, false, 200, 3)).unwrap();
        }
        drop(w);
        let trace = read_trace(&p).unwrap();
        let e = relearn(&trace, None, None).unwrap_err().to_string();
        assert!(e.contains("config v2 at step 3"), "{e}");
        assert!(e.contains("alters the layout"), "{e}");
    }
}
