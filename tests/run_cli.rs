#![allow(clippy::unwrap_used)]
//! The binary: learning as the default command, `--json` lines, clear errors for impossible
//! combinations, `report` and `exploit` on a finished run.

use assert_cmd::Command;
use predicates::prelude::*;

fn nxt() -> Command {
    let mut c = Command::cargo_bin("nxt-learn").unwrap();
    c.env_remove("RUST_LOG");
    c
}

#[test]
fn learn_report_exploit_round() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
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
    for f in ["reward.svg", "timing.svg", "visits.svg", "policy.svg"] {
        let svg = std::fs::read_to_string(run.join("report").join(f)).unwrap();
        assert!(svg.starts_with("<svg") || svg.contains("<svg"), "{f}");
    }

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

    // Finished: resuming needs more steps.
    nxt()
        .arg("--resume")
        .arg(&run)
        .args(["--speed", "max", "--quiet"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("already finished"));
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
    nxt()
        .args(["--port", "usb", "--speed", "max", "--quiet", "--run-dir"])
        .arg(tmp.path().join("r"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("--speed max"));
}

#[test]
fn bad_task_and_port_are_clear_errors() {
    nxt()
        .args(["--task", "wander9", "--speed", "max", "--quiet"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("wander9"));
    nxt()
        .args(["--port", "wifi"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("unknown port"));
}

#[test]
fn disconnect_without_reconnect_exits_2_and_resume_completes() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    nxt()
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
        .arg(&run)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("link lost").and(predicate::str::contains("--resume")));
    nxt()
        .arg("--resume")
        .arg(&run)
        .args(["--speed", "max", "--quiet"])
        .assert()
        .success();
    let q: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("q.json")).unwrap()).unwrap();
    assert_eq!(q["steps"], 200);
}

#[test]
fn killed_run_resumes_from_a_recent_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_nxt-learn"))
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

    let c: serde_json::Value = serde_json::from_slice(&std::fs::read(&cp).unwrap()).unwrap();
    let cp_step = c["step"].as_u64().unwrap();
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
    let q: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("q.json")).unwrap()).unwrap();
    assert_eq!(q["steps"].as_u64().unwrap(), target);
    // steps.csv continues from the checkpoint: no step twice, none missing.
    let (rows, _) = nxt_learn::run::outputs::read_steps(&run.join("steps.csv")).unwrap();
    assert_eq!(
        rows.iter().map(|r| r.step).collect::<Vec<_>>(),
        (0..target).collect::<Vec<_>>()
    );
}
