#![allow(clippy::unwrap_used)]
//! Messages in the person's words: a regular file as a port or as a run directory is named as
//! such (not "Not a typewriter", not "File exists"), a missing replay file is said once, and
//! the trace's stop detail says how the run ended in words, not in type names.

use std::path::Path;

use crate::common::{self, exit_and_stderr, nxt};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `nxt-learn args` is refused (exit 2) saying `said`, and not in the system's words `not`.
fn refused_in_words(args: &[&str], said: &str, not: &str) {
    let err = common::assert_refused(nxt().args(args), &[said]);
    assert!(!err.contains(not), "{err}");
}

#[test]
fn files_where_a_port_or_a_directory_belongs_are_named_as_files() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("afile");
    std::fs::write(&file, "").unwrap();
    let port = format!("bt:{}", s(&file));
    refused_in_words(
        &["--port", &port, "--quiet", "--no-keys", "--steps", "3"],
        "afile is a regular file, not a serial port",
        "typewriter",
    );
    let (code, err) = exit_and_stderr(&["doctor", "--port", &port]);
    assert_ne!(code, Some(0), "{err}");
    refused_in_words(
        &[
            "--run-dir",
            s(&file),
            "--speed",
            "max",
            "--quiet",
            "--no-keys",
            "--steps",
            "3",
        ],
        "afile is a file, not a directory",
        "File exists",
    );
}

#[test]
fn a_missing_replay_file_is_said_once() {
    let tmp = tempfile::tempdir().unwrap();
    let port = format!("--port=replay:{}", s(&tmp.path().join("none.jsonl")));
    refused_in_words(
        &[&port, "--speed", "max", "--quiet", "--no-keys"],
        "none.jsonl: cannot read",
        "cannot replay cannot",
    );
}

#[test]
fn the_stop_detail_says_how_the_run_ended_in_words() {
    let (_tmp, dir) = common::run_dir();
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
