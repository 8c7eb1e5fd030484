//! `nxt-learn collect`: the random-action data collector (thesis appendix C.5).

use std::process::ExitCode;

/// Options of `nxt-learn collect`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn collect`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn collect` is not implemented yet")
}
