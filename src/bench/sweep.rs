//! Benchmark: sweep.

/// Run the sweep benchmark.
pub fn run(_quick: bool) -> anyhow::Result<super::Table> {
    anyhow::bail!("bench sweep is not implemented yet")
}
