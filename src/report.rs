//! SVG reports of a run directory (`nxt-learn report RUN_DIR`): moving-average reward, the
//! greedy policy over time, the visit-count heatmap, the step-timing histogram and, for runs
//! on the virtual brick, the trajectory in the arena.
//!
//! Reads only the files the run loop wrote (`steps.csv`, `policy.csv`, `q.json`,
//! `trace.jsonl`); the arena drawing is the world's own renderer
//! ([`crate::sim::render`]). Plots are drawn with plotters' SVG backend. Key function:
//! [`render`].

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::run::outputs::{self, QFile, RunFiles, StepRow};
use nxt_common::stats::{self, Bound};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A run file is missing or unreadable.
    #[error("{path}: {message} (is this a run directory made by `nxt-learn learn`?)")]
    Input {
        /// The file.
        path: String,
        /// What was wrong.
        message: String,
    },
    /// Drawing or writing an SVG failed.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The SVG being written.
        path: String,
        /// The plotters error.
        message: String,
    },
}

fn draw_err(path: &Path) -> impl Fn(String) -> ReportError + '_ {
    move |message| ReportError::Draw {
        path: path.display().to_string(),
        message,
    }
}

/// What [`render`] wrote.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Rendered {
    /// SVG files written.
    pub files: Vec<PathBuf>,
    /// Plots skipped and why (e.g. no trajectory on a real robot).
    pub skipped: Vec<String>,
}

/// Render every plot of `run_dir` into `out_dir` (created if needed).
pub fn render(run_dir: &Path, out_dir: &Path) -> Result<Rendered, ReportError> {
    std::fs::create_dir_all(out_dir).map_err(|e| ReportError::Draw {
        path: out_dir.display().to_string(),
        message: e.to_string(),
    })?;
    let steps_path = RunFiles(run_dir).steps();
    let (rows, bad) = outputs::read_steps(&steps_path).map_err(|e| ReportError::Input {
        path: steps_path.display().to_string(),
        message: e.source.to_string(),
    })?;
    if bad > 0 {
        tracing::warn!("{}: skipped {bad} unreadable lines", steps_path.display());
    }
    let mut out = Rendered::default();
    let reward = out_dir.join("reward.svg");
    reward_plot(&rows, &reward)?;
    out.files.push(reward);
    let timing = out_dir.join("timing.svg");
    timing_plot(&rows, &timing)?;
    out.files.push(timing);

    let q_path = RunFiles(run_dir).q();
    let q: Option<QFile> = std::fs::read(&q_path)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    match &q {
        Some(q) => {
            let visits = out_dir.join("visits.svg");
            visits_plot(q, &visits)?;
            out.files.push(visits);
        }
        None => out
            .skipped
            .push(format!("visits.svg: no readable {}", q_path.display())),
    }
    let policy_path = RunFiles(run_dir).policy();
    match outputs::read_policy_log(&policy_path) {
        Ok(changes) if !changes.is_empty() => {
            let (states, actions) = q
                .as_ref()
                .map(|q| (q.states.clone(), q.actions.clone()))
                .unwrap_or_default();
            let last = rows.last().map_or(0, |r| r.step + 1);
            let policy = out_dir.join("policy.svg");
            policy_plot(&changes, (&states, &actions), last, &policy)?;
            out.files.push(policy);
        }
        _ => out
            .skipped
            .push(format!("policy.svg: no readable {}", policy_path.display())),
    }
    match trajectory(run_dir, out_dir) {
        Ok(path) => out.files.push(path),
        Err(why) => out.skipped.push(format!("trajectory.svg: {why}")),
    }
    Ok(out)
}

/// Moving average of the reward (100 steps), plus the per-step reward faintly.
fn reward_plot(rows: &[StepRow], path: &Path) -> Result<(), ReportError> {
    let e = draw_err(path);
    let mut avg = crate::run::status::MovingAverage::new(100);
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.step as f64, avg.push(r.reward)))
        .collect();
    let x_max = rows.last().map_or(1.0, |r| r.step as f64 + 1.0);
    let (lo, hi) = rows.iter().fold((0.0f64, 0.0f64), |(lo, hi), r| {
        (lo.min(r.reward), hi.max(r.reward))
    });
    let root = SVGBackend::new(path, (900, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption("reward (moving average of 100 steps)", ("sans-serif", 20))
        .margin(10)
        .margin_right(30)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..x_max, (lo - 0.1)..(hi + 0.1))
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("step")
        .y_desc("reward")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(rows.iter().map(|r| {
            Circle::new(
                (r.step as f64, r.reward),
                1,
                RGBColor(200, 200, 200).filled(),
            )
        }))
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(LineSeries::new(pts, BLUE.stroke_width(2)))
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// Histogram of step periods (blue) and observation times (orange), 2 ms bins.
fn timing_plot(rows: &[StepRow], path: &Path) -> Result<(), ReportError> {
    let e = draw_err(path);
    let bin = 2.0;
    let max_ms = rows
        .iter()
        .map(|r| r.period_ms.max(r.observe_ms))
        .fold(0.0f64, f64::max)
        .max(bin);
    let n_bins = ((max_ms / bin).ceil() as usize + 1).min(2000);
    let upper: Vec<f64> = (1..=n_bins).map(|i| i as f64 * bin).collect();
    let periods = stats::histogram(rows.iter().map(|r| r.period_ms), &upper, Bound::Exclusive);
    let observes = stats::histogram(rows.iter().map(|r| r.observe_ms), &upper, Bound::Exclusive);
    let y_max = periods
        .iter()
        .chain(&observes)
        .copied()
        .max()
        .unwrap_or(1)
        .max(1);
    let root = SVGBackend::new(path, (900, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "step timing: period (blue), observation (orange)",
            ("sans-serif", 20),
        )
        .margin(10)
        .margin_right(30)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(
            0f64..(n_bins as f64 * bin),
            0usize..(y_max + y_max / 10 + 1),
        )
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("ms")
        .y_desc("steps")
        .x_label_formatter(&tick)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (h, color) in [
        (&periods, BLUE.mix(0.6)),
        (&observes, RGBColor(230, 120, 0).mix(0.6)),
    ] {
        chart
            .draw_series(h.iter().enumerate().filter(|(_, c)| **c > 0).map(|(i, c)| {
                let x0 = i as f64 * bin;
                Rectangle::new([(x0, 0), (x0 + bin, *c)], color.filled())
            }))
            .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// A colour for a count on a white-to-dark-blue scale.
fn heat(frac: f64) -> RGBColor {
    let f = frac.clamp(0.0, 1.0);
    let c = |lo: f64, hi: f64| (lo + (hi - lo) * f) as u8;
    RGBColor(c(255.0, 8.0), c(255.0, 48.0), c(255.0, 107.0))
}

/// Visits per (state, action), with the counts written in the cells.
fn visits_plot(q: &QFile, path: &Path) -> Result<(), ReportError> {
    let e = draw_err(path);
    let widest = q.visits.iter().map(Vec::len).max().unwrap_or(0);
    check_size(path, q.visits.len(), widest)?;
    let n_s = q.visits.len().max(1) as i32;
    let n_a = q.visits.first().map_or(1, |r| r.len().max(1)) as i32;
    let max = q.visits.iter().flatten().copied().max().unwrap_or(1).max(1) as f64;
    let height = (120 + 28 * n_s) as u32;
    let (states, actions) = (label_names(&q.states), label_names(&q.actions));
    let cell_w = 70.max(7 * longest(&actions) + 10);
    let label_w = 60.max(7 * longest(&states) + 20);
    let root =
        SVGBackend::new(path, (100 + label_w + cell_w * n_a as u32, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption("visits per state and action", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(label_w)
        .build_cartesian_2d((0..n_a - 1).into_segmented(), (0..n_s - 1).into_segmented())
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("action")
        .y_desc("state")
        .x_labels(n_a as usize)
        .y_labels(n_s as usize)
        .x_label_formatter(&|v| segment_name("a", &actions, v))
        .y_label_formatter(&|v| segment_name("s", &states, v))
        .draw()
        .map_err(|x| e(x.to_string()))?;
    let cells = q.visits.iter().enumerate().flat_map(|(s, row)| {
        row.iter()
            .enumerate()
            .map(move |(a, c)| (a as i32, s as i32, *c))
    });
    chart
        .draw_series(cells.clone().map(|(a, s, c)| {
            Rectangle::new(
                [
                    (SegmentValue::Exact(a), SegmentValue::Exact(s)),
                    (SegmentValue::Exact(a + 1), SegmentValue::Exact(s + 1)),
                ],
                heat(c as f64 / max).filled(),
            )
        }))
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(cells.map(|(a, s, c)| {
            let color = if (c as f64) / max > 0.5 { WHITE } else { BLACK };
            Text::new(
                c.to_string(),
                (SegmentValue::CenterOf(a), SegmentValue::CenterOf(s)),
                ("sans-serif", 12).into_font().color(&color),
            )
        }))
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// The name of segment `i` (the config's state or action name), else "s3" for segment 2
/// (1-based, as in the thesis); nothing off the centres.
fn segment_name(prefix: &str, names: &[String], v: &SegmentValue<i32>) -> String {
    match v {
        SegmentValue::CenterOf(i) => usize::try_from(*i)
            .ok()
            .and_then(|i| names.get(i))
            .cloned()
            .unwrap_or_else(|| format!("{prefix}{}", i + 1)),
        _ => String::new(),
    }
}

/// Names as labels: at most [`LABEL_CHARS`] characters each (they come from a file).
fn label_names(names: &[String]) -> Vec<String> {
    names
        .iter()
        .map(|n| match n.char_indices().nth(LABEL_CHARS) {
            Some((i, _)) => format!("{}…", &n[..i]),
            None => n.clone(),
        })
        .collect()
}

/// The longest name's length in characters, as pixels are reckoned from it.
fn longest(names: &[String]) -> u32 {
    names
        .iter()
        .map(|n| n.chars().count())
        .max()
        .unwrap_or(0)
        .min(LABEL_CHARS + 1) as u32
}

/// A table read from a file sizes a drawing only within the task limits: a damaged file with
/// a million rows is refused, not drawn a kilometre high.
fn check_size(path: &Path, states: usize, actions: usize) -> Result<(), ReportError> {
    use nxt_core::task::{MAX_ACTIONS, MAX_STATES};
    if states > MAX_STATES || actions > MAX_ACTIONS {
        return Err(ReportError::Input {
            path: path.display().to_string(),
            message: format!(
                "{states} states × {actions} actions is beyond any task ({MAX_STATES} × {MAX_ACTIONS} at most): a damaged file?"
            ),
        });
    }
    Ok(())
}

/// Longest label drawn for a state or action name.
const LABEL_CHARS: usize = 24;

/// An axis tick: no "-0.0" for a value that rounds to zero, no trailing "." or zeros.
fn tick(v: &f64) -> String {
    let v = if v.abs() < 5e-4 { 0.0 } else { *v };
    let s = format!("{v:.3}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        &s
    };
    s.to_string()
}

/// Colours for actions (up to nine distinct, then repeating).
const ACTION_COLORS: [RGBColor; 9] = [
    RGBColor(150, 150, 150),
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// The greedy action of every state over time: one band per state, coloured by action.
fn policy_plot(
    changes: &[(u64, Vec<usize>)],
    names: (&[String], &[String]),
    last_step: u64,
    path: &Path,
) -> Result<(), ReportError> {
    let (state_names, action_names) = (label_names(names.0), label_names(names.1));
    let widest = changes.iter().map(|(_, p)| p.len()).max().unwrap_or(0);
    let most = changes
        .iter()
        .flat_map(|(_, p)| p.iter().map(|a| a + 1))
        .max()
        .unwrap_or(0);
    check_size(path, widest, most.max(action_names.len()))?;
    let e = draw_err(path);
    let n_s = changes
        .iter()
        .map(|(_, p)| p.len())
        .max()
        .unwrap_or(1)
        .max(1) as i32;
    let n_a = action_names.len().max(
        changes
            .iter()
            .flat_map(|(_, p)| p.iter().map(|a| a + 1))
            .max()
            .unwrap_or(1),
    );
    let x_max = last_step.max(changes.last().map_or(0, |c| c.0) + 1) as f64;
    let legend_w = 60 + 7 * longest(&action_names);
    let label_w = 60.max(7 * longest(&state_names) + 20);
    let root = SVGBackend::new(
        path,
        (800 + legend_w, (140 + 26 * n_s.max(n_a as i32)) as u32),
    )
    .into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    // The legend has its own strip to the right: inside the plot it covered the bands.
    let (plot, legend) = root.split_horizontally(800);
    let title = "greedy policy over time (colour = action)";
    let mut chart = ChartBuilder::on(&plot)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .margin_right(30)
        .x_label_area_size(35)
        .y_label_area_size(label_w)
        .build_cartesian_2d(0f64..x_max, (0..n_s - 1).into_segmented())
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .x_desc("step")
        .y_desc("state")
        .y_labels(n_s as usize)
        .y_label_formatter(&|v| segment_name("s", &state_names, v))
        .x_label_formatter(&tick)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    let mut bands = Vec::new();
    for (i, (from, policy)) in changes.iter().enumerate() {
        let to = changes.get(i + 1).map_or(x_max, |n| n.0 as f64);
        for (s, a) in policy.iter().enumerate() {
            bands.push((*from as f64, to, s as i32, *a));
        }
    }
    chart
        .draw_series(bands.into_iter().map(|(x0, x1, s, a)| {
            Rectangle::new(
                [
                    (x0, SegmentValue::Exact(s)),
                    (x1, SegmentValue::Exact(s + 1)),
                ],
                ACTION_COLORS[a % ACTION_COLORS.len()].filled(),
            )
        }))
        .map_err(|x| e(x.to_string()))?;
    for a in 0..n_a {
        let color = ACTION_COLORS[a % ACTION_COLORS.len()];
        let name = action_names.get(a).map_or("", String::as_str);
        let y = 50 + 20 * a as i32;
        legend
            .draw(&Rectangle::new([(5, y - 5), (15, y + 5)], color.filled()))
            .map_err(|x| e(x.to_string()))?;
        legend
            .draw(&Text::new(
                format!("a{} {name}", a + 1),
                (22, y - 7),
                ("sans-serif", 14),
            ))
            .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// The trajectory of a sim run, drawn by the world's renderer (contacts highlighted).
fn trajectory(run_dir: &Path, out_dir: &Path) -> Result<PathBuf, String> {
    // Every segment of a resumed run, in step order: the robot's whole path.
    let segments = crate::trace::segment_files(run_dir);
    let Some((_, trace_path)) = segments.first() else {
        return Err("no trace.jsonl (recorded with --no-record?)".into());
    };
    let mut track = Vec::new();
    for (_, file) in &segments {
        let (part, _) = crate::sim::render::read_track(file).map_err(|e| e.to_string())?;
        track.extend(part);
    }
    if track.is_empty() {
        return Err("no poses in the trace (recorded on a real robot, or --no-record)".into());
    }
    let header = crate::trace::read_header(trace_path).map_err(|e| e.to_string())?;
    // A bare `sim` ran in the task's default world (the run loop records `sim:WORLD` now).
    let world = match header.link.parse() {
        Ok(crate::link::LinkSelector::Sim { world: Some(w) }) => w,
        Ok(crate::link::LinkSelector::Sim { world: None }) => default_world(header.config)?,
        _ => {
            return Err(format!(
                "recorded on {}, not the virtual brick",
                header.link
            ))
        }
    };
    let arena = crate::sim::world::Arena::load(&world).map_err(|e| e.to_string())?;
    let out = out_dir.join("trajectory.svg");
    crate::sim::render::render_track_svg(&arena, &track, &out).map_err(|e| e.to_string())?;
    Ok(out)
}

/// The default world of the task whose config a trace header carries.
fn default_world(config: String) -> Result<String, String> {
    let src = nxt_common::configs::ConfigSource {
        origin: "trace header".into(),
        path: None,
        text: config,
    };
    nxt_core::task::Task::from_source(&src)
        .map(|t| t.default_world().to_string())
        .map_err(|e| e.to_string())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn row(step: u64, reward: f64, period_ms: f64, observe_ms: f64) -> StepRow {
        StepRow {
            step,
            t_ms: 250.0 * (step + 1) as f64,
            state: 0,
            action: 0,
            reward,
            next_state: 0,
            left_bumper: false,
            right_bumper: false,
            sonar_cm: 40,
            left_delta: 0,
            right_delta: 0,
            period_ms,
            observe_ms,
            config_version: 1,
            exploit: false,
            gap_ms: None,
        }
    }

    fn draw(f: impl FnOnce(&Path) -> Result<(), ReportError>) -> String {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plot.svg");
        f(&path).unwrap();
        std::fs::read_to_string(&path).unwrap()
    }

    /// The text of every `<text>` element, trimmed.
    fn texts(svg: &str) -> Vec<String> {
        svg.split("<text")
            .skip(1)
            .map(|t| {
                let body = &t[t.find('>').unwrap() + 1..];
                body[..body.find("</text>").unwrap()].trim().to_string()
            })
            .collect()
    }

    /// The elements `<tag …>` whose attributes contain `attr`.
    fn elements<'a>(svg: &'a str, tag: &str, attr: &str) -> Vec<&'a str> {
        svg.split(&format!("<{tag} "))
            .skip(1)
            .map(|e| &e[..e.find('>').unwrap()])
            .filter(|e| e.contains(attr))
            .collect()
    }

    #[test]
    fn reward_plot_has_a_point_per_step_and_its_axes() {
        let rows: Vec<StepRow> = (0..7)
            .map(|i| row(i, [0.0, 1.0, -0.5][i as usize % 3], 250.0, 5.0))
            .collect();
        let svg = draw(|p| reward_plot(&rows, p));
        let t = texts(&svg);
        for label in ["reward (moving average of 100 steps)", "step", "reward"] {
            assert!(t.iter().any(|x| x == label), "no {label:?} in {t:?}");
        }
        // One faint dot per step and the blue moving average through one point per step.
        assert_eq!(elements(&svg, "circle", "").len(), rows.len());
        let avg = elements(&svg, "polyline", "stroke=\"#0000FF\"");
        assert_eq!(avg.len(), 1);
        let points = avg[0].split("points=\"").nth(1).unwrap();
        let points = &points[..points.find('"').unwrap()];
        assert_eq!(points.split_whitespace().count(), rows.len());
    }

    #[test]
    fn timing_plot_has_a_bar_per_occupied_bin_of_each_series() {
        // Periods fall in two 2 ms bins (250 and 252), observations in three (4, 10, 30).
        let rows = [
            row(0, 0.0, 250.0, 4.0),
            row(1, 0.0, 250.5, 10.0),
            row(2, 0.0, 252.0, 30.0),
            row(3, 0.0, 251.0, 10.5),
        ];
        let svg = draw(|p| timing_plot(&rows, p));
        assert_eq!(elements(&svg, "rect", "fill=\"#0000FF\"").len(), 2);
        assert_eq!(elements(&svg, "rect", "fill=\"#E67800\"").len(), 3);
        let t = texts(&svg);
        for label in ["ms", "steps"] {
            assert!(t.iter().any(|x| x == label), "no {label:?} in {t:?}");
        }
    }

    fn qfile(visits: Vec<Vec<u64>>) -> QFile {
        let (n_s, n_a) = (visits.len(), visits[0].len());
        QFile {
            nxt_learn: "test".into(),
            task: "wander1".into(),
            seed: 1,
            steps: visits.iter().flatten().sum(),
            states: (0..n_s).map(|s| format!("state {s}")).collect(),
            actions: (0..n_a).map(|a| format!("action {a}")).collect(),
            q: vec![vec![0.0; n_a]; n_s],
            v: vec![0.0; n_s],
            policy: vec![0; n_s],
            visits,
            transitions: vec![vec![vec![0; n_s]; n_a]; n_s],
            ..QFile::default()
        }
    }

    #[test]
    fn visits_plot_labels_every_state_and_action_and_writes_every_count() {
        let q = qfile(vec![vec![5, 0], vec![17, 3], vec![1, 42]]);
        let svg = draw(|p| visits_plot(&q, p));
        let t = texts(&svg);
        for label in [
            "state 0", "state 1", "state 2", "action 0", "action 1", "state", "action",
        ] {
            assert!(t.iter().any(|x| x == label), "no {label:?} in {t:?}");
        }
        assert!(
            !t.iter().any(|x| x == "state 3" || x == "action 2"),
            "{t:?}"
        );
        // The counts in the cells, row by row.
        let counts: Vec<&str> = t
            .iter()
            .map(String::as_str)
            .filter(|x| ["5", "0", "17", "3", "1", "42"].contains(x))
            .collect();
        assert_eq!(counts, ["5", "0", "17", "3", "1", "42"]);
        // One cell per (state, action), the most visited darkest (heat(1.0)).
        let cells = elements(&svg, "rect", "")
            .into_iter()
            .filter(|r| !r.contains("fill=\"#FFFFFF\""))
            .count();
        assert_eq!(cells + 1, 6, "the zero count is white");
        assert_eq!(elements(&svg, "rect", "fill=\"#08306B\"").len(), 1);
    }

    #[test]
    fn policy_plot_has_a_band_per_state_and_change_and_names_the_actions() {
        let changes = vec![(0, vec![0, 0, 0]), (5, vec![1, 0, 1])];
        let names = vec!["forward".to_string(), "back".to_string()];
        let states: Vec<String> = ["near", "left", "right"].map(String::from).to_vec();
        let svg = draw(|p| policy_plot(&changes, (&states, &names), 10, p));
        let t = texts(&svg);
        for label in [
            "near",
            "left",
            "right",
            "a1 forward",
            "a2 back",
            "step",
            "state",
        ] {
            assert!(t.iter().any(|x| x == label), "no {label:?} in {t:?}");
        }
        let colour = |c: RGBColor| format!("fill=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2);
        // Bands: 3 states × 2 policies; action 0 in 4 of them, action 1 in 2, plus one legend
        // swatch each.
        assert_eq!(
            elements(&svg, "rect", &colour(ACTION_COLORS[0])).len(),
            4 + 1
        );
        assert_eq!(
            elements(&svg, "rect", &colour(ACTION_COLORS[1])).len(),
            2 + 1
        );
    }
}
