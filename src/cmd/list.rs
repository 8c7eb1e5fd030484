//! `nxt-learn list`: list the bricks this machine can see.

use std::process::ExitCode;

/// Options of `nxt-learn list`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn list`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn list` is not implemented yet")
}
