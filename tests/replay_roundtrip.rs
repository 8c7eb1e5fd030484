#![allow(clippy::unwrap_used)]
//! Record on the virtual brick, replay the recording, get the same run: the replayed `q.json`
//! is byte-identical and the replay's own trace repeats every exchange and step (only the
//! header and the sim-only poses differ). Made fresh on each run, so it does not depend on the
//! stored fixtures.

use std::path::Path;

use nxt_learn::trace::{read_trace, Record, RecordedErrorKind};

use crate::common::{fast_run, nxt};

fn learn(port: &str, run_dir: &Path, extra: &[&str]) {
    fast_run("wander2", 150, run_dir)
        .args(["--seed", "11"])
        .arg(format!("--port={port}"))
        .args(extra)
        .assert()
        .success();
}

/// Exchanges and steps with the pose removed (a replay has no world to ask).
fn comparable(path: &Path) -> Vec<Record> {
    read_trace(path)
        .unwrap()
        .records
        .into_iter()
        .filter_map(|r| match r {
            Record::Step(mut s) => {
                s.pose = None;
                Some(Record::Step(s))
            }
            Record::Exchange(x) => Some(Record::Exchange(x)),
            _ => None,
        })
        .collect()
}

/// Record with `extra` flags, replay, compare; returns the recorded exchanges and steps.
fn round_trip(extra: &[&str]) -> Vec<Record> {
    let dir = tempfile::tempdir().unwrap();
    let (rec, rep) = (dir.path().join("recorded"), dir.path().join("replayed"));
    learn("sim", &rec, extra);
    let trace = rec.join("trace.jsonl");
    learn(&format!("replay:{}", trace.display()), &rep, &[]);
    assert_eq!(
        std::fs::read_to_string(rep.join("q.json")).unwrap(),
        std::fs::read_to_string(rec.join("q.json")).unwrap()
    );
    let (a, b) = (comparable(&trace), comparable(&rep.join("trace.jsonl")));
    assert!(a.len() > 300, "a 150-step run makes more than 300 records");
    assert_eq!(a, b);
    let header = read_trace(&rep.join("trace.jsonl")).unwrap().header;
    assert!(header.link.starts_with("replay:"), "{}", header.link);
    a
}

#[test]
fn a_sim_run_replays_identically() {
    let _ = round_trip(&[]);
}

#[test]
fn a_bluetooth_timed_sim_run_replays_identically() {
    let _ = round_trip(&["--link-model", "bluetooth"]);
}

/// The `error` types of the recorded exchanges.
fn error_kinds(records: &[Record]) -> Vec<RecordedErrorKind> {
    records
        .iter()
        .filter_map(|r| match r {
            Record::Exchange(x) => x.error.as_ref().map(|e| e.kind.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn a_run_with_a_lost_reply_replays_identically() {
    // The recorded timeout comes back as the same error at the same exchange.
    let kinds = error_kinds(&round_trip(&["--fault", "drop-reply@30"]));
    assert!(kinds.contains(&RecordedErrorKind::Timeout), "{kinds:?}");
}

#[test]
fn a_run_with_reconnections_replays_identically() {
    // Disconnected every ~5 s of simulated time: the replay fails the same exchange, the run
    // loop reopens the link, and the reopened replay link continues where it stopped.
    let kinds = error_kinds(&round_trip(&["--fault", "disconnect@5000"]));
    assert!(
        kinds.contains(&RecordedErrorKind::Disconnected),
        "{kinds:?}"
    );
}

/// A run in real time sets its observations' lead by the wall clock's rule; its replay runs on
/// a virtual clock and must begin each observation where the recorded run did, so it takes
/// the rule from the recording's header (a battery read or a keep-alive fits the step by it).
#[test]
fn a_real_time_recording_replays_with_the_lead_rule_it_was_made_with() {
    let dir = tempfile::tempdir().unwrap();
    let (rec, rep) = (dir.path().join("recorded"), dir.path().join("replayed"));
    nxt()
        .args(["--task", "wander2", "--seed", "11", "--steps", "24"])
        .args([
            "--port=sim",
            "--link-model",
            "bluetooth",
            "--quiet",
            "--no-keys",
        ])
        .arg("--run-dir")
        .arg(&rec)
        .assert()
        .success();
    let trace = rec.join("trace.jsonl");
    assert_eq!(
        read_trace(&trace).unwrap().header.lead.as_deref(),
        Some("adaptive-warm-up")
    );
    let at_max = |port: &str, run_dir: &Path, steps: u64| {
        fast_run("wander2", steps, run_dir)
            .args(["--seed", "11"])
            .arg(format!("--port={port}"))
            .assert()
            .success();
    };
    at_max(&format!("replay:{}", trace.display()), &rep, 24);
    assert_eq!(
        std::fs::read_to_string(rep.join("q.json")).unwrap(),
        std::fs::read_to_string(rec.join("q.json")).unwrap()
    );
    let replayed = rep.join("trace.jsonl");
    // What was sent and answered, and every step's learning; a replay's clock times come
    // from the recorded durations, not from the recorded run's wall clock.
    let untimed = |path: &Path| -> Vec<Record> {
        comparable(path)
            .into_iter()
            .map(|r| match r {
                Record::Exchange(mut x) => {
                    (x.t_us, x.dur_us) = (0, 0);
                    Record::Exchange(x)
                }
                Record::Step(mut s) => {
                    (s.t_us, s.period_us, s.observe_us, s.gap_us) = (0, 0, 0, None);
                    Record::Step(s)
                }
                other => other,
            })
            .collect()
    };
    assert_eq!(untimed(&trace), untimed(&replayed));
    assert_eq!(
        read_trace(&replayed).unwrap().header.lead.as_deref(),
        Some("adaptive-warm-up"),
        "the replay ran by the recorded rule"
    );
    // A run on the virtual clock keeps the fixed rule, and its header says nothing of it, so
    // every recording made before the rule was written reads as what it was made with.
    let max = dir.path().join("max");
    at_max("sim", &max, 5);
    let text = std::fs::read_to_string(max.join("trace.jsonl")).unwrap();
    assert!(!text.lines().next().unwrap().contains("\"lead\""), "{text}");
}
