//! `nxt-learn report`: render a run directory's SVG plots (see [`crate::report`]).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

/// Options of `nxt-learn report`.
///
/// Writes reward.svg (moving-average reward), policy.svg (greedy policy over time),
/// visits.svg (visit counts per state and action), timing.svg (step period and observation
/// time histogram) and, for runs on the virtual brick, trajectory.svg (the path in the arena).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run directory (made by `nxt-learn learn`).
    #[arg(value_name = "RUN_DIR")]
    pub run_dir: PathBuf,
    /// Where to write the SVGs (default: RUN_DIR/report/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the list of files as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `nxt-learn report`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.run_dir.join("report"));
    let r = crate::report::render(&args.run_dir, &out)
        .with_context(|| format!("cannot report on {}", args.run_dir.display()))?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&r)?)?;
    } else {
        for f in &r.files {
            outln!("{}", f.display())?;
        }
        for s in &r.skipped {
            eprintln!("skipped {s}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
