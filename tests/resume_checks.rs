#![allow(clippy::unwrap_used)]
//! Issue 18 items 9 and 10, from the command line: `--resume` applies a config edit made while
//! the run was stopped as the next config version (and refuses one that changes the layout,
//! touching nothing), and refuses a checkpoint whose parts do not fit together, naming the
//! field and leaving the run directory exactly as it was.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::common::{self, json, WANDER1};
const WANDER3: &str = include_str!("../configs/wander3.toml");

/// A finished `steps`-step wander1 run in `dir` watching `config` (or the task's own file).
fn run(dir: &Path, steps: u32, config: Option<&Path>) {
    let mut c = common::fast_run("wander1", steps.into(), dir);
    if let Some(p) = config {
        c.arg("--config").arg(p);
    }
    c.assert().success();
}

fn resume(dir: &Path, steps: u32) -> (Option<i32>, String) {
    common::code_and_stderr(&mut common::fast_resume(dir, steps.into()))
}

/// A resume to `steps` that is refused (exit 2) with each of `wants`: its stderr.
fn refused_resume(dir: &Path, steps: u32, wants: &[&str]) -> String {
    common::assert_refused(&mut common::fast_resume(dir, steps.into()), wants)
}

/// Every file of a run directory with its bytes (`.lock` too when `lock`).
fn snapshot(dir: &Path, lock: bool) -> BTreeMap<PathBuf, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| lock || p.file_name().unwrap() != ".lock")
        .map(|p| {
            let bytes = std::fs::read(&p).unwrap();
            (p, bytes)
        })
        .collect()
}

/// config_version of every steps.csv row, in order.
fn row_versions(dir: &Path) -> Vec<u32> {
    std::fs::read_to_string(dir.join("steps.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(13).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn an_alpha_edited_while_stopped_applies_as_config_v2_from_the_first_resumed_step() {
    let (tmp, dir) = common::run_dir();
    let cfg = common::wander1_copy(tmp.path());
    run(&dir, 100, Some(&cfg));
    std::fs::write(&cfg, WANDER1.replace("alpha = 0.02", "alpha = 0.5")).unwrap();
    let (code, err) = resume(&dir, 200);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("was edited while the run was stopped: config v2 applies from step 100: learning.alpha 0.02 → 0.5"),
        "{err}"
    );
    let v2 = std::fs::read_to_string(dir.join("config.v2.toml")).unwrap();
    assert!(v2.contains("alpha = 0.5"));
    let versions = row_versions(&dir);
    assert_eq!(versions.len(), 200);
    assert!(versions[..100].iter().all(|v| *v == 1));
    assert!(
        versions[100..].iter().all(|v| *v == 2),
        "{:?}",
        &versions[95..105]
    );
    let trace = std::fs::read_to_string(dir.join("trace.resume-100.jsonl")).unwrap();
    let config: serde_json::Value = trace
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|r| r["kind"] == "config")
        .unwrap();
    assert_eq!(
        (config["step"].as_u64(), config["version"].as_u64()),
        (Some(100), Some(2))
    );
    let cp = json(&dir.join("checkpoint.json"));
    assert_eq!(cp["config_version"], 2);
    assert!(cp["config_text"].as_str().unwrap().contains("alpha = 0.5"));
    // The agent learned with it.
    assert!(
        cp["agent"]["params"]
            .as_str()
            .unwrap()
            .contains("alpha = 0.5"),
        "{}",
        cp["agent"]["params"]
    );
    assert_eq!(json(&dir.join("summary.json"))["config_version"], 2);
    // Resumed again with no edit since: no new version.
    let (code, err) = resume(&dir, 220);
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("was edited"), "{err}");
    assert!(!dir.join("config.v3.toml").exists());
}

#[test]
fn an_edit_that_changes_the_layout_or_does_not_load_is_refused_and_nothing_is_lost() {
    let (tmp, dir) = common::run_dir();
    let cfg = common::wander1_copy(tmp.path());
    run(&dir, 100, Some(&cfg));
    let before = snapshot(&dir, false);
    std::fs::write(
        &cfg,
        WANDER1.replace("name = \"forward\"", "name = \"ahead\""),
    )
    .unwrap();
    refused_resume(
        &dir,
        200,
        &[
            "was edited while the run was stopped, and the edit changes the task's actions (actions differ:",
            "forward (80, 80)] vs 4 [",
            "ahead (80, 80)",
            "put back the run's config v1",
        ],
    );
    assert_eq!(snapshot(&dir, false), before, "nothing written");

    std::fs::write(&cfg, WANDER1.replace("alpha = 0.02", "alpha = 1.5")).unwrap();
    refused_resume(
        &dir,
        200,
        &[
            "was edited while the run was stopped and does not load",
            // file:line:column
            "wander1.toml:",
        ],
    );
    assert_eq!(snapshot(&dir, false), before, "nothing written");

    // Put back, the run continues from where it was.
    std::fs::write(&cfg, WANDER1).unwrap();
    let (code, err) = resume(&dir, 150);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(row_versions(&dir).len(), 150);
    assert_eq!(json(&dir.join("summary.json"))["config_version"], 1);
}

/// Doctor `dir`'s checkpoint with `edit`, resume, and expect a refusal containing `want`
/// with the directory untouched (its lock file included).
fn refused(dir: &Path, edit: impl FnOnce(&mut serde_json::Value), want: &str) {
    common::edit_json(&dir.join("checkpoint.json"), edit);
    let before = snapshot(dir, true);
    let err = refused_resume(
        dir,
        100,
        &["checkpoint.json: not a valid checkpoint: ", want],
    );
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(snapshot(dir, true), before, "the directory is untouched");
}

#[test]
fn a_checkpoint_whose_parts_do_not_fit_together_is_refused_naming_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("good");
    run(&good, 50, None);
    let copy = |name: &str| {
        let d = tmp.path().join(name);
        std::fs::create_dir(&d).unwrap();
        for (p, bytes) in snapshot(&good, true) {
            std::fs::write(d.join(p.file_name().unwrap()), bytes).unwrap();
        }
        d
    };
    refused(
        &copy("states"),
        |cp| cp["config_text"] = WANDER3.into(),
        "config_text describes 16 states × 9 actions, but the agent's tables are 4 × 4",
    );
    refused(
        &copy("step"),
        |cp| {
            cp["step"] = 60.into();
            cp["finished"] = false.into();
        },
        "step 60 is past total_steps 50",
    );
    refused(
        &copy("total"),
        |cp| cp["total_steps"] = 1_000_000_000_000u64.into(),
        "total_steps 1000000000000 is beyond the most a run may have (100000000)",
    );
    refused(
        &copy("nan"),
        |cp| cp["agent"]["table"]["F64"]["q"][1][2] = "NaN".into(),
        "Q[1][2] is NaN, not a finite number",
    );
    refused(
        &copy("text"),
        |cp| cp["config_text"] = "this is not toml".into(),
        "config_text (as of config v1)",
    );
    // The undoctored run still resumes.
    let (code, err) = resume(&good, 60);
    assert_eq!(code, Some(0), "{err}");
}

#[test]
fn a_resume_with_steps_not_past_the_stopped_step_is_refused_and_nothing_is_written() {
    let (_tmp, dir) = common::run_dir();
    run(&dir, 40, None);
    // As if stopped with q at step 40 of 100.
    common::edit_json(&dir.join("checkpoint.json"), |cp| {
        cp["total_steps"] = 100.into();
        cp["finished"] = false.into();
    });
    let before = snapshot(&dir, false);
    for steps in [10, 40] {
        refused_resume(
            &dir,
            steps,
            &[&format!("stopped at step 40 of 100; --steps {steps} is not past it: pass --steps N (more than 40)")],
        );
        assert_eq!(snapshot(&dir, false), before, "nothing written");
    }
    let (code, err) = resume(&dir, 100);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(row_versions(&dir).len(), 100);
}
