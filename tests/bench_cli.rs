#![allow(clippy::unwrap_used)]
//! `nxt-learn bench W --quick --json`, a smoke test of each benchmark: it runs, and its JSON is
//! a list of tables, each a non-empty title, headers and rows as wide as the headers, with the
//! measured columns numbers. The numbers themselves are never asserted (they are the
//! machine's; the README's tables have them).

use serde_json::Value;

use crate::common::nxt;

/// The tables `bench which --quick --json` prints.
fn bench(which: &str) -> Vec<Value> {
    let out = nxt()
        .args(["bench", which, "--quick", "--json"])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let v: Value = serde_json::from_slice(&out).unwrap_or_else(|e| {
        panic!(
            "bench {which}: not JSON ({e}): {}",
            String::from_utf8_lossy(&out)
        )
    });
    v.as_array()
        .unwrap_or_else(|| panic!("bench {which}: not a list of tables: {v}"))
        .clone()
}

/// Check one table's shape; `measured` are headers whose every cell must be a number.
fn check_table(which: &str, t: &Value, measured: &[&str]) {
    let title = t["title"].as_str().unwrap_or_default();
    assert!(
        !title.is_empty(),
        "bench {which}: a table without a title: {t}"
    );
    let headers: Vec<&str> = t["headers"]
        .as_array()
        .unwrap_or_else(|| panic!("bench {which}: no headers: {t}"))
        .iter()
        .map(|h| h.as_str().unwrap())
        .collect();
    assert!(!headers.is_empty(), "{title}");
    let rows = t["rows"].as_array().unwrap();
    assert!(!rows.is_empty(), "bench {which}: {title}: no rows");
    for r in rows {
        let cells = r.as_array().unwrap();
        assert_eq!(cells.len(), headers.len(), "{title}: row {r}");
        assert!(cells.iter().all(Value::is_string), "{title}: row {r}");
    }
    for m in measured {
        let col = headers
            .iter()
            .position(|h| h == m)
            .unwrap_or_else(|| panic!("bench {which}: {title}: no column {m:?} in {headers:?}"));
        for r in rows {
            let cell = r[col].as_str().unwrap();
            let x: f64 = cell
                .parse()
                .unwrap_or_else(|_| panic!("{title}: {m} = {cell:?} is not a number"));
            assert!(x.is_finite() && x >= 0.0, "{title}: {m} = {x}");
        }
    }
}

#[test]
fn bench_observe_quick_prints_the_observation_and_gap_tables() {
    let t = bench("observe");
    assert_eq!(t.len(), 2, "observation table and sense-to-act gap table");
    check_table("observe", &t[0], &["median ms", "round trips"]);
    check_table("observe", &t[1], &["gap p50 ms"]);
}

#[test]
fn bench_sweep_quick_prints_its_throughput() {
    let t = bench("sweep");
    assert_eq!(t.len(), 1);
    check_table("sweep", &t[0], &["cells", "steps", "steps/s"]);
}

#[test]
fn bench_replay_quick_prints_its_throughput() {
    let t = bench("replay");
    assert_eq!(t.len(), 1);
    check_table("replay", &t[0], &["seconds", "steps/s"]);
}

#[test]
fn bench_realtime_quick_prints_the_loop_timing() {
    let t = bench("realtime");
    assert_eq!(t.len(), 1);
    check_table("realtime", &t[0], &["steps", "period p50 ms", "overruns"]);
}
