#![allow(clippy::unwrap_used)]
//! `nxt-learn sim render` and `sim show` run as a user would run them.

use std::path::{Path, PathBuf};

use predicates::prelude::*;

use crate::common::{self, nxt};

const TRACE: &str = r#"{"kind":"header","format":1,"nxt_learn":"0.1.0","task":"wander1","config":"","link":"sim:scenario-b","link_kind":"sim","seed":1,"link_model":"none","started_utc":null}
{"kind":"exchange","t_us":1000,"sent":"0005010405a0","recv":null}
{"kind":"step","step":0,"t_us":0,"left_bumper":false,"right_bumper":false,"pose":[17.5,30.0,1.5708]}
{"kind":"step","step":1,"t_us":250000,"left_bumper":false,"right_bumper":false,"pose":[17.6,36.0,1.55]}

{"kind":"event","step":1,"event":"overrun","detail":""}
{"kind":"step","step":2,"t_us":500000,"left_bumper":true,"right_bumper":false,"pose":[17.9,42.0,1.50]}
{"kind":"step","step":3,"t_us":750000,"left_bumper":false,"right_bumper":false,"po"#;

/// `text` as the trace file `name` in `dir`.
fn trace_file(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// `nxt-learn sim render EXTRA --trace TRACE`.
fn render(extra: &[&str], trace: &Path) -> assert_cmd::Command {
    let mut c = nxt();
    c.args(["sim", "render"])
        .args(extra)
        .arg("--trace")
        .arg(trace);
    c
}

#[test]
fn render_writes_an_svg_of_the_trace_world() {
    let dir = tempfile::tempdir().unwrap();
    let trace = trace_file(&dir, "trace.jsonl", TRACE);
    let out = dir.path().join("path.svg");
    render(&[], &trace)
        .arg("--out")
        .arg(&out)
        .assert()
        .success()
        .stdout(predicate::str::contains("3 poses, 1 with a bumper pressed"));
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.starts_with("<svg"));
    assert!(
        svg.contains("scenario-b"),
        "world taken from the trace header"
    );
    assert!(svg.contains("</svg>"));
}

#[test]
fn render_without_trace_draws_the_arena_next_to_default_name() {
    let dir = tempfile::tempdir().unwrap();
    nxt()
        .current_dir(dir.path())
        .args(["sim", "render", "--world", "scenario-c"])
        .assert()
        .success();
    let svg = std::fs::read_to_string(dir.path().join("scenario-c.svg")).unwrap();
    assert!(svg.contains("<polygon"));
}

#[test]
fn a_bad_line_in_the_middle_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let trace = trace_file(
        &dir,
        "trace.jsonl",
        "{\"kind\":\"step\",\"pose\":[1,2,0]}\nnot json\n{\"kind\":\"step\",\"pose\":[1,2,0]}\n",
    );
    let scenario_a = ["--world", "scenario-a"];
    common::assert_refused(
        render(&scenario_a, &trace)
            .arg("--out")
            .arg(dir.path().join("x.svg")),
        &["trace.jsonl:2:"],
    );
    std::fs::write(&trace, "{\"kind\":\"step\",\"pose\":[1,\"a\",0]}\n").unwrap();
    common::assert_refused(
        &mut render(&scenario_a, &trace),
        &["trace.jsonl:1:", "pose"],
    );
}

#[test]
fn unknown_world_is_a_clear_error() {
    common::assert_refused(
        nxt().args(["sim", "show", "--world", "nowhere"]),
        &["nowhere", "scenario-c"],
    );
}

#[test]
fn show_prints_a_summary_and_json() {
    nxt()
        .args(["sim", "show", "--world", "scenario-b"])
        .assert()
        .success()
        .stdout(
            predicate::str::contains("105 x 70 cm").and(predicate::str::contains("centre block")),
        );
    let v = common::json_stdout(nxt().args(["sim", "show", "--world", "scenario-a", "--json"]));
    assert_eq!(v["width_cm"], 70.0);
    assert_eq!(v["arena"]["name"], "scenario-a");
    assert_eq!(v["robot_fits_at_start"], true);
}

#[test]
fn a_trace_without_poses_draws_the_arena_only() {
    let dir = tempfile::tempdir().unwrap();
    let trace = trace_file(
        &dir,
        "real.jsonl",
        "{\"kind\":\"header\",\"link\":\"usb\"}\n{\"kind\":\"step\",\"step\":0,\"left_bumper\":false}\n",
    );
    render(&[], &trace)
        .assert()
        .success()
        .stdout(predicate::str::contains("0 poses"));
    assert!(dir.path().join("real.svg").is_file());
}

#[test]
fn last_keeps_only_the_end_of_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let trace = trace_file(&dir, "trace.jsonl", TRACE);
    render(&["--last", "2"], &trace)
        .assert()
        .success()
        .stdout(predicate::str::contains("2 poses, 1 with a bumper pressed"));
}
