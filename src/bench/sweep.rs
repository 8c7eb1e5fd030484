//! Benchmark: offline sweep throughput (agent steps per second) over the full 36-cell thesis
//! grid on the frequentist wander-1 model, once in f64 and once in fixed:10000, using every
//! core rayon finds.

use std::time::Instant;

use super::Table;
use nxt_learn::learn::Arithmetic;
use nxt_learn::model::{ModelKind, OfflineModel};
use nxt_learn::sweep::{self, SweepSpec};
use nxt_learn::task::Task;

/// Run the sweep benchmark; `quick` uses 2 experiments per cell instead of 40.
pub fn run(quick: bool) -> anyhow::Result<Table> {
    let task = Task::load("wander1")?;
    let model = OfflineModel::load(&ModelKind::Frequentist)?;
    let optimal = task
        .optimal()
        .ok_or_else(|| anyhow::anyhow!("task wander1 lost its [optimal] set"))?;
    let experiments = if quick { 2 } else { 40 };
    let threads = rayon::current_num_threads();
    let mut table = Table::new(
        format!(
            "sweep throughput: wander1 frequentist, 6x6 alpha/gamma grid, {experiments} experiments x 2000 steps per cell, {threads} threads"
        ),
        &["arithmetic", "cells", "steps", "seconds", "steps/s", "success %"],
    );
    for arithmetic in [Arithmetic::F64, Arithmetic::Fixed { fp: 10000 }] {
        let spec = SweepSpec {
            task: task.name().into(),
            model: "frequentist".into(),
            alphas: vec![0.01, 0.02, 0.05, 0.1, 0.2, 0.4],
            gammas: vec![0.0, 0.2, 0.4, 0.6, 0.8, 0.9],
            experiments,
            steps: 2000,
            seed: 1,
            arithmetic,
            base: task.learning().clone(),
        };
        let started = Instant::now();
        let r = sweep::run(&spec, &model, optimal, None, &|| {});
        let secs = started.elapsed().as_secs_f64();
        let steps = r.cells.len() as u64 * u64::from(experiments) * spec.steps;
        let successes: u32 = r.cells.iter().map(|c| c.successes).sum();
        let runs = r.cells.len() as f64 * f64::from(experiments);
        table.row(vec![
            arithmetic.to_string(),
            r.cells.len().to_string(),
            steps.to_string(),
            format!("{secs:.3}"),
            format!("{:.0}", steps as f64 / secs.max(1e-9)),
            format!("{:.1}", 100.0 * f64::from(successes) / runs),
        ]);
    }
    Ok(table)
}
