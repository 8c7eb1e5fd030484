#![allow(clippy::unwrap_used)]
//! Issue 18 item 7, health during long runs, from the command line on the virtual brick: the
//! battery is read while the run goes and a battery under the floor stops it resumably; wheels
//! that do not turn under power stop it as stuck; a normal run reports its health and is
//! never taken for stuck (its "stop" steps included).

use std::path::Path;

use crate::common::{self, json, nxt};

/// (action, left_delta, right_delta) of every steps.csv row.
fn rows(dir: &Path) -> Vec<(u64, i64, i64)> {
    let text = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[3].parse().unwrap(),
                f[9].parse().unwrap(),
                f[10].parse().unwrap(),
            )
        })
        .collect()
}

fn sim_run(task: &str, steps: u32, dir: &Path, extra: &[&str]) -> (Option<i32>, String) {
    common::code_and_stderr(common::fast_run(task, steps.into(), dir).args(extra))
}

/// A [`sim_run`] that a health check stops (exit 2) saying each of `wants`; its summary.json,
/// whose exit reason is `reason` and whose health stop reason starts `stop_reason`.
fn stopped_run(
    task: &str,
    steps: u32,
    dir: &Path,
    extra: &[&str],
    wants: &[&str],
    (reason, stop_reason): (&str, &str),
) -> serde_json::Value {
    common::assert_exit(
        common::fast_run(task, steps.into(), dir).args(extra),
        2,
        wants,
    );
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["exit"]["reason"], reason, "{s}");
    assert!(
        s["health"]["stop_reason"]
            .as_str()
            .unwrap()
            .starts_with(stop_reason),
        "{s}"
    );
    s
}

fn resume(dir: &Path, steps: u64, extra: &[&str]) -> (Option<i32>, String) {
    common::code_and_stderr(common::fast_resume(dir, steps).args(extra))
}

#[test]
fn a_battery_under_the_floor_stops_the_run_motors_off_saved_and_resumable() {
    let (_tmp, dir) = common::run_dir();
    // The virtual brick's fresh 8391 mV reads about 8270 under wander1's power 80 and, with
    // the battery-drain fault, drains about 0.08 mV a step: a floor of 8200 mV is met in the
    // first thousands of steps.
    let s = stopped_run(
        "wander1",
        6000,
        &dir,
        &["--battery-floor-mv", "8200", "--fault", "battery-drain"],
        &[
            "error: battery low at step",
            "under the floor of 8200 mV",
            "the motors are off",
            "charge or swap the batteries (or pass --battery-floor-mv 0 to run on regardless), then continue with: nxt-learn --resume",
        ],
        ("battery-low", "battery low: "),
    );
    let steps = s["steps"].as_u64().unwrap();
    assert!(steps > 240 && steps < 6000, "stopped at step {steps}");
    let h = &s["health"];
    assert!(h["battery_mv_last"].as_u64().unwrap() < 8200, "{h}");
    assert!(h["battery_mv_first"].as_u64().unwrap() > 8200, "{h}");
    assert_eq!(h["battery_mv_min"], h["battery_mv_last"], "{h}");
    assert!(h["battery_reads"].as_u64().unwrap() >= 3, "{h}");
    // Saved where it stopped: the checkpoint, steps.csv and the trace agree.
    let cp = json(&dir.join("checkpoint.json"));
    assert_eq!(cp["step"].as_u64(), Some(steps));
    assert_eq!(cp["finished"], false);
    assert_eq!(rows(&dir).len() as u64, steps);
    let trace = std::fs::read_to_string(dir.join("trace.jsonl")).unwrap();
    assert!(trace.contains("(under the floor: stopping)"), "trace event");
    assert!(trace.contains(r#""event":"stop""#));
    // A fresh battery (the resumed virtual brick's) goes on.
    let (code, err) = resume(&dir, steps + 40, &["--battery-floor-mv", "8200"]);
    assert_eq!(code, Some(0), "{err}");
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["exit"]["reason"], "completed");
    assert_eq!(s["steps"].as_u64(), Some(steps + 40));
}

#[test]
fn wheels_that_do_not_turn_under_power_stop_the_run_as_stuck() {
    let (_tmp, dir) = common::run_dir();
    // From 30 s (step 120) on the wheels are held; wander2 also has a "stop" action, whose
    // steps do not count.
    let s = stopped_run(
        "wander2",
        2000,
        &dir,
        &["--fault", "stall@30000"],
        &[
            "error: robot stuck at step",
            "did not turn in 20 powered steps",
            "free the robot (wheels, gears, motor cables), then continue with",
        ],
        ("stuck", "robot stuck: "),
    );
    assert_eq!(s["health"]["stuck_events"], 1);
    let steps = s["steps"].as_u64().unwrap();
    assert!((140..200).contains(&steps), "stopped at step {steps}");
    let r = rows(&dir);
    assert_eq!(r.len() as u64, steps);
    let powered_tail: Vec<_> = r
        .iter()
        .rev()
        .filter(|(a, _, _)| *a != 0)
        .take(20)
        .collect();
    assert!(
        powered_tail
            .iter()
            .all(|(_, l, rr)| l.abs() < 5 && rr.abs() < 5),
        "{powered_tail:?}"
    );
    assert_eq!(
        json(&dir.join("checkpoint.json"))["step"].as_u64(),
        Some(steps)
    );
    // Freed (no fault on the resumed brick), the run goes on.
    let (code, err) = resume(&dir, steps + 40, &[]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(
        json(&dir.join("summary.json"))["steps"].as_u64(),
        Some(steps + 40)
    );
}

#[test]
fn a_normal_run_reports_its_health_and_its_stop_steps_are_not_stuck() {
    let (_tmp, dir) = common::run_dir();
    let (code, err) = sim_run("wander2", 2000, &dir, &["--seed", "1"]);
    assert_eq!(code, Some(0), "{err}");
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["exit"]["reason"], "completed");
    let h = &s["health"];
    // 2000 steps are 500 s of run time: the set-up reading and one a minute.
    assert_eq!(h["battery_reads"], 9, "{h}");
    let first = h["battery_mv_first"].as_u64().unwrap();
    let min = h["battery_mv_min"].as_u64().unwrap();
    assert!(min < first && first > 8000, "{h}");
    assert_eq!(h["low_battery_warnings"], 0);
    assert_eq!(h["battery_floor_mv"], 6100);
    assert_eq!(h["stuck_steps"], 20);
    assert_eq!(h["stuck_events"], 0);
    assert!(h["stop_reason"].is_null());
    assert_eq!(s["battery_mv"], h["battery_mv_first"]);
    // The run had "stop" steps whose wheels stood still (they would be stalled steps if they
    // counted) and powered steps with a bumper pressed; neither made it stuck.
    let r = rows(&dir);
    let still_stops = r
        .iter()
        .filter(|(a, l, rr)| *a == 0 && l.abs() < 5 && rr.abs() < 5)
        .count();
    assert!(
        still_stops >= 5,
        "{still_stops} stop steps with still wheels"
    );
    let text = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    let pushing = text
        .lines()
        .skip(1)
        .filter(|l| {
            let f: Vec<&str> = l.split(',').collect();
            f[3] != "0" && (f[6] == "1" || f[7] == "1")
        })
        .count();
    assert!(
        pushing > 50,
        "{pushing} powered steps with a bumper pressed"
    );
    let trace = std::fs::read_to_string(dir.join("trace.jsonl")).unwrap();
    assert_eq!(trace.matches(r#""event":"battery""#).count(), 9);
    assert!(!trace.contains(r#""event":"stuck""#));
}

#[test]
fn the_health_flags_have_ranges() {
    for (flag, value, want) in [
        ("--battery-floor-mv", "9001", "9001 is not in 0..=9000"),
        ("--stuck-steps", "100001", "100001 is not in 0..=100000"),
    ] {
        common::assert_refused(nxt().args(["--task", "wander1", flag, value]), &[want]);
    }
}

/// An 8-step wander-1 run into `dir` through a pty brick whose battery reads `mv` millivolts.
#[cfg(unix)]
fn on_a_battery_of(mv: &str, dir: &Path) -> (Option<i32>, String) {
    let brick = common::PtyBrick::start(&["--latency", "none", "--battery", mv]);
    common::code_and_stderr(
        nxt()
            .args(["--task", "wander1", "--port"])
            .arg(format!("bt:{}", brick.link.display()))
            .args(["--steps", "8", "--quiet", "--no-keys", "--run-dir"])
            .arg(dir),
    )
}

/// The set-up reading through a pty brick with a given battery: under 6500 mV it warns and
/// counts a warning, under the floor the run stops before its first step.
#[cfg(unix)]
#[test]
fn the_set_up_reading_warns_under_6500_mv_and_stops_under_the_floor() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("low");
    let (code, err) = on_a_battery_of("6400", &dir);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("step 0: battery at 6397 mV (under 6500 mV)"),
        "{err}"
    );
    let h = &json(&dir.join("summary.json"))["health"];
    assert_eq!(h["low_battery_warnings"], 1, "{h}");

    let dir = tmp.path().join("flat");
    let (code, err) = on_a_battery_of("6000", &dir);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("battery low at step 0"), "{err}");
    assert!(err.contains("at set-up, motors still"), "{err}");
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["steps"], 0);
    assert_eq!(json(&dir.join("checkpoint.json"))["step"], 0);
}
