//! `nxt-learn sweep`: the offline simulation study over (alpha, gamma) cells, and
//! `nxt-learn sweep merge` to join shards. Turns options into a [`SweepSpec`], runs
//! [`crate::sweep::run`] with a progress bar, writes the directory and prints a summary.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};

use crate::learn::Arithmetic;
use crate::model::{ModelKind, ModelReward, OfflineModel};
use crate::sweep::{self, output, Shard, SweepResult, SweepSpec};
use crate::task::Task;

/// Options of `nxt-learn sweep`.
///
/// Runs EXPERIMENTS learning processes of STEPS steps for every (alpha, gamma) pair on an
/// offline model and records when the optimal policy was learned (thesis §3.4.3). Example, the
/// thesis's frequentist study in a few seconds:
///
///   nxt-learn sweep --task wander1 --model frequentist --experiments 40 --out sweep-freq
///
/// Writes DIR/sweep.csv, DIR/sweep.json and heatmaps DIR/heatmap-*.svg.
#[derive(Debug, clap::Args)]
#[command(
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    after_help = "Examples:\n  nxt-learn sweep --out sweep-freq                  # thesis Figs 3.11/3.12 (frequentist model)\n  nxt-learn sweep --model conceptual --out sweep-c  # Figs 3.9/3.10\n  nxt-learn sweep --arithmetic fixed:10000 --experiments 1000 --alphas 0.02 --gammas 0.9 --out t35\n  nxt-learn sweep --shard 1/2 --out s1 && nxt-learn sweep --shard 2/2 --out s2 && nxt-learn sweep merge s1 s2 --out all\n\nWrites DIR/sweep.csv, DIR/sweep.json and DIR/heatmap-{step-learned,q-estimator,success}.svg."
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
    /// Task whose optimal set and exploration are used (name or path; needs an [optimal] set).
    #[arg(long, default_value = "wander1")]
    pub task: String,
    /// Offline model: `frequentist` (thesis counts), `conceptual` (appendix B.2), or a counts
    /// JSON file from `nxt-learn collect` / `nxt-learn model from-trace`.
    #[arg(long, default_value = "frequentist")]
    pub model: String,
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
    /// `f64`, or `fixed:FP` to emulate the brick's fixed point (e.g. fixed:10000).
    #[arg(long)]
    pub arithmetic: Option<Arithmetic>,
    /// Run only shard i of n (1-based, e.g. 2/4); join with `nxt-learn sweep merge`.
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
    let out = a.out.context("--out DIR is required")?;
    check_grid("alphas", &a.alphas, 0.0, false)?;
    check_grid("gammas", &a.gammas, 0.0, true)?;
    if a.experiments == 0 {
        bail!("--experiments must be at least 1");
    }
    if a.steps == Some(0) {
        bail!("--steps must be at least 1 (the thesis uses 2000)");
    }
    let task = Task::load(&a.task).with_context(|| format!("cannot load task {:?}", a.task))?;
    let Some(optimal) = task.optimal() else {
        bail!(
            "task {} has no [optimal] policy set, so there is no step learned to measure; use wander1 (or add an [optimal] table to the task file)",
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
    let bar = crate::progress::bar(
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

fn finish(result: &SweepResult, out: &std::path::Path, json: bool) -> anyhow::Result<ExitCode> {
    let files = output::write_dir(result, out)
        .with_context(|| format!("cannot write the sweep to {}", out.display()))?;
    let mut w = std::io::stdout().lock();
    if json {
        writeln!(w, "{}", serde_json::to_string_pretty(result)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    let s = &result.spec;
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
    let missing = result.missing_cells();
    if !missing.is_empty() {
        writeln!(
            w,
            "{} of {} cells not in this result (a shard; join with `nxt-learn sweep merge`)",
            missing.len(),
            s.cells().len()
        )?;
    }
    for f in files {
        writeln!(w, "wrote {}", f.display())?;
    }
    Ok(ExitCode::SUCCESS)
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
