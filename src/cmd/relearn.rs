//! `nxt-learn relearn`: feed a recorded run's observations and actions through a fresh agent,
//! possibly with other learning parameters, rewards, state thresholds or arithmetic, and write
//! a new `q.json` (the thesis's precision study, §4.2.2, did this with `history_a` and
//! `history_sp`).
//!
//! The walk over the step records is [`nxt_learn::trace::relearn`]; states and rewards are
//! recomputed by [`nxt_learn::task::Task`] from the recorded sensors and wheel deltas, updates are
//! [`nxt_learn::learn::Agent`]'s, and the output is the run loop's [`QFile`] shape. Actions are the
//! recorded ones: the agent's own exploration is never consulted, so its seed does not matter.
//!
//! Replaying the recorded config (no `--config`) follows the live config changes recorded in
//! the trace at the step they happened and skips learning between `exploit-on` and
//! `exploit-off` events, so relearning a run with its own config gives the run's `q.json`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use nxt_learn::run::outputs::QFile;
use nxt_learn::task::params::{AgentKind, Arithmetic, UpdateRule};
use nxt_learn::task::Task;
// The walk itself is library code (the dashboard and the fleet relearn too); this command
// reads the files, writes `q.json` and reports.
use nxt_learn::trace::relearn::{relearn_with, Relearned};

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
    if nxt_learn::fleet::is_fleet_dir(&args.trace) {
        return run_fleet(&args);
    }
    // A run directory means its whole history, every resumed segment included.
    let trace = nxt_learn::trace::read_run(&args.trace).context("cannot relearn")?;
    let shown = nxt_learn::trace::describe_run(&args.trace);
    args.trace = nxt_learn::trace::resolve_path(&args.trace);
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
    nxt_learn::run::checkpoint::write_atomic(&out, text.as_bytes())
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

/// `nxt-learn relearn --trace FLEET_DIR` ([`nxt_learn::fleet::relearn`]): the recorded config only.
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
    let done = nxt_learn::fleet::relearn::relearn(&args.trace)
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
