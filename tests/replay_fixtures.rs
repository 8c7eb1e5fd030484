#![allow(clippy::unwrap_used)]
//! The recorded fixtures in `tests/fixtures/` (see its README.md) replayed through the real
//! binary: each good recording reproduces its `q.json` byte for byte, through the replay link
//! and through `relearn`; each damaged copy fails with its clear error, never a panic.

use std::path::Path;

use assert_cmd::Command;
use nxt_learn::trace::{hex_spaced, read_trace, Record};
use predicates::prelude::*;

use crate::common::{self, fast_run, fixture, nxt};

const GOOD: &[&str] = &["wander1", "wander2", "wander3-bluetooth"];

/// `nxt-learn --port replay:FILE` with the task, seed and step count the recording has.
fn replay(trace: &Path, run_dir: &Path) -> Command {
    let t = read_trace(trace).unwrap();
    let steps = t.steps().count();
    let mut c = nxt();
    c.args(["--task", &t.header.task])
        .args(["--seed", &t.header.seed.to_string()])
        .args(["--steps", &steps.to_string()])
        .arg(format!("--port=replay:{}", trace.display()))
        .args(["--speed", "max", "--quiet", "--no-keys"])
        .arg("--run-dir")
        .arg(run_dir);
    c
}

/// `nxt-learn relearn EXTRA --trace TRACE --out OUT`.
fn relearn(extra: &[&str], trace: &Path, out: &Path) -> Command {
    let mut c = nxt();
    c.arg("relearn")
        .args(extra)
        .arg("--trace")
        .arg(trace)
        .arg("--out")
        .arg(out);
    c
}

#[test]
fn every_fixture_replays_to_its_recorded_q_json() {
    for name in GOOD {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run");
        let trace = fixture(&format!("{name}/trace.jsonl"));
        replay(&trace, &run).assert().success();
        let want = std::fs::read_to_string(fixture(&format!("{name}/q.json"))).unwrap();
        let got = std::fs::read_to_string(run.join("q.json")).unwrap();
        assert_eq!(
            got, want,
            "{name}: replayed q.json differs from the recorded one"
        );
    }
}

#[test]
fn relearning_a_fixture_with_its_own_config_gives_its_q_json() {
    for name in GOOD {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("q.json");
        relearn(&[], &fixture(&format!("{name}/trace.jsonl")), &out)
            .assert()
            .success()
            .stdout(predicate::str::contains("relearned 300 steps"));
        let want = std::fs::read_to_string(fixture(&format!("{name}/q.json"))).unwrap();
        assert_eq!(std::fs::read_to_string(&out).unwrap(), want, "{name}");
    }
}

#[test]
fn relearning_with_other_parameters_changes_the_table_not_the_counts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("q.json");
    relearn(
        &["--arithmetic", "fixed:100", "--json"],
        &fixture("wander1/trace.jsonl"),
        &out,
    )
    .assert()
    .success()
    .stdout(predicate::str::contains("\"arithmetic\":\"fixed:100\""));
    let got = common::json(&out);
    let want = common::json(&fixture("wander1/q.json"));
    assert_eq!(got["visits"], want["visits"]);
    assert_eq!(got["transitions"], want["transitions"]);
    assert_ne!(
        got["q"], want["q"],
        "two-decimal fixed point must round Q differently"
    );
}

#[test]
fn model_from_trace_counts_every_step() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("counts.json");
    nxt()
        .args(["model", "from-trace"])
        .arg(fixture("wander2/trace.jsonl"))
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .assert()
        .success()
        .stdout(predicate::str::contains("\"transitions\":300"));
    let c = nxt_learn_counts(&out);
    assert_eq!(c.total(), 300);
    assert_eq!(c.n_states(), read_q_states("wander2"));
}

fn nxt_learn_counts(p: &Path) -> nxt_learn::model::TransitionCounts {
    nxt_learn::model::TransitionCounts::load(p.to_str().unwrap()).unwrap()
}

fn read_q_states(name: &str) -> usize {
    let q = common::json(&fixture(&format!("{name}/q.json")));
    q["states"].as_array().unwrap().len()
}

/// The message the replay must give for `damaged/diverged.jsonl`, worked out from the two
/// files: which exchange differs, how many steps came before it, and both telegrams.
fn expected_divergence() -> String {
    let good = read_trace(&fixture("wander1/trace.jsonl")).unwrap();
    let bad = read_trace(&fixture("damaged/diverged.jsonl")).unwrap();
    let (mut exchanges, mut steps) = (0, 0);
    for (g, b) in good.records.iter().zip(&bad.records) {
        match (g, b) {
            (Record::Step(_), _) => steps += 1,
            (Record::Exchange(g), Record::Exchange(b)) => {
                exchanges += 1;
                if g.sent != b.sent {
                    return format!(
                        "replay diverged at exchange {exchanges} (step {steps}): expected {}, sent {}",
                        hex_spaced(&b.sent, 16),
                        hex_spaced(&g.sent, 16)
                    );
                }
            }
            _ => {}
        }
    }
    panic!("diverged.jsonl does not differ from wander1/trace.jsonl in a sent telegram");
}

#[test]
fn a_changed_telegram_diverges_with_its_position() {
    let want = expected_divergence();
    assert!(want.contains("(step 101)"), "{want}");
    let dir = tempfile::tempdir().unwrap();
    replay(&fixture("damaged/diverged.jsonl"), &dir.path().join("run"))
        .assert()
        .failure()
        .stderr(predicate::str::contains(want))
        .stderr(predicate::str::contains("panicked").not());
}

/// A replay of the damaged recording `trace` as wander1 seed 1, for more steps than it holds.
fn replay_damaged(trace: &Path, run_dir: &Path) -> Command {
    let mut c = fast_run("wander1", 300, run_dir);
    c.args(["--seed", "1"])
        .arg(format!("--port=replay:{}", trace.display()));
    c
}

#[test]
fn a_cut_off_recording_is_read_then_ends() {
    let dir = tempfile::tempdir().unwrap();
    replay_damaged(&fixture("damaged/truncated.jsonl"), &dir.path().join("run"))
        .assert()
        .failure()
        .stderr(predicate::str::contains(
            "truncated.jsonl:1000: ignoring the unfinished last line",
        ))
        .stderr(predicate::str::contains("replay ended: all"))
        .stderr(predicate::str::contains("panicked").not());
}

#[test]
fn a_line_that_is_not_json_is_named_by_number() {
    let dir = tempfile::tempdir().unwrap();
    let trace = fixture("damaged/garbage-line.jsonl");
    let err = common::assert_refused(
        &mut replay_damaged(&trace, &dir.path().join("run")),
        &["garbage-line.jsonl:100: not a JSON object"],
    );
    assert!(!err.contains("panicked"), "{err}");
    common::assert_refused(
        &mut relearn(&[], &trace, &dir.path().join("q.json")),
        &["garbage-line.jsonl:100: not a JSON object"],
    );
}

#[test]
fn fixtures_stay_small() {
    for name in GOOD {
        let len = std::fs::metadata(fixture(&format!("{name}/trace.jsonl")))
            .unwrap()
            .len();
        assert!(len < 2_000_000, "{name}: {len} bytes");
    }
}

#[test]
fn relearning_with_another_reward_recomputes_the_rewards() {
    let dir = tempfile::tempdir().unwrap();
    let base =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/wander1.toml"))
            .unwrap();
    assert!(
        base.contains("forward = 1.0"),
        "wander1.toml changed: update this test"
    );
    let config = dir.path().join("double-forward.toml");
    std::fs::write(&config, base.replacen("forward = 1.0", "forward = 2.0", 1)).unwrap();
    let out = dir.path().join("q.json");
    relearn(&[], &fixture("wander1/trace.jsonl"), &out)
        .arg("--config")
        .arg(&config)
        .assert()
        .success()
        .stdout(predicate::str::contains(
            "relearned 300 steps (299 updates)",
        ))
        .stdout(predicate::str::contains("1 steps not learned"));
    let got = common::json(&out);
    let want = common::json(&fixture("wander1/q.json"));
    // The largest Q value comes from driving forward; doubling its reward raises it.
    let max = |v: &serde_json::Value| {
        v["q"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
            .fold(f64::MIN, f64::max)
    };
    assert!(max(&got) > max(&want), "{} vs {}", max(&got), max(&want));
}
