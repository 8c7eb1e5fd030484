//! Benchmarks behind `nxt-learn bench` and `scripts/bench`: each returns a [`Table`].
//! Numbers are printed, never asserted: machines here are noisy.

pub mod learning;
pub mod observe;
pub mod realtime;
pub mod replay;
pub mod sim;
pub mod sweep;

use std::fmt;
use std::time::Duration;

/// Re-exported: the benchmarks and `doctor` read percentiles from here.
pub use crate::stats::percentile;

/// One benchmark's result: a title, column names and rows of already formatted cells.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Table {
    /// What was measured, and how (machine, steps, link model).
    pub title: String,
    /// Column names.
    pub headers: Vec<String>,
    /// One row per case.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// An empty table with these columns.
    pub fn new(title: impl Into<String>, headers: &[&str]) -> Self {
        Self {
            title: title.into(),
            headers: headers.iter().map(|h| h.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Append a row.
    pub fn row(&mut self, cells: Vec<String>) {
        self.rows.push(cells);
    }
}

impl fmt::Display for Table {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.headers.len();
        let mut w: Vec<usize> = self.headers.iter().map(|h| h.len()).collect();
        for r in &self.rows {
            for (i, c) in r.iter().enumerate().take(n) {
                w[i] = w[i].max(c.len());
            }
        }
        writeln!(f, "## {}", self.title)?;
        let line = |cells: &[String]| {
            cells
                .iter()
                .enumerate()
                .map(|(i, c)| format!("{c:>width$}", width = w.get(i).copied().unwrap_or(0)))
                .collect::<Vec<_>>()
                .join("  ")
        };
        writeln!(f, "{}", line(&self.headers))?;
        for r in &self.rows {
            writeln!(f, "{}", line(r))?;
        }
        Ok(())
    }
}

/// Format a duration in milliseconds with two decimals.
pub fn ms(d: Duration) -> String {
    format!("{:.2}", d.as_secs_f64() * 1e3)
}
