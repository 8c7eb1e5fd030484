#![allow(clippy::unwrap_used)]
//! `nxt-learn dashboard PATH` on a wrong path: a file is refused (exit 2), a directory that
//! does not exist yet is named as what the dashboard waits for.

use std::io::{BufRead, BufReader};
use std::process::Stdio;

use crate::common;

#[test]
fn a_file_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("trace.jsonl");
    std::fs::write(&file, "").unwrap();
    let out = common::nxt_process()
        .arg("dashboard")
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("is a file, not a run directory"), "{err}");
}

#[test]
fn a_missing_directory_is_named_as_waited_for() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("runs/typo");
    let mut child = common::nxt_process()
        .arg("dashboard")
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stderr.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let _ = child.kill();
    let _ = child.wait();
    assert!(
        first.starts_with(&format!("waiting for {} to appear", dir.display())),
        "{first}"
    );
}
