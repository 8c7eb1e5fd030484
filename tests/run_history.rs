#![allow(clippy::unwrap_used)]
#![cfg(unix)] // the `q` key goes in through a pseudo-terminal, the kill is SIGKILL
//! One run, many segments: a run tuned live twice, stopped with `q`, resumed, killed with
//! SIGKILL, edited while stopped and resumed again is one history. Replaying its directory with no flag but
//! `--speed max` reproduces its final `q.json` byte for byte (the recorded edits are made
//! again at their steps, each segment is replayed as it was made); relearn, `model
//! from-trace` and `report` see every step of every segment; the trace, steps.csv and the
//! checkpoint agree. Also: what a replay takes from the header, the flags that disagree with
//! it, a replay past the recording's end or shorter than it, and `--no-record` kept by a
//! resume.
//!
//! The first segments run in real time (a live edit and a key press need a running process);
//! where a test only needs the result, `--speed max`. Waits poll for an observable change in
//! the trace with a generous timeout; nothing asserts wall-clock speed.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::common::{self, json};

/// Long enough for a loaded 2-core machine; only reached when something is wrong.
const TIMEOUT: Duration = Duration::from_secs(90);

fn nxt(dir: &Path) -> Command {
    let mut c = common::nxt_process();
    c.current_dir(dir);
    c
}

fn run_ok(c: &mut Command) -> Output {
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{:?} failed ({}):\n{}",
        c,
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Step records in every segment of `run`, as the history reader merges them.
fn history_steps(run: &Path) -> usize {
    nxt_learn::trace::read_run(run)
        .map(|t| t.steps().count())
        .unwrap_or(0)
}

/// Step records written so far in all of `run`'s trace files (the live count, not merged).
fn written_steps(run: &Path) -> usize {
    let Ok(rd) = std::fs::read_dir(run) else {
        return 0;
    };
    rd.flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("trace"))
        .map(|e| common::trace_records(&e.path(), "step"))
        .sum()
}

fn wait_for(child: &mut Child, what: &str, mut ok: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ok() {
        if let Ok(Some(st)) = child.try_wait() {
            panic!("nxt-learn exited ({st}) before {what}");
        }
        assert!(start.elapsed() < TIMEOUT, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn csv_rows(p: &Path) -> usize {
    std::fs::read_to_string(p).unwrap().lines().count() - 1
}

/// Replace `from` by `to` in the task file (a live edit).
fn edit(file: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(file).unwrap();
    assert!(text.contains(from), "{from} not in {}", file.display());
    std::fs::write(file, text.replacen(from, to, 1)).unwrap();
}

/// The shipped wander-1 task, as a file the run watches.
fn task_file(dir: &Path) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/wander1.toml");
    let dst = dir.join("w1.toml");
    std::fs::copy(src, &dst).unwrap();
    dst
}

/// The run directory a replay made under `cwd/runs/` (the default place).
fn only_run_under(cwd: &Path) -> PathBuf {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(cwd.join("runs"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    dirs.pop().unwrap()
}

#[test]
fn a_run_edited_stopped_killed_and_resumed_replays_relearns_and_reports_as_one() {
    let tmp = tempfile::tempdir().unwrap();
    let cwd = tmp.path();
    let task = task_file(cwd);
    let run = cwd.join("run");

    // Segment 1, real time, keys on a pty: two live edits, then `q`.
    let pty = nix::pty::openpty(None, None).unwrap();
    let mut child = nxt(cwd)
        .args(["--task", "wander1", "--config"])
        .arg(&task)
        .args(["--port", "sim", "--steps", "60", "--quiet", "--run-dir"])
        .arg(&run)
        .stdin(Stdio::from(pty.slave.try_clone().unwrap()))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for(&mut child, "8 steps", || written_steps(&run) >= 8);
    edit(&task, "alpha = 0.02", "alpha = 0.05");
    wait_for(&mut child, "config v2", || {
        common::trace_records(&run.join("trace.jsonl"), "config") >= 1
    });
    let at = written_steps(&run);
    wait_for(&mut child, "8 more steps", || written_steps(&run) >= at + 8);
    edit(&task, "epsilon = 0.3", "epsilon = 0.2");
    wait_for(&mut child, "config v3", || {
        common::trace_records(&run.join("trace.jsonl"), "config") >= 2
    });
    let at = written_steps(&run);
    wait_for(&mut child, "4 more steps", || written_steps(&run) >= at + 4);
    let mut keys = File::from(pty.master);
    keys.write_all(b"q").unwrap();
    assert!(child.wait().unwrap().success());
    let stopped_at = json(&run.join("checkpoint.json"))["step"].as_u64().unwrap();
    assert!(stopped_at < 60, "q stops before the end ({stopped_at})");

    // Segment 2, real time, killed with SIGKILL after some steps.
    let mut child = nxt(cwd)
        .arg("--resume")
        .arg(&run)
        .args(["--no-keys", "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let at = written_steps(&run);
    wait_for(&mut child, "6 resumed steps", || {
        written_steps(&run) >= at + 6
    });
    child.kill().unwrap();
    child.wait().unwrap();

    // An edit made while the run was stopped: the resume applies it before its first step.
    edit(&task, "alpha = 0.05", "alpha = 0.1");

    // Segment 3, simulated time, to the end.
    run_ok(
        nxt(cwd)
            .arg("--resume")
            .arg(&run)
            .args(["--no-keys", "--quiet", "--speed", "max"]),
    );
    let segments = nxt_learn::trace::segment_files(&run);
    assert_eq!(segments.len(), 3, "{segments:?}");
    assert!(
        run.join("config.v4.toml").exists(),
        "the edit made while stopped is v4"
    );

    // The trace, steps.csv and the checkpoint agree.
    assert_eq!(history_steps(&run), 60);
    assert_eq!(csv_rows(&run.join("steps.csv")), 60);
    assert_eq!(json(&run.join("checkpoint.json"))["step"], 60);

    // Replay with no flag but --speed max: the same q.json, byte for byte.
    run_ok(
        nxt(cwd)
            .arg("--port")
            .arg(format!("replay:{}", run.display()))
            .args(["--speed", "max"])
            .stdin(Stdio::null()),
    );
    let replayed = only_run_under(cwd);
    assert_eq!(
        std::fs::read(replayed.join("q.json")).unwrap(),
        std::fs::read(run.join("q.json")).unwrap(),
        "the replay of {} reproduces its q.json",
        run.display()
    );
    let versions: Vec<String> = std::fs::read_to_string(replayed.join("steps.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.to_string())
        .collect();
    assert_eq!(versions.len(), 60);

    // relearn of the whole history: the same table.
    let rl = cwd.join("rl.json");
    run_ok(
        nxt(cwd)
            .arg("relearn")
            .arg("--trace")
            .arg(&run)
            .arg("--out")
            .arg(&rl),
    );
    assert_eq!(
        std::fs::read(&rl).unwrap(),
        std::fs::read(run.join("q.json")).unwrap()
    );

    // model from-trace counts every step; report draws every pose.
    let counts = cwd.join("counts.json");
    let out = run_ok(
        nxt(cwd)
            .args(["model", "from-trace"])
            .arg(&run)
            .arg("--out")
            .arg(&counts)
            .arg("--json"),
    );
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["transitions"], 60);
    run_ok(nxt(cwd).arg("report").arg(&run));
    let svg = std::fs::read_to_string(run.join("report/trajectory.svg")).unwrap();
    assert!(
        svg.contains("60 poses"),
        "the trajectory draws all 60 poses"
    );
}

/// A 40-step wander-2 run at `--speed max`, seed 3, into `cwd/rec`.
fn recorded(cwd: &Path) -> PathBuf {
    let rec = cwd.join("rec");
    run_ok(
        nxt(cwd)
            .args(["--task", "wander2", "--seed", "3", "--steps", "40"])
            .args(["--speed", "max", "--no-keys", "--quiet", "--run-dir"])
            .arg(&rec),
    );
    rec
}

fn replay(cwd: &Path, rec: &Path, out: &str, extra: &[&str]) -> Output {
    nxt(cwd)
        .arg("--port")
        .arg(format!("replay:{}", rec.display()))
        .args(["--speed", "max", "--no-keys", "--quiet", "--run-dir", out])
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn a_replay_takes_task_seed_config_and_steps_from_the_header_and_names_a_flag_that_disagrees() {
    let tmp = tempfile::tempdir().unwrap();
    let cwd = tmp.path();
    let rec = recorded(cwd);
    let header = common::trace_header(&rec.join("trace.jsonl"));
    assert_eq!(header["steps"], 40, "the header has the planned step count");

    let out = replay(cwd, &rec, "same", &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read(cwd.join("same/q.json")).unwrap(),
        std::fs::read(rec.join("q.json")).unwrap()
    );
    assert_eq!(csv_rows(&cwd.join("same/steps.csv")), 40);

    let other = cwd.join("other.toml");
    std::fs::write(&other, "# not the recorded config\n").unwrap();
    for (flags, says) in [
        (
            vec!["--task", "wander1"],
            "--task wander1 disagrees with the recording",
        ),
        (vec!["--seed", "4"], "--seed 4 disagrees with the recording"),
        (
            vec!["--config", other.to_str().unwrap()],
            "differs from the config",
        ),
    ] {
        let out = replay(cwd, &rec, "refused", &flags);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flags:?}: {err}");
        assert!(err.contains(says), "{flags:?}: {err}");
        assert!(
            !cwd.join("refused").exists(),
            "nothing written for {flags:?}"
        );
    }
    // Flags that agree are fine.
    let out = replay(cwd, &rec, "agree", &["--task", "wander2", "--seed", "3"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_replay_past_the_end_says_replay_ended_and_a_shorter_one_is_not_a_divergence() {
    let tmp = tempfile::tempdir().unwrap();
    let cwd = tmp.path();
    let rec = recorded(cwd);

    let out = replay(cwd, &rec, "longer", &["--steps", "50"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("replay ended"), "{err}");
    assert!(err.contains("ends at step 40"), "{err}");
    assert!(!err.contains("diverged"), "{err}");
    assert!(!err.contains("could not command the motors off"), "{err}");
    assert_eq!(json(&cwd.join("longer/checkpoint.json"))["step"], 40);

    let out = replay(cwd, &rec, "shorter", &["--steps", "25"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(!err.contains("diverged"), "{err}");
    assert!(!err.contains("could not command the motors off"), "{err}");
    assert_eq!(csv_rows(&cwd.join("shorter/steps.csv")), 25);
}

#[test]
fn no_record_is_kept_by_a_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let cwd = tmp.path();
    let run = cwd.join("run");
    run_ok(
        nxt(cwd)
            .args([
                "--steps",
                "10",
                "--speed",
                "max",
                "--no-keys",
                "--quiet",
                "--no-record",
            ])
            .arg("--run-dir")
            .arg(&run),
    );
    run_ok(nxt(cwd).arg("--resume").arg(&run).args([
        "--steps",
        "20",
        "--speed",
        "max",
        "--no-keys",
        "--quiet",
    ]));
    assert_eq!(csv_rows(&run.join("steps.csv")), 20);
    assert!(
        nxt_learn::trace::segment_files(&run).is_empty(),
        "no trace in {}",
        run.display()
    );
}
