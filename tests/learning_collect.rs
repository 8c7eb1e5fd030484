#![allow(clippy::unwrap_used)]
//! `nxt-learn collect` on the virtual brick: the random-action collector (thesis C.5) writes a
//! counts file the model loader reads, the same seed gives the same counts, and the counts
//! feed a sweep.

use assert_cmd::Command;
use nxt_learn::model::TransitionCounts;

fn collect(out: &std::path::Path, seed: &str) {
    Command::cargo_bin("nxt-learn")
        .unwrap()
        .args([
            "collect", "--task", "wander1", "--port", "sim", "--speed", "max",
        ])
        .args(["--steps", "300", "--seed", seed, "--out"])
        .arg(out)
        .assert()
        .success();
}

#[test]
fn collect_counts_are_reproducible_and_feed_a_sweep() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a.json"), tmp.path().join("b.json"));
    collect(&a, "3");
    collect(&b, "3");
    let ca = TransitionCounts::load(a.to_str().unwrap()).unwrap();
    assert_eq!(ca.total(), 300);
    assert_eq!((ca.n_states(), ca.n_actions()), (4, 4));
    assert_eq!(
        ca.counts,
        TransitionCounts::load(b.to_str().unwrap()).unwrap().counts
    );
    // Every action was tried from the start state at least once in 300 uniform draws.
    assert!(ca.counts[0].iter().all(|row| row.iter().sum::<u64>() > 0));
    Command::cargo_bin("nxt-learn")
        .unwrap()
        .args([
            "sweep",
            "--alphas",
            "0.02",
            "--gammas",
            "0.9",
            "--experiments",
            "4",
            "--model",
        ])
        .arg(&a)
        .arg("--out")
        .arg(tmp.path().join("sweep"))
        .assert()
        .success();
}

#[test]
fn collect_refuses_max_speed_on_a_real_brick() {
    Command::cargo_bin("nxt-learn")
        .unwrap()
        .args(["collect", "--port", "usb", "--speed", "max", "--steps", "1"])
        .assert()
        .code(2)
        .stderr(predicates::str::contains("--speed max needs --port sim"));
}
