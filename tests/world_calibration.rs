#![allow(clippy::unwrap_used)]
//! The contact physics reproduces what matters in the thesis robot's recorded transitions
//! (appendix B.1, `configs/models/wander1-counts.json`): from a single-bumper state, turning
//! away from the pressed side frees the bumper clearly more often than turning toward it
//! (robot: left bumper, right turn 67 % vs left turn 21 %; right bumper, left turn 71 % vs
//! right turn 33 %). Without that, Q-learning on the sim has no reason to prefer the thesis's
//! policy. `scripts/calibration` prints the full table and the learning outcome.

use assert_cmd::Command;

/// Random-action transition counts from `nxt-learn collect` on the sim: wander-1 runs in
/// scenario A at power 80, wander-2 in scenario B at power 50.
fn collect(task: &str, seed: u64, steps: u32) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("counts.json");
    Command::cargo_bin("nxt-learn")
        .unwrap()
        .args(["collect", "--task", task, "--port", "sim", "--speed", "max"])
        .args(["--steps", &steps.to_string(), "--seed", &seed.to_string()])
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

/// How often action `a` (0 stop, 1 left turn, 2 right turn, 3 forward) taken in state `s`
/// ("s2" left bumper, "s3" right bumper) led to a state without contact (wander-1's s1;
/// wander-2's s1 and s5, obstacle near or far), and out of how many.
fn freed(counts: &[serde_json::Value], s: &str, a: usize) -> (f64, u64) {
    let mut row = [0u64; 5];
    for c in counts {
        for (sum, v) in row.iter_mut().zip(c["counts"][s][a].as_array().unwrap()) {
            *sum += v.as_u64().unwrap();
        }
    }
    let n: u64 = row.iter().sum();
    let free = row[0] + row.get(4).copied().unwrap_or(0);
    (free as f64 / n.max(1) as f64, n)
}

/// Asserts that turning away frees a single pressed bumper at least `ratio` times as often as
/// turning toward it.
fn away_beats_toward(counts: &[serde_json::Value], ratio: f64) {
    for (state, away, toward) in [("s2", 2, 1), ("s3", 1, 2)] {
        let (p_away, n_away) = freed(counts, state, away);
        let (p_toward, n_toward) = freed(counts, state, toward);
        assert!(
            n_away >= 40 && n_toward >= 40,
            "{state}: too few samples ({n_away}, {n_toward}) to judge"
        );
        assert!(
            p_away >= ratio * p_toward,
            "{state}: turning away frees {:.0} % of {n_away}, toward {:.0} % of {n_toward}",
            100.0 * p_away,
            100.0 * p_toward
        );
    }
}

#[test]
fn turning_away_from_the_pressed_bumper_frees_it_more_often_than_turning_toward_it() {
    away_beats_toward(&[1, 2, 3].map(|seed| collect("wander1", seed, 3600)), 1.5);
}

#[test]
fn in_scenario_b_at_power_50_turning_away_still_frees_more_often() {
    // Before backing off was modelled, a slow turn away jammed its leading corner against the
    // wall and turning toward the bumper freed it more often (about 13 % vs 54 %). The margin
    // here is smaller than in scenario A (seeds 1-3: about 85 % vs 55 %).
    away_beats_toward(&[1, 2, 3].map(|seed| collect("wander2", seed, 3600)), 1.3);
}

#[test]
fn stopping_keeps_a_pressed_bumper_pressed() {
    // The robot: stop keeps the state (s2 84 %, s3 85 %); a world that lets go of contacts by
    // itself would make "stop" look like an escape.
    let counts = [collect("wander1", 8, 2400)];
    for state in ["s2", "s3"] {
        let (p, n) = freed(&counts, state, 0);
        assert!(n >= 20, "{state}: too few stops ({n})");
        assert!(
            p < 0.25,
            "{state}: stopping freed the bumper {:.0} % of {n}",
            100.0 * p
        );
    }
}
