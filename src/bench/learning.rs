//! `nxt-learn bench learning`: the table of [`nxt_learn::study`]'s rows.

use super::Table;
use nxt_learn::study::{Paired, Row, Spec};

/// The rows as a table (docs/measurements.md has them).
pub fn table(rows: &[Row], spec: &Spec) -> Table {
    let seeds = match (spec.seeds.first(), spec.seeds.last()) {
        (Some(a), Some(b)) => format!("seeds {a}-{b} ({} runs a row)", spec.seeds.len()),
        _ => "no seeds".into(),
    };
    let mut t = Table::new(
        format!(
            "learning: {seeds}, greedy reward over {} episodes x {} steps, {} threads",
            spec.eval_episodes,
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
            "greedy % of best (mean [95% CI], min)",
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
        let mut cells = names(r);
        cells.extend([
            r.steps.to_string(),
            success,
            rate,
            opt(r.steps_to_learn_median),
            opt(r.steps_to_learn_p90),
            greedy_cell(r),
            r.reference
                .as_ref()
                .map_or_else(|| "-".into(), |b| format!("{:.3} ({})", b.reward, b.method)),
            format!("{:.3}", r.learning_reward_median),
            format!("{:.0}", r.gap_p50_ms),
            format!("{:.1}", r.wall_s),
        ]);
        t.row(cells);
    }
    t
}

/// The greedy column: the mean with its interval (when there is one), then the lowest run.
fn greedy_cell(r: &Row) -> String {
    let (Some(mean), Some(min)) = (r.greedy_fraction_mean, r.greedy_fraction_min) else {
        return "-".into();
    };
    match r.greedy_fraction_interval {
        Some((lo, hi)) => format!(
            "{:.1} [{:.1}, {:.1}], {:.1}",
            100.0 * mean,
            100.0 * lo,
            100.0 * hi,
            100.0 * min
        ),
        None => format!("{:.1}, {:.1}", 100.0 * mean, 100.0 * min),
    }
}

/// The cells that name a row: task, world, link, and the agent (with its fleet size).
fn names(r: &Row) -> Vec<String> {
    let agent = if r.bricks > 1 {
        format!("{}, {} bricks sharing", r.agent, r.bricks)
    } else {
        r.agent.clone()
    };
    vec![r.task.clone(), r.world.clone(), r.link.clone(), agent]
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
    let pair = |(a, b): (u64, u64)| format!("{a} / {b}");
    let (mut learning, mut greedy) = (vec!["-".to_string(); 3], vec!["-".to_string(); 2]);
    if let Some(l) = &p.learning {
        learning = vec![
            pair((l.only_here, l.only_there)),
            pair(l.sooner_later),
            format!("{:+}", l.steps_median_difference),
        ];
    }
    if let Some(g) = &p.greedy {
        greedy = vec![
            match g.points_se {
                Some(se) => format!("{:+.1} ± {se:.1}", g.points_mean),
                None => format!("{:+.1}", g.points_mean),
            },
            pair(g.better_worse),
        ];
    }
    let mut cells = names(r);
    cells.push(p.seeds.to_string());
    cells.extend(learning);
    cells.extend(greedy);
    cells
}
