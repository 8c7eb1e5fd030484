//! `nxt-learn dashboard RUN_DIR [ADDR]`: serve the live dashboard of a run directory, running
//! or finished, by following its trace files (see [`nxt_learn::dashboard`]); of a fleet directory,
//! the page of the whole fleet ([`nxt_learn::dashboard::fleet`]). The controls need the
//! run itself: start it with `--dashboard` for those.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use nxt_learn::dashboard::{self, Dashboard, TableSource};

/// Options of `nxt-learn dashboard`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Prints `dashboard: http://ADDR/?token=TOKEN` on stderr and serves until stopped (Ctrl-C).
Any address other than loopback lets everyone on that network watch the run.

Examples:
  nxt-learn dashboard runs/20261213T061100Z-wander1/
  nxt-learn dashboard runs/20261213T061100Z-wander1/ 127.0.0.1:8080"
)]
pub struct Args {
    /// The run directory to show (it may still be running, or not exist yet), or a fleet
    /// directory (one page for all its bricks).
    #[arg(value_name = "RUN_DIR")]
    pub run_dir: PathBuf,
    /// Where to listen (default: loopback, a free port).
    #[arg(value_name = "ADDR", default_value = dashboard::DEFAULT_ADDR)]
    pub addr: SocketAddr,
}

/// The table source for a run directory: an `exploit` run (`RUN/exploit-…/`) shows the
/// policy it follows, from the parent's `q.json`; a learning run's table is rebuilt.
pub fn table_source(run_dir: &std::path::Path) -> TableSource {
    let is_exploit = run_dir
        .file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with("exploit-"));
    let parent_q = run_dir
        .parent()
        .map(|p| nxt_learn::run::outputs::RunFiles(p).q());
    match parent_q.filter(|_| is_exploit) {
        Some(q) => match std::fs::read(&q)
            .ok()
            .and_then(|b| serde_json::from_slice::<nxt_learn::run::outputs::QFile>(&b).ok())
        {
            Some(qf) => TableSource::Fixed(Box::new(qf)),
            None => {
                tracing::warn!(
                    "{} is not readable: the table is rebuilt from the steps instead",
                    q.display()
                );
                TableSource::Relearn
            }
        },
        None => TableSource::Relearn,
    }
}

/// Run `nxt-learn dashboard`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let dir = &args.run_dir;
    if nxt_learn::fleet::is_fleet_dir(dir) {
        let d = Dashboard::fleet(dashboard::fleet::FleetPageOptions {
            dir: dir.clone(),
            addr: args.addr,
        })
        .with_context(|| format!("cannot serve the dashboard of fleet {}", dir.display()))?;
        eprintln!("dashboard: {}", d.url());
        d.wait();
        return Ok(ExitCode::SUCCESS);
    }
    if dir.exists() && !dir.is_dir() {
        anyhow::bail!(
            "{} is a file, not a run directory: give the directory the run writes (the one holding trace.jsonl)",
            dir.display()
        );
    }
    if !dir.exists() {
        // A typo looks the same as a run about to start: say which one is waited for.
        eprintln!(
            "waiting for {} to appear (a run started with --run-dir {0} makes it; check the path if no run is starting)",
            dir.display()
        );
    } else if nxt_learn::trace::segment_files(dir).is_empty() {
        eprintln!(
            "waiting for {} to appear",
            dir.join(nxt_learn::trace::FILE_NAME).display()
        );
    }
    let d = Dashboard::start(dashboard::Options {
        table: table_source(&args.run_dir),
        run_dir: args.run_dir.clone(),
        addr: args.addr,
        controls: None,
    })
    .with_context(|| format!("cannot serve the dashboard of {}", args.run_dir.display()))?;
    eprintln!("dashboard: {}", d.url());
    d.wait();
    Ok(ExitCode::SUCCESS)
}
