//! Relearning a recorded run: its observations and actions fed through a fresh agent, possibly
//! with another config (same states and actions) or number representation. States and rewards
//! are recomputed by [`Task`] from the recorded sensors and wheel deltas; actions are the
//! recorded ones, so the agent's own exploration (and its seed) never matters. With the
//! recorded config the walk follows the recorded live changes and skips learning while
//! exploiting, so the result is the run's own table. `nxt-learn relearn` and the fleet's
//! relearning use it; the dashboard's rebuilt table is tested against it.

use crate::learn::Agent;
use crate::task::params::{AgentKind, Arithmetic};
use crate::task::Task;
use crate::trace::{recorded_task, StepRecord, Trace, TransitionError, Transitions, Walked};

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
