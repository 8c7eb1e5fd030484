//! Benchmark: realtime.

/// Run the realtime benchmark.
pub fn run(_quick: bool) -> anyhow::Result<super::Table> {
    anyhow::bail!("bench realtime is not implemented yet")
}
