//! Fleets: several bricks learning at once from one process (`--port` repeated, `--share`),
//! their fleet directory, replay, a brick leaving with its link and `--resume FLEET_DIR`.

#![allow(clippy::unwrap_used)]

use std::path::Path;

use predicates::prelude::PredicateBooleanExt;

use crate::common::{self, json, nxt};

const SIM_B: &str = "sim:scenario-b";

/// `nxt-learn --task wander2 --speed max --steps STEPS --port P… --run-dir DIR`: bricks on
/// `ports` as fast as they go; a test adds its own options (seed, share, agent, faults).
fn wander2_fast(ports: &[&str], steps: u32, dir: &Path) -> assert_cmd::Command {
    let mut c = nxt();
    c.args(["--task", "wander2", "--speed", "max", "--steps"])
        .arg(steps.to_string());
    for port in ports {
        c.args(["--port", port]);
    }
    c.arg("--run-dir").arg(dir);
    c
}

/// The fleet most tests run: 200 steps on two scenario-b bricks and the default sim.
fn fleet(dir: &Path, extra: &[&str]) -> assert_cmd::assert::Assert {
    wander2_fast(&[SIM_B, SIM_B, "sim"], 200, dir)
        .args(extra)
        .assert()
}

fn names(dir: &Path) -> Vec<String> {
    json(&dir.join("fleet.json"))["bricks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["name"].as_str().unwrap().to_string())
        .collect()
}

fn q(dir: &Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name).join("q.json")).unwrap()
}

/// Brick `name`'s summary.json in fleet directory `dir`.
fn brick_summary(dir: &Path, name: &str) -> serde_json::Value {
    json(&dir.join(name).join("summary.json"))
}

/// Brick 2's link goes 20 s in (step ~80 of 200) and it may not reconnect.
const LOSE_BRICK_2: [&str; 4] = [
    "--brick-fault",
    "2:disconnect@20000",
    "--reconnect-tries",
    "0",
];

/// `nxt-learn --speed max --resume FLEET_DIR`, completed.
fn resume_fleet(dir: &Path) {
    nxt()
        .args(["--speed", "max", "--resume"])
        .arg(dir)
        .assert()
        .success();
}

/// `nxt-learn EXTRA --speed max --port replay:FLEET_DIR --run-dir AGAIN`.
fn replay_fleet(dir: &Path, again: &Path, extra: &[&str]) -> assert_cmd::assert::Assert {
    nxt()
        .args(extra)
        .args(["--speed", "max", "--port"])
        .arg(format!("replay:{}", dir.display()))
        .arg("--run-dir")
        .arg(again)
        .assert()
}

/// Every brick of fleet `dir` has the same q.json, byte for byte, in its replay `again`.
fn assert_replayed_q_jsons(dir: &Path, again: &Path) {
    for name in names(dir) {
        assert!(
            q(dir, &name) == q(again, &name),
            "{name}'s q.json differs in the replay {}",
            again.display()
        );
    }
}

#[test]
fn a_sim_fleet_shared_or_not_replays_and_relearns_every_q_json_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    for share in ["none", "experience"] {
        let dir = tmp.path().join(share);
        fleet(&dir, &["--share", share]).success();
        let f = json(&dir.join("fleet.json"));
        assert_eq!(f["share"], share);
        assert_eq!(names(&dir), ["sim-scenario-b", "sim-scenario-b-2", "sim"]);
        let seeds: Vec<u64> = f["bricks"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b["seed"].as_u64().unwrap())
            .collect();
        let s = json(&dir.join("summary.json"));
        assert_eq!(s["bricks_completed"], 3, "{s}");
        for (i, name) in names(&dir).iter().enumerate() {
            let run = brick_summary(&dir, name);
            assert_eq!(run["steps"], 200);
            assert_eq!(run["exit"]["reason"], "completed");
            assert_eq!(run["seed"].as_u64().unwrap(), seeds[i]);
        }
        assert_eq!(seeds, [1, 2, 3]);
        if share == "none" {
            // Alone, same world, other seeds: two different agents.
            assert_ne!(q(&dir, "sim-scenario-b"), q(&dir, "sim-scenario-b-2"));
        } else {
            // One agent: 600 updates, every brick's last q.json taken from it.
            assert_eq!(s["shared_agent"]["steps"], 600, "{s}");
            let last = json(&dir.join("sim").join("checkpoint.json"));
            assert_eq!(last["agent"]["step"].as_u64().unwrap() % 3, 0);
        }

        let again = tmp.path().join(format!("{share}-replay"));
        replay_fleet(&dir, &again, &[]).success();
        assert_eq!(names(&again), names(&dir));
        assert_replayed_q_jsons(&dir, &again);

        // Relearning the recording gives each brick's table, or the one shared table.
        let done = relearn_fleet(&dir);
        if share == "none" {
            assert_eq!(done.len(), 3, "{done:?}");
            for (r, name) in done.iter().zip(names(&dir)) {
                assert_eq!(r["name"], name.as_str());
                assert_eq!(r["updates"], 200);
            }
        } else {
            // One shared agent: all 600 updates in the order of its turns.
            assert_eq!(done.len(), 1, "{done:?}");
            assert_eq!(done[0]["updates"], 600);
        }
        for r in &done {
            assert_eq!(r["same"], true, "{share}: {r}");
        }
    }
}

#[test]
fn a_shared_sim_fleet_is_the_same_every_time() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    fleet(&a, &["--share", "experience"]).success();
    fleet(&b, &["--share", "experience"]).success();
    for name in names(&a) {
        assert!(q(&a, &name) == q(&b, &name), "{name}'s q.json differs");
    }
}

#[test]
fn a_brick_that_loses_its_link_leaves_with_the_hint_and_resume_brings_it_back() {
    let tmp = tempfile::tempdir().unwrap();
    for share in ["none", "experience"] {
        let dir = tmp.path().join(share);
        let out = fleet(&dir, &[&["--share", share][..], &LOSE_BRICK_2].concat()).code(2);
        let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
        assert!(err.contains("sim-scenario-b-2: "), "{err}");
        assert!(err.contains("link lost"), "{err}");
        assert!(
            err.contains(&format!("nxt-learn --resume {}", dir.display())),
            "{err}"
        );
        let lost = brick_summary(&dir, "sim-scenario-b-2");
        assert_eq!(lost["exit"]["reason"], "link-lost", "{lost}");
        let at = lost["steps"].as_u64().unwrap();
        assert!(at > 10 && at < 200, "lost at step {at}");
        for name in ["sim-scenario-b", "sim"] {
            let s = brick_summary(&dir, name);
            assert_eq!(s["exit"]["reason"], "completed", "{name}: {s}");
            assert_eq!(s["steps"], 200);
        }
        let done = q(&dir, "sim");

        resume_fleet(&dir);
        let back = brick_summary(&dir, "sim-scenario-b-2");
        assert_eq!(back["exit"]["reason"], "completed", "{back}");
        assert_eq!(back["steps"], 200);
        assert_eq!(back["started_at_step"].as_u64().unwrap(), at);
        // The bricks that had finished were left alone.
        assert!(q(&dir, "sim") == done);
        let s = json(&dir.join("summary.json"));
        assert_eq!(s["bricks"].as_array().unwrap().len(), 3, "{s}");
        assert_eq!(s["bricks_completed"], 3, "{s}");
    }
}

#[test]
fn fleet_flags_that_cannot_work_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    common::assert_refused(
        nxt()
            .args(["--port", "sim", "--port", "sim", "--speed", "max"])
            .args(["--brick-fault", "3:disconnect@100", "--run-dir"])
            .arg(tmp.path().join("f")),
        &["names brick 3 but the fleet has 2"],
    );
    common::assert_refused(
        nxt().args(["exploit", "--run", "x", "--port", "sim", "--port", "sim"]),
        &["exploit drives one brick"],
    );
}

#[test]
fn a_shared_fleet_in_real_time_records_its_turns_and_replays_them_in_that_order() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rt");
    nxt()
        .args([
            "--task",
            "wander2",
            "--steps",
            "12",
            "--share",
            "experience",
        ])
        .args(["--port", SIM_B, "--port", SIM_B, "--port", "sim"])
        .arg("--run-dir")
        .arg(&dir)
        .assert()
        .success();
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["bricks_completed"], 3, "{s}");
    assert_eq!(s["shared_agent"]["steps"], 36, "{s}");
    // No brick waits for its turn while another runs on: each keeps its own schedule (a
    // brick passed over until another finished had a step as long as that brick's run).
    for name in names(&dir) {
        let longest = brick_summary(&dir, &name)["timing"]["period"]["max_ms"]
            .as_f64()
            .unwrap();
        assert!(longest < 1000.0, "{name}: a step of {longest} ms");
    }
    // Every turn that changed the one agent is on record once, in the trace of the brick
    // that took it: its first (choosing the first action) and one per step (learning and
    // choosing the next). Together they number the turns 1 … 39, and the updates 1 … 36.
    let (mut turns, mut updates) = (Vec::new(), Vec::new());
    for name in names(&dir) {
        let trace = nxt_learn::trace::read_trace(&dir.join(&name).join("trace.jsonl")).unwrap();
        let mine: Vec<(u64, u64)> = trace
            .records
            .iter()
            .filter_map(|r| match r {
                nxt_learn::trace::Record::Event(e)
                    if e.kind == nxt_learn::trace::TraceEvent::Shared =>
                {
                    let (step, turn) = e
                        .detail
                        .strip_prefix("agent step ")?
                        .split_once(", turn ")?;
                    Some((step.parse().ok()?, turn.parse().ok()?))
                }
                _ => None,
            })
            .collect();
        assert_eq!(mine.len(), 13, "{name}: {mine:?}");
        assert!(mine.windows(2).all(|w| w[0].1 < w[1].1), "{name}: {mine:?}");
        turns.extend(mine.iter().map(|m| m.1));
        updates.extend(mine.iter().skip(1).map(|m| m.0));
    }
    turns.sort_unstable();
    updates.sort_unstable();
    assert_eq!(turns, (1..=39).collect::<Vec<u64>>());
    assert_eq!(updates, (1..=36).collect::<Vec<u64>>());

    // A replay takes the turns in the recorded order again: every q.json byte for byte.
    let again = tmp.path().join("rt-replay");
    replay_fleet(&dir, &again, &[])
        .success()
        .stderr(predicates::str::contains("parts from the recording").not());
    assert_replayed_q_jsons(&dir, &again);
    // Relearning takes the steps in the order the turns came, too.
    assert_relearns_the_shared_q_json(&dir, 36);
}

#[test]
fn report_on_a_fleet_plots_every_brick() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("f");
    fleet(&dir, &[]).success();
    nxt().arg("report").arg(&dir).assert().success();
    for name in names(&dir) {
        for svg in ["reward.svg", "policy.svg", "trajectory.svg"] {
            assert!(
                dir.join(&name).join("report").join(svg).is_file(),
                "{name}/{svg}"
            );
        }
    }
}

#[test]
fn a_shared_fleet_of_one_learns_what_the_brick_learns_alone() {
    // The turns at a shared agent change nothing in what is learned: one brick seated at it
    // (agent seeded with the fleet's seed, world with seed + 0) makes the run alone.
    let tmp = tempfile::tempdir().unwrap();
    let (alone, fleet) = (tmp.path().join("alone"), tmp.path().join("fleet"));
    for (dir, extra) in [(&alone, None), (&fleet, Some("experience"))] {
        let mut cmd = wander2_fast(&[SIM_B], 300, dir);
        cmd.args(["--seed", "4"]);
        if let Some(share) = extra {
            cmd.args(["--share", share]);
        }
        cmd.assert().success();
    }
    assert!(
        std::fs::read(alone.join("q.json")).unwrap() == q(&fleet, "sim-scenario-b"),
        "the shared fleet of one learned another q.json"
    );
}

/// (s, a, r, s′) of every step in a brick's `steps.csv`, in step order.
fn transitions(dir: &Path) -> Vec<(usize, usize, f64, usize)> {
    let text = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (s, a, r, s2) = (
        col("state"),
        col("action"),
        col("reward"),
        col("next_state"),
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[s].parse().unwrap(),
                f[a].parse().unwrap(),
                f[r].parse().unwrap(),
                f[s2].parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn a_shared_agent_learns_each_bricks_own_steps_at_each_boundary_brick_by_brick() {
    // Every update of the shared agent is one brick's own (s, a, r, s′), as that brick's
    // steps.csv has it, and the updates of a step boundary go brick by brick: the shared
    // Q-table is wander-2's Q-learning (α 0.02, γ 0.9) applied by hand in that order. An
    // agent that kept one brick's state, action or pending update across another's turn, or
    // paired a brick's reward with another's action, would learn another table.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("f");
    wander2_fast(&[SIM_B, SIM_B], 150, &dir)
        .args(["--agent", "thesis", "--seed", "7", "--share", "experience"])
        .assert()
        .success();
    let bricks: Vec<_> = names(&dir)
        .iter()
        .map(|n| transitions(&dir.join(n)))
        .collect();
    assert_eq!(bricks.len(), 2);
    assert!(bricks.iter().all(|b| b.len() == 150));
    assert_ne!(
        bricks[0], bricks[1],
        "two bricks, two streams of experience"
    );
    let (alpha, gamma) = (0.02, 0.9);
    let mut q = vec![vec![0.0_f64; 4]; 5];
    // The table after each brick's last update: its run's q.json is written then.
    let mut last = Vec::new();
    for t in 0..150 {
        for b in &bricks {
            let (s, a, r, s2) = b[t];
            let v = q[s2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            q[s][a] = (1.0 - alpha) * q[s][a] + alpha * (r + gamma * v);
            if t == 149 {
                last.push(q.clone());
            }
        }
    }
    for (name, q) in names(&dir).iter().zip(&last) {
        let got: Vec<Vec<f64>> = json(&dir.join(name).join("q.json"))["q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|row| {
                row.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect();
        assert_eq!(
            &got, q,
            "{name}: the shared Q-table is not the hand-computed one"
        );
    }
}

/// One HTTP/1.1 request with `Connection: close`: the status and the body.
fn http_get(addr: std::net::SocketAddr, path: &str) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let code = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (code, body.to_string())
}

#[test]
fn the_fleet_page_shows_every_brick_and_the_shared_table_once() {
    use nxt_learn::dashboard::fleet::FleetPageOptions;
    use nxt_learn::dashboard::Dashboard;
    let tmp = tempfile::tempdir().unwrap();
    for share in ["experience", "none"] {
        let dir = tmp.path().join(share);
        wander2_fast(&[SIM_B, SIM_B], 80, &dir)
            .args(["--seed", "3", "--share", share])
            .assert()
            .success();
        let page = Dashboard::fleet(FleetPageOptions {
            dir: dir.clone(),
            addr: "127.0.0.1:0".parse().unwrap(),
        })
        .unwrap();
        // The token rule of every dashboard: no frame without it; the page itself is public.
        assert_eq!(http_get(page.addr, "/api/frame").0, 403);
        assert_eq!(http_get(page.addr, "/api/frame?token=wrong").0, 403);
        assert_eq!(http_get(page.addr, "/events").0, 403);
        let (code, body) = http_get(page.addr, &format!("/api/frame?token={}", page.token));
        assert_eq!(code, 200);
        assert!(body.contains("\"fleet\":true"), "{body}");
        let (code, html) = http_get(page.addr, "/");
        assert_eq!(code, 200);
        assert!(html.contains("fleet.js"), "{html}");
        if share == "experience" {
            // A finished fleet's table is whole before anyone says the fleet ended (as under
            // `nxt-learn dashboard FLEET_DIR`): each brick's last turn follows its stop.
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
            loop {
                let f: serde_json::Value = serde_json::from_str(&page.frame()).unwrap();
                if f["shared"]["updates"] == 160 {
                    break;
                }
                assert!(std::time::Instant::now() < deadline, "{}", f["shared"]);
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
        }

        let f: serde_json::Value = serde_json::from_str(&page.finish()).unwrap();
        assert_eq!(f["ended"], true, "{f}");
        assert_eq!(f["share"], share);
        let bricks = f["bricks"].as_array().unwrap();
        assert_eq!(bricks.len(), 2);
        for (b, name) in bricks.iter().zip(names(&dir)) {
            assert_eq!(b["name"], name.as_str());
            let v = &b["view"];
            assert_eq!(v["steps"], 80, "{name}");
            assert_eq!(v["world"]["name"], "scenario-b", "{name}: its arena");
            assert!(v["last"]["sonar_cm"].is_u64(), "{name}: its sensors");
            assert!(v["last"]["pose"].is_array(), "{name}: its robot");
            assert_eq!(v["hist"]["sense_to_act"]["n"], 80, "{name}: its gap");
            let own: Vec<serde_json::Value> = json(&dir.join(&name).join("q.json"))["q"]
                .as_array()
                .unwrap()
                .clone();
            if share == "none" {
                assert_eq!(v["q"].as_array().unwrap(), &own, "{name}: its own table");
            } else {
                assert!(v.get("q").is_none(), "{name}: shared, no table of its own");
            }
        }
        if share == "none" {
            assert!(f["shared"].is_null());
            continue;
        }
        // Once, and the shared agent's: the q.json of the brick that saved it last (after
        // every update).
        let s = &f["shared"];
        assert_eq!(s["updates"], 160, "{s}");
        let last = names(&dir)
            .into_iter()
            .map(|n| json(&dir.join(n).join("q.json")))
            .max_by_key(|q| q["steps"].as_u64().unwrap())
            .unwrap();
        assert_eq!(last["steps"], 160);
        assert_eq!(s["q"], last["q"], "the shared table");
        assert_eq!(s["policy"], last["policy"]);
    }
}

/// `nxt-learn relearn --json --trace FLEET_DIR`, run.
fn relearn(dir: &Path) -> assert_cmd::assert::Assert {
    nxt()
        .args(["relearn", "--json", "--trace"])
        .arg(dir)
        .assert()
}

/// A shared fleet at `dir` relearns to one table, of `updates` updates, that is its recorded
/// `q.json` byte for byte.
fn assert_relearns_the_shared_q_json(dir: &Path, updates: u64) {
    let done = relearn_fleet(dir);
    assert_eq!(done.len(), 1, "{done:?}");
    assert_eq!(done[0]["updates"], updates, "{}", done[0]);
    assert_eq!(done[0]["same"], true, "{}", done[0]);
}

/// The fleet page on a finished (and resumed) shared fleet rebuilds, session by session, the
/// table relearn wrote (`q.relearn.json`, the recorded `q.json` byte for byte).
fn assert_the_fleet_page_shows_the_relearned_table(dir: &Path, updates: u64) {
    use nxt_learn::dashboard::fleet::FleetPageOptions;
    use nxt_learn::dashboard::Dashboard;
    let page = Dashboard::fleet(FleetPageOptions {
        dir: dir.to_path_buf(),
        addr: "127.0.0.1:0".parse().unwrap(),
    })
    .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let shared = loop {
        let f: serde_json::Value = serde_json::from_str(&page.frame()).unwrap();
        if f["shared"]["updates"] == updates {
            break f["shared"].clone();
        }
        assert!(std::time::Instant::now() < deadline, "{}", f["shared"]);
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let _ = page.finish();
    assert!(shared["notice"].is_null(), "{shared}");
    let relearned = common::json(&dir.join("q.relearn.json"));
    assert_eq!(shared["q"], relearned["q"]);
    assert_eq!(shared["policy"], relearned["policy"]);
}

/// `nxt-learn relearn --trace FLEET_DIR --json`: every relearned table, and whether it is the
/// recorded `q.json` byte for byte.
fn relearn_fleet(dir: &Path) -> Vec<serde_json::Value> {
    let out = relearn(dir).success();
    let text = String::from_utf8_lossy(&out.get_output().stdout).to_string();
    serde_json::from_str::<serde_json::Value>(&text)
        .unwrap()
        .as_array()
        .unwrap()
        .clone()
}

/// `nxt-learn relearn --trace FLEET_DIR`, expected to fail: its stderr.
fn relearn_refused(dir: &Path) -> String {
    let out = relearn(dir).failure();
    let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn a_resumed_shared_fleet_relearns_and_replays_its_q_json_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("f");
    // Stopped at 120 steps a brick, then resumed to 200: two sessions, every brick in both.
    wander2_fast(&[SIM_B, SIM_B, "sim"], 120, &dir)
        .args(["--seed", "5", "--share", "experience"])
        .assert()
        .success();
    nxt()
        .args(["--speed", "max", "--steps", "200", "--resume"])
        .arg(&dir)
        .assert()
        .success();
    let text = std::fs::read_to_string(dir.join("sessions.jsonl")).unwrap();
    let sessions: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(sessions.len(), 2, "{text}");
    assert_eq!(sessions[1]["agent_steps"], 360, "{text}");
    assert_eq!(sessions[1]["bricks"][0]["trace"], "trace.resume-120.jsonl");
    assert_relearns_the_shared_q_json(&dir, 600);
    assert_the_fleet_page_shows_the_relearned_table(&dir, 600);
    replays_byte_for_byte(&dir, &tmp.path().join("again"), &[]);

    // Without the record, or with its last session cut off, the turns cannot be ordered:
    // refused with what is missing, not relearned into some other table.
    let record = dir.join("sessions.jsonl");
    let first = format!("{}\n", text.lines().next().unwrap());
    std::fs::write(&record, &first).unwrap();
    let err = relearn_refused(&dir);
    assert!(
        err.contains("trace.resume-120.jsonl was recorded in no session"),
        "{err}"
    );
    std::fs::write(&record, &text[..text.len() - 30]).unwrap();
    let err = relearn_refused(&dir);
    assert!(err.contains("line 2 is damaged"), "{err}");
    std::fs::remove_file(&record).unwrap();
    let err = relearn_refused(&dir);
    assert!(err.contains("sessions.jsonl is missing"), "{err}");
    let out = replay_fleet(&dir, &tmp.path().join("no-record"), &[]).failure();
    let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
    assert!(
        err.contains("sessions.jsonl is missing") && !err.contains("panicked"),
        "{err}"
    );
    // A trace whose turns were cut short does not add up.
    std::fs::write(&record, &text).unwrap();
    let trace = dir.join("sim").join("trace.jsonl");
    let lines: Vec<String> = std::fs::read_to_string(&trace)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    std::fs::write(&trace, lines[..lines.len() / 2].join("\n") + "\n").unwrap();
    let err = relearn_refused(&dir);
    assert!(err.contains("a trace is"), "{err}");
}

#[test]
fn a_shared_fleet_with_a_brick_that_left_and_came_back_relearns_and_replays_byte_for_byte() {
    // The lost brick's second session runs alone, after the others finished, from the agent
    // the last of them saved.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("f");
    fleet(
        &dir,
        &[&["--share", "experience"][..], &LOSE_BRICK_2].concat(),
    )
    .code(2);
    resume_fleet(&dir);
    let text = std::fs::read_to_string(dir.join("sessions.jsonl")).unwrap();
    let second: serde_json::Value = serde_json::from_str(text.lines().nth(1).unwrap()).unwrap();
    assert_eq!(second["bricks"].as_array().unwrap().len(), 1, "{text}");
    assert_eq!(second["bricks"][0]["name"], "sim-scenario-b-2");
    assert_relearns_the_shared_q_json(&dir, 600);
    assert_the_fleet_page_shows_the_relearned_table(&dir, 600);
    replays_byte_for_byte(&dir, &tmp.path().join("again"), &["--reconnect-tries", "0"]);
}

/// `--port replay:FLEET_DIR` into `again` gives back every brick's `q.json`, and the replay
/// keeps a sessions record of its own that relearns to the same table.
fn replays_byte_for_byte(dir: &Path, again: &Path, extra: &[&str]) {
    replay_fleet(dir, again, extra)
        .success()
        .stderr(predicates::str::contains("parts from the recording").not());
    assert_replayed_q_jsons(dir, again);
    let done = relearn_fleet(again);
    assert_eq!(done[0]["same"], true, "{}", done[0]);
}
