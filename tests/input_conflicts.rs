#![allow(clippy::unwrap_used)]
//! Input that says two things is not resolved silently: `--task` against a `--config` of
//! another task is refused, `collect` keeps an existing counts file unless `--force`, and a
//! live run says both what it accepted (also with `--quiet`) and that its config file is gone.

use std::time::Duration;

use crate::common::{self, fast_run, nxt, shipped_config, WANDER1};

#[test]
fn a_task_and_a_config_of_another_task_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    common::assert_refused(
        fast_run("wander1", 5, &tmp.path().join("run"))
            .arg("--config")
            .arg(shipped_config("wander2.toml")),
        &[
            "--task wander1 and --config",
            "disagree: the file is task wander2",
        ],
    );
    assert!(!tmp.path().join("run").exists());
    // The same task by name and file is fine.
    fast_run("wander2", 5, &tmp.path().join("run"))
        .arg("--config")
        .arg(shipped_config("wander2.toml"))
        .assert()
        .success();
}

#[test]
fn collect_keeps_an_existing_counts_file_unless_forced() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("counts.json");
    std::fs::write(&out, "thirty minutes of robot work").unwrap();
    let collect = |force: bool| {
        let mut c = nxt();
        c.args([
            "collect", "--port", "sim", "--speed", "max", "--steps", "20", "--out",
        ])
        .arg(&out);
        if force {
            c.arg("--force");
        }
        c
    };
    common::assert_refused(
        &mut collect(false),
        &["already exists (an earlier collection?): pass --force"],
    );
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "thirty minutes of robot work"
    );
    let o = collect(true).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read_to_string(&out).unwrap().starts_with('{'));
}

/// Long enough for a loaded 2-core machine; only reached when something is wrong.
const TIMEOUT: Duration = Duration::from_secs(60);

#[test]
fn a_quiet_live_run_says_what_it_accepted_and_that_its_file_is_gone() {
    let (tmp, dir) = common::run_dir();
    let cfg = common::wander1_copy(tmp.path());
    let child = common::nxt_process()
        .args(["--task", "wander1", "--quiet", "--no-keys", "--steps", "40"])
        .arg("--config")
        .arg(&cfg)
        .arg("--run-dir")
        .arg(&dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    common::wait_for("step 2", TIMEOUT, || {
        common::trace_records(&dir.join("trace.jsonl"), "step") >= 2
    });
    std::fs::write(&cfg, WANDER1.replace("alpha = 0.02", "alpha = 0.5")).unwrap();
    common::wait_for("config v2", TIMEOUT, || {
        common::trace_records(&dir.join("trace.jsonl"), "config") >= 1
    });
    std::fs::remove_file(&cfg).unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("config v2 at step"), "{err}");
    assert!(err.contains("learning.alpha 0.02 → 0.5"), "{err}");
    assert!(
        err.contains(
            "wander1.toml is gone (deleted or renamed): the run goes on with its current config"
        ),
        "{err}"
    );
}
