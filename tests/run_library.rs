#![allow(clippy::unwrap_used)]
//! The run loop driven as a library on the virtual clock: byte-identical outputs for the same
//! seed, live tuning at step boundaries (accepted and rejected edits), and a lost link that
//! leaves the motors commanded off, a recent checkpoint and a resumable run.

use std::path::{Path, PathBuf};
use std::time::Duration;

use nxt_learn::link::LinkSelector;
use nxt_learn::run::{self, ExitReason, Hooks, Watch};
use nxt_learn::sim::link_model::Fault;

use crate::common::{self, fast_config};

fn shipped_config(task: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(format!("{task}.toml"))
}

#[test]
fn same_seed_gives_byte_identical_q_json() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let sa = run::learn(fast_config("wander1", &a, 300, 5), Hooks::default()).unwrap();
    let sb = run::learn(fast_config("wander1", &b, 300, 5), Hooks::default()).unwrap();
    assert_eq!(sa.exit, ExitReason::Completed);
    assert_eq!(sa.policy, sb.policy);
    assert_eq!(sa.steps, 300);
    let qa = std::fs::read(a.join("q.json")).unwrap();
    assert_eq!(qa, std::fs::read(b.join("q.json")).unwrap());
    assert_eq!(
        std::fs::read(a.join("steps.csv")).unwrap(),
        std::fs::read(b.join("steps.csv")).unwrap()
    );
    for f in [
        "config.toml",
        "steps.csv",
        "policy.csv",
        "trace.jsonl",
        "datalog.m",
        "summary.json",
        "checkpoint.json",
    ] {
        assert!(a.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(a.join("steps.csv")).unwrap();
    assert_eq!(csv.lines().count(), 301);
    // A different seed explores differently.
    let c = tmp.path().join("c");
    run::learn(fast_config("wander1", &c, 300, 6), Hooks::default()).unwrap();
    assert_ne!(qa, std::fs::read(c.join("q.json")).unwrap());
    // Simulated time: 300 steps of 250 ms.
    assert!(sa.clock_s >= 75.0, "clock {}", sa.clock_s);
}

#[test]
fn config_edits_apply_at_a_step_boundary_and_bad_ones_are_rejected() {
    let (tmp, dir) = common::run_dir();
    let cfg_path = tmp.path().join("wander1.toml");
    let original = std::fs::read_to_string(shipped_config("wander1")).unwrap();
    std::fs::write(&cfg_path, &original).unwrap();
    let mut cfg = fast_config("wander1", &dir, 200, 2);
    cfg.config = Some(cfg_path.clone());
    cfg.watch = Watch::Poll;
    let edited = original.replace("forward = 1.0 ", "forward = 1.5 ");
    assert_ne!(edited, original, "the test's edit must change the file");
    let p = cfg_path.clone();
    let hooks = Hooks {
        after_step: Some(Box::new(move |step, _link| {
            match step {
                49 => std::fs::write(&p, &edited).unwrap(),
                99 => std::fs::write(&p, "this is [not toml").unwrap(),
                129 => std::fs::write(&p, edited.replace("alpha = 0.02", "alpha = 2.0")).unwrap(),
                159 => std::fs::write(
                    &p,
                    edited.replace("[[actions]]\nname = \"stop\"\nleft = 0\nright = 0\n\n", ""),
                )
                .unwrap(),
                _ => {}
            }
            true
        })),
        ..Default::default()
    };
    let s = run::learn(cfg, hooks).unwrap();
    assert_eq!(s.exit, ExitReason::Completed);
    assert_eq!(s.config_version, 2);
    assert_eq!(s.config_rejected, 3);
    let v2 = std::fs::read_to_string(dir.join("config.v2.toml")).unwrap();
    assert!(v2.contains("forward = 1.5"));
    let trace = nxt_learn::trace::read_trace(&dir.join("trace.jsonl")).unwrap();
    let mut config_steps = Vec::new();
    let mut rejected = Vec::new();
    for r in &trace.records {
        match r {
            nxt_learn::trace::Record::Config(c) => {
                config_steps.push(c.step);
                assert!(
                    c.changes.iter().any(|ch| ch.contains("reward.forward")),
                    "{:?}",
                    c.changes
                );
            }
            nxt_learn::trace::Record::Event(e)
                if e.kind == nxt_learn::trace::TraceEvent::ConfigRejected =>
            {
                rejected.push((e.step, e.detail.clone()))
            }
            _ => {}
        }
    }
    // Written after step 49 → applied from step 50, the next boundary.
    assert_eq!(config_steps, vec![50]);
    assert_eq!(rejected.len(), 3);
    assert_eq!(rejected[0].0, 100);
    // Errors point into the file.
    assert!(
        rejected[0].1.contains("wander1.toml:1:"),
        "{}",
        rejected[0].1
    );
    // Steps from 50 on carry config version 2.
    let versions: Vec<(u64, u32)> = trace.steps().map(|s| (s.step, s.config_version)).collect();
    assert!(versions
        .iter()
        .all(|(st, v)| *v == if *st >= 50 { 2 } else { 1 }));
}

/// The sim link of `cfg`'s run dies `at_ms` of run time after it opens (and so does every
/// link opened again, when `every`); the run may reconnect `tries` times.
fn lose_link(cfg: &mut run::RunConfig, at_ms: u64, every: bool, tries: u32) {
    cfg.sim.faults = vec![Fault::DisconnectAt {
        at: Duration::from_millis(at_ms),
        every,
    }];
    cfg.reconnect.tries = tries;
}

#[test]
fn lost_link_stops_motors_saves_and_resumes() {
    let (tmp, dir) = common::run_dir();
    let mut cfg = fast_config("wander1", &dir, 300, 4);
    lose_link(&mut cfg, 30_000, false, 0);
    cfg.checkpoint_every = 10;
    let motors_idle = std::sync::Arc::new(std::sync::Mutex::new(None));
    let seen = motors_idle.clone();
    let hooks = Hooks {
        after_step: None,
        at_exit: Some(Box::new(move |link| {
            // The host went silent: within a second the brick's safety tacho limit must have
            // stopped both wheels.
            let vb = nxt_learn::link::sim::virtual_brick(link).unwrap();
            let t = vb.now() + Duration::from_millis(1500);
            vb.run_until(t);
            let (b, c) = (vb.motor_state(1), vb.motor_state(2));
            *seen.lock().unwrap() = Some((b.actual_pwm, c.actual_pwm));
        })),
        ..Default::default()
    };
    let s = run::learn(cfg, hooks).unwrap();
    let ExitReason::LinkLost(why) = &s.exit else {
        panic!("expected a lost link, got {:?}", s.exit)
    };
    assert!(why.contains("reconnecting is off"), "{why}");
    assert!(s.steps < 300 && s.steps > 50, "stopped at {}", s.steps);
    assert_eq!(*motors_idle.lock().unwrap(), Some((0, 0)));
    // The trace says the motors were commanded off (and that it could not reach the brick).
    let trace = nxt_learn::trace::read_trace(&dir.join("trace.jsonl")).unwrap();
    assert!(trace
        .records
        .iter()
        .any(|r| matches!(r, nxt_learn::trace::Record::Event(e) if e.kind == nxt_learn::trace::TraceEvent::Stop)));
    let cp = common::json(&dir.join("checkpoint.json"));
    let cp_step = cp["step"].as_u64().unwrap();
    assert!(
        s.steps - cp_step <= 10,
        "checkpoint at {cp_step}, stopped at {}",
        s.steps
    );

    // Resume twice from copies of the same checkpoint: both complete identically.
    let copy = tmp.path().join("copy");
    std::fs::create_dir_all(&copy).unwrap();
    for e in std::fs::read_dir(&dir).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), copy.join(e.file_name())).unwrap();
    }
    let mut rcfg = fast_config("wander1", &dir, 300, 4);
    rcfg.steps = None;
    let r1 = run::resume(&dir, rcfg.clone(), Hooks::default()).unwrap();
    assert_eq!(r1.exit, ExitReason::Completed);
    assert_eq!(r1.steps, 300);
    assert_eq!(r1.started_at_step, cp_step);
    let r2 = run::resume(&copy, rcfg.clone(), Hooks::default()).unwrap();
    assert_eq!(r2.steps, 300);
    assert_eq!(
        std::fs::read(dir.join("q.json")).unwrap(),
        std::fs::read(copy.join("q.json")).unwrap()
    );
    let q = common::json(&dir.join("q.json"));
    assert_eq!(q["steps"].as_u64().unwrap(), 300);
    // A finished run does not resume again without more steps.
    assert!(run::resume(&dir, rcfg, Hooks::default()).is_err());
}

#[test]
fn lost_link_is_reopened_and_the_run_goes_on() {
    let (_tmp, dir) = common::run_dir();
    let mut cfg = fast_config("wander1", &dir, 200, 8);
    // Every link opened dies 20 s (80 steps) later (`disconnect@20000/every`): two
    // reconnections in 50 s.
    lose_link(&mut cfg, 20_000, true, 2);
    cfg.reconnect.backoff = Duration::from_millis(200);
    let s = run::learn(cfg, Hooks::default()).unwrap();
    assert_eq!(s.exit, ExitReason::Completed);
    assert_eq!(s.steps, 200);
    assert_eq!(s.reconnects, 2);
    let trace = nxt_learn::trace::read_trace(&dir.join("trace.jsonl")).unwrap();
    let reconnects = trace
        .records
        .iter()
        .filter(|r| matches!(r, nxt_learn::trace::Record::Event(e) if e.kind == nxt_learn::trace::TraceEvent::Reconnect))
        .count();
    assert_eq!(reconnects, 2);
    // Steps are numbered without gaps across the reconnections.
    let steps: Vec<u64> = trace.steps().map(|s| s.step).collect();
    assert_eq!(steps, (0..200).collect::<Vec<_>>());
}

#[test]
fn replaying_a_run_reproduces_its_q_json() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let mut cfg = fast_config("wander2", &a, 200, 9);
    cfg.sim.link_model = nxt_learn::sim::link_model::LinkModelKind::Bluetooth;
    run::learn(cfg, Hooks::default()).unwrap();
    let mut replay = fast_config("wander2", &b, 200, 9);
    replay.port = LinkSelector::Replay {
        file: a.join("trace.jsonl"),
    };
    let s = run::learn(replay, Hooks::default()).unwrap();
    assert_eq!(s.exit, ExitReason::Completed);
    assert_eq!(
        std::fs::read(a.join("q.json")).unwrap(),
        std::fs::read(b.join("q.json")).unwrap()
    );
}

#[test]
fn steps_keep_their_deadlines_and_a_slow_reply_is_one_overrun() {
    let (_tmp, dir) = common::run_dir();
    let mut cfg = fast_config("wander1", &dir, 120, 3);
    cfg.sim.link_model = nxt_learn::sim::link_model::LinkModelKind::Bluetooth;
    // One reply 400 ms late, well inside the 1 s timeout, around step 50.
    cfg.sim.faults = vec!["delay@300:400".parse().unwrap()];
    let s = run::learn(cfg, Hooks::default()).unwrap();
    assert_eq!(s.exit, ExitReason::Completed);
    assert_eq!(s.timing.overruns, 1, "{:?}", s.timing);
    let (rows, _) = nxt_learn::run::outputs::read_steps(&dir.join("steps.csv")).unwrap();
    let late: Vec<_> = rows.iter().filter(|r| r.period_ms > 275.0).collect();
    assert_eq!(late.len(), 1, "one long step");
    // Every other step lasts one period: no burst of short steps to catch up (those would be
    // tens of ms short). The lead's margin is at most 5 ms, so an observation slower than the
    // recent ones closes its step a few ms late now and then; p99 stays within 5 ms.
    let mut devs: Vec<f64> = rows
        .iter()
        .skip(1)
        .filter(|r| r.period_ms <= 275.0)
        .map(|r| (r.period_ms - 250.0).abs())
        .collect();
    devs.sort_by(f64::total_cmp);
    assert!(devs.iter().all(|d| *d < 10.0), "{devs:?}");
    let p99 = devs[(devs.len() * 99 / 100).min(devs.len() - 1)];
    assert!(p99 <= 5.0, "p99 |period - 250| = {p99} ms");
    // The observation under the bluetooth model takes tens of milliseconds.
    assert!(s.timing.observe.p50_ms > 30.0, "{:?}", s.timing);
}

#[test]
fn a_dropped_reply_fires_once_across_reconnections() {
    // Regression: exchange-numbered faults were counted per link opening, so every reopened
    // link dropped its own exchange 30 again and the run timed out at nearly every step.
    let (_tmp, dir) = common::run_dir();
    let mut cfg = fast_config("wander2", &dir, 150, 2);
    cfg.sim.faults = vec![Fault::DropReply { exchange: 30 }];
    let s = run::learn(cfg, Hooks::default()).unwrap();
    assert_eq!(s.exit, ExitReason::Completed);
    assert_eq!(s.steps, 150);
    let trace = nxt_learn::trace::read_trace(&dir.join("trace.jsonl")).unwrap();
    let timeouts = trace
        .exchanges()
        .filter(|e| {
            e.error
                .as_ref()
                .is_some_and(|err| err.kind == nxt_learn::trace::RecordedErrorKind::Timeout)
        })
        .count();
    assert_eq!(timeouts, 1);
}

/// Share of steps whose recorded sonar reading is within `tol_cm` of the true distance at the
/// step's recorded end pose (steps where either side has no echo are left out).
fn sonar_agreement(trace: &Path, world: &str, tol_cm: f64) -> (f64, usize) {
    use nxt_learn::robot::RobotConfig;
    use nxt_learn::sim::world::{Pose, World};
    let robot = RobotConfig::load("robot").unwrap();
    let mut w = World::load(world, robot, 1).unwrap();
    let trace = nxt_learn::trace::read_trace(trace).unwrap();
    let (mut near, mut n) = (0, 0);
    for s in trace.steps() {
        let [x, y, h] = s.pose.unwrap();
        w.set_pose(Pose::new(x, y, h));
        let Some(truth) = w.sonar_true_cm() else {
            continue;
        };
        if s.sonar_cm == 255 || truth > 100.0 {
            continue;
        }
        n += 1;
        if (f64::from(s.sonar_cm) - truth).abs() <= tol_cm {
            near += 1;
        }
    }
    (f64::from(near) / n as f64, n)
}

#[test]
fn the_sonar_reading_is_where_the_step_left_the_robot() {
    // Regression: the sonar's I²C read was begun with the drive command, and the transfer
    // latches the distance, so s′ paired this step's bumpers with last step's distance.
    let (_tmp, dir) = common::run_dir();
    let s = run::learn(fast_config("wander2", &dir, 400, 3), Hooks::default()).unwrap();
    assert_eq!(s.exit, ExitReason::Completed);
    let (share, n) = sonar_agreement(&dir.join("trace.jsonl"), "scenario-b", 4.0);
    assert!(n > 200, "only {n} steps with an echo");
    // The reading has ±3 cm noise and is a few tens of ms older than the end pose.
    assert!(
        share > 0.9,
        "{:.0} % of {n} readings within 4 cm",
        share * 100.0
    );
}
