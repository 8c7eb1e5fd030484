//! A fleet: several bricks learning at once from one process, each with its own run loop and
//! 250 ms schedule (a thread per brick), alone or sharing one agent.
//!
//! Each brick's run is a normal run directory inside the fleet directory
//! (`runs/<stamp>-<task>-fleet/<brick name>/`), so everything that reads a run (report,
//! replay, relearn, `--resume`) reads a brick. `fleet.json` names the bricks, their ports and
//! seeds and how they share; `summary.json` (written at the end) says how each brick ended.
//!
//! With [`Share::None`] the runs are independent: brick i is seeded with seed + i (its
//! agent's exploration and its virtual world). With [`Share::Experience`] they learn into and
//! act from one agent, seeded with the fleet's seed ([`crate::run::shared`] says how the turns
//! at it are ordered). Either way each brick keeps its own safety: a lost link, a low battery
//! or stuck wheels end that brick's run (saved, resumable) and the others go on.
//! [`resume`] continues every brick that did not finish; [`replay`] replays every brick of a
//! fleet directory (a shared fleet on virtual clocks with the same turns, so every `q.json`
//! comes out byte for byte). `sessions.jsonl` ([`sessions`]) records which bricks each
//! session (the start, each resume) ran and the agent it continued from, which orders a
//! resumed shared fleet's turns for replay and relearn.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::Serialize;

use crate::link::LinkSelector;
use crate::run::checkpoint::Checkpoint;
use crate::run::outputs::RunFiles;
use crate::run::shared::SharedAgent;
use crate::run::{self, Hooks, RunConfig, RunError, RunSummary, Speed, StatusMode};
use crate::sim::link_model::Fault;
use nxt_core::learn::Agent;
use nxt_core::task::Task;

pub(crate) mod keys;
pub mod relearn;
pub(crate) use crate::run::fleet_sessions as sessions;
pub(crate) mod status;

pub use crate::run::fleet_file::{
    is_fleet_dir, FleetBrick, FleetFile, FleetFileError, Share, FLEET_FILE, FORMAT,
};

impl FleetFile {
    fn write(&self, dir: &Path) -> anyhow::Result<()> {
        write_json(&dir.join(FLEET_FILE), self)
    }
}

/// What a fleet is started with besides the run config every brick starts from.
#[derive(Debug, Clone, Default)]
pub struct FleetOptions {
    /// The bricks' ports, in index order.
    pub ports: Vec<LinkSelector>,
    /// How they share.
    pub share: Share,
    /// Sim faults for one brick only: (0-based brick index, fault), besides the config's
    /// faults every brick gets.
    pub brick_faults: Vec<(usize, Fault)>,
    /// Serve a dashboard for each brick, from this address on (a port other than 0 counts up
    /// by brick), and the fleet's page on the port after the last brick's.
    pub dashboard: Option<SocketAddr>,
}

/// How one brick's run went.
#[derive(Debug)]
pub struct BrickOutcome {
    /// The brick.
    pub brick: FleetBrick,
    /// Its run directory.
    pub dir: PathBuf,
    /// Its summary, or why it has none.
    pub result: Result<RunSummary, RunError>,
}

/// How a fleet went.
#[derive(Debug)]
pub struct FleetOutcome {
    /// The fleet directory.
    pub dir: PathBuf,
    /// Each brick that ran, in index order.
    pub bricks: Vec<BrickOutcome>,
    /// The agent the bricks shared, as it ended (`None`: they shared none). Its
    /// convergence counts the updates of all bricks together.
    pub shared: Option<Agent>,
}

/// A name for each port, unique in the fleet and safe as a directory name: `sim`, `sim-2`,
/// `usb-0016530AB1C2`, `bt-rfcomm1`.
pub fn brick_names(ports: &[LinkSelector]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for p in ports {
        let base = match p {
            LinkSelector::Usb { serial: None } => "usb".to_string(),
            LinkSelector::Usb { serial: Some(s) } => format!("usb-{s}"),
            LinkSelector::Bluetooth { path } => format!(
                "bt-{}",
                path.file_name().map_or_else(
                    || path.display().to_string(),
                    |f| f.to_string_lossy().into()
                )
            ),
            LinkSelector::Sim { world: None } => "sim".to_string(),
            LinkSelector::Sim { world: Some(w) } => format!(
                "sim-{}",
                Path::new(w)
                    .file_stem()
                    .map_or_else(|| w.clone(), |f| f.to_string_lossy().into())
            ),
            LinkSelector::Replay { file } => format!(
                "replay-{}",
                file.file_name()
                    .map_or_else(|| "run".into(), |f| f.to_string_lossy().into_owned())
            ),
        };
        let base: String = base
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        let name = if names.contains(&base) {
            (2..)
                .map(|n| format!("{base}-{n}"))
                .find(|n| !names.contains(n))
                .unwrap_or(base)
        } else {
            base
        };
        names.push(name);
    }
    names
}

/// The task a run config names (`--config` or the task's name or path).
fn load_task(cfg: &RunConfig) -> anyhow::Result<Task> {
    let src = match &cfg.config {
        Some(p) => nxt_common::configs::read_path(p),
        None => nxt_common::configs::find(nxt_common::configs::ConfigKind::Top, &cfg.task),
    }
    .with_context(|| format!("cannot load task {}", cfg.task))?;
    Task::from_source(&src).with_context(|| format!("cannot load task {}", cfg.task))
}

/// A new fleet directory for `task`: `runs/<stamp>-<task>-fleet` (numbered when taken).
fn default_dir(task: &str) -> PathBuf {
    let base = run::outputs::RunDir::default_path(task);
    let name = base
        .file_name()
        .map_or_else(|| task.to_string(), |n| n.to_string_lossy().into_owned());
    let dir = base.with_file_name(format!("{name}-fleet"));
    if !dir.exists() {
        return dir;
    }
    (2..)
        .map(|n| base.with_file_name(format!("{name}-fleet-{n}")))
        .find(|p| !p.exists())
        .unwrap_or(dir)
}

/// The agent a fleet shares: as a brick's run would make it, seeded with the fleet's seed.
fn shared_agent(
    task: &Task,
    agent: Option<nxt_core::learn::AgentKind>,
    seed: u64,
) -> anyhow::Result<Agent> {
    let task = task.clone().with_agent(agent)?;
    let mut a = Agent::new(task.n_states(), task.n_actions(), task.learning(), seed);
    a.set_optimal(task.optimal().cloned());
    Ok(a)
}

/// A brick's run config: `base` with the brick's port, seed and directory; no status line
/// and no keyboard of its own (the fleet owns the terminal).
fn brick_config(base: &RunConfig, port: LinkSelector, seed: u64, dir: PathBuf) -> RunConfig {
    let mut cfg = base.clone();
    cfg.port = port;
    cfg.seed = seed;
    cfg.run_dir = Some(dir);
    cfg.status = StatusMode::Quiet;
    cfg.controls = false;
    cfg.seat = None;
    cfg
}

/// Start a fleet: every port of `opts` learns the task of `base` at once; `base.run_dir`
/// is the fleet directory (default `runs/<stamp>-<task>-fleet`).
pub fn learn(base: RunConfig, opts: &FleetOptions) -> anyhow::Result<FleetOutcome> {
    if opts.ports.is_empty() {
        anyhow::bail!("a fleet needs at least one --port");
    }
    if let Some(p) = opts
        .ports
        .iter()
        .find(|p| matches!(p, LinkSelector::Replay { .. }))
    {
        anyhow::bail!(
            "--port {p} cannot be one brick of a fleet: replay a whole fleet with --port replay:FLEET_DIR"
        );
    }
    if let Some((i, _)) = opts
        .brick_faults
        .iter()
        .find(|(i, _)| *i >= opts.ports.len())
    {
        anyhow::bail!(
            "--brick-fault names brick {} but the fleet has {} bricks",
            i + 1,
            opts.ports.len()
        );
    }
    let task = load_task(&base)?;
    let dir = base
        .run_dir
        .clone()
        .unwrap_or_else(|| default_dir(task.name()));
    if is_fleet_dir(&dir) {
        anyhow::bail!(
            "{} already holds a fleet: continue it with --resume {0}, or pick another --run-dir",
            dir.display()
        );
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let names = brick_names(&opts.ports);
    let bricks: Vec<FleetBrick> = names
        .iter()
        .zip(&opts.ports)
        .enumerate()
        .map(|(i, (name, port))| FleetBrick {
            name: name.clone(),
            port: port.to_string(),
            // Each brick its own world and noise, shared or not: bricks that all saw the
            // same world would bring a shared agent the same experience four times.
            seed: base.seed.wrapping_add(i as u64),
        })
        .collect();
    let ordered = base.speed == Speed::Max;
    let file = FleetFile {
        format: FORMAT,
        nxt_learn: crate::trace::VERSION.to_string(),
        task: task.name().to_string(),
        seed: base.seed,
        share: opts.share,
        ordered,
        bricks: bricks.clone(),
    };
    file.write(&dir)?;
    sessions::append(&dir, &[], sessions::first_session(&file))?;
    let shared = match opts.share {
        Share::None => None,
        Share::Experience => Some(SharedAgent::new(
            shared_agent(&task, base.agent, base.seed)?,
            bricks.len(),
            ordered,
        )),
    };
    let mut configs: Vec<RunConfig> = bricks
        .iter()
        .zip(&opts.ports)
        .enumerate()
        .map(|(i, (b, port))| {
            let mut cfg = brick_config(&base, port.clone(), b.seed, dir.join(&b.name));
            cfg.sim.faults.extend(
                opts.brick_faults
                    .iter()
                    .filter(|(n, _)| *n == i)
                    .map(|(_, f)| f.clone()),
            );
            cfg.seat = shared.as_ref().map(|s| s.seat(i));
            cfg
        })
        .collect();
    let attached = attach(&dir, &bricks, base.controls, opts.dashboard, &mut configs)?;
    let (line, progress) = status_line(&base, &bricks);
    let results = run_all(configs, |i, cfg| {
        run::learn_observed(cfg, Hooks::default(), observers(&progress, i))
    });
    drop(line);
    attached.finish();
    finish(dir, &file, bricks, results, shared.as_deref())
}

/// What steers a fleet while it runs: its keys, each brick's dashboard and the fleet page.
struct Attached {
    keys: Option<keys::FleetKeys>,
    dashboards: Vec<crate::dashboard::Dashboard>,
    page: Option<crate::dashboard::Dashboard>,
}

impl Attached {
    /// The pages show how the runs ended before their servers go; the terminal leaves raw
    /// mode before the fleet reports.
    fn finish(self) {
        drop(self.keys);
        for d in self.dashboards {
            d.finish();
        }
        if let Some(p) = self.page {
            p.finish();
        }
    }
}

/// With the keyboard (`base.controls`) or `dashboard`: a control queue per brick, fed by the
/// fleet's keys and by the brick's own dashboard; with `dashboard`, also the page of the whole
/// fleet ([`crate::dashboard::fleet`]).
fn attach(
    dir: &Path,
    bricks: &[FleetBrick],
    keyboard: bool,
    dashboard: Option<SocketAddr>,
    configs: &mut [RunConfig],
) -> anyhow::Result<Attached> {
    let mut a = Attached {
        keys: None,
        dashboards: Vec::new(),
        page: None,
    };
    if !keyboard && dashboard.is_none() {
        return Ok(a);
    }
    let mut queues = Vec::new();
    for (i, (b, cfg)) in bricks.iter().zip(configs.iter_mut()).enumerate() {
        // Each brick its own channel, whatever the config it was cloned from had.
        cfg.control_channel = None;
        let tx = cfg.control_sender();
        if let Some(mut addr) = dashboard {
            if addr.port() != 0 {
                let port = u16::try_from(usize::from(addr.port()) + i).map_err(|_| {
                    anyhow::anyhow!("--dashboard {addr}: no port left for brick {}", b.name)
                })?;
                addr.set_port(port);
            }
            let d = crate::dashboard::Dashboard::start(crate::dashboard::Options {
                run_dir: dir.join(&b.name),
                addr,
                controls: Some(tx.clone()),
                table: Default::default(),
            })?;
            eprintln!("dashboard {}: {}", b.name, d.url());
            a.dashboards.push(d);
        }
        queues.push(tx);
    }
    if let Some(mut addr) = dashboard {
        // The fleet page on the port after the last brick's (any free one for port 0).
        if addr.port() != 0 {
            let port = u16::try_from(usize::from(addr.port()) + bricks.len()).map_err(|_| {
                anyhow::anyhow!("--dashboard {addr}: no port left for the fleet page")
            })?;
            addr.set_port(port);
        }
        let p = crate::dashboard::Dashboard::fleet(crate::dashboard::fleet::FleetPageOptions {
            dir: dir.to_path_buf(),
            addr,
        })?;
        eprintln!("dashboard of the fleet: {}", p.url());
        a.page = Some(p);
    }
    if keyboard {
        a.keys = keys::FleetKeys::start(bricks.iter().map(|b| b.name.clone()).collect(), queues);
    }
    Ok(a)
}

/// The fleet's status line, when the base config asks for one and stderr is a terminal.
fn status_line(
    base: &RunConfig,
    bricks: &[FleetBrick],
) -> (Option<status::StatusLine>, Vec<status::Progress>) {
    use std::io::IsTerminal;
    if base.status != StatusMode::Line || !std::io::stderr().is_terminal() {
        return (None, Vec::new());
    }
    let progress: Vec<status::Progress> = bricks.iter().map(|_| Default::default()).collect();
    let shown = bricks
        .iter()
        .map(|b| b.name.clone())
        .zip(progress.iter().cloned())
        .collect();
    (Some(status::StatusLine::start(shown)), progress)
}

/// Brick `i`'s subscriber to the status line, if there is one.
fn observers(progress: &[status::Progress], i: usize) -> run::Observers<'static> {
    progress
        .get(i)
        .map(|p| Box::new(p.clone()) as Box<dyn run::RunObserver>)
        .into_iter()
        .collect()
}

/// Run each config on its own thread (`go` is `learn`, `resume` or a replay); a seat's run
/// always leaves its seat, so the others are never held up by a brick that failed.
fn run_all<F>(configs: Vec<RunConfig>, go: F) -> Vec<Result<RunSummary, RunError>>
where
    F: Fn(usize, RunConfig) -> Result<RunSummary, RunError> + Sync,
{
    std::thread::scope(|scope| {
        let handles: Vec<_> = configs
            .into_iter()
            .enumerate()
            .map(|(i, cfg)| {
                let go = &go;
                scope.spawn(move || {
                    let seat = cfg.seat.clone();
                    let r = go(i, cfg);
                    if let Some(s) = seat {
                        s.shared().leave(s.index());
                    }
                    r
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(RunError::Usage(
                        "the brick's run panicked (a bug); its run directory keeps what was saved"
                            .into(),
                    ))
                })
            })
            .collect()
    })
}

/// Write the fleet's `summary.json` and hand back the outcome.
fn finish(
    dir: PathBuf,
    file: &FleetFile,
    bricks: Vec<FleetBrick>,
    results: Vec<Result<RunSummary, RunError>>,
    shared: Option<&SharedAgent>,
) -> anyhow::Result<FleetOutcome> {
    let outcome = FleetOutcome {
        shared: shared.map(SharedAgent::agent),
        bricks: bricks
            .into_iter()
            .zip(results)
            .map(|(brick, result)| BrickOutcome {
                dir: dir.join(&brick.name),
                brick,
                result,
            })
            .collect(),
        dir,
    };
    write_json(
        &RunFiles(&outcome.dir).summary(),
        &summary_json(file, &outcome),
    )?;
    Ok(outcome)
}

/// The fleet's `summary.json`: the fleet, then every brick's own `summary.json` (or the
/// error that left it without one), also of the bricks this call did not run (a resume).
fn summary_json(file: &FleetFile, o: &FleetOutcome) -> serde_json::Value {
    let mut completed = 0;
    let bricks: Vec<serde_json::Value> = file
        .bricks
        .iter()
        .map(|b| {
            let mut v = serde_json::json!({
                "name": b.name,
                "port": b.port,
                "dir": b.name,
            });
            let failed = o
                .bricks
                .iter()
                .find(|r| r.brick.name == b.name)
                .and_then(|r| r.result.as_ref().err());
            let own = std::fs::read_to_string(RunFiles(&o.dir.join(&b.name)).summary())
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
            match (failed, own) {
                (Some(e), _) => v["error"] = serde_json::Value::String(crate::run::error_chain(e)),
                (None, Some(s)) => {
                    if s["exit"]["reason"] == "completed" {
                        completed += 1;
                    }
                    v["summary"] = s;
                }
                (None, None) => v["error"] = "no summary.json".into(),
            }
            v
        })
        .collect();
    let mut v = serde_json::json!({
        "task": file.task,
        "seed": file.seed,
        "share": file.share,
        "bricks_completed": completed,
        "bricks": bricks,
    });
    if let Some(a) = &o.shared {
        // step_learned counts the shared agent's updates, all bricks together.
        let c = a.convergence();
        v["shared_agent"] = serde_json::json!({
            "steps": c.steps,
            "policy": a.policy(),
            "optimal": c.step_learned.is_some(),
            "step_learned": c.step_learned,
        });
    }
    v
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text + "\n").with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// Continue every brick of the fleet in `dir` that did not finish, each from its checkpoint
/// and on the port it used. `base` supplies speed, outputs and links as for one `--resume`.
/// A shared fleet continues from the newest agent any brick saved.
pub fn resume(
    dir: &Path,
    base: RunConfig,
    dashboard: Option<SocketAddr>,
) -> anyhow::Result<FleetOutcome> {
    let file = FleetFile::read(dir)?;
    let mut todo = Vec::new();
    let mut starts = Vec::new();
    let mut newest: Option<(Agent, String)> = None;
    for b in &file.bricks {
        let bdir = dir.join(&b.name);
        let cp: Checkpoint<Agent> = Checkpoint::load(&bdir)
            .with_context(|| format!("cannot resume brick {} ({})", b.name, bdir.display()))?;
        if file.share == Share::Experience
            && newest
                .as_ref()
                .is_none_or(|(a, _)| cp.agent.steps() > a.steps())
        {
            newest = Some((cp.agent.clone(), b.name.clone()));
        }
        let more = base.steps.is_some_and(|s| s > cp.step);
        if !cp.finished || more {
            todo.push(b.clone());
            starts.push(cp.step);
        }
    }
    if todo.is_empty() {
        anyhow::bail!(
            "every brick of {} already finished; pass --steps N to continue them further",
            dir.display()
        );
    }
    // Written before any brick runs: a session cut short is still on record, so the turns
    // of every segment it left can be placed.
    if let Some(earlier) = sessions::before_resume(dir, &file)? {
        let next = sessions::Session {
            session: 0,
            ordered: base.speed == Speed::Max,
            agent_steps: newest.as_ref().map_or(0, |(a, _)| a.steps()),
            agent_from: newest.as_ref().map(|(_, name)| name.clone()),
            bricks: todo
                .iter()
                .zip(&starts)
                .map(|(b, &start)| sessions::SessionBrick {
                    name: b.name.clone(),
                    start,
                    trace: crate::trace::segment_name(start),
                })
                .collect(),
        };
        sessions::append(dir, &earlier, next)?;
    }
    let newest = newest.map(|(a, _)| a);
    let shared = match (file.share, newest) {
        (Share::Experience, Some(a)) => {
            Some(SharedAgent::new(a, todo.len(), base.speed == Speed::Max))
        }
        _ => None,
    };
    let mut configs: Vec<RunConfig> = todo
        .iter()
        .enumerate()
        .map(|(i, b)| -> anyhow::Result<RunConfig> {
            let port: LinkSelector = b
                .port
                .parse()
                .with_context(|| format!("fleet.json names a bad port for brick {}", b.name))?;
            let mut cfg = brick_config(&base, port, b.seed, dir.join(&b.name));
            cfg.run_dir = None;
            cfg.seat = shared.as_ref().map(|s| s.seat(i));
            Ok(cfg)
        })
        .collect::<anyhow::Result<_>>()?;
    let attached = attach(dir, &todo, base.controls, dashboard, &mut configs)?;
    let (line, progress) = status_line(&base, &todo);
    let results = run_all(configs, |i, cfg| {
        let d = dir.join(&todo[i].name);
        run::resume_observed(&d, cfg, Hooks::default(), observers(&progress, i))
    });
    drop(line);
    attached.finish();
    finish(dir.to_path_buf(), &file, todo, results, shared.as_deref())
}

/// Replay every brick of the fleet directory `from` into a new fleet directory
/// (`base.run_dir`, default `runs/<stamp>-<task>-fleet`). A shared fleet that ran on virtual
/// clocks takes its turns in the same order again, so every brick's `q.json` is reproduced.
pub fn replay(from: &Path, base: RunConfig) -> anyhow::Result<FleetOutcome> {
    let file = FleetFile::read(from)?;
    let plans: Vec<run::replay::ReplayPlan> = file
        .bricks
        .iter()
        .map(|b| {
            run::replay::ReplayPlan::read(&from.join(&b.name))
                .with_context(|| format!("cannot replay brick {}", b.name))
        })
        .collect::<anyhow::Result<_>>()?;
    let shared = if file.share == Share::Experience {
        if base.speed != Speed::Max {
            anyhow::bail!(
                "{} shared one agent: replay it at --speed max (its turns are taken again in the recorded order)",
                from.display()
            );
        }
        let first = &plans[0];
        let src = nxt_common::configs::ConfigSource {
            origin: format!("the header of {}", first.path.display()),
            path: None,
            text: first.config.clone(),
        };
        let task = Task::from_source(&src)?;
        let agent = shared_agent(&task, first.agent, file.seed)?;
        if file.ordered {
            Some(SharedAgent::new(agent, plans.len(), true))
        } else {
            // Arrival order: the turns as the bricks' traces numbered them.
            let script = plans
                .iter()
                .map(|p| recorded_turns(&p.segments[0].file))
                .collect::<anyhow::Result<_>>()?;
            Some(SharedAgent::scripted(agent, script))
        }
    } else {
        None
    };
    let dir = base
        .run_dir
        .clone()
        .unwrap_or_else(|| default_dir(&file.task));
    if is_fleet_dir(&dir) {
        anyhow::bail!(
            "{} already holds a fleet: pick another --run-dir",
            dir.display()
        );
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let bricks: Vec<FleetBrick> = file
        .bricks
        .iter()
        .map(|b| FleetBrick {
            name: b.name.clone(),
            port: format!("replay:{}", from.join(&b.name).display()),
            seed: b.seed,
        })
        .collect();
    let out = FleetFile {
        bricks: bricks.clone(),
        nxt_learn: crate::trace::VERSION.to_string(),
        ..file.clone()
    };
    out.write(&dir)?;
    if let Some(first) = shared
        .as_ref()
        .filter(|_| plans.iter().any(|p| p.segments.len() > 1))
    {
        let first = std::sync::Arc::clone(first);
        return replay_sessions(from, &file, &plans, base, &dir, &out, bricks, first);
    }
    // Bricks that learned alone replay their segments one after another, as the sessions
    // the source recorded ran them.
    let record = if plans.iter().any(|p| p.segments.len() > 1) {
        sessions::read(from)?
    } else {
        Some(vec![sessions::first_session(&out)])
    };
    let mut written: Vec<sessions::Session> = Vec::new();
    for s in record.into_iter().flatten() {
        written.push(sessions::append(&dir, &written, s)?);
    }
    let configs: Vec<RunConfig> = bricks
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let port = LinkSelector::Replay {
                file: from.join(&b.name),
            };
            let mut cfg = brick_config(&base, port, b.seed, dir.join(&b.name));
            cfg.seat = shared.as_ref().map(|s| s.seat(i));
            cfg
        })
        .collect();
    let results = run_all(configs, |i, cfg| {
        run::replay::replay(&plans[i], cfg, plans[i].recorded_steps())
    });
    finish(dir, &out, bricks, results, shared.as_deref())
}

/// The replay of a shared fleet that was resumed: session by session as `sessions.jsonl`
/// records them, each brick's segment of a session replayed to the end the recording gives
/// it (its planned steps, or the recorded link loss that stopped it; the first segment as a
/// new run, a later one as a resume of the replay's own run directory), and each later
/// session from the agent its recorded brick saved in the replay, so the agent goes through
/// the same checkpoint round trips as the live one. A brick that ended a session by a link
/// loss replays it with the live run's `--reconnect-tries`, which the recording does not
/// hold.
#[allow(clippy::too_many_arguments)]
fn replay_sessions(
    from: &Path,
    file: &FleetFile,
    plans: &[run::replay::ReplayPlan],
    base: RunConfig,
    dir: &Path,
    out: &FleetFile,
    bricks: Vec<FleetBrick>,
    first_agent: std::sync::Arc<SharedAgent>,
) -> anyhow::Result<FleetOutcome> {
    let record = sessions::read(from)?.with_context(|| {
        format!(
            "{} was resumed, but its {} is missing: the turns across a resume cannot be put in order",
            from.display(),
            sessions::SESSIONS_FILE
        )
    })?;
    // Each brick's (segment index, step it stops at) for every session it ran in.
    let mut legs: Vec<Vec<(usize, usize, u64)>> = vec![Vec::new(); record.len()];
    for (bi, (b, plan)) in file.bricks.iter().zip(plans).enumerate() {
        for (si, seg) in plan.segments.iter().enumerate() {
            let name = seg
                .file
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let session = record
                .iter()
                .position(|s| {
                    s.bricks
                        .iter()
                        .any(|sb| sb.name == b.name && sb.trace == name)
                })
                .with_context(|| {
                    format!(
                        "{} was recorded in no session of {}: the record is cut short",
                        seg.file.display(),
                        from.join(sessions::SESSIONS_FILE).display()
                    )
                })?;
            let stop = plan.segments.get(si + 1).map_or(seg.end, |next| next.start);
            if stop < seg.end {
                // Its steps after the checkpoint taught the shared agent in that session, yet
                // a replay stops the brick where it resumed.
                anyhow::bail!(
                    "{} recorded steps {stop} to {} after the checkpoint its resume continued from; a shared fleet's replay cannot repeat those (relearn reproduces its q.json: nxt-learn relearn --trace {})",
                    seg.file.display(),
                    seg.end,
                    from.display()
                );
            }
            // Run to the end the segment was planned for, so the recording ends it as it
            // ended live (its last step, or a link lost after the agent's last turn).
            let planned = crate::trace::read_trace(&seg.file)
                .ok()
                .and_then(|t| t.header.steps)
                .unwrap_or(stop)
                .max(stop);
            legs[session].push((bi, si, planned));
        }
    }
    let mut results: Vec<Option<Result<RunSummary, RunError>>> =
        (0..bricks.len()).map(|_| None).collect();
    let mut done: Vec<sessions::Session> = Vec::new();
    for (s, legs) in record.iter().zip(&legs) {
        let shared = if s.session == 1 {
            std::sync::Arc::clone(&first_agent)
        } else {
            let name = s.agent_from.as_deref().unwrap_or_default();
            let agent = Checkpoint::<Agent>::load(&dir.join(name))
                .with_context(|| {
                    format!("session {}: cannot load brick {name}'s agent", s.session)
                })?
                .agent;
            if agent.steps() != s.agent_steps {
                anyhow::bail!(
                    "session {} continued from brick {name}'s agent of {} updates, but the replay's has {}: the replay parted from the recording",
                    s.session,
                    s.agent_steps,
                    agent.steps()
                );
            }
            if s.ordered {
                SharedAgent::new(agent, legs.len(), true)
            } else {
                let script = legs
                    .iter()
                    .map(|&(bi, si, _)| recorded_turns(&plans[bi].segments[si].file))
                    .collect::<anyhow::Result<_>>()?;
                SharedAgent::scripted(agent, script)
            }
        };
        if s.session > 1
            && legs
                .iter()
                .any(|&(bi, si, _)| si == 0 || bi >= bricks.len())
        {
            anyhow::bail!(
                "session {} of {} names a brick's first segment: the record is damaged",
                s.session,
                from.display()
            );
        }
        let configs: Vec<RunConfig> = legs
            .iter()
            .enumerate()
            .map(|(i, &(bi, si, stop))| {
                let b = &bricks[bi];
                let seg = &plans[bi].segments[si];
                let port = LinkSelector::Replay {
                    file: seg.file.clone(),
                };
                let mut cfg = brick_config(&base, port, b.seed, dir.join(&b.name));
                if si > 0 {
                    cfg.run_dir = None;
                    cfg.steps = Some(stop);
                    cfg.lead = Some(seg.lead);
                    cfg.watch = run::Watch::Off;
                }
                cfg.seat = Some(shared.seat(i));
                cfg
            })
            .collect();
        let this = sessions::Session {
            bricks: legs
                .iter()
                .map(|&(bi, si, _)| sessions::SessionBrick {
                    name: bricks[bi].name.clone(),
                    start: plans[bi].segments[si].start,
                    trace: crate::trace::segment_name(plans[bi].segments[si].start),
                })
                .collect(),
            ..s.clone()
        };
        done.push(sessions::append(dir, &done, this)?);
        let got = run_all(configs, |i, cfg| {
            let (bi, si, stop) = legs[i];
            if si == 0 {
                // The first segment alone: a plan of the whole brick stops it where its next
                // segment resumed, before a link loss that ended the session is replayed.
                let first = run::replay::ReplayPlan::read(&plans[bi].segments[0].file)?;
                run::replay::replay(&first, cfg, stop)
            } else {
                run::resume_observed(
                    &dir.join(&bricks[bi].name),
                    cfg,
                    Hooks::default(),
                    Vec::new(),
                )
            }
        });
        for (&(bi, _, _), r) in legs.iter().zip(got) {
            results[bi] = Some(r);
        }
    }
    let results = results
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err(RunError::Usage("the brick ran in no session".into()))))
        .collect();
    // The agent as the last session left it, for the fleet's summary.
    let last = bricks
        .iter()
        .filter_map(|b| Checkpoint::<Agent>::load(&dir.join(&b.name)).ok())
        .map(|cp| cp.agent)
        .max_by_key(Agent::steps);
    let shared = last.map(|a| SharedAgent::new(a, 0, true));
    finish(dir.to_path_buf(), out, bricks, results, shared.as_deref())
}

/// The numbers of the agent-changing turns a brick of a shared fleet took, from the
/// `shared` events of its trace (`agent step N, turn T`).
fn recorded_turns(trace: &Path) -> anyhow::Result<Vec<u64>> {
    let t = crate::trace::read_trace(trace)?;
    Ok(t.records
        .iter()
        .filter_map(|r| match r {
            crate::trace::Record::Event(e) if e.kind == crate::trace::TraceEvent::Shared => {
                crate::trace::shared_turn(&e.detail)
            }
            _ => None,
        })
        .collect())
}

/// A thread of the fleet's terminal (its keys, its status line) that runs until it sees its
/// stop flag; stopping (or dropping) raises the flag and waits for it. A thread that cannot
/// be started leaves the fleet without that part, which then runs as if stopped.
#[derive(Debug)]
struct Worker {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Worker {
    /// Run `f` with the stop flag on a thread named `name`.
    fn spawn(
        name: &str,
        f: impl FnOnce(std::sync::Arc<std::sync::atomic::AtomicBool>) + Send + 'static,
    ) -> Self {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = std::sync::Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || f(flag))
            .ok();
        Self { stop, thread }
    }

    fn stop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brick_names_are_unique_and_safe() {
        let ports: Vec<LinkSelector> = [
            "usb:00165301ABCD",
            "bt:/dev/rfcomm1",
            "sim",
            "sim",
            "sim:scenario-b",
            "usb",
        ]
        .iter()
        .map(|p| p.parse().unwrap_or_else(|e| panic!("{e}")))
        .collect();
        assert_eq!(
            brick_names(&ports),
            [
                "usb-00165301ABCD",
                "bt-rfcomm1",
                "sim",
                "sim-2",
                "sim-scenario-b",
                "usb"
            ]
        );
    }
}
