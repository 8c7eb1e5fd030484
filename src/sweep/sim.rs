//! The sweep on the virtual brick: every experiment of every (α, γ) cell is a full learning
//! run at `--speed max`, in this process, made and measured by `nxt-learn bench learning`'s
//! [`Runner`] (no trace, a checkpoint only at the end, no run directory kept). Each run's
//! measures are kept in [`RunRecord`]s and the cells are summarised from them, so a shard may
//! hold any part of a cell: a [`Shard`] takes job `j = cell · experiments + experiment` when
//! `j % n + 1 == i`.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{experiment_seed, summarise, CellResult, Outcome, Shard, SweepResult, SweepSpec};
use crate::sim::link_model::LinkModelKind;
use crate::study::{AgentSpec, Case, Runner, Spec};
use nxt_common::stats::{percentile_of, wilson};

/// Greedy episodes a sweep cell's policies are evaluated over: fewer than `bench learning`'s
/// [`crate::study::EVAL_EPISODES`], since a sweep evaluates every run's policy (720 in the
/// wander-3 study) and compares cells by their mean over many runs, not single policies.
const SWEEP_EVAL_EPISODES: usize = 3;

/// What a sweep on the virtual brick ran on, beside its [`SweepSpec`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SimSettings {
    /// The world.
    pub world: String,
    /// The sim link's timing model (`none`, `usb`, `bluetooth`, …).
    pub link: String,
    /// Steps of each greedy evaluation of a learned policy, per evaluation seed (0: none).
    pub eval_steps: u64,
    /// The task has an optimal set, so success and steps to learn are measured.
    pub optimal: bool,
}

/// One learning run of a brick sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Cell index.
    pub cell: usize,
    /// Experiment index in the cell.
    pub experiment: u32,
    /// The run's seed ([`experiment_seed`]).
    pub seed: u64,
    /// The final greedy policy is optimal (`None`: the task has no optimal set).
    pub optimal: Option<bool>,
    /// Steps to learn; the run's length when it never learned.
    pub steps_to_learn: u64,
    /// Mean reward per step while learning.
    pub learning_reward: f64,
    /// The final greedy policy's reward per step (`None`: not evaluated).
    pub greedy_reward: Option<f64>,
    /// The final greedy policy, 1-based actions as in the thesis.
    pub policy: String,
}

/// The job indices of one shard (or all): `cell · experiments + experiment`.
fn jobs(spec: &SweepSpec, shard: Option<Shard>) -> Vec<(usize, u32)> {
    let per = spec.experiments as usize;
    (0..spec.cells().len() * per)
        .filter(|j| shard.is_none_or(|s| s.has(*j)))
        .map(|j| (j / per, (j % per) as u32))
        .collect()
}

/// How many learning runs [`run`] makes for this shard.
pub fn job_count(spec: &SweepSpec, shard: Option<Shard>) -> usize {
    jobs(spec, shard).len()
}

/// TOML text of a number, so a cell's α or γ goes into the task file as it is given.
fn toml_float(x: f64) -> String {
    // Debug keeps the point (`0.0`), which TOML needs to read a float.
    format!("{x:?}")
}

/// Run the sweep (or one shard) of task `task` (name or path) on the virtual brick;
/// `progress` is called once per finished learning run.
pub fn run(
    spec: &SweepSpec,
    task: &str,
    sim: &SimSettings,
    link: LinkModelKind,
    shard: Option<Shard>,
    progress: &(dyn Fn() + Sync),
) -> anyhow::Result<SweepResult> {
    let cells = spec.cells();
    let bench = Spec {
        cases: vec![Case {
            task: task.to_string(),
            world: Some(sim.world.clone()),
            steps: Some(spec.steps),
        }],
        links: vec![link],
        agents: cells
            .iter()
            .map(|(_, a, g)| AgentSpec {
                label: format!("alpha={a},gamma={g}"),
                keys: vec![
                    ("alpha".to_string(), toml_float(*a)),
                    ("gamma".to_string(), toml_float(*g)),
                ],
            })
            .collect(),
        bricks: vec![1],
        seeds: Vec::new(),
        steps: None,
        eval_steps: sim.eval_steps,
        eval_episodes: SWEEP_EVAL_EPISODES,
        keep: None,
        pipeline: crate::pipeline::PipelineMode::Auto,
    };
    let runner = Runner::new(&bench)?;
    let runs = jobs(spec, shard)
        .par_iter()
        .map(|&(c, e)| {
            let seed = experiment_seed(spec.seed, c, e);
            let m = runner.learn(0, 0, c, seed)?;
            let greedy_reward = match sim.eval_steps {
                0 => None,
                _ => Some(runner.greedy_reward(0, 0, &m.policy)?),
            };
            progress();
            Ok(RunRecord {
                cell: c,
                experiment: e,
                seed,
                optimal: m.optimal,
                steps_to_learn: m.steps_to_learn,
                learning_reward: m.learning_reward,
                greedy_reward,
                policy: m
                    .policy
                    .iter()
                    .map(|a| (a + 1).to_string())
                    .collect::<Vec<_>>()
                    .join(" "),
            })
        })
        .collect::<anyhow::Result<Vec<RunRecord>>>()?;
    Ok(SweepResult {
        spec: spec.clone(),
        shards: shard.into_iter().collect(),
        cells: summarise_all(spec, sim, &runs),
        sim: Some(sim.clone()),
        runs,
    })
}

/// The cells that have runs in `runs` (sorted by cell, then experiment), each summarised from
/// its runs.
pub fn summarise_all(spec: &SweepSpec, sim: &SimSettings, runs: &[RunRecord]) -> Vec<CellResult> {
    spec.cells()
        .into_iter()
        .filter_map(|(c, alpha, gamma)| {
            let mine: Vec<&RunRecord> = runs.iter().filter(|r| r.cell == c).collect();
            (!mine.is_empty()).then(|| summarise_cell(c, alpha, gamma, spec.steps, sim, &mine))
        })
        .collect()
}

fn summarise_cell(
    c: usize,
    alpha: f64,
    gamma: f64,
    steps: u64,
    sim: &SimSettings,
    runs: &[&RunRecord],
) -> CellResult {
    let outcomes: Vec<Outcome> = runs
        .iter()
        .map(|r| Outcome {
            step_learned: (r.optimal == Some(true)).then_some(r.steps_to_learn),
            estimator: None,
            overflows: 0,
        })
        .collect();
    let mut cell = summarise(c, alpha, gamma, steps, &outcomes);
    let n = runs.len() as u64;
    if sim.optimal {
        let to_learn: Vec<u64> = runs.iter().map(|r| r.steps_to_learn).collect();
        cell.success_interval = Some(wilson(u64::from(cell.successes), n));
        cell.steps_to_learn_median = percentile_of(&to_learn, 50.0);
        cell.steps_to_learn_p90 = percentile_of(&to_learn, 90.0);
    }
    let greedy: Vec<f64> = runs.iter().filter_map(|r| r.greedy_reward).collect();
    if !greedy.is_empty() {
        cell.greedy_reward_mean = Some(greedy.iter().sum::<f64>() / greedy.len() as f64);
        cell.greedy_reward_min = Some(greedy.iter().copied().fold(f64::INFINITY, f64::min));
    }
    cell.learning_reward_mean =
        Some(runs.iter().map(|r| r.learning_reward).sum::<f64>() / n.max(1) as f64);
    cell
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(experiments: u32) -> SweepSpec {
        SweepSpec {
            task: "wander1".into(),
            model: "virtual brick".into(),
            alphas: vec![0.1, 0.2],
            gammas: vec![0.0, 0.9, 0.5],
            experiments,
            steps: 10,
            seed: 1,
            arithmetic: nxt_core::learn::Arithmetic::F64,
            base: nxt_core::task::Task::load("wander1")
                .unwrap()
                .learning()
                .clone(),
        }
    }

    #[test]
    fn shards_split_cells_by_experiment() {
        let s = spec(4);
        let all = jobs(&s, None);
        assert_eq!(all.len(), 24);
        assert_eq!(all[5], (1, 1));
        let mut joined: Vec<(usize, u32)> = (1..=5)
            .flat_map(|i| jobs(&s, Some(Shard { index: i, count: 5 })))
            .collect();
        joined.sort();
        assert_eq!(joined, all);
        // A shard takes part of a cell, not whole cells.
        assert_eq!(
            jobs(&s, Some(Shard { index: 2, count: 3 }))[..2],
            [(0, 1), (1, 0)]
        );
    }

    #[test]
    fn floats_go_into_toml_as_floats() {
        assert_eq!(toml_float(0.0), "0.0");
        assert_eq!(toml_float(0.02), "0.02");
        assert_eq!(toml_float(1.0), "1.0");
    }
}
