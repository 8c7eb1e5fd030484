//! The `nxt-learn` binary: parse the command line, run it, print any error chain once.
//!
//! Exit codes: 0 success, 1 a check failed (`doctor` found a problem), 2 an error (bad
//! arguments, bad config, link lost, replay diverged).

mod bench;
mod cli;
mod cmd;

fn main() -> std::process::ExitCode {
    cli::main()
}
