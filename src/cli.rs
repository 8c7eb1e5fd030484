//! The command line: clap derive structs (doc comments are the help text), logging set-up,
//! dispatch to one `run` per subcommand in [`crate::cmd`], and the single place where an error
//! chain is printed and turned into an exit code.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::cmd;

/// Teach a LEGO Mindstorms NXT robot to wander and avoid obstacles by Q-learning.
///
/// Without a subcommand nxt-learn learns: `nxt-learn --task wander3 --port usb` drives the
/// brick every 250 ms, learns a Q-table and writes a run directory. `--port sim` uses the
/// built-in virtual brick, so you can try everything without a robot:
///
///   nxt-learn --task wander1 --port sim --speed max --steps 2000
///   nxt-learn doctor --port usb            check a real brick and say what to fix
///   nxt-learn report runs/<run>            plots of a finished run
///
/// Exit codes: 0 success; 1 a check failed (doctor found a problem); 2 an error (bad
/// arguments, bad config, link lost, replay diverged).
#[derive(Debug, Parser)]
#[command(
    name = "nxt-learn",
    version,
    args_conflicts_with_subcommands = true,
    verbatim_doc_comment
)]
pub struct Cli {
    /// Options shared by every subcommand.
    #[command(flatten)]
    pub global: Global,
    /// What to do (default: learn).
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Options of the default `learn` command.
    #[command(flatten)]
    pub learn: cmd::learn::Args,
}

/// Options shared by every subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct Global {
    /// More log output (-v info, -vv debug, -vvv trace); RUST_LOG overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Learn on a robot (the default when no subcommand is given).
    Learn(cmd::learn::Args),
    /// Run a learned policy without learning.
    Exploit(cmd::exploit::Args),
    /// Render a run directory's plots to SVG.
    Report(cmd::report::Args),
    /// The thesis's study over (alpha, gamma) cells, in parallel: on an offline model or
    /// (--port sim) on the virtual brick.
    Sweep(cmd::sweep::Args),
    /// Collect random-action transition counts on any link (thesis appendix C.5).
    Collect(cmd::collect::Args),
    /// Build and inspect offline transition models.
    Model(cmd::model::Args),
    /// Re-learn from a recorded trace with other parameters or rewards.
    Relearn(cmd::relearn::Args),
    /// Check a link and a brick: versions, battery, latency; says what to fix.
    Doctor(cmd::doctor::Args),
    /// List the bricks this machine can see.
    List(cmd::list::Args),
    /// Serve the virtual brick on a pseudo-terminal for any NXT client.
    ///
    /// Prints the pty's path (e.g. /dev/pts/3) on stdout, then answers direct and system
    /// commands like a LEGO NXT with firmware 1.31, with Bluetooth framing, until killed.
    /// Example, with nxt-python:
    ///
    ///   nxt-learn virtual-brick --pty --link /tmp/nxt &
    ///   python -c 'import nxt.locator; b = nxt.locator.find(backends=["devfile"], filename="/tmp/nxt"); print(b.get_battery_level())'
    #[command(verbatim_doc_comment)]
    VirtualBrick(cmd::virtual_brick::Args),
    /// Virtual-world tools (render an arena and a trajectory to SVG).
    Sim(cmd::sim::Args),
    /// Measure speed and print tables.
    Bench(cmd::bench::Args),
    /// Serve the live dashboard of a run directory (running or finished) in the browser.
    Dashboard(cmd::dashboard::Args),
}

fn init_logging(verbose: u8) {
    use tracing_subscriber::EnvFilter;
    let default = match verbose {
        0 => "warn",
        1 => "info",
        2 => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // NO_COLOR (no-color.org): any non-empty value turns colour off.
        .with_ansi(
            std::io::IsTerminal::is_terminal(&std::io::stderr())
                && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty()),
        )
        .with_target(false)
        .try_init();
}

/// Parse, dispatch, report. The binary's `main` is just this.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.global.verbose);
    match dispatch(cli) {
        Ok(code) => code,
        Err(err) => {
            if is_broken_pipe(&err) {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {}", error_text(&err));
            ExitCode::from(2)
        }
    }
}

/// The error and its causes, `a: b: c`, leaving out a cause whose text the message already
/// carries (an error type that shows its `{source}` and also returns it from `source()` would
/// otherwise print the OS error twice).
fn error_text(err: &anyhow::Error) -> String {
    nxt_learn::run::error_chain(err.as_ref())
}

fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Run one parsed command line.
pub fn dispatch(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        None => cmd::learn_or_fleet(cli.learn),
        Some(Command::Learn(a)) => cmd::learn_or_fleet(a),
        Some(Command::Exploit(a)) => cmd::exploit::run(a),
        Some(Command::Report(a)) => cmd::report::run(a),
        Some(Command::Sweep(a)) => cmd::sweep::run(a),
        Some(Command::Collect(a)) => cmd::collect::run(a),
        Some(Command::Model(a)) => cmd::model::run(a),
        Some(Command::Relearn(a)) => cmd::relearn::run(a),
        Some(Command::Doctor(a)) => cmd::doctor::run(a),
        Some(Command::List(a)) => cmd::list::run(a),
        Some(Command::VirtualBrick(a)) => cmd::virtual_brick::run(a),
        Some(Command::Sim(a)) => cmd::sim::run(a),
        Some(Command::Bench(a)) => cmd::bench::run(a),
        Some(Command::Dashboard(a)) => cmd::dashboard::run(a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }
}
