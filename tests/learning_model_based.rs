#![allow(clippy::unwrap_used)]
//! The model-based agent through everything a run does: `--agent` on the command line, a
//! checkpoint and `--resume`, replay and relearn giving the run's own `q.json` byte for byte,
//! live tuning of its bonus (a bad value rejected with file:line:col, a swap of agent
//! refused), and `q.json` showing how sure it is of each pair.

use std::path::Path;

use nxt_learn::run::{self, ExitReason, Hooks, Watch};

use crate::common::{self, json, nxt};

const COMMON: [&str; 6] = [
    "--speed",
    "max",
    "--quiet",
    "--no-keys",
    "--link-model",
    "bluetooth",
];

/// `nxt-learn --resume RUN --steps 200 EXTRA` with [`COMMON`].
fn resume_to_200(run: &Path, extra: &[&str]) -> assert_cmd::Command {
    let mut c = nxt();
    c.arg("--resume")
        .arg(run)
        .args(["--steps", "200"])
        .args(extra)
        .args(COMMON);
    c
}

/// `nxt-learn relearn EXTRA --trace RUN --out OUT`, completed.
fn relearn(run: &Path, out: &Path, extra: &[&str]) {
    nxt()
        .arg("relearn")
        .args(extra)
        .arg("--trace")
        .arg(run)
        .arg("--out")
        .arg(out)
        .assert()
        .success();
}

/// The shipped wander2 task with `lines` at the top of its `[learning]` table.
fn wander2_with(lines: &str) -> String {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/wander2.toml");
    std::fs::read_to_string(shipped)
        .unwrap()
        .replace("[learning]\n", &format!("[learning]\n{lines}"))
}

#[test]
fn a_model_based_run_resumes_replays_and_relearns_to_the_same_table() {
    let (tmp, run) = common::run_dir();
    nxt()
        .args(["--task", "wander2", "--agent", "model-based", "--seed", "7"])
        .args(["--steps", "80"])
        .args(COMMON)
        .arg("--run-dir")
        .arg(&run)
        .assert()
        .success();
    let q80 = json(&run.join("q.json"));
    assert_eq!(q80["agent"], "model-based");
    assert_eq!(q80["steps"], 80);

    // The resume keeps the agent without being told, and refuses another one.
    common::assert_refused(
        &mut resume_to_200(&run, &["--agent", "thesis"]),
        &["was learned by the model-based agent"],
    );
    resume_to_200(&run, &[]).assert().success();
    let q = json(&run.join("q.json"));
    assert_eq!(q["agent"], "model-based");
    assert_eq!(q["steps"], 200);
    // How sure it is: β/√n per pair, null where a pair was never tried.
    let visits = q["visits"].as_array().unwrap();
    let bonus = q["bonus"].as_array().unwrap();
    for (vrow, brow) in visits.iter().zip(bonus) {
        for (v, b) in vrow
            .as_array()
            .unwrap()
            .iter()
            .zip(brow.as_array().unwrap())
        {
            match v.as_u64().unwrap() {
                0 => assert!(b.is_null()),
                n => assert!((b.as_f64().unwrap() - 4.0 / (n as f64).sqrt()).abs() < 1e-12),
            }
        }
    }
    assert!(q["optimistic"].is_array());

    // Relearning the whole history feeds a fresh agent the same steps: the same table, so
    // the resume continued the agent exactly; a replay of both segments makes the same
    // q.json, byte for byte.
    relearns_and_replays_to_its_table(&run, tmp.path(), &q);

    // relearn by the other agent, asked for: the thesis table from the same steps.
    let thesis = tmp.path().join("q.thesis.json");
    relearn(&run, &thesis, &["--agent", "thesis"]);
    let t = json(&thesis);
    assert!(t.get("agent").is_none() && t.get("bonus").is_none());
    assert_eq!(t["visits"], q["visits"]);
    assert_ne!(t["q"], q["q"]);
}

#[test]
fn the_bonus_is_tuned_live_and_a_bad_edit_names_its_line() {
    let (tmp, dir) = common::run_dir();
    let cfg_path = tmp.path().join("wander2.toml");
    let original = wander2_with("agent = \"model-based\"\n");
    std::fs::write(&cfg_path, &original).unwrap();
    let mut cfg = common::fast_config("wander2", &dir, 120, 3);
    cfg.config = Some(cfg_path.clone());
    cfg.watch = Watch::Poll;
    let tuned = original.replace(
        "agent = \"model-based\"\n",
        "agent = \"model-based\"\nbonus = 2\n",
    );
    let bad = original.replace(
        "agent = \"model-based\"\n",
        "agent = \"model-based\"\nbonus = -3\n",
    );
    let thesis = original.replace("agent = \"model-based\"\n", "");
    let p = cfg_path.clone();
    let hooks = Hooks {
        after_step: Some(Box::new(move |step, _link| {
            match step {
                29 => std::fs::write(&p, &tuned).unwrap(),
                59 => std::fs::write(&p, &bad).unwrap(),
                89 => std::fs::write(&p, &thesis).unwrap(),
                _ => {}
            }
            true
        })),
        ..Default::default()
    };
    let s = run::learn(cfg, hooks).unwrap();
    assert_eq!(s.exit, ExitReason::Completed);
    assert_eq!((s.config_version, s.config_rejected), (2, 2));
    let trace = nxt_learn::trace::read_trace(&dir.join("trace.jsonl")).unwrap();
    let mut applied = Vec::new();
    let mut rejected = Vec::new();
    for r in &trace.records {
        match r {
            nxt_learn::trace::Record::Config(c) => applied.push((c.step, c.changes.clone())),
            nxt_learn::trace::Record::Event(e)
                if e.kind == nxt_learn::trace::TraceEvent::ConfigRejected =>
            {
                rejected.push((e.step, e.detail.clone()))
            }
            _ => {}
        }
    }
    assert_eq!(
        applied,
        vec![(30, vec!["learning.bonus 4 → 2".to_string()])]
    );
    let line = original
        .lines()
        .position(|l| l.starts_with("agent"))
        .unwrap()
        + 2;
    assert_eq!(rejected[0].0, 60);
    assert!(
        rejected[0].1.contains(&format!(
            "wander2.toml:{line}:9: learning.bonus must be in [0, 100], got -3"
        )),
        "{}",
        rejected[0].1
    );
    assert_eq!(rejected[1].0, 90);
    assert!(
        rejected[1]
            .1
            .contains("the agent cannot change during a run"),
        "{}",
        rejected[1].1
    );
    let q = json(&dir.join("q.json"));
    assert_eq!(q["agent"], "model-based");
    assert_eq!(q["params"]["bonus"], 2.0);
}

#[test]
fn a_posterior_sampling_run_resumes_replays_and_relearns_to_the_same_table() {
    // The draws come from the agent's seeded generator, in the checkpoint: a resumed run, a
    // relearn of its whole history and a replay all make the same table.
    let tmp = tempfile::tempdir().unwrap();
    let text = wander2_with("agent = \"model-based\"\nexplore = \"posterior\"\n");
    let task = tmp.path().join("wander2-posterior.toml");
    std::fs::write(&task, text).unwrap();
    let run = tmp.path().join("run");
    nxt()
        .arg("--task")
        .arg(&task)
        .args(["--seed", "7", "--steps", "80"])
        .args(COMMON)
        .arg("--run-dir")
        .arg(&run)
        .assert()
        .success();
    resume_to_200(&run, &[]).assert().success();
    let q = json(&run.join("q.json"));
    assert_eq!(
        (q["agent"].as_str(), q["steps"].as_u64()),
        (Some("model-based"), Some(200))
    );
    assert_eq!(q["params"]["explore"], "posterior");

    relearns_and_replays_to_its_table(&run, tmp.path(), &q);
}

/// `relearn` of the run's trace gives its `q.json` (`q`, parsed), and a replay of the run gives
/// the same file byte for byte.
fn relearns_and_replays_to_its_table(run: &Path, tmp: &Path, q: &serde_json::Value) {
    let relearned = tmp.join("q.relearn.json");
    relearn(run, &relearned, &[]);
    assert_eq!(&json(&relearned), q);

    let replayed = tmp.join("replayed");
    nxt()
        .arg(format!("--port=replay:{}", run.display()))
        .args(["--speed", "max", "--quiet", "--no-keys", "--run-dir"])
        .arg(&replayed)
        .assert()
        .success();
    let read = |p: &Path| {
        std::fs::read_to_string(p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
    };
    assert_eq!(read(&replayed.join("q.json")), read(&run.join("q.json")));
}
