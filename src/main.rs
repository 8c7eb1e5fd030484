//! The `nxt-learn` binary: parse the command line, run it, print any error chain once.
//!
//! Exit codes: 0 success, 1 the command ran but its check failed (e.g. `doctor` found a
//! problem, a replay diverged), 2 an error (bad arguments, bad config, link failure).

fn main() -> std::process::ExitCode {
    nxt_learn::cli::main()
}
