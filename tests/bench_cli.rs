#![allow(clippy::unwrap_used)]
//! `nxt-learn bench W --quick --json`, a smoke test of each benchmark: it runs, and its JSON is
//! a list of tables, each a non-empty title, headers and rows as wide as the headers, with the
//! measured columns numbers. The numbers themselves are never asserted (they are the
//! machine's; docs/measurements.md has them).

use serde_json::Value;

use crate::common::{self, nxt};

/// The list `bench ARGS --quick --json` prints: tables, or `bench learning`'s rows.
fn bench(args: &[&str]) -> Vec<Value> {
    let v = common::json_stdout(nxt().arg("bench").args(args).args(["--quick", "--json"]));
    v.as_array()
        .unwrap_or_else(|| panic!("bench {args:?}: not a list: {v}"))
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

/// `bench which` prints one table, of the shape [`check_table`] checks.
fn one_table(which: &str, measured: &[&str]) {
    let t = bench(&[which]);
    assert_eq!(t.len(), 1, "bench {which}: {t:?}");
    check_table(which, &t[0], measured);
}

#[test]
fn bench_observe_quick_prints_the_observation_and_gap_tables() {
    let t = bench(&["observe"]);
    assert_eq!(t.len(), 2, "observation table and sense-to-act gap table");
    check_table("observe", &t[0], &["median ms", "round trips"]);
    check_table("observe", &t[1], &["gap p50 ms"]);
}

#[test]
fn bench_sweep_quick_prints_its_throughput() {
    one_table("sweep", &["cells", "steps", "steps/s"]);
}

#[test]
fn bench_replay_quick_prints_its_throughput() {
    one_table("replay", &["seconds", "steps/s"]);
}

/// `bench sim --repeat 2`: every task in process and through the CLI twice, each measure a
/// number and its range from the slowest round to the fastest, the median between them.
#[test]
fn bench_sim_repeated_prints_medians_inside_their_ranges() {
    let t = bench(&["sim", "--repeat", "2"]);
    assert_eq!(t.len(), 1, "bench sim: {t:?}");
    let measured = ["in-process steps/s", "CLI steps/s"];
    check_table("sim", &t[0], &measured);
    let title = t[0]["title"].as_str().unwrap_or_default();
    assert!(title.contains("median of 2 interleaved rounds"), "{title}");
    let headers: Vec<&str> = t[0]["headers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h.as_str().unwrap())
        .collect();
    let col = |name: &str| headers.iter().position(|h| *h == name).unwrap();
    for row in t[0]["rows"].as_array().unwrap() {
        let cell = |name: &str| row[col(name)].as_str().unwrap().to_string();
        for (rate, range) in measured.iter().zip(["in-process range", "CLI range"]) {
            let median: f64 = cell(rate).parse().unwrap();
            let range = cell(range);
            let (slowest, fastest) = range.split_once('–').unwrap_or_else(|| panic!("{range}"));
            let (slowest, fastest): (f64, f64) =
                (slowest.parse().unwrap(), fastest.parse().unwrap());
            assert!(
                slowest <= median + 1.0 && median <= fastest + 1.0,
                "{row}: {rate} {median} outside {range}"
            );
        }
    }
}

#[test]
fn bench_realtime_quick_prints_the_loop_timing() {
    one_table("realtime", &["steps", "period p50 ms", "overruns"]);
}

/// `bench learning`: one row per (task, world, link, agent), success within its runs and
/// inside its Wilson interval, and no learned policy scored above the best one (the best is
/// chosen among candidates that include every learned policy).
#[test]
fn bench_learning_quick_prints_a_row_per_agent_with_consistent_measures() {
    let rows = bench(&[
        "learning",
        "--tasks",
        "wander1",
        "--links",
        "none",
        "--agents",
        "thesis,model-based",
    ]);
    let agents: Vec<&str> = rows.iter().map(|r| r["agent"].as_str().unwrap()).collect();
    assert_eq!(agents, ["thesis", "model-based"]);
    for r in &rows {
        let (runs, k) = (
            r["runs"].as_u64().unwrap(),
            r["successes"].as_u64().unwrap(),
        );
        assert_eq!(runs, 2, "--quick runs two seeds: {r}");
        assert!(k <= runs, "{r}");
        let (lo, hi) = (
            r["success_interval"][0].as_f64().unwrap(),
            r["success_interval"][1].as_f64().unwrap(),
        );
        let rate = k as f64 / runs as f64;
        assert!(lo <= rate && rate <= hi, "{r}");
        assert!(r["steps_to_learn_median"].as_u64().unwrap() <= r["steps"].as_u64().unwrap());
        let (mean, min) = (
            r["greedy_fraction_mean"].as_f64().unwrap(),
            r["greedy_fraction_min"].as_f64().unwrap(),
        );
        assert!(min <= mean && mean <= 1.0, "{r}");
        let (lo, hi) = (
            r["greedy_fraction_interval"][0].as_f64().unwrap(),
            r["greedy_fraction_interval"][1].as_f64().unwrap(),
        );
        assert!(min <= lo && lo <= mean && mean <= hi, "{r}");
        assert_eq!(r["reference"]["method"], "exhaustive");
        assert!(
            r["reference"]["evaluated"].as_u64().unwrap() >= 256,
            "every wander-1 policy"
        );
    }
    // The second agent is paired with the first seed by seed: the differences of its counts
    // are the differences of the rows' counts, and the mean difference of the means.
    assert!(rows[0].get("paired").is_none(), "{}", rows[0]);
    let (base, row, p) = (&rows[0], &rows[1], &rows[1]["paired"]);
    assert_eq!(p["against"], "thesis", "{p}");
    assert_eq!(p["seeds"], 2, "{p}");
    let n = |v: &Value| v.as_u64().unwrap() as i64;
    let (l, g) = (&p["learning"], &p["greedy"]);
    assert_eq!(
        n(&l["only_here"]) - n(&l["only_there"]),
        n(&row["successes"]) - n(&base["successes"]),
        "{p}"
    );
    assert!(
        n(&l["sooner_later"][0]) + n(&l["sooner_later"][1]) <= 2,
        "{p}"
    );
    let f = |v: &Value| v.as_f64().unwrap();
    let means = 100.0 * (f(&row["greedy_fraction_mean"]) - f(&base["greedy_fraction_mean"]));
    assert!((f(&g["points_mean"]) - means).abs() < 1e-9, "{p}");
    assert!(f(&g["points_se"]) >= 0.0, "{p}");
}

/// `bench learning --eval-episodes N`: a policy's greedy reward is its mean reward per step
/// over N greedy runs of `--eval-steps` steps, from seeds 1000001, 1000002, …, each what
/// `nxt-learn exploit` of the kept run earns from that seed; the best policy's is measured
/// the same way, so the run's fraction of it is the ratio of the two.
#[test]
fn bench_learning_greedy_reward_is_the_mean_of_its_episodes_as_exploit_runs_them() {
    let tmp = tempfile::tempdir().unwrap();
    let keep = tmp.path().join("runs");
    let v = common::json_stdout(
        nxt()
            .args(["bench", "learning", "--tasks", "wander1", "--links", "none"])
            .args(["--agents", "thesis", "--seeds", "4", "--steps", "120"])
            .args(["--eval-steps", "60", "--eval-episodes", "2", "--json"])
            .arg("--keep-runs")
            .arg(&keep),
    );
    let row = &v[0];
    let reference = &row["reference"];
    assert_eq!(reference["episodes"], 2, "{reference}");
    assert_eq!(reference["episode_steps"], 60, "{reference}");
    let run = std::fs::read_dir(&keep)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let exploit = |seed: &str| {
        let out = tmp.path().join(format!("exploit-{seed}"));
        let got = nxt()
            .args(["exploit", "--port", "sim", "--link-model", "none"])
            .args(["--speed", "max", "--steps", "60", "--seed", seed])
            .args(["--no-record", "--json", "--json-every", "100000"])
            .arg("--run")
            .arg(&run)
            .arg("--run-dir")
            .arg(&out)
            .output()
            .unwrap();
        assert!(got.status.success(), "{got:?}");
        // The status lines come first; the summary is the last line.
        let text = String::from_utf8(got.stdout).unwrap();
        let summary: Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
        assert_eq!(summary["kind"], "summary", "{summary}");
        summary["mean_reward"].as_f64().unwrap()
    };
    let mean = (exploit("1000001") + exploit("1000002")) / 2.0;
    let best = reference["reward"].as_f64().unwrap();
    let fraction = row["per_run"][0]["greedy_fraction"].as_f64().unwrap();
    assert!(
        (mean / best - fraction).abs() < 1e-9,
        "exploit's mean {mean} over the best {best} against the row's {fraction}"
    );
}

/// `bench learning` as a table: the paired table follows the rows, one line per agent after
/// the first, and none with one agent.
#[test]
fn bench_learning_prints_the_paired_table_after_the_rows() {
    let table = |agents: &str| {
        let out = nxt()
            .args(["bench", "learning", "--quick", "--tasks", "wander1"])
            .args(["--links", "none", "--agents", agents])
            .output()
            .unwrap();
        assert!(out.status.success(), "{out:?}");
        String::from_utf8(out.stdout).unwrap()
    };
    let two = table("thesis,model-based");
    let (_, paired) = two
        .split_once("## paired by seed with thesis")
        .unwrap_or_else(|| panic!("no paired table:\n{two}"));
    let lines: Vec<&str> = paired
        .lines()
        .filter(|l| l.starts_with("wander1"))
        .collect();
    assert_eq!(lines.len(), 1, "{paired}");
    assert!(lines[0].contains("model-based"), "{paired}");
    assert!(
        !table("model-based").contains("paired"),
        "one agent: nothing to pair"
    );
}

/// What a run directory's `summary.json` says its final greedy policy is, and the step it
/// learned at: a brick's own summary, or a fleet's shared agent.
fn learned(summary: &Value) -> (Value, Value) {
    let s = summary.get("shared_agent").unwrap_or(summary);
    (s["policy"].clone(), s["step_learned"].clone())
}

/// `bench learning --bricks 1,2`: the one-brick row is the run `nxt-learn` makes alone, and
/// the two-brick row the fleet `--share experience` makes, its steps to learn the shared
/// agent's updates per brick.
#[test]
fn bench_learning_fleet_rows_are_the_cli_fleets_counted_per_brick() {
    let (seed, steps) = (3u64, 400u64);
    let v = common::json_stdout(nxt().args([
        "bench",
        "learning",
        "--tasks",
        "wander2",
        "--links",
        "none",
        "--agents",
        "thesis",
        "--bricks",
        "1,2",
        "--seeds",
        &seed.to_string(),
        "--steps",
        &steps.to_string(),
        "--eval-steps",
        "0",
        "--json",
    ]));
    let rows = v.as_array().unwrap();
    let bricks: Vec<u64> = rows.iter().map(|r| r["bricks"].as_u64().unwrap()).collect();
    assert_eq!(bricks, [1, 2]);
    for r in rows {
        let n = r["bricks"].as_u64().unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        let mut cli = nxt();
        for _ in 0..n {
            cli.args(["--port", "sim:scenario-b"]);
        }
        if n > 1 {
            cli.args(["--share", "experience"]);
        }
        cli.args([
            "--task",
            "wander2",
            "--agent",
            "thesis",
            "--link-model",
            "none",
        ])
        .args(["--speed", "max", "--no-record", "--quiet"])
        .args(["--seed", &seed.to_string(), "--steps", &steps.to_string()])
        .arg("--run-dir")
        .arg(&dir)
        .assert()
        .success();
        let (policy, step_learned) = learned(&common::json(&dir.join("summary.json")));
        let run = &r["per_run"][0];
        assert_eq!(run["policy"], policy, "{r}");
        let want = match (run["optimal"].as_bool().unwrap(), step_learned.as_u64()) {
            (true, Some(at)) => at.div_ceil(n),
            _ => steps,
        };
        assert_eq!(run["steps_to_learn"].as_u64(), Some(want), "{r}");
    }
}

/// One run named twice in the lists (here a task with and without its own world), a world
/// that does not load, or a `--keep-runs` directory that already holds one of the runs, is
/// refused before anything runs, and the kept run is left as it was.
#[test]
fn bench_learning_refuses_a_run_named_twice_a_missing_world_or_a_kept_run() {
    let learning = |extra: &[&str]| {
        let mut cmd = nxt();
        cmd.args(["bench", "learning", "--quick", "--links", "none"])
            .args(["--agents", "thesis", "--seeds", "1", "--eval-steps", "0"])
            .args(extra);
        common::code_and_stderr(&mut cmd)
    };
    let (code, err) = learning(&["--tasks", "wander1,wander1:scenario-a"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("would run wander1-scenario-a-300-none-thesis-1 twice"),
        "{err}"
    );

    let (code, err) = learning(&["--tasks", "wander1,wander1:moon"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("cannot load world \"moon\" of --tasks wander1:moon: no world named"),
        "{err}"
    );

    let tmp = tempfile::tempdir().unwrap();
    let keep = tmp.path().join("kept");
    let keep_arg = keep.to_str().unwrap();
    let (code, err) = learning(&["--tasks", "wander1", "--keep-runs", keep_arg]);
    assert_eq!(code, Some(0), "{err}");
    let kept = keep
        .join("wander1-scenario-a-300-none-thesis-1")
        .join("q.json");
    let before = std::fs::read(&kept).unwrap();
    let (code, err) = learning(&["--tasks", "wander1,wander2", "--keep-runs", keep_arg]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("already holds wander1-scenario-a-300-none-thesis-1"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&kept).unwrap(),
        before,
        "the kept run is untouched"
    );
    assert!(
        !keep.join("wander2-scenario-b-300-none-thesis-1").exists(),
        "nothing else ran"
    );
}

/// An agent setting the task does not take is refused with what is wrong with the setting,
/// not with a place in the temporary task file the benchmark wrote from it.
#[test]
fn bench_learning_refuses_a_bad_agent_setting_in_the_users_words() {
    let learning = |agent: &str| {
        let mut cmd = nxt();
        cmd.args(["bench", "learning", "--quick", "--tasks", "wander1"])
            .args(["--links", "none", "--seeds", "1", "--agents", agent]);
        common::code_and_stderr(&mut cmd)
    };
    let (code, err) = learning("model-based:bonus=-1");
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(
            "agent model-based:bonus=-1 does not fit task wander1: learning.bonus must be in [0, 100], got -1"
        ),
        "{err}"
    );
    assert!(
        !err.contains(".toml:"),
        "no place in a file the user never saw: {err}"
    );

    let (code, err) = learning("model-based:replan=step");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("step is not a TOML value"), "{err}");
}
