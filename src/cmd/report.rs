//! `nxt-learn report`: render a run directory's SVG plots.

use std::process::ExitCode;

/// Options of `nxt-learn report`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn report`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn report` is not implemented yet")
}
