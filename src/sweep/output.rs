//! Writing and reading a sweep directory: `sweep.csv` (one row per cell), `sweep.json` (the
//! spec and every cell, read back by `sweep merge`) and SVG heatmaps of mean step learned,
//! mean Q-estimator and success rate (thesis Figs 3.9–3.12).

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{heatmap, CellResult, OutputError, SweepResult};
use crate::run::outputs::cells;

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or(String::new(), |x| format!("{x:.digits$}"))
}

/// The columns of a cell every sweep writes: the thesis's measures (Figs 3.9–3.12).
#[derive(Serialize)]
struct CellColumns {
    #[serde(serialize_with = "cells::display")]
    alpha: f64,
    #[serde(serialize_with = "cells::display")]
    gamma: f64,
    experiments: u32,
    successes: Option<u32>,
    success_rate: String,
    mean_step: String,
    median_step: String,
    sd_step: String,
    sem_step: String,
    mean_step_thesis: String,
    mean_estimator: String,
    overflows: u64,
}

/// The learning measures a sweep on the brick adds after [`CellColumns`].
#[derive(Serialize)]
struct LearningColumns {
    success_ci_low: String,
    success_ci_high: String,
    steps_to_learn_median: Option<u64>,
    steps_to_learn_p90: Option<u64>,
    greedy_reward_mean: String,
    greedy_reward_min: String,
    learning_reward_mean: String,
}

impl CellColumns {
    /// A cell's columns; `optimal`: the task has an optimal set, so success and the steps
    /// to learn it mean something (on the model they always do).
    fn of(c: &CellResult, optimal: bool) -> Self {
        let rate = f64::from(c.successes) / f64::from(c.experiments.max(1));
        let when = |text: String| if optimal { text } else { String::new() };
        Self {
            alpha: c.alpha,
            gamma: c.gamma,
            experiments: c.experiments,
            successes: optimal.then_some(c.successes),
            success_rate: when(format!("{rate:.4}")),
            mean_step: opt(c.mean_step, 2),
            median_step: opt(c.median_step, 1),
            sd_step: opt(c.sd_step, 2),
            sem_step: opt(c.sem_step, 2),
            mean_step_thesis: when(format!("{:.2}", c.mean_step_thesis)),
            mean_estimator: opt(c.mean_estimator, 4),
            overflows: c.overflows,
        }
    }
}

impl LearningColumns {
    fn of(c: &CellResult) -> Self {
        Self {
            success_ci_low: opt(c.success_interval.map(|i| i.0), 4),
            success_ci_high: opt(c.success_interval.map(|i| i.1), 4),
            steps_to_learn_median: c.steps_to_learn_median,
            steps_to_learn_p90: c.steps_to_learn_p90,
            greedy_reward_mean: opt(c.greedy_reward_mean, 4),
            greedy_reward_min: opt(c.greedy_reward_min, 4),
            learning_reward_mean: opt(c.learning_reward_mean, 4),
        }
    }
}

/// The CSV text: one row per cell, through the csv crate from the rows above. A sweep on
/// the brick adds the learning measures; there, success and step columns are empty for a
/// task without an optimal set, and the Q-estimator is not measured.
pub fn to_csv(r: &SweepResult) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    for c in &r.cells {
        // Into memory, rows of numbers and digits cannot fail to serialise.
        let _ = match &r.sim {
            None => w.serialize(CellColumns::of(c, true)),
            Some(sim) => w.serialize((CellColumns::of(c, sim.optimal), LearningColumns::of(c))),
        };
    }
    let bytes = w.into_inner().ok().unwrap_or_default();
    String::from_utf8(bytes).unwrap_or_default()
}

fn write(path: &Path, text: &str) -> Result<(), OutputError> {
    std::fs::write(path, text).map_err(|source| OutputError::Io {
        action: "write",
        path: path.display().to_string(),
        source,
    })
}

/// Write `sweep.csv`, `sweep.json` and the heatmaps into `dir` (created if missing).
/// Returns the files written.
pub fn write_dir(r: &SweepResult, dir: &Path) -> Result<Vec<PathBuf>, OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError::Io {
        action: "create",
        path: dir.display().to_string(),
        source,
    })?;
    let csv = dir.join("sweep.csv");
    write(&csv, &to_csv(r))?;
    let json = dir.join("sweep.json");
    let text = serde_json::to_string_pretty(r).map_err(|e| OutputError::Json {
        path: json.display().to_string(),
        message: e.to_string(),
    })?;
    write(&json, &text)?;
    let mut files = vec![csv, json];
    files.extend(heatmap::write_all(r, dir)?);
    Ok(files)
}

/// Read `DIR/sweep.json`.
pub fn read_dir(dir: &Path) -> Result<SweepResult, OutputError> {
    let path = dir.join("sweep.json");
    let text = std::fs::read_to_string(&path).map_err(|source| OutputError::Io {
        action: "read",
        path: path.display().to_string(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| OutputError::Json {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}
