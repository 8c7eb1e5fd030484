//! Starting a run: a new one ([`learn`]) or one continued from its checkpoint ([`resume`]).
//! Loads the task, prepares the run directory, opens the link through its connector, builds
//! the step machine, the driver and the subscribers, and runs them to the end.
//!
//! # Resume
//! `--resume RUN_DIR` restores the agent (Q, counts, RNG), the step and the config version from
//! `checkpoint.json` and continues to the run's total steps, appending to `steps.csv` and
//! recording into `trace.resume-<step>.jsonl`. The robot is wherever it is: on a sim link the
//! virtual world restarts from its start pose (seeded with seed + step), so a resumed sim run
//! equals any other resume from the same checkpoint, not the uninterrupted run.

use std::path::{Path, PathBuf};

use super::checkpoint::Checkpoint;
use super::console::Console;
use super::controls::Controls;
use super::driver::{new_brick, open_link, Driver, DriverParts, Hooks, Observers, PlanRequest};
use super::lock::RunLock;
use super::outputs::{self, PolicyLog, RunDir, RunFiles, StepsCsv};
use super::recorder::{CheckpointPace, RecordInfo, Recorder};
use super::resume_check::{edit_while_stopped, load_checked};
use super::schedule::Lead;
use super::step::{StepMachine, StepSettings};
use super::types::{trace_err, utc_now, Mode, RunConfig, RunError, RunSummary, Speed, Watch};
use super::watch::{ConfigFeed, ConfigWatcher};
use crate::clock::{SharedClock, VirtualClock, WallClock};
use crate::link::{self, Connector, LinkSelector, OpenOptions};
use crate::trace::{TraceHeader, TraceWriter};
use nxt_common::configs::{self, ConfigKind, ConfigSource};
use nxt_core::learn::Agent;
use nxt_core::task::Task;

/// Load the task: from `config` if given, else by name/path through [`nxt_common::configs`].
fn load_task(task: &str, config: Option<&Path>) -> Result<(Task, ConfigSource), RunError> {
    let src = match config {
        Some(p) => configs::read_path(p),
        None => configs::find(ConfigKind::Top, task),
    }
    .map_err(nxt_core::task::ConfigError::from)?;
    let t = Task::from_source(&src)?;
    Ok((t, src))
}

/// The connector for the link the config names.
fn connect(
    cfg: &RunConfig,
    port: &LinkSelector,
    clock: &SharedClock,
    total: u64,
) -> Box<dyn Connector> {
    let mut opts = OpenOptions::new(clock.clone());
    opts.replay_steps = Some(total);
    opts.sim = cfg.sim.clone();
    opts.timeout = cfg.timeout;
    // A link that can pipeline is opened so it may; whether observations do is decided once
    // the brick is set up (`--pipeline`, the brick's stored probe).
    opts.pipeline = Some(cfg.pipeline != crate::pipeline::PipelineMode::Off);
    link::connector(port, &opts)
}

/// A run about to start: what a new run or a checkpoint provides.
struct Prepared {
    /// Held until the run is over: no second process writes this directory meanwhile.
    _lock: RunLock,
    task: Task,
    agent: Agent,
    dir: RunDir,
    config_path: Option<PathBuf>,
    start_step: u64,
    total: u64,
    config_version: u32,
    /// The watched file's text, edited while the run was stopped (resume only): applied as
    /// the next config version before the first step.
    edit: Option<String>,
}

/// Run a learning (or exploit) session to its end and save it. Returns the summary also when
/// the run stopped early (Ctrl-C, lost link): look at [`RunSummary::exit`].
pub fn learn(cfg: RunConfig, hooks: Hooks<'_>) -> Result<RunSummary, RunError> {
    learn_observed(cfg, hooks, Vec::new())
}

/// [`learn`], with more subscribers to the run's events.
pub fn learn_observed<'h>(
    cfg: RunConfig,
    hooks: Hooks<'h>,
    observers: Observers<'h>,
) -> Result<RunSummary, RunError> {
    let (task, src) = load_task(&cfg.task, cfg.config.as_deref())?;
    // Absolute, so a resume from another directory still watches the same file.
    let config_path = src.path.map(|p| std::fs::canonicalize(&p).unwrap_or(p));
    learn_task(cfg, task, config_path, hooks, observers)
}

/// A new run of `task`, watching `config_path` (if any) for live edits.
pub(super) fn learn_task<'h>(
    cfg: RunConfig,
    task: Task,
    config_path: Option<PathBuf>,
    hooks: Hooks<'h>,
    observers: Observers<'h>,
) -> Result<RunSummary, RunError> {
    let dir_path = cfg
        .run_dir
        .clone()
        .unwrap_or_else(|| RunDir::default_path(task.name()));
    let files = RunFiles(&dir_path);
    if files.checkpoint().exists() || files.steps().exists() {
        return Err(RunError::Usage(format!(
            "{} already holds a run: continue it with --resume {0}, or pick another --run-dir",
            dir_path.display()
        )));
    }
    if dir_path.exists() && !dir_path.is_dir() {
        return Err(RunError::Usage(format!(
            "{} is a file, not a directory: give --run-dir a new or empty directory",
            dir_path.display()
        )));
    }
    let task = task
        .with_agent(cfg.agent)
        .map_err(|e| RunError::Usage(e.to_string()))?;
    let created = !dir_path.exists();
    let dir = RunDir::create(&dir_path)?;
    let lock = RunLock::acquire(&dir_path).map_err(|e| RunError::Usage(e.to_string()))?;
    let total = cfg.steps.unwrap_or_else(|| task.default_steps());
    let mut agent = Agent::new(task.n_states(), task.n_actions(), task.learning(), cfg.seed);
    agent.set_optimal(task.optimal().cloned());
    dir.write_config(1, task.source_text())?;
    if matches!(cfg.mode, Mode::Learn) {
        // A checkpoint before the first step: a run that dies at any point can be resumed.
        initial_checkpoint(&cfg, &task, &agent, config_path.clone(), total).save(&dir_path)?;
    }
    let p = Prepared {
        _lock: lock,
        task,
        agent,
        dir,
        config_path,
        start_step: 0,
        total,
        config_version: 1,
        edit: None,
    };
    let result = start(cfg, hooks, observers, p);
    // A run that never got to its first step (no brick, bad port) leaves no directory behind;
    // one with steps is never removed, whatever failed later (a full disk, say).
    match result {
        Err(e) if holds_steps(&dir_path) => Err(RunError::Kept {
            dir: dir_path,
            cause: Box::new(e),
        }),
        Err(e) => {
            if created {
                let _ = std::fs::remove_dir_all(&dir_path);
            }
            Err(e)
        }
        ok => ok,
    }
}

/// True when a run directory records at least one step (a row after the CSV header).
fn holds_steps(dir: &Path) -> bool {
    std::fs::read(RunFiles(dir).steps())
        .map(|b| b.iter().filter(|&&c| c == b'\n').count() > 1)
        .unwrap_or(false)
}

/// The step-0 checkpoint of a new run, as the recorder would write it before any step.
fn initial_checkpoint(
    cfg: &RunConfig,
    task: &Task,
    agent: &Agent,
    config_path: Option<PathBuf>,
    total: u64,
) -> Checkpoint<Agent> {
    Checkpoint {
        format: super::checkpoint::FORMAT,
        nxt_learn: crate::trace::VERSION.to_string(),
        task: cfg.task.clone(),
        config_path,
        config_text: task.source_text().to_string(),
        config_version: 1,
        port: cfg.port.to_string(),
        seed: cfg.seed,
        total_steps: total,
        step: 0,
        finished: false,
        record: cfg.record,
        agent: agent.clone(),
    }
}

/// Continue a run from its `checkpoint.json`. `cfg` supplies the port, speed, outputs and
/// controls; task, seed, steps and config come from the checkpoint (`cfg.steps`, when given,
/// changes the total).
pub fn resume(run_dir: &Path, cfg: RunConfig, hooks: Hooks<'_>) -> Result<RunSummary, RunError> {
    resume_observed(run_dir, cfg, hooks, Vec::new())
}

/// [`resume`], with more subscribers to the run's events.
pub fn resume_observed<'h>(
    run_dir: &Path,
    mut cfg: RunConfig,
    hooks: Hooks<'h>,
    observers: Observers<'h>,
) -> Result<RunSummary, RunError> {
    // Checked once before locking, so a wrong directory is named as such (not as a lock
    // file) and a damaged checkpoint leaves the directory untouched; again once it is ours.
    load_checked(run_dir)?;
    let lock = RunLock::acquire(run_dir).map_err(|e| RunError::Usage(e.to_string()))?;
    let (cp, task) = load_checked(run_dir)?;
    if cp.finished && cfg.steps.is_none_or(|s| s <= cp.step) {
        return Err(RunError::Usage(format!(
            "{} already finished at step {} of {}; pass --steps N (more than {}) to continue it",
            run_dir.display(),
            cp.step,
            cp.total_steps,
            cp.step
        )));
    }
    // A total at or below the checkpoint's step would end the run before its first step and
    // rewrite its summary and checkpoint with a total it is already past.
    if let Some(s) = cfg.steps.filter(|&s| !cp.finished && s <= cp.step) {
        return Err(RunError::Usage(format!(
            "{} stopped at step {} of {}; --steps {s} is not past it: pass --steps N (more than {}) or leave --steps out to continue to {}",
            run_dir.display(),
            cp.step,
            cp.total_steps,
            cp.step,
            cp.total_steps
        )));
    }
    let learned_by = cp.agent.kind();
    if let Some(asked) = cfg.agent.filter(|k| *k != learned_by) {
        return Err(RunError::Usage(format!(
            "{} was learned by the {learned_by} agent; --agent {asked} cannot continue it (start a new run)",
            run_dir.display()
        )));
    }
    // The agent the run was learned by, where it is not the one its config names (`--agent`
    // at the start): every config version of the run is run by it.
    cfg.agent = (task.learning().agent != learned_by).then_some(learned_by);
    let task = task
        .with_agent(cfg.agent)
        .map_err(|e| RunError::Usage(e.to_string()))?;
    let edit = match cfg.watch {
        Watch::Off => None,
        _ => edit_while_stopped(run_dir, &cp, &task, cfg.agent)?,
    };
    cfg.task = cp.task.clone();
    cfg.seed = cp.seed;
    if !cp.record && cfg.record {
        tracing::info!("the run was started with --no-record; the resume records no trace either");
        cfg.record = false;
    }
    let total = cfg.steps.unwrap_or(cp.total_steps);
    let dir = RunDir::create(run_dir)?;
    // Rows written after the checkpoint belong to steps the agent no longer remembers.
    outputs::truncate_after(&dir.files().steps(), cp.step)?;
    outputs::truncate_after(&dir.files().policy(), cp.step)?;
    let mut agent = cp.agent;
    agent.set_params(task.learning());
    let p = Prepared {
        _lock: lock,
        task,
        agent,
        dir,
        config_path: cp.config_path,
        start_step: cp.step,
        total,
        config_version: cp.config_version,
        edit,
    };
    start(cfg, hooks, observers, p).map_err(|e| {
        // A refusal before the link opened changed nothing: its own message says what to do.
        if holds_steps(run_dir) && !matches!(e, RunError::Usage(_)) {
            RunError::Kept {
                dir: run_dir.to_path_buf(),
                cause: Box::new(e),
            }
        } else {
            e
        }
    })
}

/// The `--port` a saved run used (for `--resume` without `--port`).
pub fn checkpoint_port(run_dir: &Path) -> Result<LinkSelector, RunError> {
    let cp: Checkpoint<serde_json::Value> = Checkpoint::load(run_dir)?;
    cp.port
        .parse()
        .map_err(|e: crate::link::selector::SelectorError| RunError::Usage(e.to_string()))
}

fn start<'h>(
    cfg: RunConfig,
    hooks: Hooks<'h>,
    observers: Observers<'h>,
    p: Prepared,
) -> Result<RunSummary, RunError> {
    let started_utc = utc_now();
    let wall = std::time::Instant::now();
    let seat = cfg.seat.clone();
    let clock: SharedClock = match cfg.speed {
        Speed::Max => VirtualClock::shared(),
        Speed::Realtime => WallClock::shared(),
    };
    // The effective port (`sim:scenario-b`, not `sim`), so the trace names the world.
    let port = cfg.port.with_world(p.task.default_world());
    let mut connector = connect(&cfg, &port, &clock, p.total);
    if cfg.speed == Speed::Max && !connector.supports_virtual_time() {
        let instead = if p.start_step > 0 {
            format!(
                "; this run was on {0}: resume it there in real time (leave out --speed max), or on the virtual brick with --port sim --speed max",
                cfg.port
            )
        } else {
            String::new()
        };
        return Err(RunError::Usage(format!(
            "--speed max runs simulated time and needs --port sim or --port replay:FILE, not {}{instead}",
            cfg.port
        )));
    }
    // In real time an observation's length varies with the link and the host; on a virtual
    // clock the fixed rule stays, with which every recording and learning result was made. A
    // replay (virtual clock) of a real-time recording takes the recorded run's rule.
    let lead = cfg.lead.unwrap_or(match clock.is_virtual() {
        true => Lead::Fixed,
        false => Lead::AdaptiveWarmUp,
    });
    let trace = if cfg.record {
        let mut header = TraceHeader::new(
            p.task.name(),
            p.task.source_text(),
            port.to_string(),
            connector.kind(),
            cfg.seed,
        );
        header.link_model = connector.link_model();
        header.agent = cfg.agent;
        header.steps = Some(p.total);
        header.lead = lead.header_name();
        Some(TraceWriter::create(&p.dir.files().trace(p.start_step), &header).map_err(trace_err)?)
    } else {
        None
    };
    let link_seed = cfg.seed.wrapping_add(p.start_step);
    let link = open_link(&mut *connector, &port, &clock, link_seed, trace.as_ref())?;
    let brick = new_brick(link, &clock)?;
    // A recording's edits are made again at their steps; its config file is not watched.
    let recorded = connector.recorded_changes();
    // An edit made while stopped is the file's current text: only later edits are news.
    let current = p.edit.as_deref().unwrap_or(p.task.source_text());
    let watcher = match (cfg.watch, &p.config_path) {
        (Watch::Off, _) | (_, None) => None,
        _ if recorded.is_some() => None,
        (w, Some(path)) => Some(ConfigWatcher::new(path, current, w == Watch::Notify)),
    };
    let mut console = Console::new(cfg.status);
    if p.config_path.is_none() && cfg.watch != Watch::Off && recorded.is_none() {
        let note = format!(
            "task {} comes from the copy built into nxt-learn, so edits cannot be watched: live tuning needs a file (--config FILE or ./configs/{}.toml)",
            p.task.name(),
            p.task.name()
        );
        // In real time a person may be about to tune live: tell them, not only the log.
        if cfg.watch == Watch::Notify {
            console.message(&note);
        } else {
            tracing::info!("{note}");
        }
    }
    let csv = StepsCsv::open(&p.dir.files().steps())?;
    let policy_log = PolicyLog::open(&p.dir.files().policy())?;
    // Signals always stop and save; `controls` only decides whether the keyboard is read.
    // An agent outside the loop lives in a process that owns its signals (Python's Ctrl-C
    // is its KeyboardInterrupt, which closes the environment): the run installs none.
    let external = hooks.choose.is_some();
    let channel = cfg.control_channel.clone().unwrap_or_default();
    let controls = match external {
        true => Controls::none(channel),
        false => Controls::start(cfg.controls, channel),
    };
    let info = RecordInfo {
        task: cfg.task.clone(),
        port: cfg.port.to_string(),
        seed: cfg.seed,
        config_path: p.config_path.clone(),
        record: cfg.record,
    };
    // Asked of the connector, not of the port's name: a robot's lost steps are gone, a
    // simulated run's can be simulated again.
    let pace =
        (cfg.checkpoint_by_link && cfg.speed == Speed::Max && connector.remakes_lost_steps())
            .then_some(CheckpointPace::REMAKEABLE);
    let checkpoint_every = if cfg.checkpoint_by_link {
        1
    } else {
        cfg.checkpoint_every
    };
    let recorder =
        Recorder::new(p.dir, csv, policy_log, trace.clone(), info).with_pace(pace, p.start_step);
    let settings = StepSettings {
        mode: cfg.mode.clone(),
        seed: cfg.seed,
        start_step: p.start_step,
        total: p.total,
        config_version: p.config_version,
        config_path: p.config_path,
        checkpoint_every,
        sound: cfg.sound,
        reconnect: cfg.reconnect,
        health: cfg.health,
        agent: cfg.agent,
    };
    let mut machine = StepMachine::new(p.task, p.agent, settings);
    if external {
        machine = machine.with_external_policy();
    }
    machine = machine.with_lead(lead);
    tracing::info!(
        "observation lead: {}",
        match lead {
            Lead::Fixed => "fixed (slowest of the last 16 observations, +1 ms at most)",
            Lead::Adaptive =>
                "adaptive (slowest of the last 32, + a quarter of their spread + the most a recent one outlasted its lead, +25 ms at most)",
            Lead::AdaptiveWarmUp =>
                "adaptive with warm-up (slowest of the last 32, + a quarter of their spread, more while fewer than 32 were measured, + the most a recent one outlasted its lead, +25 ms at most)",
        }
    );
    // One feed of edits: a recording's, made again at their steps, or the watched file's.
    let mut config_feed: Option<Box<dyn ConfigFeed>> = match recorded.clone() {
        Some(r) => Some(Box::new(r)),
        None => watcher.map(|w| Box::new(w) as Box<dyn ConfigFeed>),
    };
    // An edit made while the run was stopped goes in before the first step: the file's, found
    // against the checkpoint, or the one a recording made there (a replay of a resume).
    let stopped_edit = match p.edit {
        Some(text) => Some(text),
        None if recorded.is_some() => config_feed
            .as_mut()
            .and_then(|f| f.edit_before(p.start_step)),
        None => None,
    };
    if let Some(text) = stopped_edit {
        machine.apply_edit_made_while_stopped(text);
    }
    let mut driver = Driver::new(DriverParts {
        machine,
        brick,
        connector,
        port,
        clock,
        trace,
        config_feed,
        recorded,
        controls,
        plan_request: PlanRequest {
            mode: cfg.pipeline,
            drops_back_to_back: cfg.sim.drops_back_to_back(),
            sim_bluetooth: cfg.sim.imitates_bluetooth(),
        },
        hooks,
        recorder,
        console,
        observers,
    });
    let battery = driver.set_up()?;
    if let Some(seat) = seat {
        return super::shared::run_seated(driver, &seat, battery, started_utc, wall);
    }
    driver.run();
    driver.finish(battery, started_utc, wall)
}
