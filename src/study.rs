//! How well each agent learns, over many seeds: the measure behind `nxt-learn bench learning`
//! and the simulated sweep.
//!
//! Every (task and world, link model, agent) is run for every seed: a full learning run on the
//! virtual brick at `--speed max`, in-process and in parallel, with no trace and a checkpoint
//! only at the end. Then the greedy policy it learned is run, without learning, on the same
//! world and link. A row reports:
//! - **success**: runs whose final greedy policy is in the task's optimal set, with the 95 %
//!   Wilson interval of the rate;
//! - **steps to learn**: the step from which the greedy policy stayed optimal (a run that
//!   never learned counts as its length), median and p90;
//! - **greedy reward**: the learned policy's mean reward per step as a fraction of the best
//!   policy's on the same world and link (see [`Reference`] for how the best is found).
//!
//! Each policy is scored by the same evaluation: its mean reward per step over
//! `eval_episodes` greedy episodes of `eval_steps` steps, each from its own seed
//! ([`eval_seeds`]; the seeds move the world's noise), averaged.
//! A policy is evaluated once per (task, world, link) however many runs learned it.
//!
//! Each row of another agent than the first is also compared with the first agent's row of
//! the same task, world and link seed by seed ([`Paired`]): which seeds only one of them
//! learned, which learned sooner, and the mean difference in greedy reward with its standard
//! error.
//!
//! A row may also be a fleet ([`Spec::bricks`]): that many virtual bricks learning at once
//! into one shared agent ([`crate::fleet`], `--share experience`), each for the row's steps.
//! Its greedy policy is the shared agent's, and its steps to learn are counted per brick: the
//! shared agent's updates when it learned, over the number of bricks.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Context;
use rayon::prelude::*;
use serde::Serialize;

use crate::fleet::{FleetOptions, Share};
use crate::link::LinkSelector;
use crate::run::{self, ExitReason, Hooks, Mode, RunConfig, Speed, StatusMode, Watch};
use crate::sim::link_model::LinkModelKind;
use nxt_common::configs::{self, ConfigKind};
use nxt_common::stats::{median, percentile, percentile_of, wilson};
use nxt_core::task::{ConfigError, Task};

/// The first seed a policy's greedy reward is measured on: episode i of an evaluation runs
/// from seed `EVAL_SEED_BASE + i` (apart from the learning seeds, which start at 1).
pub const EVAL_SEED_BASE: u64 = 1_000_001;
/// Greedy episodes a policy is evaluated over in `bench learning`. A policy that now and then
/// ends at a wall earns 0.85 per step in one episode and nothing in the next, so a few
/// episodes rank it by luck, and the best of hundreds of searched policies by the luck of its
/// few (docs/measurements.md has the numbers).
pub const EVAL_EPISODES: usize = 20;

/// The seeds of an evaluation over `episodes` greedy episodes.
pub fn eval_seeds(episodes: usize) -> Vec<u64> {
    (EVAL_SEED_BASE..).take(episodes).collect()
}

/// Policies of a task with at most this many are all screened for the best one.
const EXHAUSTIVE_LIMIT: u64 = 4096;
/// Steps of the screening that ranks every policy (one evaluation seed).
const SCREEN_STEPS: u64 = 250;
/// How many of the best screened policies get the full evaluation.
const SCREEN_KEEP: usize = 16;
/// Passes of the one-state-at-a-time search over the states of a task too large to screen.
const SEARCH_PASSES: usize = 2;

/// A task, optionally in another world than its own and for another step count:
/// `wander2`, `wander2:scenario-a`, `wander3:scenario-c@5000`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Case {
    /// Task name or path.
    pub task: String,
    /// World (default: the task's).
    pub world: Option<String>,
    /// Steps per learning run (default: `--steps`, else the task's).
    pub steps: Option<u64>,
}

impl FromStr for Case {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (rest, steps) = match s.split_once('@') {
            Some((r, n)) => {
                let n: u64 = n
                    .parse()
                    .ok()
                    .filter(|n| (1..=nxt_core::task::MAX_STEPS).contains(n))
                    .ok_or_else(|| {
                        format!("bad step count in {s:?}: expected TASK[:WORLD][@STEPS]")
                    })?;
                (r, Some(n))
            }
            None => (s, None),
        };
        let (task, world) = match rest.split_once(':') {
            Some((t, w)) => (t, Some(w.to_string())),
            None => (rest, None),
        };
        if task.is_empty() || world.as_deref() == Some("") {
            return Err(format!(
                "bad case {s:?}: expected TASK[:WORLD][@STEPS], e.g. wander2:scenario-b"
            ));
        }
        Ok(Case {
            task: task.to_string(),
            world,
            steps,
        })
    }
}

/// An agent as the benchmark names it: `thesis`, `planning` (the thesis agent with Dyna-Q's
/// `planning = 10`), `model-based`, each optionally with more keys of the task file,
/// `[learning]`'s by default and another section's with its name in front:
/// `model-based:bonus=1`, `model-based:bonus=0,known=5` (R-max),
/// `thesis:states.previous_action=true`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct AgentSpec {
    /// As given on the command line.
    pub label: String,
    /// Keys to set, `section.key` (`[learning]` when no section is named), TOML values as
    /// text.
    pub keys: Vec<(String, String)>,
}

impl FromStr for AgentSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (name, extra) = s.split_once(':').unwrap_or((s, ""));
        let mut keys = match name {
            "thesis" => vec![("agent".to_string(), "\"thesis\"".to_string())],
            "model-based" => vec![("agent".to_string(), "\"model-based\"".to_string())],
            "planning" => vec![
                ("agent".to_string(), "\"thesis\"".to_string()),
                ("planning".to_string(), "10".to_string()),
            ],
            other => {
                return Err(format!(
                    "unknown agent {other:?}: expected thesis, planning or model-based, optionally with :key=value,… (e.g. model-based:bonus=1)"
                ))
            }
        };
        for kv in extra.split(',').filter(|kv| !kv.is_empty()) {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| format!("bad setting {kv:?} in {s:?}: expected key=value"))?;
            let ok_key = !k.is_empty()
                && !k.starts_with('.')
                && k.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.');
            if !ok_key || v.is_empty() || v.contains(['\n', '[', ']']) {
                return Err(format!("bad setting {kv:?} in {s:?}: expected key=value"));
            }
            // Caught here, where the setting is still the user's text: in the task file
            // written from it, TOML's complaint would be about a line they never wrote.
            if toml::from_str::<toml::Table>(&format!("v = {v}")).is_err() {
                return Err(format!(
                    "bad setting {kv:?} in {s:?}: {v} is not a TOML value (a number, true \
                     or false, or a string in quotes, as in model-based:replan='\"step\"')"
                ));
            }
            keys.retain(|(old, _)| old != k);
            keys.push((k.to_string(), v.to_string()));
        }
        Ok(AgentSpec {
            label: s.to_string(),
            keys,
        })
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct Spec {
    /// Tasks and worlds.
    pub cases: Vec<Case>,
    /// Link models of the virtual brick.
    pub links: Vec<LinkModelKind>,
    /// Agents.
    pub agents: Vec<AgentSpec>,
    /// Fleet sizes: 1 is one brick alone; more is that many bricks sharing one agent.
    pub bricks: Vec<usize>,
    /// Learning seeds.
    pub seeds: Vec<u64>,
    /// Steps per learning run where a case does not say (default: the task's).
    pub steps: Option<u64>,
    /// Steps of each greedy episode of an evaluation.
    pub eval_steps: u64,
    /// Greedy episodes of an evaluation, each from its own seed ([`eval_seeds`]).
    pub eval_episodes: usize,
    /// Keep every learning run's directory under this one (default: none is kept).
    pub keep: Option<PathBuf>,
    /// The observation plan of every run.
    pub pipeline: crate::pipeline::PipelineMode,
}

/// How the best policy of a (task, world, link) was found.
#[derive(Debug, Clone, Serialize)]
pub struct Reference {
    /// The best policy found, 0-based actions.
    pub policy: Vec<usize>,
    /// Its evaluated mean reward per step.
    pub reward: f64,
    /// `exhaustive` (every policy screened, the best and the learned ones evaluated) or
    /// `best known` (a search from the learned policies and the task's reference).
    pub method: String,
    /// Policies evaluated (screened ones included).
    pub evaluated: usize,
    /// Greedy episodes each policy's reward (this one's and the learned ones') is the mean of.
    pub episodes: usize,
    /// Steps of each of those episodes.
    pub episode_steps: u64,
}

/// One row of the benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Task name.
    pub task: String,
    /// World.
    pub world: String,
    /// Link model.
    pub link: String,
    /// Agent as named.
    pub agent: String,
    /// Bricks learning at once into one shared agent (1: one brick alone).
    pub bricks: usize,
    /// Steps per learning run (per brick, for a fleet).
    pub steps: u64,
    /// Learning runs.
    pub runs: u64,
    /// Runs whose final greedy policy is optimal (`None`: the task has no optimal set).
    pub successes: Option<u64>,
    /// 95 % Wilson interval of the success rate.
    pub success_interval: Option<(f64, f64)>,
    /// Median steps to learn (runs that never learned count as their length).
    pub steps_to_learn_median: Option<u64>,
    /// 90th percentile of the same.
    pub steps_to_learn_p90: Option<u64>,
    /// Mean over runs of the learned greedy policy's reward / the best policy's (`None`:
    /// not evaluated, `--eval-steps 0`).
    pub greedy_fraction_mean: Option<f64>,
    /// The 95 % interval of that mean ([`mean_interval`]; `None` for fewer than two runs).
    pub greedy_fraction_interval: Option<(f64, f64)>,
    /// The lowest run's fraction.
    pub greedy_fraction_min: Option<f64>,
    /// Runs whose fraction is at least 0.95.
    pub greedy_at_95: Option<u64>,
    /// The best policy's reward and how it was found.
    pub reference: Option<Reference>,
    /// Median over runs of each run's sense-to-act gap p50, ms.
    pub gap_p50_ms: f64,
    /// Median over runs of the mean reward per step while learning: what exploring cost
    /// (bumps and turns instead of driving on).
    pub learning_reward_median: f64,
    /// Wall time of this row's learning runs, seconds (they run in parallel with others).
    pub wall_s: f64,
    /// Each run, in seed order (in `--json` only): which seeds fell short.
    pub per_run: Vec<RunRow>,
    /// Seed by seed against the first agent's row of the same task, world, link and fleet
    /// size (absent on that row itself).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paired: Option<Paired>,
}

/// A row against another of the same task, world, link and fleet size, seed by seed: each
/// seed gives both agents the same world noise and link jitter, so what differs is the
/// agents', and a difference can stand out where the two rows' intervals overlap. Every count
/// and difference is this row's less the other's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Paired {
    /// The agent of the row compared against.
    pub against: String,
    /// Seeds both rows ran.
    pub seeds: u64,
    /// Success and steps to learn (`None`: the task has no optimal set).
    pub learning: Option<PairedLearning>,
    /// Greedy reward (`None`: not evaluated).
    pub greedy: Option<PairedGreedy>,
}

/// [`Paired`]'s success and steps to learn.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedLearning {
    /// Seeds whose run ended optimal here and not there.
    pub only_here: u64,
    /// Seeds whose run ended optimal there and not here.
    pub only_there: u64,
    /// Seeds that learned in fewer steps here, and in more.
    pub sooner_later: (u64, u64),
    /// Median over the seeds of the steps to learn here less there.
    pub steps_median_difference: f64,
}

/// [`Paired`]'s greedy reward, in points of the best policy's (percent of its reward).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedGreedy {
    /// Mean over the seeds of the greedy reward here less there.
    pub points_mean: f64,
    /// The standard error of that mean (`None` below two seeds).
    pub points_se: Option<f64>,
    /// Seeds higher here by more than one point, and lower by more than one.
    pub better_worse: (u64, u64),
}

impl Paired {
    /// `row` against `base`, over the seeds both ran.
    pub fn of(row: &Row, base: &Row) -> Paired {
        let pairs: Vec<(&RunRow, &RunRow)> = row
            .per_run
            .iter()
            .filter_map(|r| {
                base.per_run
                    .iter()
                    .find(|b| b.seed == r.seed)
                    .map(|b| (r, b))
            })
            .collect();
        Paired {
            against: base.agent.clone(),
            seeds: pairs.len() as u64,
            learning: PairedLearning::of(&pairs),
            greedy: PairedGreedy::of(&pairs),
        }
    }
}

impl PairedLearning {
    fn of(pairs: &[(&RunRow, &RunRow)]) -> Option<Self> {
        let known = !pairs.is_empty()
            && pairs
                .iter()
                .all(|(r, b)| r.optimal.is_some() && b.optimal.is_some());
        if !known {
            return None;
        }
        let count = |f: &dyn Fn(&RunRow, &RunRow) -> bool| {
            pairs.iter().filter(|(r, b)| f(r, b)).count() as u64
        };
        let steps = pairs
            .iter()
            .map(|(r, b)| r.steps_to_learn as f64 - b.steps_to_learn as f64)
            .collect();
        Some(PairedLearning {
            only_here: count(&|r, b| r.optimal == Some(true) && b.optimal == Some(false)),
            only_there: count(&|r, b| r.optimal == Some(false) && b.optimal == Some(true)),
            sooner_later: (
                count(&|r, b| r.steps_to_learn < b.steps_to_learn),
                count(&|r, b| r.steps_to_learn > b.steps_to_learn),
            ),
            steps_median_difference: median(steps),
        })
    }
}

impl PairedGreedy {
    fn of(pairs: &[(&RunRow, &RunRow)]) -> Option<Self> {
        let points: Vec<f64> = pairs
            .iter()
            .filter_map(|(r, b)| Some(100.0 * (r.greedy_fraction? - b.greedy_fraction?)))
            .filter(|d| d.is_finite())
            .collect();
        if points.is_empty() {
            return None;
        }
        let (points_mean, points_se) = mean_and_se(&points);
        let by = |f: fn(f64) -> bool| points.iter().filter(|d| f(**d)).count() as u64;
        Some(PairedGreedy {
            points_mean,
            points_se,
            better_worse: (by(|d| d > 1.0), by(|d| d < -1.0)),
        })
    }
}

/// The mean of `xs` and its standard error (the sample deviation over √n; `None` below two).
fn mean_and_se(xs: &[f64]) -> (f64, Option<f64>) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n.max(1.0);
    let se = (xs.len() >= 2).then(|| {
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (var / n).sqrt()
    });
    (mean, se)
}

/// One learning run of a [`Row`].
#[derive(Debug, Clone, Serialize)]
pub struct RunRow {
    /// The run's seed.
    pub seed: u64,
    /// Its final greedy policy, 0-based actions.
    pub policy: Vec<usize>,
    /// Whether that policy is in the task's optimal set.
    pub optimal: Option<bool>,
    /// The step from which it stayed optimal (its length when it never did); per brick for a
    /// fleet.
    pub steps_to_learn: u64,
    /// Its greedy reward / the reference's, when evaluated.
    pub greedy_fraction: Option<f64>,
    /// Mean reward per step while learning.
    pub learning_reward: f64,
}

/// One learning run's result.
#[derive(Debug, Clone)]
struct Outcome {
    seed: u64,
    optimal: Option<bool>,
    gap_p50_ms: f64,
    mean_reward: f64,
    steps_to_learn: u64,
    policy: Vec<usize>,
    wall_s: f64,
}

/// A (case, link) pair: what a policy's reward is measured on.
type Ground = (usize, usize);

/// A row: (case, link, agent, bricks).
type Key = (usize, usize, usize, usize);

/// The benchmark's state: task files per (case, agent), and the reward of each policy
/// evaluated so far per ground.
struct Bench<'a> {
    spec: &'a Spec,
    dir: PathBuf,
    tasks: Vec<Task>,
    /// Per (case, agent), the task file the agent's runs load and the task it holds.
    files: BTreeMap<(usize, usize), (PathBuf, Task)>,
    /// Per case, the task file of each other state layout an agent brings (`[states]
    /// previous_action = true`), by its number of states: its policies run on it.
    layouts: BTreeMap<(usize, usize), PathBuf>,
    rewards: Mutex<BTreeMap<(Ground, Vec<usize>), f64>>,
    progress: indicatif::ProgressBar,
}

/// Resamples behind [`mean_interval`].
const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// The 95 % interval of the mean of `values`: the 2.5th and 97.5th percentiles of the means
/// of resamples drawn with replacement (the percentile bootstrap; Efron & Tibshirani 1993,
/// "An introduction to the bootstrap", ch. 13), from a fixed seed, so the same runs give the
/// same interval. Not mean ± 1.96 SE: a few runs ending near 0 skew the greedy fractions,
/// and the interval should lean the way they do. `None` for fewer than two values or any
/// that is not finite.
fn mean_interval(values: &[f64]) -> Option<(f64, f64)> {
    use rand::{Rng, SeedableRng};
    let n = values.len();
    if n < 2 || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(BOOTSTRAP_SEED);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| values[rng.gen_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    Some((percentile(&means, 2.5)?, percentile(&means, 97.5)?))
}

/// The resampling seed of [`mean_interval`] (any fixed one: it only has to be the same).
const BOOTSTRAP_SEED: u64 = 2013;

/// What is wrong with a task file this benchmark wrote for an agent, without its place: the
/// file is a temporary one, gone when the benchmark ends, so `file:line:col` in it would send
/// the user nowhere; the agent's label already says which key it came from.
fn without_place(e: &ConfigError) -> String {
    match e {
        ConfigError::Syntax(at) | ConfigError::Invalid(at) => at.message.trim().replace('\n', "; "),
        ConfigError::Find(_) => e.to_string(),
    }
}

/// Run the benchmark; returns its rows in (case, link, agent) order.
pub fn run(spec: &Spec) -> anyhow::Result<Vec<Row>> {
    let tmp = tempfile::tempdir()?;
    let bench = Bench::new(spec, tmp.path())?;
    let jobs: Vec<(Key, u64)> = (0..spec.cases.len())
        .flat_map(|c| (0..spec.links.len()).map(move |l| (c, l)))
        .flat_map(|(c, l)| (0..spec.agents.len()).map(move |a| (c, l, a)))
        .flat_map(|(c, l, a)| spec.bricks.iter().map(move |b| (c, l, a, *b)))
        .flat_map(|key| spec.seeds.iter().map(move |s| (key, *s)))
        .collect();
    bench.check_runs(&jobs)?;
    bench.progress.set_length(jobs.len() as u64);
    bench.progress.set_message("learning runs");
    let outcomes: Vec<anyhow::Result<Outcome>> = jobs
        .par_iter()
        .map(|&(key, seed)| {
            let o = bench.learn(key, seed);
            bench.progress.inc(1);
            o
        })
        .collect();
    let mut by_row: BTreeMap<Key, Vec<Outcome>> = BTreeMap::new();
    for (job, o) in jobs.iter().zip(outcomes) {
        by_row.entry(job.0).or_default().push(o?);
    }
    // Cases of the same task and world (other step counts) share their best policy.
    let mut references = BTreeMap::new();
    let grounds = (0..spec.cases.len()).filter(|c| bench.ground_of(*c) == *c);
    for c in grounds.filter(|_| spec.eval_steps > 0) {
        for l in 0..spec.links.len() {
            let learned: BTreeSet<Vec<usize>> = by_row
                .iter()
                .filter(|((rc, rl, _, _), _)| (bench.ground_of(*rc), *rl) == (c, l))
                .flat_map(|(_, os)| os.iter().map(|o| o.policy.clone()))
                .collect();
            references.insert((c, l), bench.reference((c, l), &learned)?);
        }
    }
    bench.progress.finish_and_clear();
    let mut rows = BTreeMap::new();
    for (key, outcomes) in by_row {
        let reference = references.get(&(bench.ground_of(key.0), key.1)).cloned();
        rows.insert(key, bench.row(key, &outcomes, reference)?);
    }
    let paired: Vec<(Key, Paired)> = rows
        .iter()
        .filter(|((_, _, a, _), _)| *a > 0)
        .filter_map(|(&(c, l, a, b), row)| {
            let base = rows.get(&(c, l, 0, b))?;
            Some(((c, l, a, b), Paired::of(row, base)))
        })
        .collect();
    for (key, p) in paired {
        if let Some(row) = rows.get_mut(&key) {
            row.paired = Some(p);
        }
    }
    let rows: Vec<Row> = rows.into_values().collect();
    Ok(rows)
}

impl<'a> Bench<'a> {
    fn new(spec: &'a Spec, dir: &Path) -> anyhow::Result<Self> {
        let mut tasks = Vec::new();
        let mut files = BTreeMap::new();
        let mut layouts = BTreeMap::new();
        for (c, case) in spec.cases.iter().enumerate() {
            let src = configs::find(ConfigKind::Top, &case.task)
                .map_err(|e| anyhow::anyhow!("cannot load task {:?}: {e}", case.task))?;
            // A world that does not load would fail every run of the case, after all of them.
            if let Some(world) = &case.world {
                crate::sim::world::Arena::load(world).with_context(|| {
                    format!(
                        "cannot load world {world:?} of --tasks {}:{world}",
                        case.task
                    )
                })?;
            }
            let task = Task::from_source(&src)
                .map_err(|e| anyhow::anyhow!("cannot load task {:?}: {e}", case.task))?;
            for (a, agent) in spec.agents.iter().enumerate() {
                let text = with_learning_keys(&src.text, &agent.keys);
                let path = dir.join(format!("case{c}-agent{a}.toml"));
                std::fs::write(&path, &text)?;
                let check = configs::read_path(&path).map_err(|e| anyhow::anyhow!("{e}"))?;
                let own = Task::from_source(&check).map_err(|e| {
                    anyhow::anyhow!(
                        "agent {} does not fit task {}: {}",
                        agent.label,
                        case.task,
                        without_place(&e)
                    )
                })?;
                if own.n_states() != task.n_states() {
                    layouts
                        .entry((c, own.n_states()))
                        .or_insert_with(|| path.clone());
                }
                files.insert((c, a), (path, own));
            }
            tasks.push(task);
        }
        let progress = indicatif::ProgressBar::new(0).with_style(
            indicatif::ProgressStyle::with_template("{msg} {wide_bar} {pos}/{len} {elapsed}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Ok(Self {
            spec,
            dir: dir.to_path_buf(),
            tasks,
            files,
            layouts,
            rewards: Mutex::new(BTreeMap::new()),
            progress,
        })
    }

    /// The first case with the same task and world as case `c`: what its policies are
    /// scored on.
    fn ground_of(&self, c: usize) -> usize {
        let key = |i: usize| (self.tasks[i].name().to_string(), self.world(i));
        (0..c).find(|i| key(*i) == key(c)).unwrap_or(c)
    }

    fn world(&self, c: usize) -> String {
        self.spec.cases[c]
            .world
            .clone()
            .unwrap_or_else(|| self.tasks[c].default_world().to_string())
    }

    fn steps(&self, c: usize) -> u64 {
        self.spec.cases[c]
            .steps
            .or(self.spec.steps)
            .unwrap_or_else(|| self.tasks[c].default_steps())
    }

    /// The run configuration every benchmark run shares.
    fn config(&self, task: &Path, c: usize, l: usize, seed: u64, run_dir: PathBuf) -> RunConfig {
        let mut cfg = RunConfig::new(
            task.to_string_lossy(),
            LinkSelector::Sim {
                world: Some(self.world(c)),
            },
        );
        cfg.sim.link_model = self.spec.links[l];
        cfg.seed = seed;
        cfg.speed = Speed::Max;
        cfg.run_dir = Some(run_dir);
        cfg.status = StatusMode::Quiet;
        cfg.watch = Watch::Off;
        cfg.record = false;
        cfg.checkpoint_every = 0;
        cfg.pipeline = self.spec.pipeline;
        cfg
    }

    fn learn(&self, key: Key, seed: u64) -> anyhow::Result<Outcome> {
        let (_, _, _, bricks) = key;
        if bricks > 1 {
            return self.learn_fleet(key, seed);
        }
        let (cfg, run_dir, steps) = self.learning_config(key, seed);
        let started = Instant::now();
        let s = run::learn(cfg, Hooks::default())
            .with_context(|| format!("learning run {}", run_dir.display()))?;
        if s.exit != ExitReason::Completed {
            anyhow::bail!("learning run {} ended: {}", run_dir.display(), s.exit);
        }
        if self.spec.keep.is_none() {
            let _ = std::fs::remove_dir_all(&run_dir);
        }
        Ok(Outcome {
            seed,
            steps_to_learn: steps_to_learn(s.optimal, s.step_learned, steps),
            optimal: s.optimal,
            gap_p50_ms: s.timing.gap.p50_ms,
            mean_reward: s.mean_reward,
            policy: s.policy,
            wall_s: started.elapsed().as_secs_f64(),
        })
    }

    /// The run configuration of the learning run of `key` from `seed`, with its directory and
    /// its steps (per brick for a fleet).
    fn learning_config(&self, key: Key, seed: u64) -> (RunConfig, PathBuf, u64) {
        let (c, l, a, _) = key;
        let run_dir = self.run_dir(key, seed);
        let mut cfg = self.config(&self.files[&(c, a)].0, c, l, seed, run_dir.clone());
        let steps = self.steps(c);
        cfg.steps = Some(steps);
        (cfg, run_dir, steps)
    }

    /// Refuse, before anything runs, a benchmark whose lists name one run twice (its second
    /// copy would find the first's directory) or whose `--keep-runs` directory already holds
    /// one of its runs (kept runs are never written over).
    fn check_runs(&self, jobs: &[(Key, u64)]) -> anyhow::Result<()> {
        let mut seen = BTreeSet::new();
        for &(key, seed) in jobs {
            let dir = self.run_dir(key, seed);
            let name = dir
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            if !seen.insert(name.clone()) {
                anyhow::bail!(
                    "the benchmark would run {name} twice: a task (with its world and steps), \
                     link, agent, fleet size or seed is listed twice; name each once"
                );
            }
            if let Some(keep) = self.spec.keep.as_ref().filter(|_| dir.exists()) {
                anyhow::bail!(
                    "--keep-runs {} already holds {name}, a run of an earlier benchmark; \
                     nothing was run: give a new or empty directory, or move that one away",
                    keep.display()
                );
            }
        }
        Ok(())
    }

    /// Where the learning run of `key` from `seed` writes (kept only with `--keep-runs`).
    fn run_dir(&self, key: Key, seed: u64) -> PathBuf {
        let (c, l, a, bricks) = key;
        let fleet = if bricks > 1 {
            format!("-x{bricks}")
        } else {
            String::new()
        };
        let name = format!(
            "{}-{}-{}-{}-{}{fleet}-{seed}",
            self.tasks[c].name(),
            self.world(c),
            self.steps(c),
            self.spec.links[l],
            sanitize(&self.spec.agents[a].label)
        );
        match &self.spec.keep {
            Some(k) => k.join(name),
            None => self.dir.join("runs").join(name),
        }
    }

    /// `bricks` virtual bricks learning at once into one shared agent, each for the case's
    /// steps: the outcome of the shared agent, its steps to learn per brick.
    fn learn_fleet(&self, key: Key, seed: u64) -> anyhow::Result<Outcome> {
        let (c, _, a, bricks) = key;
        // The agent's own task: its keys may change the states the policy is over.
        let task = &self.files[&(c, a)].1;
        let (cfg, run_dir, steps) = self.learning_config(key, seed);
        let opts = FleetOptions {
            ports: vec![cfg.port.clone(); bricks],
            share: Share::Experience,
            ..FleetOptions::default()
        };
        let started = Instant::now();
        let fleet = crate::fleet::learn(cfg, &opts)
            .map_err(|e| anyhow::anyhow!("fleet {}: {e:#}", run_dir.display()))?;
        let mut summaries = Vec::new();
        for b in &fleet.bricks {
            match &b.result {
                Ok(s) if s.exit == ExitReason::Completed => summaries.push(s),
                Ok(s) => anyhow::bail!("fleet brick {} ended: {}", b.dir.display(), s.exit),
                Err(e) => anyhow::bail!("fleet brick {}: {e}", b.dir.display()),
            }
        }
        let shared = fleet
            .shared
            .ok_or_else(|| anyhow::anyhow!("fleet {} shared no agent", run_dir.display()))?;
        if self.spec.keep.is_none() {
            let _ = std::fs::remove_dir_all(&run_dir);
        }
        let policy = shared.policy().to_vec();
        let optimal = task.is_optimal(&policy);
        // The shared agent's updates, all bricks together, per brick.
        let learned_at = shared
            .convergence()
            .step_learned
            .map(|updates| updates.div_ceil(bricks as u64));
        let n = summaries.len().max(1) as f64;
        Ok(Outcome {
            seed,
            optimal,
            gap_p50_ms: median(summaries.iter().map(|s| s.timing.gap.p50_ms).collect()),
            mean_reward: summaries.iter().map(|s| s.mean_reward).sum::<f64>() / n,
            steps_to_learn: steps_to_learn(optimal, learned_at, steps),
            policy,
            wall_s: started.elapsed().as_secs_f64(),
        })
    }

    /// Mean reward per step of `policy` run greedily for `steps` steps from each seed.
    fn evaluate(
        &self,
        g: Ground,
        policy: &[usize],
        seeds: &[u64],
        steps: u64,
    ) -> anyhow::Result<f64> {
        let (c, l) = g;
        let task = self
            .layouts
            .get(&(c, policy.len()))
            .cloned()
            .unwrap_or_else(|| PathBuf::from(&self.spec.cases[c].task));
        let mut total = 0.0;
        for seed in seeds {
            let dir = tempfile::tempdir_in(&self.dir)?;
            let mut cfg = self.config(&task, c, l, *seed, dir.path().join("run"));
            cfg.steps = Some(steps);
            cfg.mode = Mode::Exploit {
                policy: policy.to_vec(),
            };
            let s = run::learn(cfg, Hooks::default())
                .map_err(|e| anyhow::anyhow!("greedy run of {policy:?}: {e}"))?;
            if s.exit != ExitReason::Completed {
                anyhow::bail!("greedy run of {policy:?} ended: {}", s.exit);
            }
            total += s.mean_reward;
        }
        Ok(total / seeds.len() as f64)
    }

    /// Greedy episodes of a full evaluation: the spec's, at least one.
    fn episodes(&self) -> usize {
        self.spec.eval_episodes.max(1)
    }

    /// The full evaluation, once per (ground, policy).
    fn reward(&self, g: Ground, policy: &[usize]) -> anyhow::Result<f64> {
        let key = (g, policy.to_vec());
        if let Some(r) = self.lock_rewards().get(&key) {
            return Ok(*r);
        }
        let seeds = eval_seeds(self.episodes());
        let r = self.evaluate(g, policy, &seeds, self.spec.eval_steps)?;
        self.lock_rewards().insert(key, r);
        Ok(r)
    }

    fn lock_rewards(&self) -> std::sync::MutexGuard<'_, BTreeMap<(Ground, Vec<usize>), f64>> {
        self.rewards
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Fully evaluate many policies in parallel; returns them with their rewards.
    fn rewards_of(
        &self,
        g: Ground,
        policies: &[Vec<usize>],
    ) -> anyhow::Result<Vec<(Vec<usize>, f64)>> {
        policies
            .par_iter()
            .map(|p| {
                let r = self.reward(g, p);
                self.progress.inc(1);
                Ok((p.clone(), r?))
            })
            .collect()
    }

    /// The best policy on ground `g`: every policy screened where there are few enough, else
    /// a search from the best learned one; the learned ones are always evaluated.
    fn reference(&self, g: Ground, learned: &BTreeSet<Vec<usize>>) -> anyhow::Result<Reference> {
        let task = &self.tasks[g.0];
        let (ns, na) = (task.n_states() as u32, task.n_actions() as u64);
        let count = na.checked_pow(ns).filter(|n| *n <= EXHAUSTIVE_LIMIT);
        let label = format!("best policy, {} {}", task.name(), self.spec.links[g.1]);
        // The best is sought among the task's own policies; a learned policy of another
        // state layout is scored against it, on its own layout.
        let mut candidates: Vec<Vec<usize>> = learned
            .iter()
            .filter(|p| p.len() == ns as usize)
            .cloned()
            .collect();
        // The task's reference (wander-3's best known so far) keeps the search from starting
        // below what is already known.
        candidates.extend(
            task.reference()
                .filter(|p| p.len() == ns as usize)
                .map(<[usize]>::to_vec),
        );
        let mut evaluated = 0;
        if let Some(n) = count {
            self.progress.reset();
            self.progress
                .set_length(n + SCREEN_KEEP as u64 + learned.len() as u64);
            self.progress.set_message(format!("{label}: screening"));
            let all: Vec<Vec<usize>> = (0..n).map(|i| nth_policy(i, ns as usize, na)).collect();
            let screened: Vec<anyhow::Result<(Vec<usize>, f64)>> = all
                .par_iter()
                .map(|p| {
                    let r = self.evaluate(
                        g,
                        p,
                        &[EVAL_SEED_BASE],
                        SCREEN_STEPS.min(self.spec.eval_steps),
                    );
                    self.progress.inc(1);
                    r.map(|r| (p.clone(), r))
                })
                .collect();
            let mut screened = screened.into_iter().collect::<anyhow::Result<Vec<_>>>()?;
            evaluated += screened.len();
            screened.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
            candidates.extend(screened.into_iter().take(SCREEN_KEEP).map(|(p, _)| p));
        } else {
            self.progress.reset();
            self.progress.set_length(learned.len() as u64);
            self.progress
                .set_message(format!("{label}: learned policies"));
        }
        candidates.sort();
        candidates.dedup();
        let scored = self.rewards_of(g, &candidates)?;
        let (mut best, mut best_r) = scored
            .iter()
            .max_by(|a, b| a.1.total_cmp(&b.1).then_with(|| b.0.cmp(&a.0)))
            .cloned()
            .ok_or_else(|| anyhow::anyhow!("no policy to evaluate"))?;
        if count.is_some() {
            return Ok(Reference {
                policy: best,
                reward: best_r,
                method: "exhaustive".into(),
                evaluated: evaluated + scored.len(),
                episodes: self.episodes(),
                episode_steps: self.spec.eval_steps,
            });
        }
        // One state at a time: every other action there, the rest kept, the best kept.
        for pass in 0..SEARCH_PASSES {
            let mut improved = false;
            for s in 0..ns as usize {
                let tries: Vec<Vec<usize>> = (0..na as usize)
                    .filter(|a| *a != best[s])
                    .map(|a| {
                        let mut p = best.clone();
                        p[s] = a;
                        p
                    })
                    .collect();
                self.progress.reset();
                self.progress.set_length(tries.len() as u64);
                self.progress.set_message(format!(
                    "{label}: search pass {} state {}",
                    pass + 1,
                    s + 1
                ));
                for (p, r) in self.rewards_of(g, &tries)? {
                    if r > best_r {
                        (best, best_r, improved) = (p, r, true);
                    }
                }
            }
            if !improved {
                break;
            }
        }
        Ok(Reference {
            policy: best,
            reward: best_r,
            method: "best known".into(),
            evaluated: self.lock_rewards().keys().filter(|(k, _)| *k == g).count(),
            episodes: self.episodes(),
            episode_steps: self.spec.eval_steps,
        })
    }

    fn row(&self, key: Key, os: &[Outcome], reference: Option<Reference>) -> anyhow::Result<Row> {
        let (c, l, a, bricks) = key;
        let g = (self.ground_of(c), l);
        let runs = os.len() as u64;
        let successes = os
            .iter()
            .all(|o| o.optimal.is_some())
            .then(|| os.iter().filter(|o| o.optimal == Some(true)).count() as u64);
        let steps: Vec<u64> = os.iter().map(|o| o.steps_to_learn).collect();
        let known = successes.is_some();
        let mut fractions = Vec::new();
        if let Some(best) = reference.as_ref().map(|r| r.reward) {
            for o in os {
                let r = self.reward(g, &o.policy)?;
                fractions.push(if best > 0.0 { r / best } else { f64::NAN });
            }
        }
        let evaluated = !fractions.is_empty();
        let mean = fractions.iter().sum::<f64>() / fractions.len().max(1) as f64;
        let min = fractions.iter().copied().fold(f64::INFINITY, f64::min);
        Ok(Row {
            task: self.tasks[c].name().to_string(),
            world: self.world(c),
            link: self.spec.links[l].to_string(),
            agent: self.spec.agents[a].label.clone(),
            bricks,
            steps: self.steps(c),
            runs,
            successes,
            success_interval: successes.map(|k| wilson(k, runs)),
            steps_to_learn_median: known.then(|| percentile_of(&steps, 50.0)).flatten(),
            steps_to_learn_p90: known.then(|| percentile_of(&steps, 90.0)).flatten(),
            greedy_fraction_mean: evaluated.then_some(mean),
            greedy_fraction_interval: mean_interval(&fractions),
            greedy_fraction_min: evaluated.then_some(min),
            greedy_at_95: evaluated
                .then(|| fractions.iter().filter(|f| **f >= 0.95).count() as u64),
            reference,
            gap_p50_ms: median(os.iter().map(|o| o.gap_p50_ms).collect()),
            learning_reward_median: median(os.iter().map(|o| o.mean_reward).collect()),
            wall_s: os.iter().map(|o| o.wall_s).sum(),
            per_run: os
                .iter()
                .enumerate()
                .map(|(i, o)| RunRow {
                    seed: o.seed,
                    policy: o.policy.clone(),
                    optimal: o.optimal,
                    steps_to_learn: o.steps_to_learn,
                    greedy_fraction: fractions.get(i).copied(),
                    learning_reward: o.mean_reward,
                })
                .collect(),
            paired: None,
        })
    }
}

/// What one learning run measured, as [`run`] counts it in a row.
#[derive(Debug, Clone, PartialEq)]
pub struct RunMeasures {
    /// The final greedy policy is in the task's optimal set (`None`: the task has none).
    pub optimal: Option<bool>,
    /// The step from which the greedy policy stayed optimal; the run's length when it never
    /// learned.
    pub steps_to_learn: u64,
    /// Mean reward per step while learning.
    pub learning_reward: f64,
    /// The final greedy policy, 0-based actions.
    pub policy: Vec<usize>,
}

/// The benchmark's runs one at a time, for studies that choose their own runs (`nxt-learn
/// sweep --port sim`): a learning run of any (case, link, agent) of a [`Spec`] and the greedy
/// reward of a policy, each made and measured exactly as [`run`] makes and measures them.
/// Its seeds are not used; its temporary run directories go when it is dropped.
pub struct Runner<'a> {
    bench: Bench<'a>,
    _dir: tempfile::TempDir,
}

impl<'a> Runner<'a> {
    /// Write the task file of every (case, agent) of `spec`.
    pub fn new(spec: &'a Spec) -> anyhow::Result<Self> {
        let dir = tempfile::tempdir()?;
        let bench = Bench::new(spec, dir.path())?;
        Ok(Self { bench, _dir: dir })
    }

    /// One learning run of case `c` over link `l` by agent `a` from `seed`.
    pub fn learn(&self, c: usize, l: usize, a: usize, seed: u64) -> anyhow::Result<RunMeasures> {
        let o = self.bench.learn((c, l, a, 1), seed)?;
        Ok(RunMeasures {
            optimal: o.optimal,
            steps_to_learn: o.steps_to_learn,
            learning_reward: o.mean_reward,
            policy: o.policy,
        })
    }

    /// The greedy reward of `policy` on case `c` over link `l`: its mean reward per step over
    /// the spec's `eval_episodes` of `eval_steps` each ([`eval_seeds`]), evaluated once per
    /// policy.
    pub fn greedy_reward(&self, c: usize, l: usize, policy: &[usize]) -> anyhow::Result<f64> {
        self.bench.reward((self.bench.ground_of(c), l), policy)
    }
}

/// A run's steps to learn: the step from which its final greedy policy stayed optimal, or
/// its length when that policy is not optimal.
fn steps_to_learn(optimal: Option<bool>, learned_at: Option<u64>, steps: u64) -> u64 {
    match (optimal, learned_at) {
        (Some(true), Some(at)) => at,
        _ => steps,
    }
}

/// The `i`-th deterministic policy in base-`na` digits, state 0 the most significant.
fn nth_policy(mut i: u64, ns: usize, na: u64) -> Vec<usize> {
    let mut p = vec![0; ns];
    for slot in p.iter_mut().rev() {
        *slot = (i % na) as usize;
        i /= na;
    }
    p
}

fn sanitize(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The task file `text` with these keys set (`key` in `[learning]`, `section.key` in
/// `[section]`): lines of the same keys in that section are dropped, the new ones go right
/// under its header.
pub fn with_learning_keys(text: &str, keys: &[(String, String)]) -> String {
    let split = |k: &str| match k.split_once('.') {
        Some((section, key)) => (section.to_string(), key.to_string()),
        None => ("learning".to_string(), k.to_string()),
    };
    let keys: Vec<(String, String, &String)> = keys
        .iter()
        .map(|(k, v)| {
            let (section, key) = split(k);
            (section, key, v)
        })
        .collect();
    let mut out = String::new();
    let mut section = String::new();
    for line in text.lines() {
        let trimmed = line.trim();
        if trimmed.starts_with('[') {
            section = trimmed.trim_matches(['[', ']']).trim().to_string();
            out.push_str(line);
            out.push('\n');
            for (_, k, v) in keys.iter().filter(|(s, _, _)| *s == section) {
                out.push_str(&format!("{k} = {v}\n"));
            }
            continue;
        }
        let key = trimmed.split('=').next().unwrap_or("").trim();
        if keys.iter().any(|(s, k, _)| *s == section && k == key) {
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row of `agent` whose runs are (seed, optimal, steps to learn, greedy fraction).
    fn row_of(agent: &str, runs: &[(u64, bool, u64, f64)]) -> Row {
        Row {
            task: "wander1".into(),
            world: "scenario-a".into(),
            link: "bluetooth".into(),
            agent: agent.into(),
            bricks: 1,
            steps: 2000,
            runs: runs.len() as u64,
            successes: None,
            success_interval: None,
            steps_to_learn_median: None,
            steps_to_learn_p90: None,
            greedy_fraction_mean: None,
            greedy_fraction_interval: None,
            greedy_fraction_min: None,
            greedy_at_95: None,
            reference: None,
            gap_p50_ms: 0.0,
            learning_reward_median: 0.0,
            wall_s: 0.0,
            per_run: runs
                .iter()
                .map(|&(seed, optimal, steps, fraction)| RunRow {
                    seed,
                    policy: vec![0],
                    optimal: Some(optimal),
                    steps_to_learn: steps,
                    greedy_fraction: Some(fraction),
                    learning_reward: 0.0,
                })
                .collect(),
            paired: None,
        }
    }

    #[test]
    fn paired_differences_match_seed_by_seed_and_skip_unshared_seeds() {
        let base = row_of(
            "thesis",
            &[
                (1, false, 2000, 0.90),
                (2, true, 100, 0.95),
                (3, true, 80, 1.00),
                (9, true, 10, 0.10),
            ],
        );
        // Seed 4 is not in the base: left out. Seeds 1-3, here less there: steps -1900,
        // -60, +20; greedy points +10, +0.5, -3.
        let row = row_of(
            "model-based",
            &[
                (3, true, 100, 0.97),
                (2, true, 40, 0.955),
                (1, true, 100, 1.00),
                (4, false, 2000, 0.0),
            ],
        );
        let p = Paired::of(&row, &base);
        assert_eq!(p.against, "thesis");
        assert_eq!(p.seeds, 3);
        let l = p.learning.unwrap();
        assert_eq!((l.only_here, l.only_there), (1, 0));
        assert_eq!(l.sooner_later, (2, 1));
        assert_eq!(l.steps_median_difference, -60.0);
        let g = p.greedy.unwrap();
        assert!((g.points_mean - 7.5 / 3.0).abs() < 1e-9, "{g:?}");
        // Deviations 7.5, -2, -5.5: variance 90.5 / 2, so SE = sqrt(45.25 / 3).
        let se = g.points_se.unwrap();
        assert!((se - (45.25f64 / 3.0).sqrt()).abs() < 1e-9, "{se}");
        assert_eq!(g.better_worse, (1, 1));
        // Nothing shared: no difference to report.
        let none = Paired::of(&row_of("model-based", &[(7, true, 5, 1.0)]), &base);
        assert_eq!((none.seeds, none.learning, none.greedy), (0, None, None));
    }

    #[test]
    fn the_mean_interval_holds_the_mean_leans_with_the_tail_and_repeats() {
        assert_eq!(mean_interval(&[0.9]), None);
        assert_eq!(mean_interval(&[0.9, f64::NAN]), None);
        // 45 runs at 0.97 and 5 near 0.2: the mean 0.893 sits nearer the top of its
        // interval, as resampled means fall far only when they draw the low runs.
        let mut v = vec![0.97; 45];
        v.extend([0.15, 0.2, 0.2, 0.25, 0.3]);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let (lo, hi) = mean_interval(&v).unwrap();
        assert!(lo < mean && mean < hi, "{lo} {mean} {hi}");
        assert!(
            mean - lo > hi - mean,
            "leans toward the tail: {lo} {mean} {hi}"
        );
        assert_eq!(
            mean_interval(&v),
            Some((lo, hi)),
            "the same runs, the same interval"
        );
        let (lo4, hi4) = mean_interval(&v.repeat(4)).unwrap();
        assert!(
            hi4 - lo4 < hi - lo,
            "four times the runs, a narrower interval"
        );
        let same = mean_interval(&[0.5; 10]).unwrap();
        assert_eq!(same, (0.5, 0.5));
    }

    #[test]
    fn cases_and_agents_parse() {
        let c: Case = "wander3:scenario-c@5000".parse().unwrap();
        assert_eq!(c.task, "wander3");
        assert_eq!(c.world.as_deref(), Some("scenario-c"));
        assert_eq!(c.steps, Some(5000));
        assert!("wander2:".parse::<Case>().is_err());
        assert!("wander2@0".parse::<Case>().is_err());
        let a: AgentSpec = "model-based:bonus=1,known=2".parse().unwrap();
        assert_eq!(a.keys[0], ("agent".into(), "\"model-based\"".into()));
        assert_eq!(a.keys.len(), 3);
        let p: AgentSpec = "planning".parse().unwrap();
        assert!(p.keys.contains(&("planning".into(), "10".into())));
        assert!("sarsa".parse::<AgentSpec>().is_err());
        assert!("thesis:alpha".parse::<AgentSpec>().is_err());
        let bare = "model-based:replan=step".parse::<AgentSpec>().unwrap_err();
        assert!(bare.contains("step is not a TOML value"), "{bare}");
        let quoted: AgentSpec = "model-based:replan=\"step\"".parse().unwrap();
        assert!(quoted.keys.contains(&("replan".into(), "\"step\"".into())));
    }

    #[test]
    fn learning_keys_replace_their_old_lines() {
        let text =
            "name = \"x\"\n[learning]\nalpha = 0.02\nplanning = 3\n[optimal]\nplanning = 1\n";
        let keys = vec![("planning".to_string(), "10".to_string())];
        let out = with_learning_keys(text, &keys);
        assert_eq!(
            out,
            "name = \"x\"\n[learning]\nplanning = 10\nalpha = 0.02\n[optimal]\nplanning = 1\n"
        );
        let keys = vec![("optimal.planning".to_string(), "2".to_string())];
        let out = with_learning_keys(text, &keys);
        assert!(out.ends_with("[optimal]\nplanning = 2\n"), "{out}");
        assert!(out.contains("planning = 3\n"), "{out}");
    }

    #[test]
    fn policies_are_numbered_in_base_of_the_actions() {
        assert_eq!(nth_policy(0, 3, 4), vec![0, 0, 0]);
        assert_eq!(nth_policy(6, 3, 4), vec![0, 1, 2]);
        assert_eq!(nth_policy(63, 3, 4), vec![3, 3, 3]);
    }
}
