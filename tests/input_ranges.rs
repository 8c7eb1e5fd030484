#![allow(clippy::unwrap_used)]
//! Issue 18 item 5/10: durations and counts from flags have documented ranges checked when the
//! command line is parsed (a usage error naming the range, exit 2), not a panic or a silent
//! accept at run time.

use std::process::Command;

fn nxt(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_nxt-learn"))
        .args(args)
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn out_of_range_flags_are_usage_errors_naming_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("r");
    let run = run.to_str().unwrap();
    for (args, want) in [
        (vec!["--timeout", "18446744073709551615s"], "10ms … 1m"),
        (vec!["--timeout", "0s"], "10ms … 1m"),
        (vec!["--reconnect-backoff", "100000000h"], "0s … 1m"),
        (vec!["--reconnect-tries", "1000"], "0 … 16"),
        (vec!["--steps", "0"], "1 … 100000000"),
        (vec!["--json", "--json-every", "0"], "at least 1"),
        (vec!["--fault", "drop-reply@0"], "counted from 1"),
    ] {
        let mut a = vec!["learn", "--speed", "max", "--run-dir", run];
        a.extend(args.iter().copied());
        let (code, err) = nxt(&a);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    assert!(!dir.path().join("r").exists(), "nothing was started");
    let (code, err) = nxt(&["virtual-brick", "--pty", "--exit-after", "1e20"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("30 days"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let (code, err) = nxt(&["collect", "--steps", "0", "--speed", "max"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("1 … 100000000"), "{err}");
}
