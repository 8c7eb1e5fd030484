//! `nxt-learn sweep`: the offline simulation study over (alpha, gamma) cells.

use std::process::ExitCode;

/// Options of `nxt-learn sweep`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn sweep`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn sweep` is not implemented yet")
}
