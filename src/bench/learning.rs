//! `nxt-learn bench learning`: the table of [`nxt_learn::study`]'s rows.

use super::Table;
use nxt_learn::study::{Row, Spec, EVAL_SEEDS};

/// The rows as a table (docs/measurements.md has them).
pub fn table(rows: &[Row], spec: &Spec) -> Table {
    let seeds = match (spec.seeds.first(), spec.seeds.last()) {
        (Some(a), Some(b)) => format!("seeds {a}-{b} ({} runs a row)", spec.seeds.len()),
        _ => "no seeds".into(),
    };
    let mut t = Table::new(
        format!(
            "learning: {seeds}, greedy reward over {} x {} steps, {} threads",
            EVAL_SEEDS.len(),
            spec.eval_steps,
            rayon::current_num_threads()
        ),
        &[
            "task",
            "world",
            "link",
            "agent",
            "steps",
            "success",
            "rate % [95% CI]",
            "learn p50",
            "learn p90",
            "greedy % of best (mean, min)",
            "best",
            "reward while learning",
            "gap p50 ms",
            "wall s",
        ],
    );
    for r in rows {
        let (success, rate) = match (r.successes, r.success_interval) {
            (Some(k), Some((lo, hi))) => (
                format!("{k}/{}", r.runs),
                format!(
                    "{:.0} [{:.0}, {:.0}]",
                    100.0 * k as f64 / r.runs as f64,
                    100.0 * lo,
                    100.0 * hi
                ),
            ),
            _ => ("-".into(), "-".into()),
        };
        let opt = |x: Option<u64>| x.map_or_else(|| "-".into(), |v| v.to_string());
        t.row(vec![
            r.task.clone(),
            r.world.clone(),
            r.link.clone(),
            if r.bricks > 1 {
                format!("{}, {} bricks sharing", r.agent, r.bricks)
            } else {
                r.agent.clone()
            },
            r.steps.to_string(),
            success,
            rate,
            opt(r.steps_to_learn_median),
            opt(r.steps_to_learn_p90),
            match (r.greedy_fraction_mean, r.greedy_fraction_min) {
                (Some(mean), Some(min)) => format!("{:.1}, {:.1}", 100.0 * mean, 100.0 * min),
                _ => "-".into(),
            },
            r.reference
                .as_ref()
                .map_or_else(|| "-".into(), |b| format!("{:.3} ({})", b.reward, b.method)),
            format!("{:.3}", r.learning_reward_median),
            format!("{:.0}", r.gap_p50_ms),
            format!("{:.1}", r.wall_s),
        ]);
    }
    t
}
