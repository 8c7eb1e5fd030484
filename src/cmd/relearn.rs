//! `nxt-learn relearn`: feed a recorded sensor trace through the agent with other parameters.

use std::process::ExitCode;

/// Options of `nxt-learn relearn`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn relearn`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn relearn` is not implemented yet")
}
