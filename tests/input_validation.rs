#![allow(clippy::unwrap_used)]
//! Issue 18 items 5 and 10: durations and counts from flags have documented ranges checked when the
//! command line is parsed (a usage error naming the range, exit 2), not a panic or a silent
//! accept at run time.

use crate::common::{self, exit_and_stderr};

#[test]
fn out_of_range_flags_are_usage_errors_naming_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("r");
    let run = run.to_str().unwrap();
    for (args, want) in [
        (vec!["--timeout", "18446744073709551615s"], "10ms … 1m"),
        (vec!["--timeout", "0s"], "10ms … 1m"),
        (vec!["--reconnect-backoff", "100000000h"], "0s … 1m"),
        (vec!["--reconnect-tries", "1000"], "1000 is not in 0..=16"),
        (vec!["--steps", "0"], "0 is not in 1..=100000000"),
        (vec!["--json", "--json-every", "0"], "at least 1"),
        (vec!["--fault", "drop-reply@0"], "counted from 1"),
    ] {
        let mut a = vec!["learn", "--speed", "max", "--run-dir", run];
        a.extend(args.iter().copied());
        let (code, err) = exit_and_stderr(&a);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    assert!(!dir.path().join("r").exists(), "nothing was started");
    let (code, err) = exit_and_stderr(&["virtual-brick", "--pty", "--exit-after", "1e20"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("30 days"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let (code, err) = exit_and_stderr(&["collect", "--steps", "0", "--speed", "max"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("0 is not in 1..=100000000"), "{err}");
}

/// stderr of `nxt-learn ARGS` when it is a terminal (a pty), with `NO_COLOR` set or not.
#[cfg(unix)]
fn stderr_on_a_tty(args: &[&str], no_color: bool) -> String {
    use std::io::Read;
    let pty = nix::pty::openpty(None, None).unwrap();
    let mut cmd = common::nxt_process();
    cmd.args(args)
        .env_remove("NO_COLOR")
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::from(pty.slave));
    if no_color {
        cmd.env("NO_COLOR", "1");
    }
    let status = cmd.status().unwrap();
    assert!(status.success(), "{status:?}");
    drop(cmd);
    let mut master = std::fs::File::from(pty.master);
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    // EIO once the child's side is closed and drained.
    while let Ok(n) = master.read(&mut buf) {
        if n == 0 {
            break;
        }
        out.extend_from_slice(&buf[..n]);
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(unix)]
#[test]
fn no_color_turns_off_ansi_in_log_lines() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("q.json");
    let args = [
        "relearn",
        "--trace",
        "tests/fixtures/damaged/truncated.jsonl",
        "--out",
        out.to_str().unwrap(),
    ];
    let coloured = stderr_on_a_tty(&args, false);
    assert!(coloured.contains("WARN"), "{coloured:?}");
    assert!(
        coloured.contains('\x1b'),
        "a terminal gets colour: {coloured:?}"
    );
    let plain = stderr_on_a_tty(&args, true);
    assert!(plain.contains("WARN"), "{plain:?}");
    assert!(!plain.contains('\x1b'), "NO_COLOR: {plain:?}");
}

/// Issue 18 item 10: `exploit` checks q.json against the run's config before driving anything.
#[test]
fn exploit_refuses_a_q_json_that_does_not_fit_the_config() {
    let (tmp, run) = common::run_dir();
    common::fast_run("wander1", 20, &run).assert().success();
    let good = std::fs::read_to_string(run.join("q.json")).unwrap();
    let q: serde_json::Value = serde_json::from_str(&good).unwrap();
    let mut cases = Vec::new();
    let mut bad_policy = q.clone();
    bad_policy["policy"][0] = serde_json::json!(9);
    cases.push((bad_policy, "policy for state 1 is action index 9"));
    let mut short_row = q.clone();
    short_row["q"][2].as_array_mut().unwrap().pop();
    cases.push((short_row, "q row 3 has 3 values for 4 actions"));
    let mut more_states = q.clone();
    more_states["states"]
        .as_array_mut()
        .unwrap()
        .push("extra".into());
    cases.push((more_states, "its states are 5"));
    for (i, (bad, want)) in cases.into_iter().enumerate() {
        std::fs::write(run.join("q.json"), serde_json::to_string(&bad).unwrap()).unwrap();
        let ex = tmp.path().join(format!("ex{i}"));
        let out = common::nxt_process()
            .args([
                "exploit", "--speed", "max", "--steps", "5", "--quiet", "--run",
            ])
            .arg(&run)
            .arg("--run-dir")
            .arg(&ex)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{want}: exploit accepted it");
        assert!(err.contains(want), "{want}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    std::fs::write(run.join("q.json"), good).unwrap();
}

/// Issue 17/18: each OS error appears once in an error message.
#[test]
fn an_os_error_is_printed_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nodir");
    let (code, err) = exit_and_stderr(&["--resume", missing.to_str().unwrap()]);
    assert_ne!(code, Some(0), "{err}");
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
}
