//! `nxt-learn virtual-brick`: serve the virtual brick on a pseudo-terminal.

use std::process::ExitCode;

/// Options of `nxt-learn virtual-brick`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `nxt-learn virtual-brick`.
pub fn run(_args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`nxt-learn virtual-brick` is not implemented yet")
}
