//! `nxt-learn model`: build and inspect offline transition models.

use std::process::ExitCode;

/// Options of `nxt-learn model`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn model`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn model` is not implemented yet")
}
