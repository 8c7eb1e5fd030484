#![allow(clippy::unwrap_used)]
//! A run's life as a whole (issues 17 and 18): one process per run directory, a run killed
//! before its first step still resumes, a full disk keeps what was written, and a resumed run
//! reads as one history (relearn, `model from-trace`, `report`).

use std::path::Path;
use std::process::{Child, Command as Proc, Stdio};
use std::time::Duration;

use crate::common::{self, json, nxt};

/// A real-time sim run in the background (killed by the caller).
fn spawn_realtime(dir: &Path, steps: u32) -> Child {
    common::nxt_process()
        .args(["--task", "wander1", "--port", "sim", "--quiet", "--no-keys"])
        .args(["--steps", &steps.to_string(), "--run-dir"])
        .arg(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Long enough for a loaded 2-core machine; only reached when something is wrong.
const TIMEOUT: Duration = Duration::from_secs(30);

fn csv_rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("steps.csv"))
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

#[test]
fn a_second_run_on_a_directory_in_use_is_refused_with_the_holders_pid() {
    let (_tmp, dir) = common::run_dir();
    let mut first = spawn_realtime(&dir, 400);
    common::wait_for("the first run's steps", TIMEOUT, || csv_rows(&dir) >= 1);
    let (code, err) = common::code_and_stderr(&mut common::fast_resume_all(&dir));
    assert_ne!(code, Some(0), "the second run was not refused:\n{err}");
    assert!(
        err.contains(&format!("in use by pid {}", first.id())),
        "{err}"
    );
    first.kill().unwrap();
    first.wait().unwrap();
    // The OS dropped the lock with the process: the run resumes at once.
    common::fast_resume(&dir, 20).assert().success();
}

#[test]
fn a_run_killed_before_its_tenth_step_resumes_and_loses_at_most_the_step_in_progress() {
    let (_tmp, dir) = common::run_dir();
    let mut run = spawn_realtime(&dir, 400);
    // The old loop wrote its first checkpoint at step 10: a kill before it was a dead end.
    common::wait_for("three steps", TIMEOUT, || csv_rows(&dir) >= 3);
    run.kill().unwrap();
    run.wait().unwrap();
    let cp = json(&dir.join("checkpoint.json"));
    let rows = csv_rows(&dir) as u64;
    let at = cp["step"].as_u64().unwrap();
    assert!(rows - at <= 1, "checkpoint at {at}, steps.csv has {rows}");
    common::fast_resume(&dir, 30).assert().success();
    let summary = json(&dir.join("summary.json"));
    assert_eq!(summary["steps"], 30);
    assert_eq!(csv_rows(&dir), 30, "steps.csv agrees with the checkpoint");
    assert_eq!(json(&dir.join("checkpoint.json"))["step"], 30);
}

#[test]
fn a_run_that_never_reaches_the_brick_leaves_no_directory() {
    let (_tmp, dir) = common::run_dir();
    nxt()
        .args([
            "--task",
            "wander1",
            "--port",
            "bt:/nonexistent/nxt",
            "--quiet",
        ])
        .args(["--no-keys", "--reconnect-tries", "0", "--run-dir"])
        .arg(&dir)
        .assert()
        .failure();
    assert!(!dir.exists(), "nothing was learned, nothing is left");
}

/// A tmpfs of `kib` KiB mounted at `at`, or `None` (and a SKIPPED line) where this process may
/// not mount one.
fn small_tmpfs(at: &Path, kib: u32) -> Option<Unmount> {
    std::fs::create_dir_all(at).unwrap();
    let ok = Proc::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs"])
        .arg(at)
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        println!("SKIPPED: full-disk test (cannot mount a tmpfs here: needs root)");
        return None;
    }
    Some(Unmount(at.to_path_buf()))
}

struct Unmount(std::path::PathBuf);

impl Drop for Unmount {
    fn drop(&mut self) {
        let _ = Proc::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_stops_the_run_and_keeps_everything_written() {
    let tmp = tempfile::tempdir().unwrap();
    let mnt = tmp.path().join("small");
    let Some(_mounted) = small_tmpfs(&mnt, 1024) else {
        return;
    };
    let dir = mnt.join("run");
    let err = common::assert_exit(&mut common::fast_run("wander1", 3000, &dir), 2, &[]);
    assert!(
        dir.is_dir(),
        "the run directory survives a full disk: {err}"
    );
    assert!(csv_rows(&dir) > 0, "steps are kept: {err}");
    let cp = json(&dir.join("checkpoint.json"));
    assert!(cp["step"].as_u64().unwrap() > 0, "{cp}");
    assert!(err.contains("--resume"), "says how to continue: {err}");
}

#[test]
fn the_pipeline_flag_sets_the_observation_plan_and_says_why() {
    let tmp = tempfile::tempdir().unwrap();
    let cases = [
        ("on", &[][..], true),
        ("off", &[][..], false),
        ("auto", &[][..], true),
        ("auto", &["--fault", "drop-back-to-back"][..], false),
    ];
    for (i, (mode, extra, pipelined)) in cases.into_iter().enumerate() {
        let dir = tmp.path().join(format!("run{i}"));
        common::fast_run("wander1", 20, &dir)
            .args(["--link-model", "bluetooth", "--pipeline", mode])
            .args(extra)
            .assert()
            .success();
        let plan = &json(&dir.join("summary.json"))["plan"];
        assert_eq!(
            plan["pipelined"], pipelined,
            "--pipeline {mode} {extra:?}: {plan}"
        );
        assert!(!plan["reason"].as_str().unwrap().is_empty());
        let trace = std::fs::read_to_string(dir.join("trace.jsonl")).unwrap();
        assert!(trace.contains(r#""event":"plan""#), "--pipeline {mode}");
        assert_eq!(
            trace.contains(r#""pipelined":true"#),
            pipelined,
            "--pipeline {mode} {extra:?}: pipelined exchanges in the trace"
        );
    }
}
