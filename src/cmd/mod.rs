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

pub mod bench;
pub mod collect;
pub mod dashboard;
pub mod doctor;
pub mod exploit;
pub mod learn;
pub mod list;
pub mod model;
pub mod ranges;
pub mod relearn;
pub mod report;
pub mod sim;
pub mod sweep;
pub mod virtual_brick;
