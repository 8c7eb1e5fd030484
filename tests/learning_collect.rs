#![allow(clippy::unwrap_used)]
//! `nxt-learn collect` on the virtual brick: the random-action collector (thesis C.5) writes a
//! counts file the model loader reads, the same seed gives the same counts, and a sweep learns
//! from those counts (not from the built-in model).

use nxt_learn::model::TransitionCounts;

use crate::common::{self, json, nxt};

fn collect(out: &std::path::Path, seed: &str) {
    nxt()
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
    let sweep = |name: &str, model: Option<&std::path::Path>| {
        let out = tmp.path().join(name);
        let mut c = common::sweep(["--alphas", "0.02", "--gammas", "0.9"], &out);
        c.args(["--experiments", "4"]);
        if let Some(m) = model {
            c.arg("--model").arg(m);
        }
        c.assert().success();
        json(&out.join("sweep.json"))
    };
    let on_counts = sweep("on-counts", Some(&a));
    assert_eq!(on_counts["spec"]["model"], a.to_str().unwrap());
    let cells = on_counts["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 1);
    let cell = &cells[0];
    assert_eq!(
        (cell["alpha"].as_f64(), cell["gamma"].as_f64()),
        (Some(0.02), Some(0.9))
    );
    assert_eq!(cell["experiments"], 4);
    let learned = cell["steps_learned"].as_array().unwrap();
    assert_eq!(learned.len(), 4, "{cell}");
    let successes = learned.iter().filter(|s| s.is_u64()).count() as u64;
    assert_eq!(cell["successes"].as_u64(), Some(successes), "{cell}");
    // The counts are what the experiments learn from: the same cell on the built-in model,
    // same seeds, learns at other steps; the same counts again, at the same steps.
    let built_in = sweep("built-in", None);
    assert_eq!(built_in["spec"]["model"], "frequentist");
    assert_ne!(built_in["cells"][0]["steps_learned"], cell["steps_learned"]);
    assert_eq!(
        sweep("again", Some(&b))["cells"][0]["steps_learned"],
        cell["steps_learned"]
    );
}

#[test]
fn collect_refuses_max_speed_on_a_real_brick() {
    nxt()
        .args(["collect", "--port", "usb", "--speed", "max", "--steps", "1"])
        .assert()
        .code(2)
        .stderr(predicates::str::contains("--speed max needs --port sim"));
}
