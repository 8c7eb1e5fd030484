//! `nxt-learn learn`: learn on a (real or virtual) robot in real time; the default command.

use std::process::ExitCode;

/// Options of `nxt-learn learn`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn learn`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn learn` is not implemented yet")
}
