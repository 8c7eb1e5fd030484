//! The run's vocabulary shared by the step machine, the driver and the subscribers: what a
//! run is asked to do ([`RunConfig`] and its parts), how it ended ([`ExitReason`],
//! [`RunSummary`]) and why it could not ([`RunError`]).

use std::path::PathBuf;
use std::time::Duration;

use serde::Serialize;

use super::checkpoint::CheckpointError;
use super::controls::{Control, ControlChannel};
use super::outputs::OutputError;
use super::status::{StatusMode, TimingSummary};
use crate::brick::BrickError;
use crate::link::sim::SimLinkOptions;
use crate::link::{LinkError, LinkSelector};
// The pure part of the vocabulary is nxt-core's; these are its paths in the library.
pub use nxt_core::run::types::{
    ExitReason, HealthSettings, HealthSummary, Mode, Reconnect, Speed, BATTERY_EVERY,
    BATTERY_FLOOR_MV, LOW_BATTERY_MV, STUCK_STEPS,
};

/// How the config file is watched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watch {
    /// Not at all.
    Off,
    /// Poll (mtime, length) at step boundaries only: deterministic, for tests.
    Poll,
    /// notify plus the poll.
    Notify,
}

/// Everything a run needs; built by `nxt-learn learn` from its flags, or by tests directly.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Task name (`wander1`) or path of a task TOML.
    pub task: String,
    /// The task config file to load and watch; `None` = the task's own file
    /// (`configs/<task>.toml`, or the embedded copy, which is not watched).
    pub config: Option<PathBuf>,
    /// Which brick.
    pub port: LinkSelector,
    /// Steps to run; `None` = the task's default.
    pub steps: Option<u64>,
    /// Seed of the agent's RNG and of the sim world.
    pub seed: u64,
    /// Where outputs go; `None` = `runs/<UTC timestamp>-<task>/`.
    pub run_dir: Option<PathBuf>,
    /// Real time or as fast as possible.
    pub speed: Speed,
    /// Beep on policy changes and when the optimum is reached (thesis appendix A.4).
    pub sound: bool,
    /// What a sim link imitates (timing, faults); other links ignore it.
    pub sim: SimLinkOptions,
    /// Checkpoint every N steps (0 = only at exit).
    pub checkpoint_every: u64,
    /// Let the link set the checkpoint pace instead of `checkpoint_every` (what the CLI does
    /// when `--checkpoint-every` is not given): after every step, except at `--speed max` on
    /// a connector that remakes lost steps ([`crate::link::Connector::remakes_lost_steps`]),
    /// where it is [`super::recorder::CheckpointPace::REMAKEABLE`]. Always also at the end.
    pub checkpoint_by_link: bool,
    /// Live status output.
    pub status: StatusMode,
    /// Write `trace.jsonl`.
    pub record: bool,
    /// Lost-link policy.
    pub reconnect: Reconnect,
    /// Read the keyboard for controls (signals always stop and save the run).
    pub controls: bool,
    /// Config watching.
    pub watch: Watch,
    /// Learn or exploit.
    pub mode: Mode,
    /// Link reply timeout.
    pub timeout: Duration,
    /// The channel the run's controls arrive on (the keyboard's, and those sent through
    /// [`RunConfig::control_sender`]); `None` makes the run a new one.
    pub control_channel: Option<ControlChannel>,
    /// Observation plan: pipelined where the brick is known to keep back-to-back replies
    /// (`auto`, the default), always (`on`) or never (`off`); see
    /// [`crate::pipeline::decide`].
    pub pipeline: crate::pipeline::PipelineMode,
    /// Battery and stuck-wheel checks.
    pub health: HealthSettings,
    /// The learner, overriding the task file's `[learning] agent` (`--agent`); `None` = the
    /// file's. A resumed run keeps the agent it was learned by.
    pub agent: Option<nxt_core::learn::AgentKind>,
    /// A seat at a fleet's shared agent (`--share experience`): the run learns into and acts
    /// from the agent every brick of the fleet shares, taking turns with the others
    /// ([`super::shared`]); `None` = the run's own agent.
    pub seat: Option<super::seat::Seat>,
    /// The observation lead's rule; `None` = the clock's own (the adaptive rule in real time,
    /// the fixed one on a virtual clock). A replay sets the rule its recording was made with.
    pub lead: Option<super::schedule::Lead>,
}

impl RunConfig {
    /// Defaults for a task on a port: seed 1, task's steps, real time, checkpoints every 10
    /// steps, recording on, three reconnect tries from 500 ms, no controls, polling watch.
    pub fn new(task: impl Into<String>, port: LinkSelector) -> Self {
        Self {
            task: task.into(),
            config: None,
            port,
            steps: None,
            seed: 1,
            run_dir: None,
            speed: Speed::Realtime,
            sound: false,
            sim: SimLinkOptions::default(),
            checkpoint_every: 1,
            checkpoint_by_link: false,
            status: StatusMode::Quiet,
            record: true,
            reconnect: Reconnect {
                tries: 3,
                backoff: Duration::from_millis(500),
            },
            controls: false,
            watch: Watch::Poll,
            mode: Mode::Learn,
            timeout: Duration::from_secs(1),
            control_channel: None,
            pipeline: crate::pipeline::PipelineMode::Auto,
            health: HealthSettings::default(),
            agent: None,
            seat: None,
            lead: None,
        }
    }

    /// A `steps`-step run of `task` on the in-process sim into `dir`, at full speed, quiet,
    /// its config file not watched: what the benchmarks and the loop's own tests run.
    pub fn fast(task: impl Into<String>, dir: &std::path::Path, steps: u64, seed: u64) -> Self {
        let mut cfg = Self::new(task, LinkSelector::Sim { world: None });
        cfg.steps = Some(steps);
        cfg.seed = seed;
        cfg.speed = Speed::Max;
        cfg.run_dir = Some(dir.to_path_buf());
        cfg.status = StatusMode::Quiet;
        cfg.watch = Watch::Off;
        cfg
    }

    /// A sender of controls into this run, handled exactly like its keys (a dashboard's
    /// buttons, a binding's calls). Every call gives a sender into the same channel, made on
    /// the first call; a config cloned for another run must get a channel of its own
    /// (`control_channel = None` first).
    pub fn control_sender(&mut self) -> std::sync::mpsc::Sender<Control> {
        self.control_channel
            .get_or_insert_with(ControlChannel::new)
            .sender()
    }
}

/// The result of a run (also `summary.json`, and the last `--json` line).
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// The run directory.
    pub run_dir: PathBuf,
    /// Task name.
    pub task: String,
    /// The `--port` selector.
    pub port: String,
    /// Seed.
    pub seed: u64,
    /// How it ended.
    pub exit: ExitReason,
    /// Steps completed (including earlier segments of a resumed run).
    pub steps: u64,
    /// Steps asked for.
    pub total_steps: u64,
    /// Step the run (or this resumed segment) started at.
    pub started_at_step: u64,
    /// Final greedy policy, 0-based.
    pub policy: Vec<usize>,
    /// Final greedy policy, 1-based like the thesis.
    pub policy_thesis: String,
    /// Final policy in the task's optimal set (`None`: unknown optimum).
    pub optimal: Option<bool>,
    /// Step the optimum was reached and kept.
    pub step_learned: Option<u64>,
    /// Mean reward over the last 100 steps.
    pub avg_reward: f64,
    /// Mean reward over the whole segment.
    pub mean_reward: f64,
    /// Step timing.
    pub timing: TimingSummary,
    /// Config version in force at the end.
    pub config_version: u32,
    /// Rejected config edits.
    pub config_rejected: u32,
    /// Successful reconnections.
    pub reconnects: u32,
    /// Battery at start, mV (`None` if it could not be read).
    pub battery_mv: Option<u16>,
    /// Battery readings during the run, stuck wheels, and whether either stopped it.
    pub health: HealthSummary,
    /// The observation plan this run used and why (`None`: the brick was never set up).
    pub plan: Option<crate::pipeline::PlanChoice>,
    /// Start, RFC 3339 UTC.
    pub started_utc: String,
    /// End, RFC 3339 UTC.
    pub finished_utc: String,
    /// Wall time of the run, seconds.
    pub wall_s: f64,
    /// Simulated or real run time by the run's clock, seconds.
    pub clock_s: f64,
}

/// Why a run could not start or continue (the run is saved first whenever it had started).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The task config cannot be found or is wrong (its message carries file:line:column).
    #[error(transparent)]
    Task(Box<nxt_core::task::ConfigError>),
    /// The robot config (`configs/robot.toml`) cannot be found or is wrong.
    #[error(transparent)]
    Robot(Box<nxt_sim::robot::ConfigError>),
    /// The task file was edited while the run was stopped, and the edit does not load.
    #[error("{} was edited while the run was stopped and does not load: {why}\nfix the file or {put_back}", path.display())]
    EditedConfig {
        /// The task file.
        path: PathBuf,
        /// Why it does not load (its message carries file:line:column).
        why: Box<EditError>,
        /// How to go on without the edit.
        put_back: String,
    },
    /// Arguments that do not fit together.
    #[error("{0}")]
    Usage(String),
    /// The link could not be opened.
    #[error("cannot open {port}")]
    Open {
        /// The selector.
        port: String,
        /// Why.
        #[source]
        source: LinkError,
    },
    /// The brick failed during set-up or with a non-transient error.
    #[error(transparent)]
    Brick(#[from] BrickError),
    /// An output file could not be written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The trace could not be written.
    #[error("trace: {0}")]
    Trace(#[source] crate::trace::TraceError),
    /// The run had steps when this happened: its directory is kept and can be resumed.
    #[error("{cause}\nthe motors are off and the run is kept in {}: once that is fixed (e.g. free disk space), continue with: nxt-learn --resume {0}", dir.display())]
    Kept {
        /// The run directory.
        dir: PathBuf,
        /// What stopped the run (in the message, not a chained source, so it is said once).
        cause: Box<RunError>,
    },
}

/// An error and every cause on one line, `what: why: why`.
pub fn with_causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

/// An error with its causes, `a: b: c`, leaving out a cause whose text the line already
/// carries (an error that shows its `{source}` and also returns it from `source()` would
/// otherwise say it twice): what the CLI prints.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let t = c.to_string();
        if !text.contains(&t) {
            text.push_str(": ");
            text.push_str(&t);
        }
        cause = c.source();
    }
    text
}

/// A trace write failure as a run error.
pub(super) fn trace_err(e: crate::trace::TraceError) -> RunError {
    RunError::Trace(e)
}

impl From<nxt_core::task::ConfigError> for RunError {
    fn from(e: nxt_core::task::ConfigError) -> Self {
        RunError::Task(Box::new(e))
    }
}

impl From<nxt_sim::robot::ConfigError> for RunError {
    fn from(e: nxt_sim::robot::ConfigError) -> Self {
        RunError::Robot(Box::new(e))
    }
}

/// Why an edited task file does not load: as a task, or with the run's agent.
#[derive(Debug, thiserror::Error)]
pub enum EditError {
    /// Not a task.
    #[error(transparent)]
    Task(#[from] nxt_core::task::ConfigError),
    /// A task the run's agent cannot learn.
    #[error(transparent)]
    Agent(#[from] nxt_core::task::AgentError),
}

/// Now, RFC 3339 UTC.
pub(super) fn utc_now() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string()
}
