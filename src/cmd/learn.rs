//! `nxt-learn learn`: learn on a (real or virtual) robot in real time; the default command.
//!
//! Turns the flags into a [`nxt_learn::run::RunConfig`] and calls [`nxt_learn::run::learn`] (or
//! [`nxt_learn::run::resume`]); prints where the run went and how it ended. The option groups here
//! ([`DriveArgs`]) are reused by `exploit`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;

use super::ranges;
use nxt_learn::link::LinkSelector;
use nxt_learn::run::{
    self, ExitReason, Hooks, Reconnect, RunConfig, RunSummary, Speed, StatusMode, Watch,
};
use nxt_learn::sim::link_model::{Fault, LinkModelKind};

/// `--speed` as the command line spells it; the library's [`Speed`] knows nothing of clap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SpeedArg {
    /// Wall-clock time: one step every 250 ms.
    #[default]
    Realtime,
    /// Simulated time as fast as the machine goes (sim and replay links only).
    Max,
}

impl From<SpeedArg> for Speed {
    fn from(s: SpeedArg) -> Self {
        match s {
            SpeedArg::Realtime => Speed::Realtime,
            SpeedArg::Max => Speed::Max,
        }
    }
}

/// Which brick, and how to talk to it.
#[derive(Debug, Clone, clap::Args)]
pub struct LinkArgs {
    /// The brick: usb, usb:SERIAL, bt:PATH (or a device path such as /dev/rfcomm0, COM5),
    /// sim (the virtual brick in the task's default world), sim:WORLD, replay:FILE.
    /// Default: sim (with --resume: the port the run used). Repeat it to learn with several
    /// bricks at once (a fleet; see --share).
    #[arg(long, value_name = "PORT", action = clap::ArgAction::Append)]
    pub port: Vec<LinkSelector>,
    /// How fast time runs: realtime (one step every 250 ms) or max (simulated time as fast as
    /// the machine goes; sim and replay only).
    #[arg(long, value_enum, default_value = "realtime")]
    pub speed: SpeedArg,
    /// Timing the sim link imitates: none, usb or bluetooth (sim only), optionally with an
    /// extra one-way delay: bluetooth+40ms.
    #[arg(long, default_value = "none", value_name = "MODEL")]
    pub link_model: LinkModelKind,
    /// Inject a fault on the sim link (repeatable): drop-reply@N, delay@N:MS, corrupt@N:BYTE
    /// (exchange N of the run, reply-required telegrams only), disconnect@MS (once per run,
    /// MS after the first link opened; disconnect@MS/every: after every reopen too),
    /// stall@MS (MS after a link opened the robot's wheels are held: powered motors, still
    /// tachos), drop-back-to-back (the brick loses replies sent back to back), battery-drain
    /// (the virtual battery drains with use; without it, it never runs flat).
    #[arg(long = "fault", value_name = "FAULT", value_parser = ranges::fault)]
    pub faults: Vec<Fault>,
    /// Observation plan: auto (pipelined on a brick whose `nxt-learn doctor` pipelining
    /// probe passed, and on the sim with Bluetooth timing; three round trips otherwise), on,
    /// or off. The choice and its reason go into summary.json ("plan") and the trace (a
    /// "plan" event).
    #[arg(long, value_enum, default_value = "auto", value_name = "MODE")]
    pub pipeline: nxt_learn::pipeline::PipelineMode,
    /// Reconnection attempts when the link is lost (0 = stop at once; the run is saved; 0 … 16).
    #[arg(long, default_value_t = 3, value_name = "N", value_parser = clap::value_parser!(u32).range(0..=ranges::RECONNECT_TRIES_MAX))]
    pub reconnect_tries: u32,
    /// Wait before the first reconnection attempt, doubled after each failure (e.g. 500ms, 2s;
    /// 0s … 1m).
    #[arg(long, default_value = "500ms", value_parser = ranges::backoff, value_name = "DURATION")]
    pub reconnect_backoff: Duration,
    /// How long to wait for a reply from the brick (e.g. 1s; 10ms … 1m).
    #[arg(long, default_value = "1s", value_parser = ranges::timeout, value_name = "DURATION")]
    pub timeout: Duration,
}

/// When the robot's health stops a run (battery and wheels; see "Health" in docs/guide.md).
#[derive(Debug, Clone, clap::Args)]
pub struct HealthArgs {
    /// Stop the run (motors off, saved, resumable) when the battery reads under MV twice in a
    /// row while driving (once at set-up, motors still). The battery is read every 60 s of run
    /// time; under 6500 mV it warns. 0 = never stop for the battery (0 … 9000).
    #[arg(long, default_value_t = nxt_learn::run::BATTERY_FLOOR_MV, value_name = "MV", value_parser = clap::value_parser!(u16).range(0..=ranges::BATTERY_FLOOR_MV_MAX))]
    pub battery_floor_mv: u16,
    /// Stop the run (motors off, saved, resumable) after N steps in a row in which the wheels
    /// were given power but did not turn (under 5°); steps with both powers 0 do not count.
    /// 0 = never (0 … 100000).
    #[arg(long, default_value_t = nxt_learn::run::STUCK_STEPS, value_name = "N", value_parser = clap::value_parser!(u32).range(0..=ranges::STUCK_STEPS_MAX))]
    pub stuck_steps: u32,
}

/// What every command that drives a brick takes: the link, the brick's health checks and
/// the run's outputs (`learn` and `exploit`).
#[derive(Debug, Clone, clap::Args)]
pub struct DriveArgs {
    /// The link.
    #[command(flatten)]
    pub link: LinkArgs,
    /// Battery and stuck-wheel checks.
    #[command(flatten)]
    pub health: HealthArgs,
    /// Outputs.
    #[command(flatten)]
    pub out: OutputArgs,
}

/// Where results go and what is shown while running.
#[derive(Debug, Clone, clap::Args)]
pub struct OutputArgs {
    /// Output directory (default: runs/<UTC timestamp>-<task>/).
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// No live status line.
    #[arg(long, conflicts_with = "json")]
    pub quiet: bool,
    /// One JSON object per step on stdout (see --json-every) and a final summary object.
    #[arg(long)]
    pub json: bool,
    /// With --json, print only every K-th step (at least 1).
    #[arg(long, default_value_t = 1, value_name = "K", value_parser = ranges::positive)]
    pub json_every: u64,
    /// Do not write trace.jsonl (the recording that replay and relearn read).
    #[arg(long)]
    pub no_record: bool,
    /// Ignore the keyboard (space/e/s/q); Ctrl-C still stops and saves.
    #[arg(long)]
    pub no_keys: bool,
    /// Serve a live dashboard of the run in the browser, on ADDR (default 127.0.0.1:0, a free
    /// loopback port); its address with the access token is printed on stderr. Any address
    /// other than loopback lets everyone on that network watch.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = nxt_learn::dashboard::DEFAULT_ADDR, conflicts_with = "no_record")]
    pub dashboard: Option<std::net::SocketAddr>,
}

impl OutputArgs {
    fn status(&self) -> StatusMode {
        if self.json {
            StatusMode::Json {
                every: self.json_every.max(1),
            }
        } else if self.quiet {
            StatusMode::Quiet
        } else {
            StatusMode::Line
        }
    }
}

/// Options of `nxt-learn learn` (also accepted without the subcommand).
///
/// Keys while running on a terminal: space pause/resume (motors off), e exploit-only on/off,
/// s save and stop, q or Ctrl-C stop. Edits to the config file are applied at the next step
/// boundary (a broken edit is rejected and the run goes on). The run directory gets
/// config.toml (and config.vN.toml per edit), q.json, steps.csv, policy.csv, trace.jsonl,
/// datalog.m, checkpoint.json and summary.json.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Task name (wander1, wander2, wander3) or path of a task TOML [default: wander1; a
    /// replay: the recording's].
    #[arg(long, value_name = "NAME|PATH")]
    pub task: Option<String>,
    /// Task config file to load and watch for live tuning (default: configs/<task>.toml).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Steps to run (default: the task's, e.g. 2000 for wander1; a replay: the steps
    /// recorded; 1 … 100000000).
    #[arg(long, value_name = "N", value_parser = ranges::steps())]
    pub steps: Option<u64>,
    /// Seed for the agent's exploration and the virtual world [default: 1; a replay: the
    /// recording's].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// The learner, overriding the task file's `[learning] agent`: thesis (Q-learning with
    /// the task's α and ε, as the thesis ran it) or model-based (counts and mean rewards,
    /// planned on after every step, exploring what it knows least; see "Which agent" in
    /// docs/guide.md).
    /// A resumed run keeps the agent it was learned by; a replay, the recording's.
    #[arg(long, value_name = "AGENT")]
    pub agent: Option<nxt_learn::learn::AgentKind>,
    /// Continue the run saved in RUN_DIR from its checkpoint.json.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["task", "config", "seed", "run_dir"])]
    pub resume: Option<PathBuf>,
    /// Beep on policy changes and when the optimal policy is reached.
    #[arg(long)]
    pub sound: bool,
    /// Write checkpoint.json every N steps (0: only at exit). By default after every step, so
    /// a killed run loses at most the step in progress (`nxt-learn bench realtime` measures
    /// the cost); at --speed max on the sim or a replay, whose lost steps a resume simulates
    /// again, every 250 steps or every second, whichever comes first. Always at exit.
    #[arg(long, value_name = "N")]
    pub checkpoint_every: Option<u64>,
    /// The brick, its checks and the outputs.
    #[command(flatten)]
    pub drive: DriveArgs,
    /// Several bricks at once.
    #[command(flatten)]
    pub fleet: super::fleet_args::FleetArgs,
}

/// `--task` when none is given (and no recording says).
const DEFAULT_TASK: &str = "wander1";
/// `--seed` when none is given (and no recording says).
const DEFAULT_SEED: u64 = 1;

/// Build the run configuration the flags describe (no I/O).
pub fn run_config(args: &Args) -> RunConfig {
    let task = args
        .task
        .clone()
        .unwrap_or_else(|| DEFAULT_TASK.to_string());
    let mut cfg = RunConfig::new(task, LinkSelector::Sim { world: None });
    cfg.config = args.config.clone();
    cfg.steps = args.steps;
    cfg.seed = args.seed.unwrap_or(DEFAULT_SEED);
    cfg.agent = args.agent;
    cfg.sound = args.sound;
    cfg.checkpoint_every = args.checkpoint_every.unwrap_or(1);
    cfg.checkpoint_by_link = args.checkpoint_every.is_none();
    apply_link(&mut cfg, &args.drive.link);
    apply_health(&mut cfg, &args.drive.health);
    apply_output(&mut cfg, &args.drive.out);
    cfg.watch = if args.drive.link.speed == SpeedArg::Max {
        Watch::Poll
    } else {
        Watch::Notify
    };
    cfg
}

/// Copy the link flags into a run config.
pub fn apply_link(cfg: &mut RunConfig, link: &LinkArgs) {
    if let Some(p) = link.port.first() {
        cfg.port = p.clone();
    }
    cfg.speed = link.speed.into();
    cfg.sim.link_model = link.link_model;
    cfg.sim.faults = link.faults.clone();
    cfg.reconnect = Reconnect {
        tries: link.reconnect_tries,
        backoff: link.reconnect_backoff,
    };
    cfg.timeout = link.timeout;
    cfg.pipeline = link.pipeline;
}

/// Copy the health flags into a run config.
pub fn apply_health(cfg: &mut RunConfig, h: &HealthArgs) {
    cfg.health.battery_floor_mv = h.battery_floor_mv;
    cfg.health.stuck_steps = h.stuck_steps;
}

/// Copy the output flags into a run config.
pub fn apply_output(cfg: &mut RunConfig, out: &OutputArgs) {
    cfg.run_dir = out.run_dir.clone();
    cfg.status = out.status();
    cfg.record = !out.no_record;
    cfg.controls = !out.no_keys;
}

/// A run's `--dashboard`: the page, and what feeds it.
pub struct RunDashboard {
    /// The page; [`nxt_learn::dashboard::Dashboard::finish`] it once the run is over.
    pub page: nxt_learn::dashboard::Dashboard,
    /// A live page's subscriber, for the run's observers; `None` when the page follows files.
    pub observer: Option<nxt_learn::dashboard::LiveObserver>,
}

impl RunDashboard {
    /// The run's extra subscribers: the live page's, if any.
    pub fn observers(&mut self) -> run::Observers<'static> {
        self.observer
            .take()
            .map(|o| Box::new(o) as Box<dyn run::RunObserver>)
            .into_iter()
            .collect()
    }
}

/// The page's buttons wired into the loop's controls.
fn dashboard_controls(
    cfg: &mut RunConfig,
) -> std::sync::mpsc::Sender<nxt_learn::run::controls::Control> {
    cfg.control_sender()
}

/// With `--dashboard`: serve the run live, fed by the run's own events, with the page's
/// buttons wired into the loop's controls. The server lives as long as the returned page.
pub fn start_dashboard(
    out: &OutputArgs,
    cfg: &mut RunConfig,
    table: nxt_learn::dashboard::TableSource,
) -> anyhow::Result<Option<RunDashboard>> {
    let Some(addr) = out.dashboard else {
        return Ok(None);
    };
    let controls = Some(dashboard_controls(cfg));
    let (page, observer) =
        nxt_learn::dashboard::Dashboard::live(nxt_learn::dashboard::LiveOptions {
            addr,
            controls,
            table,
            port: &cfg.port,
            agent: cfg.agent,
        })?;
    eprintln!("dashboard: {}", page.url());
    Ok(Some(RunDashboard {
        page,
        observer: Some(observer),
    }))
}

/// With `--dashboard` on a replay: serve the run directory `dir` from its files (a replay
/// runs one leg per recorded segment, and the files join them), with the buttons wired in.
fn follow_dashboard(
    out: &OutputArgs,
    cfg: &mut RunConfig,
    dir: PathBuf,
) -> anyhow::Result<Option<RunDashboard>> {
    let Some(addr) = out.dashboard else {
        return Ok(None);
    };
    let controls = Some(dashboard_controls(cfg));
    let page = nxt_learn::dashboard::Dashboard::start(nxt_learn::dashboard::Options {
        run_dir: dir,
        addr,
        controls,
        table: Default::default(),
    })?;
    eprintln!("dashboard: {}", page.url());
    Ok(Some(RunDashboard {
        page,
        observer: None,
    }))
}

/// The run directory a new run will use, fixed now so the dashboard can follow it.
fn new_run_dir(cfg: &mut RunConfig) -> anyhow::Result<PathBuf> {
    if let Some(d) = &cfg.run_dir {
        return Ok(d.clone());
    }
    let src = match &cfg.config {
        Some(p) => nxt_learn::configs::read_path(p),
        None => nxt_learn::configs::find(nxt_learn::configs::ConfigKind::Top, &cfg.task),
    }
    .with_context(|| format!("cannot load task {}", cfg.task))?;
    let task = nxt_learn::task::Task::from_source(&src)
        .with_context(|| format!("cannot load task {}", cfg.task))?;
    let d = run::outputs::RunDir::default_path(task.name());
    cfg.run_dir = Some(d.clone());
    Ok(d)
}

/// `--task` and `--config` together must name the same task: the config file is what runs,
/// so a `--task` that says otherwise would be ignored without a word. A name or file that does
/// not load is left to the run to report.
fn check_task_and_config(args: &Args) -> anyhow::Result<()> {
    let (Some(task), Some(config)) = (&args.task, &args.config) else {
        return Ok(());
    };
    if matches!(
        args.drive.link.port.first(),
        Some(LinkSelector::Replay { .. })
    ) {
        return Ok(());
    }
    let named = nxt_learn::task::Task::load(task).map(|t| t.name().to_string());
    let file = nxt_learn::configs::read_path(config)
        .ok()
        .and_then(|src| nxt_learn::task::Task::from_source(&src).ok());
    if let (Ok(named), Some(file)) = (named, file) {
        if named != file.name() {
            anyhow::bail!(
                "--task {task} and --config {} disagree: the file is task {}; leave out --task to run it, or give the config of {named}",
                config.display(),
                file.name()
            );
        }
    }
    Ok(())
}

/// Run `nxt-learn learn` with one brick (a fleet goes to [`super::learn_or_fleet`]).
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    check_task_and_config(&args)?;
    let mut cfg = run_config(&args);
    let json = args.drive.out.json;
    if let Some(dir) = &args.resume {
        if args.drive.link.port.is_empty() {
            // Before the page starts: it shows the port the run continues on.
            cfg.port = run::checkpoint_port(dir)
                .with_context(|| format!("cannot resume {}", dir.display()))?;
        }
    }
    let replaying = args.resume.is_none() && matches!(cfg.port, LinkSelector::Replay { .. });
    let mut dashboard = if replaying && args.drive.out.dashboard.is_some() {
        let dir = new_run_dir(&mut cfg)?;
        follow_dashboard(&args.drive.out, &mut cfg, dir)?
    } else {
        start_dashboard(&args.drive.out, &mut cfg, Default::default())?
    };
    let observers = dashboard
        .as_mut()
        .map(RunDashboard::observers)
        .unwrap_or_default();
    let result = match &args.resume {
        Some(dir) => run::resume_observed(dir, cfg, Hooks::default(), observers)
            .with_context(|| format!("cannot resume {}", dir.display())),
        None => {
            let port = cfg.port.to_string();
            if let LinkSelector::Replay { file } = &cfg.port {
                let file = file.clone();
                replay(&args, cfg, &file).with_context(|| format!("replaying {port}"))
            } else {
                run::learn_observed(cfg, Hooks::default(), observers)
                    .with_context(|| format!("learning {} on {port}", cfg_task(&args)))
            }
        }
    };
    // The page shows how the run ended before the server goes.
    if let Some(d) = dashboard {
        d.page.finish();
    }
    Ok(report_end(&result?, json))
}

fn cfg_task(args: &Args) -> &str {
    args.task.as_deref().unwrap_or(DEFAULT_TASK)
}

/// `--port replay:RUN`: the recording says what to run; flags that say otherwise are errors.
fn replay(args: &Args, cfg: RunConfig, path: &std::path::Path) -> anyhow::Result<RunSummary> {
    let plan = run::replay::ReplayPlan::read(path)?;
    check_replay_flags(args, &plan)?;
    let recorded = plan.recorded_steps();
    if let Some(planned) = plan.planned_steps.filter(|&p| p > recorded) {
        eprintln!(
            "{} holds {recorded} of the {planned} steps its run was planned for (stopped or killed before the end): replaying {recorded}",
            path.display()
        );
    }
    let steps = args.steps.unwrap_or(recorded);
    Ok(run::replay::replay(&plan, cfg, steps)?)
}

/// A flag given with a replay must say what the recording says.
fn check_replay_flags(args: &Args, plan: &run::replay::ReplayPlan) -> anyhow::Result<()> {
    let from = plan.path.display();
    if let Some(task) = args.task.as_deref().filter(|t| *t != plan.task) {
        anyhow::bail!(
            "--task {task} disagrees with the recording: {from} was recorded with task {}; leave --task out to replay it",
            plan.task
        );
    }
    if let Some(seed) = args.seed.filter(|s| *s != plan.seed) {
        anyhow::bail!(
            "--seed {seed} disagrees with the recording: {from} was recorded with seed {}; leave --seed out to replay it",
            plan.seed
        );
    }
    if let Some(agent) = args.agent.filter(|a| Some(*a) != plan.agent) {
        let recorded = plan.agent.map_or_else(
            || "the agent its config names".to_string(),
            |a| a.to_string(),
        );
        anyhow::bail!(
            "--agent {agent} disagrees with the recording: {from} was learned by {recorded}; leave --agent out to replay it"
        );
    }
    if let Some(path) = &args.config {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read --config {}", path.display()))?;
        if text != plan.config {
            anyhow::bail!(
                "--config {} differs from the config {from} was recorded with (the text in its header); leave --config out: a replay runs the recorded config and its recorded edits",
                path.display()
            );
        }
    }
    Ok(())
}

/// Tell the person how the run ended; the exit code follows from it.
/// What an end line says of the policy: " (optimal)" and ", learned at step N" where known.
pub(crate) fn policy_words(s: &RunSummary) -> (&'static str, String) {
    let optimal = match s.optimal {
        Some(true) => " (optimal)",
        Some(false) => " (not optimal)",
        None => "",
    };
    let learned = s
        .step_learned
        .map(|n| format!(", learned at step {n}"))
        .unwrap_or_default();
    (optimal, learned)
}

pub fn report_end(s: &RunSummary, json: bool) -> ExitCode {
    let dir = s.run_dir.display();
    let (optimal, learned) = policy_words(s);
    if !json {
        eprintln!(
            "{} steps of {}: policy [{}]{optimal}{learned}; avg reward {:.3}; {} overruns; saved in {dir}",
            s.steps, s.task, s.policy_thesis, s.avg_reward, s.timing.overruns
        );
    }
    let error = match &s.exit {
        ExitReason::Completed => return ExitCode::SUCCESS,
        ExitReason::Stopped | ExitReason::SaveAndStop => {
            if !json {
                eprintln!(
                    "stopped at step {}; continue with: nxt-learn --resume {dir}",
                    s.steps
                );
            }
            return ExitCode::SUCCESS;
        }
        ExitReason::OutputFailed(why) => format!(
            "cannot write the run's files at step {}: {why}\nthe motors are off and everything written so far is kept in {dir}; once there is room again, continue with: nxt-learn --resume {dir}",
            s.steps
        ),
        ExitReason::BrickFailed(why) if why.starts_with("replay ended") => {
            format!("at step {}: {why}", s.steps)
        }
        ExitReason::BrickFailed(why) if s.port.starts_with("replay:") => format!(
            "the replay stopped at step {}: {why}\n{}",
            s.steps,
            replay_hint(&s.port, s.steps)
        ),
        ExitReason::BrickFailed(why) => format!(
            "the brick failed at step {}: {why}\n{}",
            s.steps,
            resume_hint(&dir, &s.port)
        ),
        ExitReason::LinkLost(why) => format!(
            "link lost at step {}: {why}\n{}",
            s.steps,
            resume_hint(&dir, &s.port)
        ),
        ExitReason::BatteryLow(why) => format!(
            "battery low at step {}: {why}; the motors are off\n{}",
            s.steps,
            fix_then_resume(
                "charge or swap the batteries (or pass --battery-floor-mv 0 to run on regardless)",
                &dir,
                &s.port
            )
        ),
        ExitReason::Stuck(why) => format!(
            "robot stuck at step {}: {why}; the motors are off\n{}",
            s.steps,
            fix_then_resume(
                "free the robot (wheels, gears, motor cables)",
                &dir,
                &s.port
            )
        ),
    };
    // Every other end is a failure, said whatever the output format.
    eprintln!("error: {error}");
    ExitCode::from(2)
}

/// What to do after a run the robot's health stopped: `fix`, then resume (a replay only
/// repeats the recording, so it gets the replay advice).
fn fix_then_resume(fix: &str, dir: &dyn std::fmt::Display, port: &str) -> String {
    if port.starts_with("replay:") {
        return resume_hint(dir, port);
    }
    format!("the run is saved; {fix}, then continue with: nxt-learn --resume {dir} --port {port}")
}

/// Why a replay parted from its recording at `step`: a pause the recording holds at or
/// before it (the live run sent motor-off and keep-alive telegrams while paused, which a
/// replay does not send again), else the general causes.
fn replay_hint(port: &str, step: u64) -> String {
    let file = port.trim_start_matches("replay:");
    let paused = nxt_learn::trace::read_trace(std::path::Path::new(file))
        .ok()
        .and_then(|t| {
            t.records
                .iter()
                .filter_map(|r| match r {
                    nxt_learn::trace::Record::Event(e)
                        if e.kind == nxt_learn::trace::TraceEvent::Pause && e.step <= step =>
                    {
                        Some(e.step)
                    }
                    _ => None,
                })
                .next_back()
        });
    match paused {
        Some(p) => format!(
            "the recording was paused at step {p}, and a replay does not repeat a pause (it is wall time, and the paused run's telegrams differ); the replay is saved, and --steps {p} replays the part before the pause"
        ),
        None => resume_hint(&"", port),
    }
}

/// What to do after a failed run. A replay that diverged or ended will fail the same way
/// again, so resuming it is no advice.
fn resume_hint(dir: &dyn std::fmt::Display, port: &str) -> String {
    if port.starts_with("replay:") {
        "the replay is saved; it stops where the program and the recording part: a recording \
         made by another nxt-learn version, or a pause in the recorded run (pauses are wall \
         time, which a replay does not repeat)"
            .to_string()
    } else {
        format!("the run is saved; continue with: nxt-learn --resume {dir} --port {port}")
    }
}
