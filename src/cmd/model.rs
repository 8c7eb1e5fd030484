//! `nxt-learn model`: build and inspect offline transition models.
//!
//! `from-trace` counts the transitions (s, a, s′) of a recorded run into the shipped counts
//! JSON shape ([`nxt_learn::model::TransitionCounts`], like `configs/models/wander1-counts.json`),
//! which `sweep`/offline learning can then sample from. `show` prints a counts file with its
//! probabilities. Counting and the file format belong to [`nxt_learn::model`]; this module only
//! walks the trace ([`transitions`]).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use nxt_learn::configs::ConfigSource;
use nxt_learn::model::{transitions_of, TransitionCounts};
use nxt_learn::task::Task;
use nxt_learn::trace::Trace;

/// Options of `nxt-learn model`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to do.
    #[command(subcommand)]
    pub command: ModelCommand,
}

/// The `model` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum ModelCommand {
    /// Count the transitions (s, a, s') of a recorded run into a counts JSON file.
    ///
    /// s and a come from one step record, s' from the next one's state (pairs across a pause
    /// or a reconnection are skipped: the robot was re-observed in between). State and action
    /// names come from the config recorded in the trace.
    FromTrace(FromTraceArgs),
    /// Print a counts file (name such as wander1-counts, or a path) with P(s' | s, a).
    Show(ShowArgs),
}

/// Options of `nxt-learn model from-trace`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Example:\n  nxt-learn model from-trace runs/20261213T061100Z-wander1/ --out my-counts.json\n  nxt-learn model show my-counts.json"
)]
pub struct FromTraceArgs {
    /// The recording: a trace.jsonl, or the run directory holding one.
    #[arg(value_name = "FILE")]
    pub trace: PathBuf,
    /// Where to write the counts (default: counts.json next to the trace).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Print a JSON summary on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Options of `nxt-learn model show`.
#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    /// A counts file name (wander1-counts) or path.
    #[arg(value_name = "COUNTS")]
    pub counts: String,
    /// Print the counts as JSON (the file format) instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Run `nxt-learn model`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        ModelCommand::FromTrace(a) => from_trace(a),
        ModelCommand::Show(a) => show(a),
    }
}

fn from_trace(mut args: FromTraceArgs) -> anyhow::Result<ExitCode> {
    // A run directory means its whole history, every resumed segment included.
    let trace = nxt_learn::trace::read_run(&args.trace).context("cannot build a model")?;
    let shown = nxt_learn::trace::describe_run(&args.trace);
    args.trace = nxt_learn::trace::resolve_path(&args.trace);
    let src = ConfigSource {
        origin: format!("{} (header)", args.trace.display()),
        path: None,
        text: trace.header.config.clone(),
    };
    let task = Task::from_source(&src).context("the config recorded in the trace does not load")?;
    let (states, actions) = (task.state_names(), task.action_names());
    let pairs = transitions_of(&trace, &task);
    let (mut counts, skipped) =
        TransitionCounts::from_transitions(states, actions, pairs.iter().copied());
    if skipped > 0 {
        tracing::warn!(
            "{skipped} transitions had a state or action outside task {} and were left out",
            task.name()
        );
    }
    counts.source = source_text(&args.trace, &trace, pairs.len() - skipped);
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.trace));
    counts
        .write_json(&out)
        .with_context(|| format!("cannot save the model from {}", args.trace.display()))?;
    if args.json {
        let summary = serde_json::json!({
            "trace": args.trace,
            "out": out,
            "task": task.name(),
            "transitions": counts.total(),
            "skipped": skipped,
        });
        outln!("{summary}")?;
    } else {
        outln!(
            "counted {} transitions of {} ({}) -> {}",
            counts.total(),
            shown,
            task.name(),
            out.display()
        )?;
        if skipped > 0 {
            outln!("{skipped} transitions left out (state or action outside the task)")?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn source_text(path: &Path, trace: &Trace, n: usize) -> String {
    format!(
        "nxt-learn {} model from-trace {}: {n} transitions of task {} recorded on {} (seed {})",
        nxt_learn::VERSION,
        path.display(),
        trace.header.task,
        trace.header.link,
        trace.header.seed
    )
}

fn default_out(trace: &Path) -> PathBuf {
    trace.with_file_name("counts.json")
}

fn show(args: ShowArgs) -> anyhow::Result<ExitCode> {
    let c = TransitionCounts::load(&args.counts)
        .with_context(|| format!("cannot show counts {:?}", args.counts))?;
    if args.json {
        out!("{}", c.to_json())?;
        return Ok(ExitCode::SUCCESS);
    }
    if !c.source.is_empty() {
        outln!("{}", c.source)?;
    }
    outln!(
        "{} transitions, {} states, {} actions",
        c.total(),
        c.n_states(),
        c.n_actions()
    )?;
    let p = c.probabilities();
    for (s, block) in c.counts.iter().enumerate() {
        outln!("\nfrom {:?}:", c.states[s])?;
        for (a, row) in block.iter().enumerate() {
            let cells: Vec<String> = row
                .iter()
                .zip(&p[s][a])
                .map(|(n, pr)| format!("{n:>5} ({pr:.2})"))
                .collect();
            // Action names come from the task file: pad by the columns they take on screen.
            let name = &c.actions[a];
            let pad = 14usize.saturating_sub(unicode_width::UnicodeWidthStr::width(name.as_str()));
            outln!("  {name}{:pad$} {}", "", cells.join(" "))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
