#![allow(clippy::unwrap_used)]
//! Issue 18 item 10, from the command line: `--resume` refuses a checkpoint whose parts do not
//! fit together, naming the field and leaving the run directory exactly as it was.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use assert_cmd::Command;

const WANDER3: &str = include_str!("../configs/wander3.toml");

fn nxt() -> Command {
    let mut c = Command::cargo_bin("nxt-learn").unwrap();
    c.env_remove("RUST_LOG");
    c
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A finished `steps`-step wander1 run in `dir` watching `config` (or the task's own file).
fn run(dir: &Path, steps: u32, config: Option<&Path>) {
    let mut c = nxt();
    c.args([
        "--task", "wander1", "--port", "sim", "--speed", "max", "--quiet",
    ])
    .args(["--no-keys", "--steps", &steps.to_string(), "--run-dir"])
    .arg(dir);
    if let Some(p) = config {
        c.arg("--config").arg(p);
    }
    c.assert().success();
}

fn resume(dir: &Path, steps: u32) -> (Option<i32>, String) {
    let out = nxt()
        .arg("--resume")
        .arg(dir)
        .args(["--speed", "max", "--quiet", "--no-keys", "--steps"])
        .arg(steps.to_string())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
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

/// Doctor `dir`'s checkpoint with `edit`, resume, and expect a refusal containing `want`
/// with the directory untouched (its lock file included).
fn refused(dir: &Path, edit: impl FnOnce(&mut serde_json::Value), want: &str) {
    let path = dir.join("checkpoint.json");
    let mut cp = json(&path);
    edit(&mut cp);
    std::fs::write(&path, serde_json::to_vec(&cp).unwrap()).unwrap();
    let before = snapshot(dir, true);
    let (code, err) = resume(dir, 100);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("checkpoint.json: not a valid checkpoint: "),
        "{err}"
    );
    assert!(err.contains(want), "{want:?} in {err}");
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
