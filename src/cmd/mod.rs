//! One module per subcommand: its clap `Args` (doc comments are the help text) and a `run`
//! that turns them into library objects and does the work. Setup hints for people live here,
//! not in the library.

/// `println!` that hands back the write error instead of panicking: a closed pipe
/// (`nxt-learn model show … | head -1`) is then a quiet exit ([`crate::cli::main`]).
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*)
    }};
}

/// `print!` that hands back the write error, as [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout(), $($arg)*)
    }};
}

/// Set `flag` on SIGINT, SIGTERM and (Unix) SIGHUP, so a long-running subcommand stops the
/// way it stops for Ctrl-C, cleaning up what it made, when its terminal closes or it is
/// killed politely. The signals that could not be caught are returned.
pub(crate) fn stop_on_signals(
    flag: &std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> Vec<(i32, std::io::Error)> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    #[cfg(unix)]
    let signals = [SIGINT, SIGTERM, signal_hook::consts::SIGHUP];
    #[cfg(not(unix))]
    let signals = [SIGINT, SIGTERM];
    signals
        .into_iter()
        .filter_map(|sig| {
            signal_hook::flag::register(sig, std::sync::Arc::clone(flag))
                .err()
                .map(|e| (sig, e))
        })
        .collect()
}

/// Run `nxt-learn learn`: with one brick, or with a fleet when the flags name several bricks
/// or a fleet directory.
pub fn learn_or_fleet(args: learn::Args) -> anyhow::Result<std::process::ExitCode> {
    if fleet::is_fleet(&args) {
        fleet::run(args)
    } else {
        learn::run(args)
    }
}

pub mod bench;
pub mod collect;
pub mod dashboard;
pub mod doctor;
pub mod exploit;
pub mod fleet;
pub mod fleet_args;
pub mod learn;
pub mod list;
pub mod model;
pub mod ranges;
pub mod relearn;
pub mod report;
pub mod sim;
pub mod sweep;
pub mod virtual_brick;
