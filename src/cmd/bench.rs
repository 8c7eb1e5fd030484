//! `nxt-learn bench`: measure speed and memory and print a table (never asserted in tests).

use std::process::ExitCode;

/// Which measurement to run.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Which {
    /// Observation wall time and round trips per link model (batched vs one sensor at a time).
    Observe,
    /// Offline sweep throughput over the 36-cell thesis grid.
    Sweep,
    /// Replay throughput of a long recording.
    Replay,
    /// The real-time loop on the virtual brick under a link model (bluetooth by default).
    Realtime,
    /// Steps per second of wander-1/2/3 on the virtual brick at --speed max, in-process and
    /// through the CLI.
    Sim,
    /// All of the above.
    All,
}

/// Options of `nxt-learn bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to measure.
    #[arg(value_enum, default_value = "all")]
    pub which: Which,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Make the run shorter (for a quick look; numbers are noisier).
    #[arg(long)]
    pub quick: bool,
    /// realtime only: serve the live dashboard during the run with one client that reads its
    /// event stream, or one that connects and never reads.
    #[arg(long, value_enum, default_value = "none", value_name = "CLIENT")]
    pub dashboard_client: crate::bench::realtime::DashboardClient,
    /// realtime only: the virtual brick's link model (none, usb, bluetooth; optionally with an
    /// extra one-way delay, e.g. bluetooth+20ms). The observation plan is the automatic one.
    #[arg(long, default_value = "bluetooth", value_name = "MODEL")]
    pub link_model: crate::sim::link_model::LinkModelKind,
}

/// Run the chosen benchmarks and print their tables.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    use crate::bench;
    let all = matches!(args.which, Which::All);
    let mut tables = Vec::new();
    if all || matches!(args.which, Which::Observe) {
        tables.push(bench::observe::run(args.quick)?);
        tables.push(bench::observe::gap_table(args.quick)?);
    }
    if all || matches!(args.which, Which::Sweep) {
        tables.push(bench::sweep::run(args.quick)?);
    }
    if all || matches!(args.which, Which::Replay) {
        tables.push(bench::replay::run(args.quick)?);
    }
    if all || matches!(args.which, Which::Sim) {
        tables.push(bench::sim::run(args.quick)?);
    }
    if all || matches!(args.which, Which::Realtime) {
        tables.push(bench::realtime::run(
            args.quick,
            args.dashboard_client,
            args.link_model,
        )?);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&tables)?);
    } else {
        for t in &tables {
            println!("{t}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
