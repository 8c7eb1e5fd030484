#![allow(clippy::unwrap_used)]
#![cfg(unix)] // a pipe with no reader
//! Output into a closed pipe (`nxt-learn model show … | head -1`) ends the command quietly
//! with exit 0, as ripgrep does, instead of a "failed printing to stdout" panic.

use std::os::fd::OwnedFd;
use std::process::Stdio;

use crate::common;

/// Run `args` with stdout a pipe whose reading end is already closed.
fn into_closed_pipe(args: &[&str]) -> (Option<i32>, String) {
    let (read, write): (OwnedFd, OwnedFd) = nix::unistd::pipe().unwrap();
    drop(read);
    let out = common::nxt_process()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .stdout(Stdio::from(write))
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn a_closed_stdout_is_a_quiet_exit() {
    for args in [
        &["model", "show", "configs/models/wander1-counts.json"][..],
        &[
            "model",
            "show",
            "--json",
            "configs/models/wander1-counts.json",
        ],
        &["list", "--json"],
        &["sim", "show", "--world", "scenario-a"],
    ] {
        let (code, err) = into_closed_pipe(args);
        assert_eq!(code, Some(0), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(!err.contains("Broken pipe"), "{args:?}: {err}");
    }
}
