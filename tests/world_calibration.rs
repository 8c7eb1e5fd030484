#![allow(clippy::unwrap_used)]
//! The contact physics reproduces what matters in the thesis robot's recorded transitions
//! (appendix B.1, `configs/models/wander1-counts.json`): from a single-bumper state, turning
//! away from the pressed side frees the bumper clearly more often than turning toward it
//! (robot: left bumper, right turn 67 % vs left turn 21 %; right bumper, left turn 71 % vs
//! right turn 33 %). Without that, Q-learning on the sim has no reason to prefer the thesis's
//! policy. `scripts/calibration` prints the full table and the learning outcome.

use crate::common::{self, nxt};

/// Random-action transition counts from `nxt-learn collect` on the sim: wander-1 runs in
/// scenario A at power 80, wander-2 in scenario B at power 50.
fn collect(task: &str, seed: u64, steps: u32) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("counts.json");
    nxt()
        .args(["collect", "--task", task, "--port", "sim", "--speed", "max"])
        .args(["--steps", &steps.to_string(), "--seed", &seed.to_string()])
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    common::json(&out)
}

/// How often action `a` (0 stop, 1 left turn, 2 right turn, 3 forward) taken in state `s`
/// ("s2" left bumper, "s3" right bumper) led to a state without contact (wander-1's s1;
/// wander-2's s1 and s5, obstacle near or far), and out of how many.
fn freed(counts: &[serde_json::Value], s: &str, a: usize) -> (f64, u64) {
    let row = summed_row(counts, s, a);
    let n: u64 = row.iter().sum();
    let free = row[0] + row.get(4).copied().unwrap_or(0);
    (free as f64 / n.max(1) as f64, n)
}

/// The counts of (s, a, s') for every s', summed over `counts`.
fn summed_row(counts: &[serde_json::Value], s: &str, a: usize) -> Vec<u64> {
    let mut row: Vec<u64> = Vec::new();
    for c in counts {
        let next = c["counts"][s][a].as_array().unwrap();
        row.resize(row.len().max(next.len()), 0);
        for (sum, v) in row.iter_mut().zip(next) {
            *sum += v.as_u64().unwrap();
        }
    }
    row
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
        eprintln!(
            "{state}: away frees {:.0} % of {n_away}, toward {:.0} % of {n_toward}",
            100.0 * p_away,
            100.0 * p_toward
        );
        assert!(
            p_away >= ratio * p_toward,
            "{state}: turning away frees {:.0} % of {n_away}, toward {:.0} % of {n_toward}",
            100.0 * p_away,
            100.0 * p_toward
        );
    }
}

/// Total variation distance between the sim's and the robot's P(s' | s, a) for bumper state
/// `s` ("s2".."s4") and action `a`: half the summed absolute differences, 0 (same) to 1.
fn distance_to_robot(
    counts: &[serde_json::Value],
    robot: &serde_json::Value,
    s: &str,
    a: usize,
) -> f64 {
    let sim = summed_row(counts, s, a);
    let ours = summed_row(std::slice::from_ref(robot), s, a);
    let share = |row: &[u64], i: usize| row[i] as f64 / row.iter().sum::<u64>().max(1) as f64;
    (0..ours.len())
        .map(|i| (share(&sim, i) - share(&ours, i)).abs())
        .sum::<f64>()
        / 2.0
}

#[test]
fn turning_away_from_the_pressed_bumper_frees_it_more_often_than_turning_toward_it() {
    // Robot: about 3x (67 % vs 21 %, 71 % vs 33 %); seeds 1-3 here: about 5x (77-83 % vs 16 %).
    away_beats_toward(&[1, 2, 3].map(|seed| collect("wander1", seed, 3600)), 2.0);
}

#[test]
fn bumper_state_transitions_match_the_robots_recorded_ones() {
    // Each of the 12 rows (s2..s4 x 4 actions) against the robot's appendix B.1 counts. The
    // robot's rows hold about 100 samples each, so a few points of difference are noise: the
    // rows that decide the policy (single bumper, turning) must be within 0.25 and all rows
    // within 0.15 on average (seeds 1-3: 0.06-0.20, mean 0.11; before the rolling contact
    // model the mean was 0.27).
    let counts = [1, 2, 3].map(|seed| collect("wander1", seed, 3600));
    let robot: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/configs/models/wander1-counts.json"
        ))
        .unwrap(),
    )
    .unwrap();
    let mut total = 0.0;
    for s in ["s2", "s3", "s4"] {
        for a in 0..4 {
            let d = distance_to_robot(&counts, &robot, s, a);
            eprintln!("{s} a{}: distance {d:.3}", a + 1);
            if s != "s4" && (a == 1 || a == 2) {
                assert!(d <= 0.25, "{s}, action {}: distance {d:.3}", a + 1);
            }
            total += d;
        }
    }
    assert!(total / 12.0 <= 0.15, "mean distance {:.3}", total / 12.0);
}

#[test]
fn in_scenario_b_at_power_50_turning_away_still_frees_more_often() {
    // Slower turns near the centre block: a smaller margin than in scenario A (seeds 1-3:
    // 69-70 % vs 25-29 %).
    away_beats_toward(&[1, 2, 3].map(|seed| collect("wander2", seed, 3600)), 1.5);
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
