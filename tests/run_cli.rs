#![allow(clippy::unwrap_used)]
//! The binary: learning as the default command, `--json` lines, clear errors for impossible
//! combinations, `report` (what each plot shows) and `exploit` (the greedy policy of the
//! finished run, step by step) on a finished run, `--sound`'s tones on the brick, and one loose
//! check of real-time pacing on the wall clock.

use std::io::BufRead;
use std::path::Path;
use std::time::{Duration, Instant};

use predicates::prelude::*;

use crate::common::{self, json, nxt};

/// The text of every `<text>` element of an SVG.
fn svg_texts(svg: &str) -> Vec<String> {
    common::svg_texts(svg).into_iter().map(|(_, t)| t).collect()
}

fn svg(run: &Path, name: &str) -> String {
    let svg = std::fs::read_to_string(run.join("report").join(name)).unwrap();
    assert!(svg.starts_with("<svg"), "{name}");
    svg
}

#[test]
fn learn_report_exploit_round() {
    let (tmp, run) = common::run_dir();
    let out = nxt()
        .args([
            "--task", "wander1", "--port", "sim", "--speed", "max", "--steps", "120",
        ])
        .args(["--seed", "3", "--json", "--json-every", "10", "--run-dir"])
        .arg(&run)
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let lines: Vec<serde_json::Value> = String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // Steps 0, 10, …, 110, the last step 119, then the summary.
    assert_eq!(lines.len(), 12 + 1 + 1);
    let last = lines.last().unwrap();
    assert_eq!(last["kind"], "summary");
    assert_eq!(last["steps"], 120);
    assert_eq!(last["exit"]["reason"], "completed");
    assert!(run.join("q.json").is_file());

    nxt()
        .arg("report")
        .arg(&run)
        .assert()
        .success()
        .stdout(predicate::str::contains("reward.svg"));
    // wander1 has 4 states and 4 actions; the run made 120 steps.
    let reward = svg(&run, "reward.svg");
    assert_eq!(reward.matches("<circle").count(), 120, "a dot per step");
    let texts = svg_texts(&reward);
    assert!(["step", "reward"]
        .iter()
        .all(|l| texts.iter().any(|t| t == l)));
    let visits = svg_texts(&svg(&run, "visits.svg"));
    let policy = svg_texts(&svg(&run, "policy.svg"));
    let q = json(&run.join("q.json"));
    // The plots name the task's states and actions.
    let states: Vec<String> = q["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap().to_string())
        .collect();
    assert_eq!(states.len(), 4);
    for s in 1..=4 {
        let state = &states[s - 1];
        for texts in [&visits, &policy] {
            assert!(texts.contains(state), "no {state:?} in {texts:?}");
        }
        let name = q["actions"][s - 1].as_str().unwrap();
        assert!(
            visits.contains(&name.to_string()),
            "no {name} in {visits:?}"
        );
        assert!(
            policy.contains(&format!("a{s} {name}")),
            "no a{s} {name} in {policy:?}"
        );
    }
    // The visit counts in the cells add up to the steps learned.
    let cells: u64 = visits
        .iter()
        .filter_map(|t| t.parse::<u64>().ok())
        .sum::<u64>();
    let visited: u64 = q["visits"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap())
        .map(|c| c.as_u64().unwrap())
        .sum();
    assert_eq!(visited, 120);
    assert_eq!(cells, visited, "{visits:?}");
    svg(&run, "timing.svg");

    let ex = tmp.path().join("ex");
    nxt()
        .args([
            "exploit", "--port", "sim", "--speed", "max", "--steps", "40", "--quiet", "--run",
        ])
        .arg(&run)
        .arg("--run-dir")
        .arg(&ex)
        .assert()
        .success();
    let csv = std::fs::read_to_string(ex.join("steps.csv")).unwrap();
    assert_eq!(csv.lines().count(), 41);
    assert!(
        csv.lines()
            .skip(1)
            .all(|l| l.split(',').nth(14) == Some("1")),
        "exploit steps are marked"
    );
    // Every step takes the learned run's greedy action for the state it is in.
    let greedy: Vec<u64> = q["policy"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_u64().unwrap())
        .collect();
    let (rows, _) = nxt_learn::run::outputs::read_steps(&ex.join("steps.csv")).unwrap();
    let states: std::collections::BTreeSet<usize> = rows.iter().map(|r| r.state).collect();
    for r in &rows {
        assert_eq!(
            r.action as u64, greedy[r.state],
            "step {}: action {} in state {}, greedy policy {greedy:?}",
            r.step, r.action, r.state
        );
    }
    assert!(states.len() >= 2, "the exploit run saw states {states:?}");

    // Finished: resuming needs more steps.
    common::assert_refused(
        nxt()
            .arg("--resume")
            .arg(&run)
            .args(["--speed", "max", "--quiet"]),
        &["already finished"],
    );
    nxt()
        .arg("--resume")
        .arg(&run)
        .args(["--speed", "max", "--quiet", "--steps", "150"])
        .assert()
        .success();
}

#[test]
fn speed_max_needs_an_offline_link() {
    let tmp = tempfile::tempdir().unwrap();
    common::assert_refused(
        nxt()
            .args(["--port", "usb", "--speed", "max", "--quiet", "--run-dir"])
            .arg(tmp.path().join("r")),
        &["--speed max"],
    );
}

#[test]
fn bad_task_and_port_are_clear_errors() {
    for (args, want) in [
        (
            &["--task", "wander9", "--speed", "max", "--quiet"][..],
            "wander9",
        ),
        (&["--port", "wifi"], "unknown port"),
    ] {
        common::assert_refused(nxt().args(args), &[want]);
    }
}

#[test]
fn disconnect_without_reconnect_exits_2_and_resume_completes() {
    let (_tmp, run) = common::run_dir();
    let mut first = nxt();
    first
        .args([
            "--task", "wander1", "--speed", "max", "--steps", "200", "--quiet",
        ])
        .args([
            "--fault",
            "disconnect@20000",
            "--reconnect-tries",
            "0",
            "--run-dir",
        ])
        .arg(&run);
    common::assert_refused(&mut first, &["link lost", "--resume"]);
    nxt()
        .arg("--resume")
        .arg(&run)
        .args(["--speed", "max", "--quiet"])
        .assert()
        .success();
    assert_eq!(json(&run.join("q.json"))["steps"], 200);
}

#[test]
fn killed_run_resumes_from_a_recent_checkpoint() {
    let (_tmp, run) = common::run_dir();
    let mut child = common::nxt_process()
        .args([
            "--task", "wander3", "--speed", "max", "--steps", "1000000", "--quiet",
        ])
        // At --speed max the sim's default pace is a second or 250 steps; ask for 10.
        .args(["--checkpoint-every", "10"])
        .arg("--run-dir")
        .arg(&run)
        .stdin(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Let it pass a few checkpoints, then kill it without warning (SIGKILL: no clean-up).
    let cp = run.join("checkpoint.json");
    let t0 = std::time::Instant::now();
    while !cp.exists() && t0.elapsed() < std::time::Duration::from_secs(60) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    child.kill().unwrap();
    child.wait().unwrap();

    let cp_step = json(&cp)["step"].as_u64().unwrap();
    assert!(cp_step >= 10);
    let trace = nxt_learn::trace::read_trace(&run.join("trace.jsonl")).unwrap();
    let recorded = trace.steps().count() as u64;
    assert!(
        recorded >= cp_step && recorded - cp_step <= 11,
        "checkpoint at {cp_step}, {recorded} steps recorded"
    );

    let target = cp_step + 40;
    nxt()
        .arg("--resume")
        .arg(&run)
        .args(["--speed", "max", "--quiet", "--steps"])
        .arg(target.to_string())
        .assert()
        .success();
    assert_eq!(json(&run.join("q.json"))["steps"].as_u64().unwrap(), target);
    // steps.csv continues from the checkpoint: no step twice, none missing.
    let (rows, _) = nxt_learn::run::outputs::read_steps(&run.join("steps.csv")).unwrap();
    assert_eq!(
        rows.iter().map(|r| r.step).collect::<Vec<_>>(),
        (0..target).collect::<Vec<_>>()
    );
}

/// The PLAYTONE telegrams of a run's trace, as hex.
fn tones(run: &Path) -> Vec<String> {
    let trace = nxt_learn::trace::read_trace(&run.join("trace.jsonl")).unwrap();
    trace
        .exchanges()
        .filter(|e| e.sent.get(1) == Some(&0x03))
        .map(|e| hex::encode(&e.sent))
        .collect()
}

/// `--sound` plays one tune per policy change on the brick: a short 1760 Hz note, or the
/// rising 1320 + 1760 Hz pair when the change reaches the optimum. Without it, no tone.
#[test]
fn sound_beeps_on_every_policy_change() {
    let tmp = tempfile::tempdir().unwrap();
    let learn = |dir: &Path, sound: bool| {
        let mut c = nxt();
        c.args(["--task", "wander1", "--port", "sim", "--speed", "max"])
            .args(["--steps", "300", "--seed", "3", "--quiet", "--run-dir"])
            .arg(dir);
        if sound {
            c.arg("--sound");
        }
        c.assert().success();
    };
    let (loud, quiet) = (tmp.path().join("loud"), tmp.path().join("quiet"));
    learn(&loud, true);
    learn(&quiet, false);
    assert_eq!(tones(&quiet), Vec::<String>::new());

    // PLAYTONE without reply: 0x80 0x03, frequency and duration little-endian.
    let (short, rise, top) = ("8003e0062800", "800328056400", "8003e006c800");
    let played = tones(&loud);
    let count = |t: &str| played.iter().filter(|p| *p == t).count();
    assert_eq!(
        count(short) + count(rise) + count(top),
        played.len(),
        "{played:?}"
    );
    // policy.csv: the first policy, then one line per change.
    let changes = std::fs::read_to_string(loud.join("policy.csv"))
        .unwrap()
        .lines()
        .count()
        - 2;
    assert!(changes > 0);
    assert_eq!(count(short) + count(rise), changes, "{played:?}");
    assert_eq!(count(rise), count(top), "the rising pair is played whole");
    assert!(count(rise) >= 1, "wander1 seed 3 reaches the optimum");
}

/// Real-time pacing on the wall clock, loosely: 40 steps on the virtual brick in real time,
/// timed by this test as the `--json` step lines arrive, have a mean period of 250 ± 25 ms.
/// (Speed is measured by `nxt-learn bench realtime`; this only catches a loop that does not
/// pace at all or paces at the wrong rate.)
#[test]
fn realtime_steps_keep_the_250_ms_period_on_the_wall_clock() {
    let tmp = tempfile::tempdir().unwrap();
    let mut child = common::nxt_process()
        .args(["--task", "wander1", "--port", "sim", "--speed", "realtime"])
        .args(["--steps", "40", "--seed", "1", "--no-keys", "--json"])
        .args(["--json-every", "1", "--run-dir"])
        .arg(tmp.path().join("run"))
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut seen = Vec::new();
    for line in std::io::BufReader::new(child.stdout.take().unwrap()).lines() {
        let line = line.unwrap();
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        if v["kind"] == "step" {
            seen.push(Instant::now());
        }
    }
    assert!(child.wait().unwrap().success());
    assert_eq!(seen.len(), 40);
    let mean = (seen[39] - seen[0]) / 39;
    assert!(
        mean >= Duration::from_millis(225) && mean <= Duration::from_millis(275),
        "mean period {mean:?} on the wall clock"
    );
}
