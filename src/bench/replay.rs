//! Benchmark: replay.

/// Run the replay benchmark.
pub fn run(_quick: bool) -> anyhow::Result<super::Table> {
    anyhow::bail!("bench replay is not implemented yet")
}
