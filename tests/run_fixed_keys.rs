#![allow(clippy::unwrap_used)]
//! A run keeps the name, world and steps it started with: an edit of one made while it was
//! stopped is refused on `--resume` (nothing written), and `exploit --run` follows the policy
//! in the world the run learned in, whatever a later config version names.

use std::path::Path;

use crate::common::{self, nxt, WANDER1};

fn run(dir: &Path, cfg: &Path) {
    common::fast_run("wander1", 30, dir)
        .arg("--config")
        .arg(cfg)
        .assert()
        .success();
}

#[test]
fn a_world_edited_while_stopped_is_refused_on_resume() {
    let (tmp, dir) = common::run_dir();
    let cfg = common::wander1_copy(tmp.path());
    run(&dir, &cfg);
    let before = std::fs::read(dir.join("checkpoint.json")).unwrap();
    std::fs::write(
        &cfg,
        WANDER1.replace("world = \"scenario-a\"", "world = \"open\""),
    )
    .unwrap();
    common::assert_refused(
        &mut common::fast_resume(&dir, 60),
        &["the edit changes world scenario-a → open: a run keeps the name, world and steps it started with"],
    );
    assert_eq!(std::fs::read(dir.join("checkpoint.json")).unwrap(), before);
    assert!(!dir.join("config.v2.toml").exists());
}

#[test]
fn exploit_runs_in_the_world_the_run_learned_in() {
    let (tmp, dir) = common::run_dir();
    let cfg = common::wander1_copy(tmp.path());
    run(&dir, &cfg);
    // A newer version naming another world, as an older nxt-learn logged a live edit.
    std::fs::write(
        dir.join("config.v2.toml"),
        WANDER1.replace("world = \"scenario-a\"", "world = \"open\""),
    )
    .unwrap();
    let out_dir = tmp.path().join("exploit");
    nxt()
        .args([
            "exploit", "--speed", "max", "--steps", "5", "--quiet", "--run",
        ])
        .arg(&dir)
        .arg("--run-dir")
        .arg(&out_dir)
        .assert()
        .success();
    let header = common::trace_header(&out_dir.join("trace.jsonl"));
    assert_eq!(header["link"], "sim:scenario-a", "{header}");
}
