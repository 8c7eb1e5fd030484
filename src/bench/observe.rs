//! Benchmark: observe.

/// Run the observe benchmark.
pub fn run(_quick: bool) -> anyhow::Result<super::Table> {
    anyhow::bail!("bench observe is not implemented yet")
}
