//! `nxt-learn bench learning`: the table of [`nxt_learn::study`]'s rows.

use super::Table;
use nxt_learn::study::{Paired, Row, Spec, EVAL_SEEDS};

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

/// The rows that name another agent than the first, each seed by seed against the first
/// agent's row of its task, world, link and fleet size; `None` when no row has one.
pub fn paired_table(rows: &[Row]) -> Option<Table> {
    let against = rows.iter().find_map(|r| r.paired.as_ref())?.against.clone();
    let mut t = Table::new(
        format!(
            "paired by seed with {against}: this row less that one (a seed gives both the same world and link noise)"
        ),
        &[
            "task",
            "world",
            "link",
            "agent",
            "seeds",
            "optimal only here / there",
            "learns sooner / later",
            "steps to learn, median difference",
            "greedy points (mean ± SE)",
            "greedy better / worse by > 1 point",
        ],
    );
    for r in rows {
        let Some(p) = &r.paired else { continue };
        t.row(paired_cells(r, p));
    }
    Some(t)
}

fn paired_cells(r: &Row, p: &Paired) -> Vec<String> {
    let pair = |a: Option<u64>, b: Option<u64>| match (a, b) {
        (Some(a), Some(b)) => format!("{a} / {b}"),
        _ => "-".into(),
    };
    vec![
        r.task.clone(),
        r.world.clone(),
        r.link.clone(),
        if r.bricks > 1 {
            format!("{}, {} bricks sharing", r.agent, r.bricks)
        } else {
            r.agent.clone()
        },
        p.seeds.to_string(),
        pair(p.optimal_only_here, p.optimal_only_there),
        pair(p.learned_sooner, p.learned_later),
        p.steps_difference_median
            .map_or_else(|| "-".into(), |d| format!("{d:+}")),
        match (p.greedy_points_mean, p.greedy_points_se) {
            (Some(m), Some(se)) => format!("{m:+.1} ± {se:.1}"),
            (Some(m), None) => format!("{m:+.1}"),
            _ => "-".into(),
        },
        pair(p.greedy_better, p.greedy_worse),
    ]
}
