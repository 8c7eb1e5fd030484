//! The simulation study of thesis §3.4.3 (Figs 3.9–3.12): for every (α, γ) cell, run many
//! learning processes and summarise the step at which the optimal policy was learned. On an
//! offline model ([`run`]) each process is an episode of the model and the Q-estimator is
//! summarised too; on the virtual brick ([`sim::run`]) each is a full learning run, and the
//! learning measures of `nxt-learn bench learning` are summarised too.
//!
//! Runs go in parallel (rayon) but results never depend on scheduling: experiment `e` of cell
//! `c` is seeded by [`experiment_seed`]`(seed, c, e)`. A [`Shard`] selects a deterministic
//! subset (of cells on a model, of cells × experiments on the brick), and [`merge`] joins shard
//! results into exactly what one run gives.
//! Writing CSV/JSON/SVG lives in [`output`]; the command line in `cmd::sweep`.
//! Key types: [`SweepSpec`], [`SweepResult`].

pub(crate) mod heatmap;
pub mod output;
pub mod sim;

use std::fmt;
use std::str::FromStr;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::model::{run_episode, OfflineModel};
use nxt_core::learn::{Arithmetic, LearningParams, OptimalSet, Schedule};

/// Why a sweep directory could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// File system error.
    #[error("cannot {action} {path}")]
    Io {
        /// "create", "write" or "read".
        action: &'static str,
        /// The file or directory.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// `sweep.json` is not a sweep result.
    #[error("{path}: not a sweep result ({message}); was it written by `nxt-learn sweep`?")]
    Json {
        /// The file.
        path: String,
        /// What serde_json said.
        message: String,
    },
    /// A heatmap could not be drawn.
    #[error("cannot draw {path}: {message}")]
    Plot {
        /// The file.
        path: String,
        /// What plotters said.
        message: String,
    },
}

/// One of `n` deterministic slices of the cells: cell `c` belongs to shard `c % n + 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 1-based shard number.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

/// A bad `--shard` value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("bad shard {0:?}: expected i/n with 1 <= i <= n, e.g. 2/4")]
pub struct ShardParseError(pub String);

impl FromStr for Shard {
    type Err = ShardParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || ShardParseError(s.to_string());
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// Whether cell `c` is in this shard.
    pub fn has(&self, cell: usize) -> bool {
        cell % self.count + 1 == self.index
    }
}

/// What to sweep. Everything here is recorded in `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    /// Task name (for the record and the optimal set).
    pub task: String,
    /// Model name (`frequentist`, `conceptual`, a counts file).
    pub model: String,
    /// Learning rates, in order (x axis).
    pub alphas: Vec<f64>,
    /// Discount rates, in order (y axis).
    pub gammas: Vec<f64>,
    /// Learning processes per cell (40 in the thesis).
    pub experiments: u32,
    /// Steps per learning process (2000 in the thesis).
    pub steps: u64,
    /// Master seed.
    pub seed: u64,
    /// f64 or fixed point.
    pub arithmetic: Arithmetic,
    /// The task's learning parameters; α, γ and arithmetic are overridden per cell.
    pub base: LearningParams,
}

impl SweepSpec {
    /// The grid, cell index order: α-major, `c = ai · len(γ) + gi`.
    pub fn cells(&self) -> Vec<(usize, f64, f64)> {
        let mut out = Vec::new();
        for (ai, a) in self.alphas.iter().enumerate() {
            for (gi, g) in self.gammas.iter().enumerate() {
                out.push((ai * self.gammas.len() + gi, *a, *g));
            }
        }
        out
    }

    /// The parameters of one cell.
    pub fn params(&self, alpha: f64, gamma: f64) -> LearningParams {
        LearningParams {
            alpha: Schedule::Constant(alpha),
            gamma,
            arithmetic: self.arithmetic,
            ..self.base.clone()
        }
    }
}

/// Summary of one (α, γ) cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// Index in [`SweepSpec::cells`].
    pub cell: usize,
    /// Learning rate.
    pub alpha: f64,
    /// Discount rate.
    pub gamma: f64,
    /// Learning processes run.
    pub experiments: u32,
    /// How many ended with an optimal policy.
    pub successes: u32,
    /// Mean step learned over the successes.
    pub mean_step: Option<f64>,
    /// Median step learned over the successes.
    pub median_step: Option<f64>,
    /// Sample standard deviation of the step learned over the successes.
    pub sd_step: Option<f64>,
    /// Standard error of `mean_step`.
    pub sem_step: Option<f64>,
    /// The thesis's average: failures count as the full number of steps (appendix B.5).
    pub mean_step_thesis: f64,
    /// Mean Q-estimator (failures count 0.5, as in appendix B.5).
    pub mean_estimator: Option<f64>,
    /// Fixed-point overflows summed over the experiments.
    pub overflows: u64,
    /// Per experiment: the step learned, or null when not learned.
    pub steps_learned: Vec<Option<u64>>,
    /// Learning runs on the virtual brick only (absent on a model): the 95 % Wilson interval
    /// of the success rate (absent when the task has no optimal set).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success_interval: Option<(f64, f64)>,
    /// Brick only: median steps to learn, a run that never learned counting as its length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps_to_learn_median: Option<u64>,
    /// Brick only: the 90th percentile of the same.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps_to_learn_p90: Option<u64>,
    /// Brick only: mean over the runs of the final greedy policy's reward per step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub greedy_reward_mean: Option<f64>,
    /// Brick only: the lowest run's greedy reward per step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub greedy_reward_min: Option<f64>,
    /// Brick only: mean over the runs of the reward per step while learning.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learning_reward_mean: Option<f64>,
}

/// A whole sweep (or one shard of it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepResult {
    /// What was run.
    pub spec: SweepSpec,
    /// Shards this result covers (empty = all cells).
    pub shards: Vec<Shard>,
    /// Cells, sorted by index.
    pub cells: Vec<CellResult>,
    /// Set when the processes were learning runs on the virtual brick.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim: Option<sim::SimSettings>,
    /// Brick only: every learning run, by (cell, experiment), from which the cells are
    /// summarised (so shards holding parts of a cell merge exactly).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub runs: Vec<sim::RunRecord>,
}

/// The seed of experiment `e` of cell `c`: a SplitMix64 mix, so neighbouring cells and
/// experiments get unrelated streams.
pub fn experiment_seed(seed: u64, cell: usize, experiment: u32) -> u64 {
    let mut z = seed
        ^ (cell as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ u64::from(experiment)
            .wrapping_mul(0xD1B5_4A32_D192_ED69)
            .rotate_left(17);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

struct Outcome {
    step_learned: Option<u64>,
    estimator: Option<f64>,
    overflows: u64,
}

/// Run the sweep (or one shard) on `model`; `progress` is called once per finished experiment.
pub fn run(
    spec: &SweepSpec,
    model: &OfflineModel,
    optimal: &OptimalSet,
    shard: Option<Shard>,
    progress: &(dyn Fn() + Sync),
) -> SweepResult {
    let cells: Vec<(usize, f64, f64)> = spec
        .cells()
        .into_iter()
        .filter(|(c, _, _)| shard.is_none_or(|s| s.has(*c)))
        .collect();
    let jobs: Vec<(usize, u32)> = (0..cells.len())
        .flat_map(|i| (0..spec.experiments).map(move |e| (i, e)))
        .collect();
    let outcomes: Vec<Outcome> = jobs
        .par_iter()
        .map(|&(i, e)| {
            let (c, alpha, gamma) = cells[i];
            let params = spec.params(alpha, gamma);
            let r = run_episode(
                model,
                &params,
                Some(optimal),
                spec.steps,
                experiment_seed(spec.seed, c, e),
                None,
            );
            progress();
            Outcome {
                step_learned: r.step_learned,
                estimator: r.estimator,
                overflows: r.overflows,
            }
        })
        .collect();
    let per = spec.experiments as usize;
    let results = cells
        .iter()
        .enumerate()
        .map(|(i, &(c, alpha, gamma))| {
            summarise(
                c,
                alpha,
                gamma,
                spec.steps,
                &outcomes[i * per..(i + 1) * per],
            )
        })
        .collect();
    SweepResult {
        spec: spec.clone(),
        shards: shard.into_iter().collect(),
        cells: results,
        sim: None,
        runs: Vec::new(),
    }
}

fn summarise(cell: usize, alpha: f64, gamma: f64, steps: u64, outcomes: &[Outcome]) -> CellResult {
    let learned: Vec<f64> = outcomes
        .iter()
        .filter_map(|o| o.step_learned)
        .map(|s| s as f64)
        .collect();
    let n = learned.len();
    let mean = (n > 0).then(|| learned.iter().sum::<f64>() / n as f64);
    let sd = mean
        .filter(|_| n > 1)
        .map(|m| (learned.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt());
    let median = (n > 0).then(|| nxt_common::stats::median(learned.clone()));
    let thesis = outcomes
        .iter()
        .map(|o| o.step_learned.unwrap_or(steps) as f64)
        .sum::<f64>()
        / outcomes.len().max(1) as f64;
    let est: Vec<f64> = outcomes.iter().filter_map(|o| o.estimator).collect();
    CellResult {
        cell,
        alpha,
        gamma,
        experiments: outcomes.len() as u32,
        successes: n as u32,
        mean_step: mean,
        median_step: median,
        sd_step: sd,
        sem_step: sd.map(|s| s / (n as f64).sqrt()),
        mean_step_thesis: thesis,
        mean_estimator: (!est.is_empty()).then(|| est.iter().sum::<f64>() / est.len() as f64),
        overflows: outcomes.iter().map(|o| o.overflows).sum(),
        steps_learned: outcomes.iter().map(|o| o.step_learned).collect(),
        success_interval: None,
        steps_to_learn_median: None,
        steps_to_learn_p90: None,
        greedy_reward_mean: None,
        greedy_reward_min: None,
        learning_reward_mean: None,
    }
}

/// Why shards could not be merged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MergeError {
    /// Nothing to merge.
    #[error("no sweep results to merge")]
    Empty,
    /// Two shards were run with different settings.
    #[error("shard {shard} was run with different settings than the first ({what} differs); re-run it with the same options")]
    Mismatch {
        /// The offending shard (position in the list, 1-based).
        shard: usize,
        /// Which setting.
        what: &'static str,
    },
    /// The same learning run appears twice with different results.
    #[error("experiment {experiment} of cell {cell} appears twice with different results")]
    RunConflict {
        /// Cell index.
        cell: usize,
        /// Experiment index.
        experiment: u32,
    },
    /// The same cell appears twice with different results.
    #[error("cell {cell} (alpha {alpha}, gamma {gamma}) appears twice with different results")]
    Conflict {
        /// Cell index.
        cell: usize,
        /// Its α.
        alpha: f64,
        /// Its γ.
        gamma: f64,
    },
}

/// Join shard results. Cells present in several inputs must agree; missing cells are left
/// out (see [`SweepResult::missing_cells`]).
pub fn merge(parts: Vec<SweepResult>) -> Result<SweepResult, MergeError> {
    let mut iter = parts.into_iter();
    let mut out = iter.next().ok_or(MergeError::Empty)?;
    for (k, p) in iter.enumerate() {
        let s = &p.spec;
        let what = if s.alphas != out.spec.alphas || s.gammas != out.spec.gammas {
            Some("the alpha/gamma grid")
        } else if s.experiments != out.spec.experiments || s.steps != out.spec.steps {
            Some("experiments or steps")
        } else if s.seed != out.spec.seed {
            Some("seed")
        } else if s.arithmetic != out.spec.arithmetic || s.base != out.spec.base {
            Some("learning parameters")
        } else if s.model != out.spec.model || s.task != out.spec.task {
            Some("task or model")
        } else if p.sim != out.sim {
            Some("world, link or greedy evaluation")
        } else {
            None
        };
        if let Some(what) = what {
            return Err(MergeError::Mismatch { shard: k + 2, what });
        }
        out.shards.extend(p.shards);
        if out.sim.is_some() {
            for r in p.runs {
                match out
                    .runs
                    .iter()
                    .find(|x| (x.cell, x.experiment) == (r.cell, r.experiment))
                {
                    Some(existing) if *existing != r => {
                        return Err(MergeError::RunConflict {
                            cell: r.cell,
                            experiment: r.experiment,
                        })
                    }
                    Some(_) => {}
                    None => out.runs.push(r),
                }
            }
            continue;
        }
        for c in p.cells {
            match out.cells.iter().find(|x| x.cell == c.cell) {
                Some(existing) if *existing != c => {
                    return Err(MergeError::Conflict {
                        cell: c.cell,
                        alpha: c.alpha,
                        gamma: c.gamma,
                    })
                }
                Some(_) => {}
                None => out.cells.push(c),
            }
        }
    }
    if let Some(sim) = &out.sim {
        out.runs.sort_by_key(|r| (r.cell, r.experiment));
        out.cells = sim::summarise_all(&out.spec, sim, &out.runs);
    }
    out.cells.sort_by_key(|c| c.cell);
    out.shards.sort_by_key(|s| (s.count, s.index));
    out.shards.dedup();
    if out.missing_cells().is_empty() {
        out.shards.clear();
    }
    Ok(out)
}

impl SweepResult {
    /// Cell indices of the grid with no result here (on the brick: not all of whose
    /// experiments are here).
    pub fn missing_cells(&self) -> Vec<usize> {
        let whole = |x: &CellResult| self.sim.is_none() || x.experiments == self.spec.experiments;
        self.spec
            .cells()
            .into_iter()
            .map(|(c, _, _)| c)
            .filter(|c| !self.cells.iter().any(|x| x.cell == *c && whole(x)))
            .collect()
    }

    /// The `n` cells with the lowest thesis-style mean step learned (failures counted as the
    /// full run, as the thesis ranks its Figs 3.9/3.11); on the brick for a task without an
    /// optimal set, the `n` with the highest mean greedy reward.
    pub fn best_cells(&self, n: usize) -> Vec<&CellResult> {
        let mut v: Vec<&CellResult> = self.cells.iter().collect();
        if self.sim.as_ref().is_some_and(|s| !s.optimal) {
            // No optimal set, so no step learned: the highest greedy reward is best.
            let key = |c: &CellResult| c.greedy_reward_mean.unwrap_or(f64::NEG_INFINITY);
            v.sort_by(|a, b| key(b).total_cmp(&key(a)));
        } else {
            v.sort_by(|a, b| a.mean_step_thesis.total_cmp(&b.mean_step_thesis));
        }
        v.truncate(n);
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_parses_and_partitions() {
        let s: Shard = "2/3".parse().unwrap();
        assert_eq!(s.to_string(), "2/3");
        assert!("0/3".parse::<Shard>().is_err());
        assert!("4/3".parse::<Shard>().is_err());
        assert!("x".parse::<Shard>().is_err());
        let shards: Vec<Shard> = (1..=3).map(|i| Shard { index: i, count: 3 }).collect();
        for c in 0..36 {
            assert_eq!(shards.iter().filter(|s| s.has(c)).count(), 1);
        }
    }

    #[test]
    fn seeds_differ_by_cell_and_experiment() {
        let a = experiment_seed(1, 0, 0);
        assert_ne!(a, experiment_seed(1, 0, 1));
        assert_ne!(a, experiment_seed(1, 1, 0));
        assert_ne!(a, experiment_seed(2, 0, 0));
        assert_eq!(a, experiment_seed(1, 0, 0));
    }
}
