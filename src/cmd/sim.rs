//! `nxt-learn sim`: virtual-world tools (render an arena and a trajectory to SVG).

use std::process::ExitCode;

/// Options of `nxt-learn sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn sim`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn sim` is not implemented yet")
}
