#![allow(clippy::unwrap_used)]
#![cfg(unix)] // signals
//! A hang-up (the terminal or ssh session closing) stops a long-running subcommand the way
//! Ctrl-C does, through its own clean-up, instead of killing it: `collect` saves its counts.

use std::os::unix::process::ExitStatusExt;
use std::process::Stdio;
use std::time::Duration;

use crate::common;

#[test]
fn collect_saves_its_counts_on_a_hang_up() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("counts.json");
    let child = common::nxt_process()
        .args(["collect", "--port", "sim", "--steps", "100000", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Real time, 250 ms a step: a few steps are counted by then.
    std::thread::sleep(Duration::from_secs(3));
    common::signal(&child, nix::sys::signal::Signal::SIGHUP);
    let done = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&done.stderr);
    assert_eq!(done.status.signal(), None, "killed by the signal: {err}");
    assert!(done.status.success(), "{err}");
    let counts = nxt_learn::model::TransitionCounts::load(out.to_str().unwrap()).unwrap();
    assert!(counts.total() > 0, "{err}");
}
