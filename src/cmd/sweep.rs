//! `nxt-learn sweep`: the simulation study over (alpha, gamma) cells, on an offline model or
//! (`--port sim`) with full learning runs on the virtual brick, and `nxt-learn sweep merge` to
//! join shards. Turns options into a [`SweepSpec`], runs [`nxt_learn::sweep::run`] or
//! [`nxt_learn::sweep::sim::run`] with a progress bar, writes the directory and prints a summary.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};

use nxt_learn::learn::Arithmetic;
use nxt_learn::model::{ModelKind, ModelReward, OfflineModel};
use nxt_learn::sweep::{self, output, Shard, SweepResult, SweepSpec};
use nxt_learn::task::Task;

/// Options of `nxt-learn sweep`.
///
/// Runs EXPERIMENTS learning processes of STEPS steps for every (alpha, gamma) pair on an
/// offline model and records when the optimal policy was learned (thesis §3.4.3). Example, the
/// thesis's frequentist study in a few seconds:
///
///   nxt-learn sweep --task wander1 --model frequentist --experiments 40 --out sweep-freq
///
/// With --port sim every learning process is a full learning run on the virtual brick, on
/// every core, and the cells also get success, steps to learn, the learned policy's greedy
/// reward and the reward while learning (as `nxt-learn bench learning` measures them):
///
///   nxt-learn sweep --port sim --task wander3 --experiments 20 --steps 15000 --out w3
///
/// Writes DIR/sweep.csv, DIR/sweep.json and heatmaps DIR/heatmap-*.svg.
#[derive(Debug, clap::Args)]
#[command(
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    after_help = "Examples:\n  nxt-learn sweep --out sweep-freq                  # thesis Figs 3.11/3.12 (frequentist model)\n  nxt-learn sweep --model conceptual --out sweep-c  # Figs 3.9/3.10\n  nxt-learn sweep --arithmetic fixed:10000 --experiments 1000 --alphas 0.02 --gammas 0.9 --out t35\n  nxt-learn sweep --shard 1/2 --out s1 && nxt-learn sweep --shard 2/2 --out s2 && nxt-learn sweep merge s1 s2 --out all\n  nxt-learn sweep --port sim --task wander3 --experiments 20 --steps 15000 --out w3   # on the virtual brick\n\nWrites DIR/sweep.csv, DIR/sweep.json and DIR/heatmap-{step-learned,q-estimator,success}.svg;\nwith --port sim DIR/heatmap-{step-learned,success,greedy-reward,learning-reward}.svg (step\nlearned and success only for a task with an optimal set). Threads: RAYON_NUM_THREADS (default: every core)."
)]
pub struct Args {
    /// `merge` joins shard directories.
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// Options of a sweep run.
    #[command(flatten)]
    pub run: RunArgs,
}

/// Sweep subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum SweepCommand {
    /// Join the outputs of `--shard i/n` runs into one directory (same result as one run).
    Merge(MergeArgs),
}

/// Options of a sweep run.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Task to learn (name or path). On a model it needs an [optimal] set; on the brick
    /// (--port sim) success and steps to learn are measured where it has one.
    #[arg(long, default_value = "wander1")]
    pub task: String,
    /// Offline model: `frequentist` (thesis counts), `conceptual` (appendix B.2), or a counts
    /// JSON file from `nxt-learn collect` / `nxt-learn model from-trace`.
    #[arg(long, default_value = "frequentist", conflicts_with = "port")]
    pub model: String,
    /// Run every learning process on the virtual brick instead of a model: `sim` (the task's
    /// world) or `sim:WORLD`. Each is a full learning run at --speed max.
    #[arg(long, value_name = "PORT")]
    pub port: Option<nxt_learn::link::LinkSelector>,
    /// --port sim: the timing the sim link imitates (none, usb, bluetooth, bluetooth+40ms).
    #[arg(long, default_value = "none", value_name = "MODEL", requires = "port")]
    pub link_model: nxt_learn::sim::link_model::LinkModelKind,
    /// --port sim: steps of each greedy evaluation of a learned policy, per evaluation seed
    /// (three seeds; `bench learning` uses twenty); 0: no greedy reward.
    #[arg(long, default_value_t = 1000, value_name = "N", requires = "port")]
    pub eval_steps: u64,
    /// Learning rates to try (thesis eq. 3.1).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.01,0.02,0.05,0.1,0.2,0.4"
    )]
    pub alphas: Vec<f64>,
    /// Discount rates to try (thesis eq. 3.2).
    #[arg(long, value_delimiter = ',', default_value = "0,0.2,0.4,0.6,0.8,0.9")]
    pub gammas: Vec<f64>,
    /// Learning processes per cell (the thesis used 40).
    #[arg(long, default_value_t = 40)]
    pub experiments: u32,
    /// Steps per learning process (default: the task's, 2000 for wander1).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Master seed; each experiment's seed derives from (seed, cell, experiment).
    #[arg(long, default_value_t = 2013)]
    pub seed: u64,
    /// `f64`, or `fixed:FP` to emulate the brick's fixed point (e.g. fixed:10000); offline
    /// models only (on the brick the task file's `arithmetic` is used).
    #[arg(long, conflicts_with = "port")]
    pub arithmetic: Option<Arithmetic>,
    /// Run only shard i of n (1-based, e.g. 2/4); join with `nxt-learn sweep merge`. On a
    /// model a shard is every n-th cell; on the brick every n-th (cell, experiment).
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Output directory (created if missing).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Print the result as JSON on stdout (and no progress bar).
    #[arg(long)]
    pub json: bool,
}

/// Options of `nxt-learn sweep merge`.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// Shard output directories (each with a sweep.json).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output directory for the merged result.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the merged result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Run `nxt-learn sweep`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Some(SweepCommand::Merge(m)) => merge(m),
        None => run_sweep(args.run),
    }
}

fn check_grid(name: &str, values: &[f64], lo: f64, hi_open: bool) -> anyhow::Result<()> {
    if values.is_empty() {
        bail!("--{name} needs at least one value");
    }
    for v in values {
        let ok = *v >= lo && if hi_open { *v < 1.0 } else { *v <= 1.0 };
        if !ok {
            let range = if hi_open { "[0, 1)" } else { "[0, 1]" };
            bail!("--{name} value {v} is outside {range}");
        }
    }
    Ok(())
}

fn run_sweep(a: RunArgs) -> anyhow::Result<ExitCode> {
    let out = a.out.clone().context("--out DIR is required")?;
    check_grid("alphas", &a.alphas, 0.0, false)?;
    check_grid("gammas", &a.gammas, 0.0, true)?;
    if a.experiments == 0 {
        bail!("--experiments must be at least 1");
    }
    if a.steps == Some(0) {
        bail!("--steps must be at least 1 (the thesis uses 2000)");
    }
    let task = Task::load(&a.task).with_context(|| format!("cannot load task {:?}", a.task))?;
    if let Some(port) = a.port.clone() {
        return run_sim(a, &task, port, &out);
    }
    let Some(optimal) = task.optimal() else {
        bail!(
            "task {} has no [optimal] policy set, so there is no step learned to measure on a model; use wander1, add an [optimal] table to the task file, or sweep on the virtual brick (--port sim), which measures the learned policy's greedy reward",
            task.name()
        );
    };
    let kind: ModelKind = a.model.parse().unwrap_or(ModelKind::Frequentist);
    let model =
        OfflineModel::load(&kind).with_context(|| format!("cannot load model {:?}", a.model))?;
    // The task's own offline reward (Fig 3.4 for wander-1), so counts of other tasks work too.
    let model = model.with_reward(ModelReward::for_task(&task));
    if (model.n_states(), model.n_actions()) != (task.n_states(), task.n_actions()) {
        bail!(
            "model {} has {} states x {} actions but task {} has {} x {}; pick a model recorded for this task",
            a.model,
            model.n_states(),
            model.n_actions(),
            task.name(),
            task.n_states(),
            task.n_actions()
        );
    }
    let spec = SweepSpec {
        task: task.name().to_string(),
        model: kind.to_string(),
        alphas: a.alphas,
        gammas: a.gammas,
        experiments: a.experiments,
        steps: a.steps.unwrap_or(task.default_steps()),
        seed: a.seed,
        arithmetic: a.arithmetic.unwrap_or(task.learning().arithmetic),
        base: task.learning().clone(),
    };
    let cells = spec
        .cells()
        .iter()
        .filter(|(c, _, _)| a.shard.is_none_or(|s| s.has(*c)))
        .count();
    let bar = nxt_learn::progress::bar(
        cells as u64 * u64::from(spec.experiments),
        a.json,
        "experiments",
    );
    let started = std::time::Instant::now();
    let result = sweep::run(&spec, &model, optimal, a.shard, &|| bar.inc(1));
    bar.finish_and_clear();
    tracing::info!(cells, elapsed = ?started.elapsed(), "sweep done");
    finish(&result, &out, a.json)
}

/// `sweep --port sim`: the same grid, each experiment a learning run on the virtual brick.
fn run_sim(
    a: RunArgs,
    task: &Task,
    port: nxt_learn::link::LinkSelector,
    out: &std::path::Path,
) -> anyhow::Result<ExitCode> {
    let nxt_learn::link::LinkSelector::Sim { world } = port else {
        bail!("sweep --port {port}: a sweep runs on the virtual brick (--port sim or sim:WORLD) or on an offline model (--model); a real brick would take days");
    };
    let world = world.unwrap_or_else(|| task.default_world().to_string());
    // Checked here once, not by every learning run, so a typo is one clear message.
    nxt_learn::sim::world::Arena::load(&world)
        .with_context(|| format!("cannot load world {world:?} of --port sim:{world}"))?;
    let sim = sweep::sim::SimSettings {
        world,
        link: a.link_model.to_string(),
        eval_steps: a.eval_steps,
        optimal: task.optimal().is_some(),
    };
    let spec = SweepSpec {
        task: task.name().to_string(),
        model: "virtual brick".to_string(),
        alphas: a.alphas,
        gammas: a.gammas,
        experiments: a.experiments,
        steps: a.steps.unwrap_or(task.default_steps()),
        seed: a.seed,
        arithmetic: task.learning().arithmetic,
        base: task.learning().clone(),
    };
    let runs = sweep::sim::job_count(&spec, a.shard);
    let bar = nxt_learn::progress::bar(runs as u64, a.json, "learning runs");
    use crate::bench::sim::{cpu_since, cpu_time, Who};
    let started = std::time::Instant::now();
    let cpu0 = cpu_time(Who::Myself);
    let result = sweep::sim::run(&spec, &a.task, &sim, a.link_model, a.shard, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let steps = runs as f64 * spec.steps as f64;
    // Wall and CPU time are not in the files: a shard's files must not depend on the machine.
    // On a shared machine the wall time says more about the others; the CPU time less so.
    let rate = steps / secs.max(1e-9);
    let threads = rayon::current_num_threads();
    let cpu = cpu_since(Who::Myself, cpu0).map_or(String::new(), |c| {
        let c = c.as_secs_f64();
        format!(", {c:.1} CPU s, {:.0} per CPU s", steps / c.max(1e-9))
    });
    let line = format!(
        "{runs} learning runs, {steps:.0} learning steps in {secs:.1} s: {rate:.0} steps/s on {threads} threads{cpu} (greedy evaluations included in the time)"
    );
    if a.json {
        eprintln!("{line}");
    } else {
        outln!("{line}")?;
    }
    finish(&result, out, a.json)
}

fn finish(result: &SweepResult, out: &std::path::Path, json: bool) -> anyhow::Result<ExitCode> {
    let files = output::write_dir(result, out)
        .with_context(|| format!("cannot write the sweep to {}", out.display()))?;
    let mut w = std::io::stdout().lock();
    if json {
        writeln!(w, "{}", serde_json::to_string_pretty(result)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    let s = &result.spec;
    if let Some(sim) = &result.sim {
        writeln!(
            w,
            "sweep of {} on the virtual brick ({}, link {}): {} cells x {} experiments x {} steps, seed {}",
            s.task, sim.world, sim.link, result.cells.len(), s.experiments, s.steps, s.seed
        )?;
        if !sim.optimal {
            return finish_by_reward(result, files, w);
        }
    } else {
        writeln!(
            w,
            "sweep of {} on the {} model: {} cells x {} experiments x {} steps, {}, seed {}",
            s.task,
            s.model,
            result.cells.len(),
            s.experiments,
            s.steps,
            s.arithmetic,
            s.seed
        )?;
    }
    writeln!(
        w,
        "best cells (lowest mean step learned, failures counted as {} steps):",
        s.steps
    )?;
    for c in result.best_cells(3) {
        writeln!(
            w,
            "  alpha {:<5} gamma {:<4} success {}/{}  mean {}  (thesis-style mean {:.0})",
            c.alpha,
            c.gamma,
            c.successes,
            c.experiments,
            c.mean_step.map_or("-".into(), |m| format!(
                "{m:.0} ± {:.0}",
                c.sem_step.unwrap_or(0.0)
            )),
            c.mean_step_thesis
        )?;
    }
    wrote(result, files, w)
}

/// The summary's end: what is missing, what was written.
fn wrote(result: &SweepResult, files: Vec<PathBuf>, mut w: impl Write) -> anyhow::Result<ExitCode> {
    let missing = result.missing_cells();
    if !missing.is_empty() {
        writeln!(
            w,
            "{} of {} cells not in this result (a shard; join with `nxt-learn sweep merge`)",
            missing.len(),
            result.spec.cells().len()
        )?;
    }
    for f in files {
        writeln!(w, "wrote {}", f.display())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The best cells of a brick sweep of a task without an optimal set: by greedy reward.
fn finish_by_reward(
    result: &SweepResult,
    files: Vec<PathBuf>,
    mut w: impl Write,
) -> anyhow::Result<ExitCode> {
    writeln!(
        w,
        "best cells (highest mean greedy reward per step of the learned policy; the task has no optimal set):"
    )?;
    let r = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.3}"));
    for c in result.best_cells(3) {
        writeln!(
            w,
            "  alpha {:<5} gamma {:<4} greedy reward {} (lowest run {})  while learning {}  ({} runs)",
            c.alpha,
            c.gamma,
            r(c.greedy_reward_mean),
            r(c.greedy_reward_min),
            r(c.learning_reward_mean),
            c.experiments
        )?;
    }
    wrote(result, files, w)
}

fn merge(m: MergeArgs) -> anyhow::Result<ExitCode> {
    let mut parts = Vec::new();
    for d in &m.dirs {
        parts.push(
            output::read_dir(d).with_context(|| format!("cannot read shard {}", d.display()))?,
        );
    }
    let merged = sweep::merge(parts).context("cannot merge the shards")?;
    let missing = merged.missing_cells();
    if !missing.is_empty() {
        eprintln!(
            "warning: {} cells missing (cell indices {:?}); run the missing shards and merge again",
            missing.len(),
            missing
        );
    }
    finish(&merged, &m.out, m.json)
}
