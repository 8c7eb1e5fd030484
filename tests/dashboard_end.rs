#![allow(clippy::unwrap_used)]
//! The live dashboard's last frame: once the run is over, [`Dashboard::finish`] reads the rest
//! of the trace, so the page gets the stop and `"ended": true` (no running badge, no live
//! buttons), and the "waiting for the trace" notice goes once the trace is there.

use std::path::Path;
use std::time::{Duration, Instant};

use nxt_learn::dashboard::{Dashboard, Options, TableSource};
use serde_json::Value;

use crate::common;

fn fixture_trace() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/wander1/trace.jsonl")
}

fn start(dir: &Path) -> Dashboard {
    let (tx, _rx) = std::sync::mpsc::channel();
    Dashboard::start(Options {
        run_dir: dir.to_path_buf(),
        addr: "127.0.0.1:0".parse().unwrap(),
        controls: Some(tx),
        table: TableSource::Relearn,
    })
    .unwrap()
}

#[test]
fn the_last_frame_shows_the_stop_and_the_end() {
    let (_tmp, dir) = common::run_dir();
    let d = start(&dir);
    // The run directory does not exist yet: the page says what it waits for.
    let deadline = Instant::now() + Duration::from_secs(30);
    while !d.frame().contains("to appear") {
        assert!(Instant::now() < deadline, "{}", d.frame());
        std::thread::sleep(Duration::from_millis(20));
    }
    std::fs::create_dir(&dir).unwrap();
    std::fs::copy(fixture_trace(), dir.join("trace.jsonl")).unwrap();
    let f: Value = serde_json::from_str(&d.finish()).unwrap();
    assert_eq!(f["ended"], true);
    assert_eq!(f["steps"], 300, "every step read");
    assert!(f["stopped"].is_string(), "the stop event: {}", f["stopped"]);
    assert_eq!(f["notices"], serde_json::json!([]), "{}", f["notices"]);
}
