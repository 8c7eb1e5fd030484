//! SVG heatmaps of a sweep over the (α, γ) grid, one value per cell with its number printed
//! in it, like thesis Figs 3.9–3.12, and a colour scale beside it from the lowest value to the
//! highest. Empty cells (no success, not run) are grey. A sweep on the virtual brick draws
//! the learning measures it has instead of the Q-estimator.

use std::path::{Path, PathBuf};

use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{OutputError, SweepResult};

/// One heatmap: file name, title, value per cell, number format, and whether low is good.
struct Map<'a> {
    file: &'a str,
    title: String,
    values: Vec<Option<f64>>,
    digits: usize,
    low_is_good: bool,
}

/// One value per cell of the grid, in cell order (`None` where the cell has none here).
fn grid(r: &SweepResult, f: &dyn Fn(&super::CellResult) -> Option<f64>) -> Vec<Option<f64>> {
    r.spec
        .cells()
        .iter()
        .map(|(c, _, _)| r.cells.iter().find(|x| x.cell == *c).and_then(f))
        .collect()
}

/// Draw every heatmap of `r` into `dir`.
pub(crate) fn write_all(r: &SweepResult, dir: &Path) -> Result<Vec<PathBuf>, OutputError> {
    let grid = |f: &dyn Fn(&super::CellResult) -> Option<f64>| grid(r, f);
    if let Some(sim) = &r.sim {
        return draw_all(r, dir, &sim_maps(r, sim));
    }
    let what = format!(
        "{} on the {} model, {} experiments x {} steps, {}",
        r.spec.task, r.spec.model, r.spec.experiments, r.spec.steps, r.spec.arithmetic
    );
    let maps = [
        step_learned_map(r, &what),
        high_is_good(
            "heatmap-q-estimator.svg",
            format!("Mean Q-estimator of s1 - {what}"),
            grid(&|c| c.mean_estimator),
            2,
        ),
        success_map(r, &what),
    ];
    draw_all(r, dir, &maps)
}

/// The maps of a sweep on the brick: step learned and success where the task has an optimal
/// set, the greedy reward where it was evaluated, and the reward while learning.
fn sim_maps(r: &SweepResult, sim: &super::sim::SimSettings) -> Vec<Map<'static>> {
    let grid = |f: &dyn Fn(&super::CellResult) -> Option<f64>| grid(r, f);
    let what = format!(
        "{} on the virtual brick ({}, link {}), {} runs x {} steps",
        r.spec.task, sim.world, sim.link, r.spec.experiments, r.spec.steps
    );
    let mut maps = Vec::new();
    if sim.optimal {
        maps.push(step_learned_map(r, &what));
        maps.push(success_map(r, &what));
    }
    if sim.eval_steps > 0 {
        maps.push(high_is_good(
            "heatmap-greedy-reward.svg",
            format!("Greedy reward per step of the learned policy - {what}"),
            grid(&|c| c.greedy_reward_mean),
            3,
        ));
    }
    maps.push(high_is_good(
        "heatmap-learning-reward.svg",
        format!("Reward per step while learning - {what}"),
        grid(&|c| c.learning_reward_mean),
        3,
    ));
    maps
}

/// A map whose best cells are its highest values.
fn high_is_good(
    file: &'static str,
    title: String,
    values: Vec<Option<f64>>,
    digits: usize,
) -> Map<'static> {
    Map {
        file,
        title,
        values,
        digits,
        low_is_good: false,
    }
}

/// The mean step learned over the successes; `what` says which sweep.
fn step_learned_map(r: &SweepResult, what: &str) -> Map<'static> {
    Map {
        file: "heatmap-step-learned.svg",
        title: format!("Mean step learned (successes) - {what}"),
        values: grid(r, &|c| c.mean_step),
        digits: 0,
        low_is_good: true,
    }
}

/// The share of the experiments that learned the optimal policy; `what` says which sweep.
fn success_map(r: &SweepResult, what: &str) -> Map<'static> {
    high_is_good(
        "heatmap-success.svg",
        format!("Success rate - {what}"),
        grid(r, &|c| {
            Some(f64::from(c.successes) / f64::from(c.experiments.max(1)))
        }),
        2,
    )
}

fn draw_all(r: &SweepResult, dir: &Path, maps: &[Map<'_>]) -> Result<Vec<PathBuf>, OutputError> {
    let mut out = Vec::new();
    for m in maps {
        let path = dir.join(m.file);
        draw(r, m, &path).map_err(|message| OutputError::Plot {
            path: path.display().to_string(),
            message,
        })?;
        out.push(path);
    }
    Ok(out)
}

/// Colour from good (green) through yellow to bad (red).
fn colour(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let (r, g) = if t < 0.5 {
        (2.0 * t, 1.0)
    } else {
        (1.0, 2.0 * (1.0 - t))
    };
    RGBColor((55.0 + 200.0 * r) as u8, (55.0 + 180.0 * g) as u8, 80)
}

/// Width of the colour scale's strip, in pixels.
const SCALE_W: u32 = 110;

/// The colour scale: a bar from the highest value (top) to the lowest, labelled at both
/// ends, and which end is good.
fn draw_scale<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    m: &Map<'_>,
    lo: f64,
    hi: f64,
) -> Result<(), String> {
    let (top, bottom, x) = (70i32, 470i32, 10i32);
    let n = 40;
    let span = if hi > lo { hi - lo } else { 1.0 };
    for i in 0..n {
        // Band i from the top: value falling from hi to lo.
        let value = hi - (hi - lo) * (f64::from(i) + 0.5) / f64::from(n);
        let t = (value - lo) / span;
        let fill = colour(if m.low_is_good { t } else { 1.0 - t });
        let y0 = top + (bottom - top) * i / n;
        let y1 = top + (bottom - top) * (i + 1) / n;
        area.draw(&Rectangle::new([(x, y0), (x + 20, y1)], fill.filled()))
            .map_err(|e| e.to_string())?;
    }
    area.draw(&Rectangle::new([(x, top), (x + 20, bottom)], BLACK))
        .map_err(|e| e.to_string())?;
    let font = ("sans-serif", 13);
    let value = |v: f64| format!("{v:.prec$}", prec = m.digits);
    area.draw(&Text::new(value(hi), (x + 26, top - 6), font))
        .map_err(|e| e.to_string())?;
    area.draw(&Text::new(value(lo), (x + 26, bottom - 8), font))
        .map_err(|e| e.to_string())?;
    let good = if m.low_is_good {
        "low is good"
    } else {
        "high is good"
    };
    area.draw(&Text::new(good, (x - 4, bottom + 16), font))
        .map_err(|e| e.to_string())?;
    Ok(())
}

fn draw(r: &SweepResult, m: &Map<'_>, path: &Path) -> Result<(), String> {
    let (na, ng) = (r.spec.alphas.len(), r.spec.gammas.len());
    let root = SVGBackend::new(path, (760 + SCALE_W, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (plot, scale) = root.split_horizontally(760);
    let mut chart = ChartBuilder::on(&plot)
        .caption(&m.title, ("sans-serif", 15))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d((0..na).into_segmented(), (0..ng).into_segmented())
        .map_err(|e| e.to_string())?;
    let alphas = r.spec.alphas.clone();
    let gammas = r.spec.gammas.clone();
    let label = |v: &SegmentValue<usize>, axis: &[f64]| match v {
        SegmentValue::CenterOf(i) => axis.get(*i).map_or(String::new(), |x| x.to_string()),
        _ => String::new(),
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("learning rate alpha")
        .y_desc("discount rate gamma")
        .x_labels(na + 1)
        .y_labels(ng + 1)
        .x_label_formatter(&|v| label(v, &alphas))
        .y_label_formatter(&|v| label(v, &gammas))
        .draw()
        .map_err(|e| e.to_string())?;
    let present: Vec<f64> = m.values.iter().flatten().copied().collect();
    let lo = present.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = present.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = if hi > lo { hi - lo } else { 1.0 };
    let mut rects = Vec::new();
    let mut texts = Vec::new();
    let style =
        TextStyle::from(("sans-serif", 14).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    for ai in 0..na {
        for gi in 0..ng {
            let v = m.values[ai * ng + gi];
            let fill = match v {
                Some(x) => {
                    let t = (x - lo) / span;
                    colour(if m.low_is_good { t } else { 1.0 - t })
                }
                None => RGBColor(200, 200, 200),
            };
            rects.push(Rectangle::new(
                [
                    (SegmentValue::Exact(ai), SegmentValue::Exact(gi)),
                    (SegmentValue::Exact(ai + 1), SegmentValue::Exact(gi + 1)),
                ],
                fill.filled(),
            ));
            let text = v.map_or("-".to_string(), |x| format!("{x:.prec$}", prec = m.digits));
            texts.push(Text::new(
                text,
                (SegmentValue::CenterOf(ai), SegmentValue::CenterOf(gi)),
                style.clone(),
            ));
        }
    }
    chart.draw_series(rects).map_err(|e| e.to_string())?;
    chart.draw_series(texts).map_err(|e| e.to_string())?;
    if !present.is_empty() {
        draw_scale(&scale, m, lo, hi)?;
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}
