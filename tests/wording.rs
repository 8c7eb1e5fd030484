#![allow(clippy::unwrap_used)]
//! Messages in the person's words: a regular file as a port or as a run directory is named as
//! such (not "Not a typewriter", not "File exists"), a missing replay file is said once, and
//! the trace's stop detail says how the run ended in words, not in type names.

use std::path::Path;

use crate::common::exit_and_stderr;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn files_where_a_port_or_a_directory_belongs_are_named_as_files() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("afile");
    std::fs::write(&file, "").unwrap();
    let port = format!("bt:{}", s(&file));
    let (code, err) = exit_and_stderr(&["--port", &port, "--quiet", "--no-keys", "--steps", "3"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(!err.contains("typewriter"), "{err}");
    assert!(
        err.contains("afile is a regular file, not a serial port"),
        "{err}"
    );
    let (code, err) = exit_and_stderr(&["doctor", "--port", &port]);
    assert_ne!(code, Some(0), "{err}");
    let (code, err) = exit_and_stderr(&[
        "--run-dir",
        s(&file),
        "--speed",
        "max",
        "--quiet",
        "--no-keys",
        "--steps",
        "3",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(!err.contains("File exists"), "{err}");
    assert!(err.contains("afile is a file, not a directory"), "{err}");
}

#[test]
fn a_missing_replay_file_is_said_once() {
    let tmp = tempfile::tempdir().unwrap();
    let port = format!("--port=replay:{}", s(&tmp.path().join("none.jsonl")));
    let (code, err) = exit_and_stderr(&[&port, "--speed", "max", "--quiet", "--no-keys"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(!err.contains("cannot replay cannot"), "{err}");
    assert!(err.contains("none.jsonl: cannot read"), "{err}");
}

#[test]
fn the_stop_detail_says_how_the_run_ended_in_words() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let (code, err) = exit_and_stderr(&[
        "--speed",
        "max",
        "--quiet",
        "--no-keys",
        "--steps",
        "5",
        "--run-dir",
        s(&dir),
    ]);
    assert_eq!(code, Some(0), "{err}");
    let trace = std::fs::read_to_string(dir.join("trace.jsonl")).unwrap();
    assert!(
        trace.contains(r#""event":"stop","detail":"completed; motors commanded off""#),
        "{}",
        trace.lines().last().unwrap()
    );
}
