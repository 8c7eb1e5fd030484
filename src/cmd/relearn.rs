//! `nxt-learn relearn`: feed a recorded run's observations and actions through a fresh agent,
//! possibly with other learning parameters, rewards, state thresholds or arithmetic, and write
//! a new `q.json` (the thesis's precision study, §4.2.2, did this with `history_a` and
//! `history_sp`).
//!
//! The walk over the step records is [`crate::trace::relearn`]; states and rewards are
//! recomputed by [`crate::task::Task`] from the recorded sensors and wheel deltas, updates are
//! [`crate::learn::Agent`]'s, and the output is the run loop's [`QFile`] shape. Actions are the
//! recorded ones: the agent's own exploration is never consulted, so its seed does not matter.
//!
//! Replaying the recorded config (no `--config`) follows the live config changes recorded in
//! the trace at the step they happened and skips learning between `exploit-on` and
//! `exploit-off` events, so relearning a run with its own config gives the run's `q.json`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use crate::run::outputs::QFile;
use crate::task::params::{AgentKind, Arithmetic, UpdateRule};
use crate::task::Task;
// The walk itself is library code (the dashboard and the fleet relearn too); this command
// reads the files, writes `q.json` and reports.
pub use crate::trace::relearn::{relearn, relearn_with, RelearnError, Relearned};

/// Options of `nxt-learn relearn`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "The recorded actions are replayed through a fresh agent; states and rewards are recomputed \
from the recorded sensors and wheel deltas. With the recorded config the result is the run's own q.json.

Examples:
  nxt-learn relearn --trace runs/20261213T061100Z-wander1/
  nxt-learn relearn --trace runs/20261213T061100Z-wander1/ --arithmetic fixed:100 --out q.fp100.json
  nxt-learn relearn --trace trace.jsonl --config my-rewards.toml --json"
)]
pub struct Args {
    /// The recording to learn from: a trace.jsonl, the run directory holding one, or a fleet
    /// directory (every brick, or its shared agent once).
    #[arg(long, value_name = "FILE")]
    pub trace: PathBuf,
    /// Learn with this task config (name or path) instead of the one recorded in the trace;
    /// it must have the same states (names, sonar thresholds, map) and actions (names, wheel
    /// powers), or it is refused with the difference. Its rewards are recomputed from the
    /// recorded sensors. Live config changes recorded in the trace are then ignored.
    #[arg(long, value_name = "CONFIG")]
    pub config: Option<String>,
    /// Number representation of Q: f64, or fixed:FP for the brick's fixed point scaled by FP
    /// (fixed:10000 on the robot). Default: the config's.
    #[arg(long, value_name = "ARITH")]
    pub arithmetic: Option<Arithmetic>,
    /// The learner: thesis (Q-learning as the thesis ran it) or model-based. Default: the one
    /// the run was learned by.
    #[arg(long, value_name = "AGENT")]
    pub agent: Option<AgentKind>,
    /// Where to write the new q.json (default: q.relearn.json next to the trace).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Print a JSON summary on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The run loop's `q.json` for a relearned agent.
pub fn q_file(r: &Relearned, seed: u64) -> QFile {
    QFile::new(&r.task, &r.agent, seed)
}

fn default_out(trace: &Path) -> PathBuf {
    trace.with_file_name("q.relearn.json")
}

/// Run `nxt-learn relearn`.
pub fn run(mut args: Args) -> anyhow::Result<ExitCode> {
    if crate::fleet::is_fleet_dir(&args.trace) {
        return run_fleet(&args);
    }
    // A run directory means its whole history, every resumed segment included.
    let trace = crate::trace::read_run(&args.trace).context("cannot relearn")?;
    let shown = crate::trace::describe_run(&args.trace);
    args.trace = crate::trace::resolve_path(&args.trace);
    if let Some(first) = trace.steps().next().filter(|s| s.step > 0) {
        tracing::warn!(
            "{} starts at step {} (a resumed run): relearning starts from an empty table, the run did not",
            args.trace.display(),
            first.step
        );
    }
    let config = args
        .config
        .as_deref()
        .map(|c| Task::load(c).with_context(|| format!("cannot load config {c:?}")))
        .transpose()?;
    let origin = args
        .config
        .clone()
        .unwrap_or_else(|| "the recorded config".to_string());
    let result = relearn_with(&trace, config, args.arithmetic, args.agent)
        .with_context(|| format!("cannot relearn from {}", args.trace.display()))?;
    if result.agent.params().rule == UpdateRule::Sarsa {
        tracing::warn!(
            "sarsa: relearn completes each update with the greedy next action, not the recorded one (the agent takes no a' from outside), so the table differs from the run's"
        );
    }
    let q = q_file(&result, trace.header.seed);
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.trace));
    let mut text = serde_json::to_string_pretty(&q).context("cannot encode q.json")?;
    text.push('\n');
    crate::run::checkpoint::write_atomic(&out, text.as_bytes())
        .with_context(|| format!("cannot write {}", out.display()))?;
    if args.json {
        let summary = serde_json::json!({
            "trace": args.trace,
            "out": out,
            "config": origin,
            "arithmetic": q.params.get("arithmetic"),
            "steps": result.steps,
            "updates": q.steps,
            "config_changes": result.config_changes,
            "not_learned_unknown_start": result.unknown_start,
            "policy": q.policy,
            "optimal": q.optimal,
            "step_learned": q.step_learned,
            "overflows": q.overflows,
        });
        outln!("{summary}")?;
    } else {
        let policy: Vec<&str> = q
            .policy
            .iter()
            .map(|a| result.task.action_name(*a))
            .collect();
        outln!(
            "relearned {} steps ({} updates) of {} with {origin} -> {}",
            result.steps,
            q.steps,
            shown,
            out.display()
        )?;
        outln!("policy: {}", policy.join(", "))?;
        match (q.optimal, q.step_learned) {
            (Some(true), Some(s)) => outln!("optimal: yes, learned at step {s}")?,
            (Some(true), None) => outln!("optimal: yes")?,
            (Some(false), _) => outln!("optimal: no")?,
            (None, _) => {}
        }
        if q.overflows > 0 {
            outln!("fixed-point overflows: {}", q.overflows)?;
        }
        if result.unknown_start > 0 {
            outln!(
                "{} steps not learned: their start state was observed outside the recorded steps (first step, after a pause or reconnection) and cannot be recomputed under {origin}",
                result.unknown_start
            )?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `nxt-learn relearn --trace FLEET_DIR` ([`crate::fleet::relearn`]): the recorded config only.
fn run_fleet(args: &Args) -> anyhow::Result<ExitCode> {
    if args.config.is_some()
        || args.arithmetic.is_some()
        || args.agent.is_some()
        || args.out.is_some()
    {
        anyhow::bail!(
            "{} is a fleet: it relearns with the recorded config into each q.relearn.json; for --config, --arithmetic, --agent or --out relearn one brick (--trace {0}/BRICK)",
            args.trace.display()
        );
    }
    let done = crate::fleet::relearn::relearn(&args.trace)
        .with_context(|| format!("cannot relearn fleet {}", args.trace.display()))?;
    if args.json {
        let v: Vec<serde_json::Value> = done
            .iter()
            .map(|r| {
                serde_json::json!({
                    "name": r.name,
                    "out": r.out,
                    "compared": r.compared,
                    "same": r.same,
                    "updates": r.q.steps,
                    "policy": r.q.policy,
                    "optimal": r.q.optimal,
                })
            })
            .collect();
        outln!("{}", serde_json::Value::Array(v))?;
    } else {
        for r in &done {
            outln!(
                "{}: relearned {} updates -> {} ({} {})",
                r.name,
                r.q.steps,
                r.out.display(),
                if r.same {
                    "the same bytes as"
                } else {
                    "differs from"
                },
                r.compared.display()
            )?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::configs::ConfigSource;
    use crate::learn::Agent;
    use crate::link::LinkKind;
    use crate::trace::{read_trace, StepRecord, Trace, TraceHeader, TraceWriter};

    fn step(n: u64, left: bool, dl: i32, action: usize) -> StepRecord {
        StepRecord {
            left_bumper: left,
            left_delta: dl,
            right_delta: dl,
            action,
            ..StepRecord::sample(n)
        }
    }

    fn wander1() -> Task {
        Task::load("wander1").unwrap()
    }

    /// A trace of wander1 with its own config and seed 4.
    fn writer(path: &Path) -> TraceWriter {
        let h = TraceHeader::new("wander1", wander1().source_text(), "sim", LinkKind::Sim, 4);
        TraceWriter::create(path, &h).unwrap()
    }

    fn write(dir: &Path, steps: &[StepRecord], exploit_at: Option<u64>) -> Trace {
        let p = dir.join("trace.jsonl");
        let w = writer(&p);
        for s in steps {
            if exploit_at == Some(s.step) {
                w.event(s.step, crate::trace::TraceEvent::ExploitOn, "")
                    .unwrap();
            }
            w.step(s).unwrap();
        }
        drop(w);
        read_trace(&p).unwrap()
    }

    #[test]
    fn follows_recorded_actions_with_recomputed_states_and_rewards() {
        let dir = tempfile::tempdir().unwrap();
        let steps: Vec<StepRecord> = (0..40)
            .map(|n| {
                step(
                    n,
                    n % 5 == 4,
                    if n % 3 == 0 { 0 } else { 200 },
                    (n % 4) as usize,
                )
            })
            .collect();
        let trace = write(dir.path(), &steps, None);
        let got = relearn(&trace, None, None).unwrap();

        let task = wander1();
        let mut want = Agent::new(task.n_states(), task.n_actions(), task.learning(), 4);
        want.set_optimal(task.optimal().cloned());
        let mut s = 0;
        for r in &steps {
            let sens = r.sensors();
            let next = task.state(&sens, r.action);
            want.learn(
                s,
                r.action,
                task.reward(&sens, r.left_delta, r.right_delta),
                next,
            );
            s = next;
        }
        want.flush();
        assert_eq!(got.steps, 40);
        assert_eq!(got.agent.q(), want.q());
        assert_eq!(got.agent.visits(), want.visits());
    }

    #[test]
    fn exploit_steps_are_not_learned_and_bad_actions_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let steps: Vec<StepRecord> = (0..10).map(|n| step(n, false, 200, 3)).collect();
        let trace = write(dir.path(), &steps, Some(6));
        let got = relearn(&trace, None, None).unwrap();
        assert_eq!(got.steps, 10);
        assert_eq!(got.agent.steps(), 6);

        let bad: Vec<StepRecord> = vec![step(0, false, 0, 9)];
        let trace = write(dir.path(), &bad, None);
        let e = relearn(&trace, None, None).unwrap_err().to_string();
        assert!(e.contains("step 0: the recording took action 9"), "{e}");
    }

    #[test]
    fn another_config_skips_steps_whose_start_state_is_unknown() {
        let dir = tempfile::tempdir().unwrap();
        let steps: Vec<StepRecord> = (0..10).map(|n| step(n, false, 200, 3)).collect();
        let trace = write(dir.path(), &steps, None);
        let got = relearn(&trace, Some(wander1()), None).unwrap();
        assert_eq!(got.unknown_start, 1);
        assert_eq!(got.agent.steps(), 9);
        let same = relearn(&trace, None, None).unwrap();
        assert_eq!(same.unknown_start, 0);
        assert_eq!(same.agent.steps(), 10);
    }

    #[test]
    fn recorded_config_changes_apply_from_their_step() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("trace.jsonl");
        let t = wander1();
        let w = writer(&p);
        let faster = t.source_text().replacen("alpha = 0.02", "alpha = 0.5", 1);
        assert_ne!(
            faster,
            t.source_text(),
            "wander1.toml changed: update this test"
        );
        for n in 0..6 {
            if n == 3 {
                w.config_change(3, 2, &["learning.alpha 0.02 → 0.5".into()], &faster)
                    .unwrap();
            }
            w.step(&step(n, false, 200, 3)).unwrap();
        }
        drop(w);
        let trace = read_trace(&p).unwrap();
        let got = relearn(&trace, None, None).unwrap();
        assert_eq!(got.config_changes, 1);
        assert_eq!(
            got.agent.params(),
            Task::from_source(&ConfigSource {
                origin: "x".into(),
                path: None,
                text: faster,
            })
            .unwrap()
            .learning()
        );
        let mut want = Agent::new(t.n_states(), t.n_actions(), t.learning(), 4);
        for n in 0..6 {
            if n == 3 {
                want.set_params(got.agent.params());
            }
            let sens = step(n, false, 200, 3).sensors();
            let next = t.state(&sens, 3);
            want.learn(next, 3, t.reward(&sens, 200, 200), next);
        }
        assert_eq!(got.agent.q(), want.q(), "alpha 0.5 applies from step 3 on");
        // With an explicit config the recorded change is ignored.
        let fixed = relearn(&trace, Some(wander1()), None).unwrap();
        assert_eq!(fixed.config_changes, 0);
        assert_eq!(fixed.agent.params(), wander1().learning());
    }

    #[test]
    fn fixed_point_arithmetic_can_be_chosen() {
        let dir = tempfile::tempdir().unwrap();
        let steps: Vec<StepRecord> = (0..20).map(|n| step(n, false, 200, 3)).collect();
        let trace = write(dir.path(), &steps, None);
        let got = relearn(&trace, None, Some(Arithmetic::Fixed { fp: 10_000 })).unwrap();
        assert!(got.agent.q_fixed().is_some());
        let q = q_file(&got, 4);
        assert_eq!(q.steps, 20);
        assert_eq!(q.policy.len(), wander1().n_states());
    }

    /// A config with other actions or states is refused, naming the
    /// difference; one differing only in rewards is accepted.
    #[test]
    fn another_config_must_have_the_recorded_states_and_actions() {
        let dir = tempfile::tempdir().unwrap();
        let steps: Vec<StepRecord> = (0..10).map(|n| step(n, false, 200, 3)).collect();
        let trace = write(dir.path(), &steps, None);
        let e = relearn(&trace, Some(Task::load("wander3").unwrap()), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("states differ: 4 (no contact"), "{e}");
        assert!(e.contains("vs 16"), "{e}");
        let w1 = wander1().source_text().to_string();
        let faster_turns = w1.replacen("left = -80", "left = -60", 1);
        let other = |text: &str| {
            Task::from_source(&ConfigSource {
                origin: "other.toml".into(),
                path: None,
                text: text.to_string(),
            })
            .unwrap()
        };
        let e = relearn(&trace, Some(other(&faster_turns)), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("actions differ"), "{e}");
        assert!(e.contains("left turn (-60, 80)"), "{e}");
        let rewards = w1.replacen("forward = 1.0", "forward = 2.0", 1);
        assert!(relearn(&trace, Some(other(&rewards)), None).is_ok());
    }

    /// A duplicated step record is refused, not learned twice.
    #[test]
    fn a_duplicated_step_record_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut steps: Vec<StepRecord> = (0..10).map(|n| step(n, false, 200, 3)).collect();
        steps.insert(5, step(4, false, 200, 3));
        let trace = write(dir.path(), &steps, None);
        let e = relearn(&trace, None, None).unwrap_err().to_string();
        assert!(e.contains("step 4 recorded after step 4"), "{e}");
    }

    /// A resumed run starts learning (exploit-only is off after a resume), so the steps of
    /// a segment that follows one ended in exploit-only are learned. Relearn used to carry
    /// the exploit flag over the join and left them out, unlike the run.
    #[test]
    fn a_resumed_segment_learns_after_an_exploit_only_end() {
        let dir = tempfile::tempdir().unwrap();
        let first: Vec<StepRecord> = (0..10).map(|n| step(n, false, 200, 3)).collect();
        write(dir.path(), &first, Some(6));
        let w = writer(&dir.path().join("trace.resume-10.jsonl"));
        for n in 10..20 {
            w.step(&step(n, false, 200, 3)).unwrap();
        }
        drop(w);
        let trace = crate::trace::read_run(dir.path()).unwrap();
        let got = relearn(&trace, None, None).unwrap();
        assert_eq!(got.steps, 20);
        assert_eq!(got.agent.steps(), 6 + 10);
    }

    /// The end of a pause is no segment join: a step recorded again after it is refused as
    /// any repeated step is.
    #[test]
    fn a_step_repeated_after_a_pause_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("trace.jsonl");
        let w = writer(&p);
        for n in 0..5 {
            w.step(&step(n, false, 200, 3)).unwrap();
        }
        w.event(5, crate::trace::TraceEvent::Pause, "").unwrap();
        w.event(5, crate::trace::TraceEvent::Resume, "").unwrap();
        w.step(&step(4, false, 200, 3)).unwrap();
        drop(w);
        let e = relearn(&read_trace(&p).unwrap(), None, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("step 4 recorded after step 4"), "{e}");
    }

    /// A recorded live change that alters the layout is refused.
    #[test]
    fn a_recorded_layout_change_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("trace.jsonl");
        let w = writer(&p);
        let w3 = Task::load("wander3").unwrap().source_text().to_string();
        for n in 0..6 {
            if n == 3 {
                w.config_change(3, 2, &["states".into()], &w3).unwrap();
            }
            w.step(&step(n, false, 200, 3)).unwrap();
        }
        drop(w);
        let trace = read_trace(&p).unwrap();
        let e = relearn(&trace, None, None).unwrap_err().to_string();
        assert!(e.contains("config v2 at step 3"), "{e}");
        assert!(e.contains("alters the layout"), "{e}");
    }
}
