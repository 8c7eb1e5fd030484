#![allow(clippy::unwrap_used)]
//! Hints that name what happened and a command that works: a paused recording's replay names
//! the pause, `--resume --speed max` of a run made on a real brick says how to go on, and
//! `exploit --run` on a run without q.json yet says why.

use crate::common::{self, code_and_stderr, fast_run, fixture, nxt};

#[test]
fn a_replay_that_parts_after_a_recorded_pause_names_the_pause() {
    let tmp = tempfile::tempdir().unwrap();
    // The diverged fixture parts from the program at step 101; a pause recorded at step 100.
    let text = std::fs::read_to_string(fixture("damaged/diverged.jsonl")).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.starts_with(r#"{"kind":"step","step":100,"#))
        .unwrap();
    lines.insert(
        at + 1,
        r#"{"kind":"event","step":100,"event":"pause","detail":""}"#,
    );
    let trace = tmp.path().join("paused.jsonl");
    std::fs::write(&trace, lines.join("\n") + "\n").unwrap();
    let (code, err) = code_and_stderr(
        fast_run("wander1", 300, &tmp.path().join("run"))
            .args(["--seed", "1"])
            .arg(format!("--port=replay:{}", trace.display())),
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(!err.contains("the brick failed"), "{err}");
    assert!(
        err.contains("error: the replay stopped at step 101: replay diverged"),
        "{err}"
    );
    assert!(
        err.contains("the recording was paused at step 100, and a replay does not repeat a pause"),
        "{err}"
    );
    assert!(
        err.contains("--steps 100 replays the part before the pause"),
        "{err}"
    );
}

#[test]
fn resuming_a_bluetooth_run_at_max_speed_says_how_to_go_on() {
    let (_tmp, dir) = common::run_dir();
    fast_run("wander1", 20, &dir).assert().success();
    common::edit_json(&dir.join("checkpoint.json"), |cp| {
        cp["port"] = "bt:/dev/rfcomm0".into();
        cp["finished"] = false.into();
        cp["total_steps"] = 100.into();
    });
    let (code, err) = code_and_stderr(&mut common::fast_resume_all(&dir));
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("this run was on bt:/dev/rfcomm0: resume it there in real time (leave out --speed max), or on the virtual brick with --port sim --speed max"),
        "{err}"
    );
    assert!(!err.contains("free disk space"), "{err}");
    // The suggested command works.
    let (code, err) = code_and_stderr(common::fast_resume_all(&dir).args(["--port", "sim"]));
    assert_eq!(code, Some(0), "{err}");
}

#[test]
fn exploit_of_a_run_without_q_json_yet_says_why() {
    let (_tmp, dir) = common::run_dir();
    fast_run("wander1", 20, &dir).assert().success();
    // As a run still going, or killed, leaves it: a checkpoint, no q.json.
    std::fs::remove_file(dir.join("q.json")).unwrap();
    let (code, err) = code_and_stderr(
        nxt()
            .args([
                "exploit", "--speed", "max", "--steps", "5", "--quiet", "--run",
            ])
            .arg(&dir),
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(!err.contains("is it a run directory"), "{err}");
    assert!(
        err.contains("has no q.json yet: the run is still going, or it was killed before its end"),
        "{err}"
    );
}
