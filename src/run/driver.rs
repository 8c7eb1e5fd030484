//! The loop itself: set-up (link, recording, brick, sonar warm-up, initial state), the
//! deadline-based steps, live tuning, controls, reconnection, checkpoints and the exit path
//! that always commands the motors off and saves the run. Key function: [`learn`].
//!
//! # One step
//! Step k starts at its boundary `t0 + k·period`: the chosen action is driven (no-reply
//! telegrams carrying the brick's safety tacho limit). The loop then sleeps until just before
//! the next boundary — by the slowest recent observation, begin to finish, plus 20 % — begins
//! the observation (the sonar's I²C read, a few ms ahead of the others, so that it latches a
//! distance from the end of this step and not its start) and finishes it so it completes at
//! the boundary, and at the boundary computes state and reward, updates the agent and records
//! the step. Deadlines are fixed (`t0 + k·period`), not "act then
//! sleep", so time spent computing does not accumulate. A step that ends more than 10 % of a
//! period late is an overrun: it is counted, the schedule restarts from now (no burst of short
//! steps to catch up) and a warning says by how much the link misses the step time.
//!
//! With `--speed max` on a sim or replay link the loop and the link share a
//! [`crate::clock::VirtualClock`]: the same code runs, sleeping jumps.
//!
//! # Resume
//! `--resume RUN_DIR` restores the agent (Q, counts, RNG), the step and the config version from
//! `checkpoint.json` and continues to the run's total steps, appending to `steps.csv` and
//! recording into `trace.resume-<step>.jsonl`. The robot is wherever it is: on a sim link the
//! virtual world restarts from its start pose (seeded with seed + step), so a resumed sim run
//! equals any other resume from the same checkpoint, not the uninterrupted run.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;

use super::checkpoint::{Checkpoint, CheckpointError};
use super::controls::{Control, Controls};
use super::outputs::{self, OutputError, PolicyLog, QFile, RunDir, StepRow, StepsCsv};
use super::status::{
    policy_string, MovingAverage, StatusMode, StatusOutput, StepStatus, Timing, TimingSummary,
};
use super::watch::ConfigWatcher;
use crate::brick::{self, Brick, BrickError, BrickOptions, Observation};
use crate::clock::{SharedClock, VirtualClock, WallClock};
use crate::configs::{self, ConfigKind, ConfigSource};
use crate::learn::Agent;
use crate::link::{self, Link, LinkError, LinkSelector, OpenOptions};
use crate::sim::link_model::{Fault, LinkModelKind};
use crate::task::{Sensors, Task};
use crate::trace::{RecordingLink, StepRecord, TraceHeader, TraceWriter};

/// Battery level under which the start-up check warns (thesis robots ran on ~7.2–8.4 V).
pub const LOW_BATTERY_MV: u16 = 6500;

/// How fast time runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Speed {
    /// Wall-clock time: one step every 250 ms.
    #[default]
    Realtime,
    /// Simulated time as fast as the machine goes (sim and replay links only).
    Max,
}

/// Learn, or only run a fixed policy.
#[derive(Debug, Clone, PartialEq)]
pub enum Mode {
    /// Learn (the default).
    Learn,
    /// Follow this policy (0-based action per state), no learning, no checkpoints.
    Exploit {
        /// The policy to follow.
        policy: Vec<usize>,
    },
}

/// Reconnection policy for a lost link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reconnect {
    /// Attempts before giving up (0 = give up at once).
    pub tries: u32,
    /// Wait before the first attempt; doubled after each failure.
    pub backoff: Duration,
}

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
    /// Sim link timing.
    pub link_model: LinkModelKind,
    /// Sim link faults.
    pub faults: Vec<Fault>,
    /// Checkpoint every N steps (0 = only at exit).
    pub checkpoint_every: u64,
    /// Live status output.
    pub status: StatusMode,
    /// Write `trace.jsonl`.
    pub record: bool,
    /// Lost-link policy.
    pub reconnect: Reconnect,
    /// Read the keyboard (and signals) for controls.
    pub controls: bool,
    /// Config watching.
    pub watch: Watch,
    /// Learn or exploit.
    pub mode: Mode,
    /// Link reply timeout.
    pub timeout: Duration,
    /// Exchanges made on every link this run opened, so a reopened sim link keeps numbering
    /// its exchange-numbered faults from where the lost one stopped.
    pub link_exchanges: Arc<AtomicU64>,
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
            link_model: LinkModelKind::None,
            faults: Vec::new(),
            checkpoint_every: 10,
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
            link_exchanges: Arc::new(AtomicU64::new(0)),
        }
    }
}

/// What a test (or another caller) may do at step boundaries.
#[derive(Default)]
pub struct Hooks<'a> {
    /// Called after each step is recorded, with the step index just completed and the link
    /// (e.g. to reach the virtual brick). Return `false` to stop the run (as `q` would).
    #[allow(clippy::type_complexity)]
    pub after_step: Option<Box<dyn FnMut(u64, &mut dyn Link) -> bool + 'a>>,
    /// Called once on the way out, after the motors were commanded off and before outputs are
    /// written, with the link if it still exists.
    #[allow(clippy::type_complexity)]
    pub at_exit: Option<Box<dyn FnMut(&mut dyn Link) + 'a>>,
}

impl std::fmt::Debug for Hooks<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Hooks").finish_non_exhaustive()
    }
}

/// Why a run ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "reason", content = "detail")]
pub enum ExitReason {
    /// All steps done.
    Completed,
    /// `s` pressed: saved, counts as finished.
    SaveAndStop,
    /// `q`, Ctrl-C, SIGTERM or a hook: saved, resumable.
    Stopped,
    /// The link was lost and could not be reopened: saved, resumable.
    LinkLost(String),
    /// The brick answered with an error that retrying does not fix: saved, resumable.
    BrickFailed(String),
    /// An output file could not be written (disk full?): stopped, saved as far as possible.
    OutputFailed(String),
}

/// Why one step failed: the brick (maybe worth a reconnect) or our own files.
enum StepError {
    Brick(BrickError),
    Output(RunError),
}

impl From<BrickError> for StepError {
    fn from(e: BrickError) -> Self {
        StepError::Brick(e)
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
    /// The task config is wrong (message carries file:line:column).
    #[error("{0}")]
    Task(String),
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
    Trace(String),
}

fn trace_err(e: impl std::fmt::Display) -> RunError {
    RunError::Trace(e.to_string())
}

fn utc_now() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string()
}

/// Load the task: from `config` if given, else by name/path through [`crate::configs`].
fn load_task(task: &str, config: Option<&Path>) -> Result<(Task, ConfigSource), RunError> {
    let src = match config {
        Some(p) => configs::read_path(p),
        None => configs::find(ConfigKind::Top, task),
    }
    .map_err(|e| RunError::Task(e.to_string()))?;
    let t = Task::from_source(&src).map_err(|e| RunError::Task(e.to_string()))?;
    Ok((t, src))
}

/// Open the link the config names (with the task's world on a bare `sim`), wrapped in the
/// recorder when there is a trace.
fn open_link(
    cfg: &RunConfig,
    task: &Task,
    clock: &SharedClock,
    seed: u64,
    trace: Option<&TraceWriter>,
) -> Result<Box<dyn Link>, RunError> {
    let sel = effective_port(&cfg.port, task);
    let mut opts = OpenOptions::new(clock.clone());
    opts.seed = seed;
    opts.link_model = cfg.link_model;
    opts.faults = cfg.faults.clone();
    opts.timeout = cfg.timeout;
    opts.exchanges = cfg.link_exchanges.clone();
    let link = link::open(&sel, &opts).map_err(|source| RunError::Open {
        port: sel.to_string(),
        source,
    })?;
    Ok(match trace {
        Some(w) => Box::new(RecordingLink::new(link, w.clone(), clock.clone())),
        None => link,
    })
}

/// `sim` means the task's default world.
fn effective_port(port: &LinkSelector, task: &Task) -> LinkSelector {
    match port {
        LinkSelector::Sim { world: None } => LinkSelector::Sim {
            world: Some(task.default_world().to_string()),
        },
        p => p.clone(),
    }
}

/// The robot's port assignment (`configs/robot.toml`) in the brick layer's type.
fn robot_ports() -> Result<crate::brick::Ports, RunError> {
    let p = crate::robot::RobotConfig::load("robot")
        .map(|r| r.ports)
        .map_err(|e| RunError::Task(e.to_string()))?;
    Ok(crate::brick::Ports {
        right_bumper: p.right_bumper,
        left_bumper: p.left_bumper,
        sonar: p.sonar,
        right_wheel: p.right_wheel,
        left_wheel: p.left_wheel,
    })
}

fn new_brick(link: Box<dyn Link>, clock: &SharedClock) -> Result<Brick, RunError> {
    Ok(Brick::new(
        link,
        clock.clone(),
        robot_ports()?,
        BrickOptions::default(),
    ))
}

/// Sensor values the task reads.
fn sensors(obs: &Observation) -> Sensors {
    Sensors {
        left_bumper: obs.left_bumper,
        right_bumper: obs.right_bumper,
        sonar_cm: obs.sonar_cm,
    }
}

/// The brick, with motors commanded off when it is dropped on any path (panic included).
struct Motors {
    brick: Option<Brick>,
}

impl Motors {
    fn get(&mut self) -> Result<&mut Brick, BrickError> {
        self.brick
            .as_mut()
            .ok_or_else(|| BrickError::Link(LinkError::Disconnected("no link open".into())))
    }

    /// Command the motors off; `Err` with the reason when that could not reach the brick.
    fn off(&mut self) -> Result<(), String> {
        match self.brick.as_mut() {
            Some(b) => b.stop().map_err(|e| e.to_string()),
            None => Err("no link open".into()),
        }
    }
}

impl Drop for Motors {
    fn drop(&mut self) {
        if let Some(b) = self.brick.as_mut() {
            let _ = b.stop();
        }
    }
}

/// Everything the loop carries between steps.
struct Runner<'h> {
    cfg: RunConfig,
    hooks: Hooks<'h>,
    task: Task,
    agent: Agent,
    motors: Motors,
    clock: SharedClock,
    dir: RunDir,
    csv: StepsCsv,
    policy_log: PolicyLog,
    trace: Option<TraceWriter>,
    watcher: Option<ConfigWatcher>,
    config_path: Option<PathBuf>,
    config_text: String,
    controls: Controls,
    status: StatusOutput,
    timing: Timing,
    avg: MovingAverage,
    reward_sum: f64,
    step: u64,
    start_step: u64,
    total: u64,
    config_version: u32,
    config_rejected: u32,
    reconnects: u32,
    exploit: bool,
    state: usize,
    tacho: (i32, i32),
    boundary: Duration,
    last_end: Duration,
    warned_at: u64,
    was_optimal: bool,
    /// Begin-to-finish times of the last few observations (wall or virtual clock).
    recent_observes: std::collections::VecDeque<Duration>,
}

/// Run a learning (or exploit) session to its end and save it. Returns the summary also when
/// the run stopped early (Ctrl-C, lost link): look at [`RunSummary::exit`].
pub fn learn(cfg: RunConfig, hooks: Hooks<'_>) -> Result<RunSummary, RunError> {
    let (task, src) = load_task(&cfg.task, cfg.config.as_deref())?;
    let dir_path = cfg
        .run_dir
        .clone()
        .unwrap_or_else(|| RunDir::default_path(task.name()));
    if ["checkpoint.json", "steps.csv"]
        .iter()
        .any(|f| dir_path.join(f).exists())
    {
        return Err(RunError::Usage(format!(
            "{} already holds a run: continue it with --resume {0}, or pick another --run-dir",
            dir_path.display()
        )));
    }
    let created = !dir_path.exists();
    let dir = RunDir::create(&dir_path)?;
    let total = cfg.steps.unwrap_or_else(|| task.default_steps());
    let mut agent = Agent::new(task.n_states(), task.n_actions(), task.learning(), cfg.seed);
    agent.set_optimal(task.optimal().cloned());
    dir.write_config(1, task.source_text())?;
    // Absolute, so a resume from another directory still watches the same file.
    let config_path = src.path.map(|p| std::fs::canonicalize(&p).unwrap_or(p));
    let result = start(cfg, hooks, task, agent, dir, config_path, 0, total, 1);
    // A run that never started (no brick, bad port) leaves no empty directory behind.
    if result.is_err() && created {
        let _ = std::fs::remove_dir_all(&dir_path);
    }
    result
}

/// Continue a run from its `checkpoint.json`. `cfg` supplies the port, speed, outputs and
/// controls; task, seed, steps and config come from the checkpoint (`cfg.steps`, when given,
/// changes the total).
pub fn resume(
    run_dir: &Path,
    mut cfg: RunConfig,
    hooks: Hooks<'_>,
) -> Result<RunSummary, RunError> {
    let cp: Checkpoint<Agent> = Checkpoint::load(run_dir)?;
    if cp.finished && cfg.steps.map_or(true, |s| s <= cp.step) {
        return Err(RunError::Usage(format!(
            "{} already finished at step {} of {}; pass --steps N (more than {}) to continue it",
            run_dir.display(),
            cp.step,
            cp.total_steps,
            cp.step
        )));
    }
    let src = ConfigSource {
        origin: cp.config_path.as_ref().map_or_else(
            || format!("{}/checkpoint.json", run_dir.display()),
            |p| p.display().to_string(),
        ),
        path: cp.config_path.clone(),
        text: cp.config_text.clone(),
    };
    let task = Task::from_source(&src).map_err(|e| RunError::Task(e.to_string()))?;
    cfg.task = cp.task.clone();
    cfg.seed = cp.seed;
    let total = cfg.steps.unwrap_or(cp.total_steps);
    let dir = RunDir::create(run_dir)?;
    // Rows written after the checkpoint belong to steps the agent no longer remembers.
    outputs::truncate_after(&dir.file("steps.csv"), cp.step)?;
    outputs::truncate_after(&dir.file("policy.csv"), cp.step)?;
    let mut agent = cp.agent;
    agent.set_params(task.learning());
    start(
        cfg,
        hooks,
        task,
        agent,
        dir,
        cp.config_path,
        cp.step,
        total,
        cp.config_version,
    )
}

/// The `--port` a saved run used (for `--resume` without `--port`).
pub fn checkpoint_port(run_dir: &Path) -> Result<LinkSelector, RunError> {
    let cp: Checkpoint<serde_json::Value> = Checkpoint::load(run_dir)?;
    cp.port
        .parse()
        .map_err(|e: crate::link::selector::SelectorError| RunError::Usage(e.to_string()))
}

#[allow(clippy::too_many_arguments)]
fn start<'h>(
    cfg: RunConfig,
    hooks: Hooks<'h>,
    task: Task,
    agent: Agent,
    dir: RunDir,
    config_path: Option<PathBuf>,
    start_step: u64,
    total: u64,
    config_version: u32,
) -> Result<RunSummary, RunError> {
    let started_utc = utc_now();
    let wall = std::time::Instant::now();
    let offline = matches!(
        cfg.port,
        LinkSelector::Sim { .. } | LinkSelector::Replay { .. }
    );
    if cfg.speed == Speed::Max && !offline {
        return Err(RunError::Usage(format!(
            "--speed max runs simulated time and needs --port sim or --port replay:FILE, not {}",
            cfg.port
        )));
    }
    let clock: SharedClock = match cfg.speed {
        Speed::Max => VirtualClock::shared(),
        Speed::Realtime => WallClock::shared(),
    };
    let trace = if cfg.record {
        let name = if start_step == 0 {
            "trace.jsonl".to_string()
        } else {
            format!("trace.resume-{start_step}.jsonl")
        };
        // The effective port (`sim:scenario-b`, not `sim`) so readers know the world.
        let mut header = TraceHeader::new(
            task.name(),
            task.source_text(),
            effective_port(&cfg.port, &task).to_string(),
            cfg.port.kind(),
            cfg.seed,
        );
        if matches!(cfg.port, LinkSelector::Sim { .. }) {
            header.link_model = Some(cfg.link_model.to_string());
        }
        Some(TraceWriter::create(&dir.file(&name), &header).map_err(trace_err)?)
    } else {
        None
    };
    let link_seed = cfg.seed.wrapping_add(start_step);
    let link = open_link(&cfg, &task, &clock, link_seed, trace.as_ref())?;
    let brick = new_brick(link, &clock)?;
    let watcher = match (cfg.watch, &config_path) {
        (Watch::Off, _) | (_, None) => None,
        (w, Some(p)) => Some(ConfigWatcher::new(
            p,
            task.source_text(),
            w == Watch::Notify,
        )),
    };
    if config_path.is_none() && cfg.watch != Watch::Off {
        tracing::info!(
            "task {} comes from the copy built into nxt-learn: live tuning needs a file (--config FILE or ./configs/{}.toml)",
            task.name(),
            task.name()
        );
    }
    let csv = StepsCsv::open(&dir.file("steps.csv"))?;
    let policy_log = PolicyLog::open(&dir.file("policy.csv"))?;
    let controls = Controls::start(cfg.controls);
    let exploit = matches!(cfg.mode, Mode::Exploit { .. });
    let mut r = Runner {
        status: StatusOutput::new(cfg.status),
        config_text: task.source_text().to_string(),
        cfg,
        hooks,
        task,
        agent,
        motors: Motors { brick: Some(brick) },
        clock,
        dir,
        csv,
        policy_log,
        trace,
        watcher,
        config_path,
        controls,
        timing: Timing::default(),
        avg: MovingAverage::new(100),
        reward_sum: 0.0,
        step: start_step,
        start_step,
        total,
        config_version,
        config_rejected: 0,
        reconnects: 0,
        exploit,
        state: 0,
        tacho: (0, 0),
        boundary: Duration::ZERO,
        last_end: Duration::ZERO,
        warned_at: 0,
        was_optimal: false,
        recent_observes: std::collections::VecDeque::new(),
    };
    let battery = r.set_up()?;
    if r.controls.has_keyboard() {
        r.status
            .message("keys: space pause/resume, e exploit on/off, s save and stop, q stop");
    }
    let exit = r.run_steps();
    r.finish(exit, battery, started_utc, wall)
}

impl Runner<'_> {
    /// Battery check, sensor modes and sonar warm-up (brick.setup), initial observation.
    fn set_up(&mut self) -> Result<Option<u16>, RunError> {
        let brick = self.motors.get()?;
        brick.setup()?;
        let battery = match brick.battery_mv() {
            Ok(mv) => {
                if mv < LOW_BATTERY_MV {
                    tracing::warn!(
                        "battery at {mv} mV (under {LOW_BATTERY_MV} mV): motors will be weak and rewards lower; charge or swap the batteries"
                    );
                }
                Some(mv)
            }
            Err(e) => {
                tracing::warn!("cannot read the battery level: {e}");
                None
            }
        };
        self.observe_fresh()?;
        Ok(battery)
    }

    /// Read the current state from scratch (start, after a pause or a reconnection) and restart
    /// the schedule from now.
    fn observe_fresh(&mut self) -> Result<(), BrickError> {
        let began = self.clock.now();
        let obs = self.motors.get()?.observe()?;
        // The steps' observations also wait out the sonar's head start.
        let took = self.clock.now().saturating_sub(began);
        self.note_observe(took + brick::SONAR_HEAD_START);
        self.tacho = (obs.left_tacho, obs.right_tacho);
        self.state = self.task.state(&sensors(&obs));
        let now = self.clock.now();
        self.boundary = now;
        self.last_end = now;
        Ok(())
    }

    /// Remember an observation's duration for scheduling the next ones.
    fn note_observe(&mut self, d: Duration) {
        if self.recent_observes.len() == 16 {
            self.recent_observes.pop_front();
        }
        self.recent_observes.push_back(d);
    }

    fn event(&self, kind: &str, detail: &str) {
        if let Some(w) = &self.trace {
            if let Err(e) = w.event(self.step, kind, detail) {
                tracing::warn!("cannot record {kind} event: {e}");
            }
        }
    }

    /// The steps, until done or stopped. Never returns an error: every way out is an
    /// [`ExitReason`], so the caller always saves.
    fn run_steps(&mut self) -> ExitReason {
        while self.step < self.total {
            match self.one_step() {
                Ok(()) => {}
                Err(StepError::Output(e)) => return ExitReason::OutputFailed(e.to_string()),
                Err(StepError::Brick(e)) if e.is_transient() => {
                    tracing::warn!("link problem at step {}: {e}", self.step);
                    if let Err(why) = self.reconnect(&e) {
                        return ExitReason::LinkLost(why);
                    }
                    continue;
                }
                Err(StepError::Brick(e)) => return ExitReason::BrickFailed(e.to_string()),
            }
            if let Some(h) = self.hooks.after_step.as_mut() {
                let step = self.step - 1;
                if let Some(b) = self.motors.brick.as_mut() {
                    if !h(step, b.link_mut()) {
                        return ExitReason::Stopped;
                    }
                }
            }
            if let Some(exit) = self.boundary_work() {
                return exit;
            }
        }
        ExitReason::Completed
    }

    /// Choose an action for the current state.
    fn choose(&mut self) -> usize {
        match &self.cfg.mode {
            Mode::Exploit { policy } => policy.get(self.state).copied().unwrap_or(0),
            Mode::Learn if self.exploit => self.agent.greedy_action(self.state),
            Mode::Learn => self.agent.select_action(self.state),
        }
    }

    /// One deadline-based step: drive at the boundary, observe so it completes at the next
    /// boundary, learn, record.
    fn one_step(&mut self) -> Result<(), StepError> {
        let period = Duration::from_millis(self.task.step_ms());
        let s = self.state;
        let a = self.choose();
        let (left, right) = self.task.action_powers(a);
        let step_start = self.clock.now();
        self.motors.get()?.drive(left, right)?;
        let drive_time = self.clock.now().saturating_sub(step_start);
        let end = self.boundary + period;
        // Begin the observation early enough for it to end at the boundary: the slowest of the
        // last 16, begin to finish, plus 20 % (bluetooth replies jitter). Not with the drive:
        // the sonar's transfer latches the distance, and s′ must see where this step's action
        // took the robot.
        let slowest = self.recent_observes.iter().max().copied();
        let lead = slowest
            .map_or(brick::SONAR_HEAD_START, |d| d + d / 5)
            .min(period * 4 / 5);
        self.clock.sleep_until(end.saturating_sub(lead));
        let began = self.clock.now();
        self.motors.get()?.begin_observation()?;
        self.clock.sleep_until(began + brick::SONAR_HEAD_START);
        let obs = self.motors.get()?.finish_observation()?;
        let done = self.clock.now();
        self.note_observe(done.saturating_sub(began));
        let overrun = done > end + period / 10;
        // Headroom: the part of the period not spent talking to the brick.
        let slack = period.saturating_sub(drive_time + obs.elapsed);
        self.clock.sleep_until(end);
        let now = self.clock.now();
        let measured = now.saturating_sub(self.last_end);
        self.last_end = now;
        self.boundary = if overrun { now } else { end };

        let sens = sensors(&obs);
        let dl = obs.left_tacho.wrapping_sub(self.tacho.0);
        let dr = obs.right_tacho.wrapping_sub(self.tacho.1);
        self.tacho = (obs.left_tacho, obs.right_tacho);
        let s_next = self.task.state(&sens);
        let reward = self.task.reward(&sens, dl, dr);
        let learning = matches!(self.cfg.mode, Mode::Learn) && !self.exploit;
        if learning {
            self.agent.learn(s, a, reward, s_next);
        }
        self.timing.push(measured, obs.elapsed, slack, overrun);
        if overrun {
            self.warn_overrun(done.saturating_sub(end), obs.elapsed, period);
        }
        let avg = self.avg.push(reward);
        self.reward_sum += reward;
        self.record(RecordArgs {
            s,
            a,
            s_next,
            reward,
            obs: &obs,
            dl,
            dr,
            step_start,
            now,
            measured,
            learning,
            avg,
        })
        .map_err(StepError::Output)?;
        self.state = s_next;
        self.step += 1;
        Ok(())
    }

    fn warn_overrun(&mut self, late: Duration, observe: Duration, period: Duration) {
        // At most one warning per 40 steps (10 s real time), with the overrun count.
        if self.timing.overruns == 1 || self.step >= self.warned_at + 40 {
            self.warned_at = self.step;
            self.status.clear_line();
            tracing::warn!(
                "step {} ended {:.1} ms late: the link cannot sustain {} ms steps (observation took {:.1} ms; {} overruns so far)",
                self.step,
                late.as_secs_f64() * 1e3,
                period.as_millis(),
                observe.as_secs_f64() * 1e3,
                self.timing.overruns
            );
        }
    }

    fn record(&mut self, r: RecordArgs<'_>) -> Result<(), RunError> {
        let pose = self
            .motors
            .brick
            .as_mut()
            .and_then(|b| b.link_mut().virtual_brick())
            .map(|vb| {
                let p = vb.world().pose();
                [p.x_cm, p.y_cm, p.heading_rad]
            });
        if let Some(w) = &self.trace {
            w.step(&StepRecord {
                step: self.step,
                t_us: r.step_start.as_micros() as u64,
                left_bumper: r.obs.left_bumper,
                right_bumper: r.obs.right_bumper,
                sonar_cm: r.obs.sonar_cm,
                left_tacho: r.obs.left_tacho,
                right_tacho: r.obs.right_tacho,
                left_delta: r.dl,
                right_delta: r.dr,
                state: r.s,
                action: r.a,
                reward: r.reward,
                config_version: self.config_version,
                period_us: r.measured.as_micros() as u64,
                observe_us: r.obs.elapsed.as_micros() as u64,
                pose,
            })
            .map_err(trace_err)?;
        }
        self.csv.push(&StepRow {
            step: self.step,
            t_ms: r.now.as_secs_f64() * 1e3,
            state: r.s,
            action: r.a,
            reward: r.reward,
            next_state: r.s_next,
            left_bumper: r.obs.left_bumper,
            right_bumper: r.obs.right_bumper,
            sonar_cm: r.obs.sonar_cm,
            left_delta: r.dl,
            right_delta: r.dr,
            period_ms: r.measured.as_secs_f64() * 1e3,
            observe_ms: r.obs.elapsed.as_secs_f64() * 1e3,
            config_version: self.config_version,
            exploit: !r.learning,
        })?;
        let policy = self.agent.policy().to_vec();
        let changed = self.policy_log.observe(self.step, &policy)?;
        if self.cfg.sound {
            self.sounds(changed, &policy);
        }
        let st = StepStatus {
            step: self.step,
            total: self.total,
            state: r.s,
            action: r.a,
            reward: r.reward,
            avg_reward: r.avg,
            policy: policy_string(&policy),
            period_ms: r.measured.as_secs_f64() * 1e3,
            observe_ms: r.obs.elapsed.as_secs_f64() * 1e3,
            overruns: self.timing.overruns,
            mode: if r.learning { "learn" } else { "exploit" },
            config_version: self.config_version,
        };
        if let Err(e) = self.status.step(&st) {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                self.status = StatusOutput::new(StatusMode::Quiet);
            }
        }
        Ok(())
    }

    /// Two high notes on a policy change, a rising pair when the optimum is reached.
    fn sounds(&mut self, changed: bool, policy: &[usize]) {
        let optimal = self.task.is_optimal(policy) == Some(true);
        let Some(b) = self.motors.brick.as_mut() else {
            return;
        };
        let res = if optimal && !self.was_optimal {
            b.play_tone(1320, 100).and_then(|_| b.play_tone(1760, 200))
        } else if changed {
            b.play_tone(1760, 40)
        } else {
            Ok(())
        };
        self.was_optimal = optimal;
        if let Err(e) = res {
            tracing::debug!("tone failed: {e}");
        }
    }

    /// Keep-alive, live tuning, controls and checkpoints, between two steps.
    fn boundary_work(&mut self) -> Option<ExitReason> {
        if let Err(e) = self.motors.get().and_then(|b| b.keep_alive_if_due()) {
            tracing::warn!("keep-alive failed: {e}");
        }
        self.check_config();
        while let Some(c) = self.controls.poll() {
            match c {
                Control::TogglePause => {
                    if let Some(exit) = self.pause() {
                        return Some(exit);
                    }
                }
                Control::ToggleExploit => self.toggle_exploit(),
                Control::SaveAndStop => return Some(ExitReason::SaveAndStop),
                Control::Stop => return Some(ExitReason::Stopped),
            }
        }
        let every = self.cfg.checkpoint_every;
        if every > 0 && self.step % every == 0 && self.step < self.total {
            if let Err(e) = self.checkpoint(false) {
                tracing::warn!("checkpoint at step {} failed: {e}", self.step);
            }
        }
        None
    }

    fn toggle_exploit(&mut self) {
        if !matches!(self.cfg.mode, Mode::Learn) {
            return;
        }
        self.exploit = !self.exploit;
        let kind = if self.exploit {
            "exploit-on"
        } else {
            "exploit-off"
        };
        self.event(kind, "");
        self.status.message(&format!(
            "step {}: {}",
            self.step,
            if self.exploit {
                "exploiting the learned policy (learning paused; e to resume)"
            } else {
                "learning again"
            }
        ));
    }

    /// Motors off until space is pressed again (or a stop); then re-read the state.
    fn pause(&mut self) -> Option<ExitReason> {
        if let Err(e) = self.motors.off() {
            tracing::warn!("cannot stop the motors for the pause: {e}");
        }
        self.event("pause", "");
        self.status.message(&format!(
            "step {}: paused, motors off (space resumes)",
            self.step
        ));
        loop {
            // Real sleep as well, so a virtual clock does not spin the CPU while paused.
            std::thread::sleep(Duration::from_millis(50));
            let now = self.clock.now();
            self.clock.sleep_until(now + Duration::from_millis(50));
            if let Err(e) = self.motors.get().and_then(|b| b.keep_alive_if_due()) {
                tracing::warn!("keep-alive failed while paused: {e}");
            }
            match self.controls.poll() {
                Some(Control::TogglePause) => break,
                Some(Control::SaveAndStop) => return Some(ExitReason::SaveAndStop),
                Some(Control::Stop) => return Some(ExitReason::Stopped),
                Some(Control::ToggleExploit) => self.toggle_exploit(),
                None => {}
            }
        }
        self.event("resume", "");
        self.status.message(&format!("step {}: resumed", self.step));
        if let Err(e) = self.observe_fresh() {
            tracing::warn!("cannot read the sensors after the pause: {e}");
        }
        None
    }

    /// Apply a changed config file at this boundary, or reject it and keep the last good one.
    fn check_config(&mut self) {
        let Some(text) = self.watcher.as_mut().and_then(|w| w.poll()) else {
            return;
        };
        let origin = self
            .config_path
            .as_ref()
            .map_or_else(|| "config".to_string(), |p| p.display().to_string());
        let src = ConfigSource {
            origin,
            path: self.config_path.clone(),
            text: text.clone(),
        };
        let newer = match Task::from_source(&src) {
            Ok(t) => t,
            Err(e) => return self.reject(&e.to_string()),
        };
        let changes = match self.task.diff(&newer) {
            Ok(c) => c,
            Err(e) => return self.reject(&format!("{}: {e}", src.origin)),
        };
        if changes.is_empty() {
            return;
        }
        let changes: Vec<String> = changes.iter().map(|c| c.to_string()).collect();
        self.config_version += 1;
        let v = self.config_version;
        self.agent.set_params(newer.learning());
        self.task = newer;
        self.config_text = text.clone();
        if let Err(e) = self.dir.write_config(v, &text) {
            tracing::warn!("cannot save config v{v}: {e}");
        }
        if let Some(w) = &self.trace {
            if let Err(e) = w.config_change(self.step, v, &changes, &text) {
                tracing::warn!("cannot record config v{v}: {e}");
            }
        }
        let msg = format!("config v{v} at step {}: {}", self.step, changes.join(", "));
        // Shown once: as a log line with -v, otherwise as a status message.
        if tracing::enabled!(tracing::Level::INFO) {
            self.status.clear_line();
            tracing::info!("{msg}");
        } else {
            self.status.message(&msg);
        }
    }

    fn reject(&mut self, why: &str) {
        self.config_rejected += 1;
        let msg = format!(
            "config edit rejected at step {} (keeping v{}): {why}",
            self.step, self.config_version
        );
        self.status.clear_line();
        tracing::warn!("{msg}");
        self.event("config-rejected", why);
    }

    /// Reopen the link with backoff. The failed step is not counted; the agent keeps its state.
    fn reconnect(&mut self, err: &BrickError) -> Result<(), String> {
        let tries = self.cfg.reconnect.tries;
        if let Some(b) = self.motors.brick.as_mut() {
            let _ = b.stop();
        }
        if tries == 0 {
            // Keep the dead link: the exit path still tries the motors-off command on it.
            return Err(format!("{err} (reconnecting is off: --reconnect-tries 0)"));
        }
        self.motors.brick = None;
        let mut wait = self.cfg.reconnect.backoff;
        let mut last = err.to_string();
        for attempt in 1..=tries {
            let now = self.clock.now();
            self.clock.sleep_until(now + wait);
            wait *= 2;
            let seed = self.cfg.seed.wrapping_add(self.step);
            let brick = open_link(
                &self.cfg,
                &self.task,
                &self.clock,
                seed,
                self.trace.as_ref(),
            )
            .and_then(|l| new_brick(l, &self.clock));
            let mut brick = match brick {
                Ok(b) => b,
                Err(e) => {
                    last = e.to_string();
                    tracing::warn!("reconnect {attempt}/{tries} failed: {last}");
                    continue;
                }
            };
            if let Err(e) = brick.setup() {
                last = e.to_string();
                tracing::warn!("reconnect {attempt}/{tries}: set-up failed: {last}");
                continue;
            }
            self.motors.brick = Some(brick);
            if let Err(e) = self.observe_fresh() {
                last = e.to_string();
                self.motors.brick = None;
                continue;
            }
            self.reconnects += 1;
            let detail = format!("attempt {attempt} after: {err}");
            self.event("reconnect", &detail);
            self.status
                .message(&format!("step {}: link back ({detail})", self.step));
            return Ok(());
        }
        Err(format!(
            "{err}; {tries} reconnect attempts failed, last: {last}"
        ))
    }

    fn q_file(&self) -> QFile {
        let policy = self.agent.policy().to_vec();
        QFile {
            nxt_learn: crate::VERSION.to_string(),
            task: self.task.name().to_string(),
            seed: self.cfg.seed,
            steps: self.agent.steps(),
            states: (0..self.task.n_states())
                .map(|s| self.task.state_name(s).to_string())
                .collect(),
            actions: (0..self.task.n_actions())
                .map(|a| self.task.action_name(a).to_string())
                .collect(),
            q: self.agent.q(),
            v: self.agent.v(),
            optimal: self.task.is_optimal(&policy),
            policy,
            visits: self.agent.visits().to_vec(),
            transitions: self.agent.transitions().to_vec(),
            step_learned: self.agent.convergence().step_learned,
            convergence: serde_json::to_value(self.agent.convergence())
                .unwrap_or(serde_json::Value::Null),
            params: serde_json::to_value(self.agent.params()).unwrap_or(serde_json::Value::Null),
            overflows: self.agent.overflows(),
        }
    }

    /// Flush the step files and write `checkpoint.json` (learn mode only).
    fn checkpoint(&mut self, finished: bool) -> Result<(), RunError> {
        self.csv.flush()?;
        self.policy_log.flush()?;
        if let Some(w) = &self.trace {
            w.flush().map_err(trace_err)?;
        }
        if !matches!(self.cfg.mode, Mode::Learn) {
            return Ok(());
        }
        Checkpoint {
            format: super::checkpoint::FORMAT,
            nxt_learn: crate::VERSION.to_string(),
            task: self.cfg.task.clone(),
            config_path: self.config_path.clone(),
            config_text: self.config_text.clone(),
            config_version: self.config_version,
            port: self.cfg.port.to_string(),
            seed: self.cfg.seed,
            total_steps: self.total,
            step: self.step,
            finished,
            agent: self.agent.clone(),
        }
        .save(self.dir.path())?;
        Ok(())
    }

    /// The one way out: motors off, exit hook, outputs saved.
    fn finish(
        mut self,
        exit: ExitReason,
        battery: Option<u16>,
        started_utc: String,
        wall: std::time::Instant,
    ) -> Result<RunSummary, RunError> {
        let off = self.motors.off();
        let detail = match (&exit, &off) {
            (_, Ok(())) => format!("{exit:?}; motors commanded off"),
            (_, Err(e)) => format!("{exit:?}; motors-off command failed ({e}): the brick's safety tacho limit stops them"),
        };
        if let Err(e) = &off {
            tracing::warn!("could not command the motors off: {e}; the brick's safety tacho limit stops them within about a second");
        }
        self.event("stop", &detail);
        self.status.finish();
        if let Some(h) = self.hooks.at_exit.as_mut() {
            if let Some(b) = self.motors.brick.as_mut() {
                h(b.link_mut());
            }
        }
        self.agent.flush();
        let finished = matches!(exit, ExitReason::Completed | ExitReason::SaveAndStop);
        self.checkpoint(finished)?;
        let q = self.q_file();
        if matches!(self.cfg.mode, Mode::Learn) {
            self.dir.write_json("q.json", &q)?;
            let title = format!(
                "{} States Task {} (nxt-learn, seed {})",
                q.states.len(),
                q.task,
                q.seed
            );
            self.dir
                .write_text("datalog.m", &outputs::datalog_m(&title, &q, 10000.0))?;
        }
        let segment = self.step.saturating_sub(self.start_step);
        let mut q = q;
        if let Mode::Exploit { policy } = &self.cfg.mode {
            q.policy = policy.clone();
            q.optimal = self.task.is_optimal(policy);
            q.step_learned = None;
        }
        let summary = RunSummary {
            run_dir: self.dir.path().to_path_buf(),
            task: self.task.name().to_string(),
            port: self.cfg.port.to_string(),
            seed: self.cfg.seed,
            exit,
            steps: self.step,
            total_steps: self.total,
            started_at_step: self.start_step,
            policy_thesis: policy_string(&q.policy),
            policy: q.policy.clone(),
            optimal: q.optimal,
            step_learned: q.step_learned,
            avg_reward: self.avg.mean(),
            mean_reward: if segment > 0 {
                self.reward_sum / segment as f64
            } else {
                0.0
            },
            timing: self.timing.summary(),
            config_version: self.config_version,
            config_rejected: self.config_rejected,
            reconnects: self.reconnects,
            battery_mv: battery,
            started_utc,
            finished_utc: utc_now(),
            wall_s: wall.elapsed().as_secs_f64(),
            clock_s: self.clock.now().as_secs_f64(),
        };
        let name = if matches!(self.cfg.mode, Mode::Learn) {
            "summary.json"
        } else {
            "exploit-summary.json"
        };
        self.dir.write_json(name, &summary)?;
        if let Err(e) = self.status.summary(&summary) {
            tracing::debug!("cannot print the summary: {e}");
        }
        Ok(summary)
    }
}

/// The per-step values [`Runner::record`] writes.
struct RecordArgs<'o> {
    s: usize,
    a: usize,
    s_next: usize,
    reward: f64,
    obs: &'o Observation,
    dl: i32,
    dr: i32,
    step_start: Duration,
    now: Duration,
    measured: Duration,
    learning: bool,
    avg: f64,
}

/// The config version files of a run directory, newest last: (version, path).
pub fn config_versions(run_dir: &Path) -> Vec<(u32, PathBuf)> {
    let mut v: Vec<(u32, PathBuf)> = std::fs::read_dir(run_dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_str()?.to_string();
            let version = if name == "config.toml" {
                1
            } else {
                name.strip_prefix("config.v")?
                    .strip_suffix(".toml")?
                    .parse()
                    .ok()?
            };
            Some((version, e.path()))
        })
        .collect();
    v.sort();
    v
}
