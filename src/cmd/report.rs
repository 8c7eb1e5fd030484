//! `nxt-learn report`: render a run directory's SVG plots (see [`nxt_learn::report`]).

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
    /// The run directory (made by `nxt-learn learn`), or a fleet directory: every brick's.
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
    if nxt_learn::fleet::is_fleet_dir(&args.run_dir) {
        return fleet(&args);
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.run_dir.join("report"));
    let r = nxt_learn::report::render(&args.run_dir, &out)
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

/// A fleet directory: every brick's plots, in `BRICK/report/` (or `OUT/BRICK/`). A brick
/// whose run cannot be reported on (it never took a step) is named and skipped.
fn fleet(args: &Args) -> anyhow::Result<ExitCode> {
    let file = nxt_learn::fleet::FleetFile::read(&args.run_dir)?;
    let mut all = Vec::new();
    for b in &file.bricks {
        let dir = args.run_dir.join(&b.name);
        let out = match &args.out {
            Some(o) => o.join(&b.name),
            None => dir.join("report"),
        };
        match nxt_learn::report::render(&dir, &out) {
            Ok(r) => all.push((b.name.clone(), r)),
            Err(e) => eprintln!("skipped brick {}: {e:#}", b.name),
        }
    }
    if all.is_empty() {
        anyhow::bail!(
            "no brick of {} could be reported on",
            args.run_dir.display()
        );
    }
    if args.json {
        let v: serde_json::Map<String, serde_json::Value> = all
            .iter()
            .map(|(n, r)| Ok((n.clone(), serde_json::to_value(r)?)))
            .collect::<Result<_, serde_json::Error>>()?;
        outln!("{}", serde_json::to_string_pretty(&v)?)?;
    } else {
        for (name, r) in &all {
            for f in &r.files {
                outln!("{}", f.display())?;
            }
            for s in &r.skipped {
                eprintln!("{name}: skipped {s}");
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
