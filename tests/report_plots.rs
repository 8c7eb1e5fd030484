#![allow(clippy::unwrap_used)]
//! The report's and the sweep's pictures read right: tick labels without "-0.0" or a trailing
//! "2000.", the state names on the visits heatmap and the policy bands, the policy legend
//! beside the bands (not over them), and a colour scale on the sweep heatmaps.

use crate::common::{self, fast_run, nxt};

/// The text of every `<text …>…</text>` element with its x attribute.
fn texts(svg: &str) -> Vec<(f64, String)> {
    common::svg_texts(svg)
        .into_iter()
        .filter_map(|(x, t)| Some((x?, t)))
        .collect()
}

#[test]
fn report_ticks_names_and_legend_read_right() {
    let (tmp, run) = common::run_dir();
    fast_run("wander1", 2000, &run).assert().success();
    let out = tmp.path().join("plots");
    nxt()
        .arg("report")
        .arg(&run)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    for file in ["reward.svg", "timing.svg", "policy.svg"] {
        let svg = std::fs::read_to_string(out.join(file)).unwrap();
        for (_, t) in texts(&svg) {
            assert_ne!(t, "-0.0", "{file}");
            assert_ne!(t, "-0", "{file}");
            assert!(!t.ends_with('.'), "{file}: {t:?}");
        }
    }
    let visits = std::fs::read_to_string(out.join("visits.svg")).unwrap();
    let labels: Vec<String> = texts(&visits).into_iter().map(|(_, t)| t).collect();
    for name in ["no contact", "both bumpers", "forward", "left turn"] {
        assert!(labels.iter().any(|t| t == name), "{name} in {labels:?}");
    }
    assert!(!labels.iter().any(|t| t == "s1"), "{labels:?}");
    let policy = std::fs::read_to_string(out.join("policy.svg")).unwrap();
    let all = texts(&policy);
    assert!(all.iter().any(|(_, t)| t == "both bumpers"), "{all:?}");
    // The bands end at the plot's right edge (under 800 px); the legend starts after it.
    let legend = all.iter().find(|(_, t)| t == "a4 forward").unwrap();
    assert!(legend.0 >= 800.0, "legend at x = {}", legend.0);
}

#[test]
fn sweep_heatmaps_have_a_colour_scale() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    common::sweep(
        [
            "--alphas",
            "0.02,0.1",
            "--gammas",
            "0.6,0.9",
            "--experiments",
            "4",
            "--steps",
            "800",
        ],
        &out,
    )
    .assert()
    .success();
    let svg = std::fs::read_to_string(out.join("heatmap-success.svg")).unwrap();
    let all = texts(&svg);
    assert!(all.iter().any(|(_, t)| t == "high is good"), "{all:?}");
    let svg = std::fs::read_to_string(out.join("heatmap-step-learned.svg")).unwrap();
    assert!(texts(&svg).iter().any(|(_, t)| t == "low is good"));
}

#[test]
fn a_table_beyond_any_task_is_refused_not_drawn() {
    let (tmp, run) = common::run_dir();
    fast_run("wander1", 20, &run).assert().success();
    // A damaged q.json: 100 000 states of visits would size a drawing 2.8 million px high.
    common::edit_json(&run.join("q.json"), |q| {
        q["visits"] = serde_json::json!(vec![vec![1u64; 4]; 100_000]);
    });
    common::assert_refused(
        nxt()
            .arg("report")
            .arg(&run)
            .arg("--out")
            .arg(tmp.path().join("plots")),
        &["100000 states × 4 actions is beyond any task"],
    );
}
