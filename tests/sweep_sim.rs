#![allow(clippy::unwrap_used)]
//! `nxt-learn sweep --port sim` end to end: learning runs on the virtual brick, sharded by
//! (cell, experiment), merged to the same files as one unsharded run byte for byte.

use std::path::{Path, PathBuf};

use predicates::prelude::*;

use crate::common;

/// A tiny grid: 4 cells x 2 experiments of 150 steps, so 3 shards each hold parts of cells.
const GRID: [&str; 16] = [
    "--port",
    "sim",
    "--task",
    "wander1",
    "--alphas",
    "0.1,0.4",
    "--gammas",
    "0.6,0.9",
    "--experiments",
    "2",
    "--steps",
    "150",
    "--eval-steps",
    "40",
    "--seed",
    "7",
];

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

fn shard(tmp: &Path, i: usize, extra: &[&str]) -> PathBuf {
    let d = tmp.join(format!("shard{i}"));
    common::sweep(GRID, &d)
        .args(extra)
        .args(["--shard", &format!("{i}/3")])
        .assert()
        .success()
        .stdout(predicate::str::contains("cells not in this result"));
    d
}

#[test]
fn sim_shards_merge_to_the_unsharded_files_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    common::sweep(GRID, &whole)
        .assert()
        .success()
        .stdout(predicate::str::contains("8 learning runs"));
    let shards: Vec<PathBuf> = (1..=3).map(|i| shard(tmp.path(), i, &[])).collect();
    // Each shard holds its own runs: jobs j = cell * 2 + experiment with j % 3 == i - 1.
    for (i, d) in shards.iter().enumerate() {
        let v = common::json(&d.join("sweep.json"));
        let jobs: Vec<u64> = v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["cell"].as_u64().unwrap() * 2 + r["experiment"].as_u64().unwrap())
            .collect();
        let want: Vec<u64> = (0..8).filter(|j| j % 3 == i as u64).collect();
        assert_eq!(jobs, want, "shard {}", i + 1);
    }
    // In another order than the shards' numbers, to show order does not matter.
    let merged = tmp.path().join("merged");
    common::sweep_merge([&shards[2], &shards[0], &shards[1]], &merged)
        .assert()
        .success();
    let (a, b) = (files(&whole), files(&merged));
    let names: Vec<&str> = a.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "heatmap-greedy-reward.svg",
            "heatmap-learning-reward.svg",
            "heatmap-step-learned.svg",
            "heatmap-success.svg",
            "sweep.csv",
            "sweep.json"
        ]
    );
    for ((na, ta), (nb, tb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(
            ta == tb,
            "{na} differs between the unsharded run and the merge"
        );
    }
    let csv = String::from_utf8(a[4].1.clone()).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    // Every cell has its learning measures.
    for row in csv.lines().skip(1) {
        let cols: Vec<&str> = row.split(',').collect();
        assert_eq!(cols[2], "2", "{row}");
        assert!(cols[16].parse::<f64>().is_ok(), "greedy reward in {row}");
        assert!(cols[18].parse::<f64>().is_ok(), "learning reward in {row}");
    }
}

#[test]
fn merge_refuses_sim_shards_of_other_settings_and_model_shards() {
    let tmp = tempfile::tempdir().unwrap();
    let a = shard(tmp.path(), 1, &[]);
    let other = tempfile::tempdir().unwrap();
    let b = shard(other.path(), 2, &["--link-model", "usb"]);
    common::assert_merge_refused(
        [&a, &b],
        &tmp.path().join("m"),
        &["world, link or greedy evaluation differs"],
    );
    let model = tmp.path().join("model");
    common::sweep(["--alphas", "0.1,0.4", "--gammas", "0.6,0.9"], &model)
        .args(["--experiments", "2", "--steps", "150", "--seed", "7"])
        .args(["--shard", "2/3"])
        .assert()
        .success();
    common::assert_merge_refused([&a, &model], &tmp.path().join("m2"), &["differs"]);
}

#[test]
fn sim_sweep_options_that_do_not_fit_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    for (args, want) in [
        (&["--port", "usb"][..], "--port sim or sim:WORLD"),
        (
            &["--port", "sim", "--model", "conceptual"],
            "cannot be used with",
        ),
        (&["--port", "sim:nowhere"], "cannot load world \"nowhere\""),
        (&["--link-model", "usb"], "--port"),
    ] {
        common::assert_refused(&mut common::sweep(args, tmp.path()), &[want]);
    }
}
