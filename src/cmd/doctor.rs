//! `nxt-learn doctor`: connect to a brick and report what works and what to fix.

use std::process::ExitCode;

/// Options of `nxt-learn doctor`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn doctor`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn doctor` is not implemented yet")
}
