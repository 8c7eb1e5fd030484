//! Writing and reading a sweep directory: `sweep.csv` (one row per cell), `sweep.json` (the
//! spec and every cell, read back by `sweep merge`) and SVG heatmaps of mean step learned,
//! mean Q-estimator and success rate (thesis Figs 3.9–3.12).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::{heatmap, OutputError, SweepResult};

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or(String::new(), |x| format!("{x:.digits$}"))
}

/// The CSV text: one row per cell.
pub fn to_csv(r: &SweepResult) -> String {
    if let Some(sim) = &r.sim {
        return to_csv_sim(r, sim);
    }
    let mut out = String::from(
        "alpha,gamma,experiments,successes,success_rate,mean_step,median_step,sd_step,sem_step,mean_step_thesis,mean_estimator,overflows\n",
    );
    for c in &r.cells {
        let _ = writeln!(
            out,
            "{},{},{},{},{:.4},{},{},{},{},{:.2},{},{}",
            c.alpha,
            c.gamma,
            c.experiments,
            c.successes,
            f64::from(c.successes) / f64::from(c.experiments.max(1)),
            opt(c.mean_step, 2),
            opt(c.median_step, 1),
            opt(c.sd_step, 2),
            opt(c.sem_step, 2),
            c.mean_step_thesis,
            opt(c.mean_estimator, 4),
            c.overflows
        );
    }
    out
}

/// The CSV of a sweep on the brick: the model sweep's columns, then the learning measures.
/// Success and step columns are empty for a task without an optimal set; the Q-estimator is
/// not measured on the brick.
fn to_csv_sim(r: &SweepResult, sim: &super::sim::SimSettings) -> String {
    let mut out = String::from(
        "alpha,gamma,experiments,successes,success_rate,mean_step,median_step,sd_step,sem_step,mean_step_thesis,mean_estimator,overflows,success_ci_low,success_ci_high,steps_to_learn_median,steps_to_learn_p90,greedy_reward_mean,greedy_reward_min,learning_reward_mean\n",
    );
    let int = |v: Option<u64>| v.map_or(String::new(), |x| x.to_string());
    for c in &r.cells {
        let rate = f64::from(c.successes) / f64::from(c.experiments.max(1));
        let (successes, rate, thesis) = if sim.optimal {
            (
                c.successes.to_string(),
                format!("{rate:.4}"),
                format!("{:.2}", c.mean_step_thesis),
            )
        } else {
            Default::default()
        };
        let _ = writeln!(
            out,
            "{},{},{},{successes},{rate},{},{},{},{},{thesis},,{},{},{},{},{},{},{},{}",
            c.alpha,
            c.gamma,
            c.experiments,
            opt(c.mean_step, 2),
            opt(c.median_step, 1),
            opt(c.sd_step, 2),
            opt(c.sem_step, 2),
            c.overflows,
            opt(c.success_interval.map(|i| i.0), 4),
            opt(c.success_interval.map(|i| i.1), 4),
            int(c.steps_to_learn_median),
            int(c.steps_to_learn_p90),
            opt(c.greedy_reward_mean, 4),
            opt(c.greedy_reward_min, 4),
            opt(c.learning_reward_mean, 4),
        );
    }
    out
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
