#![allow(clippy::unwrap_used)]
//! `nxt-learn sweep` end to end: sharded runs merged give exactly the unsharded result, the
//! files are written, and bad options or task files fail with a clear message.

use predicates::prelude::*;

use crate::common;

const GRID: [&str; 10] = [
    "--alphas",
    "0.02,0.1",
    "--gammas",
    "0.6,0.9",
    "--experiments",
    "12",
    "--steps",
    "1500",
    "--seed",
    "99",
];

#[test]
fn merged_shards_equal_one_run() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    common::sweep(GRID, &whole).assert().success();
    let mut shards = Vec::new();
    for i in 1..=3 {
        let d = tmp.path().join(format!("shard{i}"));
        common::sweep(GRID, &d)
            .args(["--shard", &format!("{i}/3"), "--json"])
            .assert()
            .success()
            .stdout(predicate::str::contains("\"cells\""));
        shards.push(d);
    }
    let merged = tmp.path().join("merged");
    common::sweep_merge(&shards, &merged).assert().success();
    assert_eq!(
        std::fs::read_to_string(whole.join("sweep.csv")).unwrap(),
        std::fs::read_to_string(merged.join("sweep.csv")).unwrap()
    );
    let (a, b) = (
        common::json(&whole.join("sweep.json")),
        common::json(&merged.join("sweep.json")),
    );
    assert_eq!(a["cells"].as_array().unwrap().len(), 4);
    for (x, y) in a["cells"]
        .as_array()
        .unwrap()
        .iter()
        .zip(b["cells"].as_array().unwrap())
    {
        assert_eq!(x["steps_learned"], y["steps_learned"]);
        assert_eq!(x["successes"], y["successes"]);
    }
    for f in [
        "heatmap-step-learned.svg",
        "heatmap-q-estimator.svg",
        "heatmap-success.svg",
    ] {
        let svg = std::fs::read_to_string(merged.join(f)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("alpha"), "{f}");
    }
}

#[test]
fn merge_refuses_shards_of_different_sweeps() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    common::sweep(GRID, &a)
        .args(["--shard", "1/2"])
        .assert()
        .success();
    common::sweep(&GRID[..8], &b)
        .args(["--shard", "2/2", "--seed", "5"])
        .assert()
        .success();
    common::assert_merge_refused([&a, &b], &tmp.path().join("m"), &["seed differs"]);
}

#[test]
fn fixed_point_sweep_runs_and_reports_no_overflow() {
    let tmp = tempfile::tempdir().unwrap();
    let v = common::json_stdout(common::sweep(GRID, tmp.path()).args([
        "--arithmetic",
        "fixed:10000",
        "--json",
    ]));
    assert_eq!(v["spec"]["arithmetic"], "fixed:10000");
    for c in v["cells"].as_array().unwrap() {
        assert_eq!(c["overflows"], 0);
    }
}

#[test]
fn bad_options_and_task_files_say_what_is_wrong() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.toml");
    let text = std::fs::read_to_string("configs/wander1.toml")
        .unwrap()
        .replace("alpha = 0.02", "alpha = 1.7");
    std::fs::write(&bad, &text).unwrap();
    let line = text.lines().position(|l| l.starts_with("alpha")).unwrap() + 1;
    let bad_alpha = format!("bad.toml:{line}:9: learning.alpha must stay within [0, 1]");
    let bad = bad.to_str().unwrap();
    for (args, want) in [
        (["--arithmetic", "fixed:x"], "expected `f64` or `fixed:FP`"),
        (["--task", "wander3"], "no [optimal] policy set"),
        (["--task", bad], bad_alpha.as_str()),
    ] {
        common::assert_refused(&mut common::sweep(args, tmp.path()), &[want]);
    }
}
