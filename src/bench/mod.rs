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

use unicode_width::UnicodeWidthStr;

/// Re-exported: the benchmarks and `doctor` read percentiles from here.
pub use nxt_learn::stats::percentile;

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

/// Columns right-aligned, two spaces apart, each as wide as its widest cell as a terminal
/// shows it (`µ`, `±`, `≤` are one column, however many bytes); cells past the headers are
/// written unpadded.
impl fmt::Display for Table {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut w: Vec<usize> = self.headers.iter().map(|h| h.width()).collect();
        for r in &self.rows {
            for (slot, c) in w.iter_mut().zip(r) {
                *slot = (*slot).max(c.width());
            }
        }
        writeln!(f, "## {}", self.title)?;
        for cells in std::iter::once(&self.headers).chain(&self.rows) {
            for (i, c) in cells.iter().enumerate() {
                let pad = w.get(i).map_or(0, |w| w.saturating_sub(c.width()));
                let gap = if i == 0 { "" } else { "  " };
                write!(f, "{gap}{:pad$}{c}", "")?;
            }
            writeln!(f)?;
        }
        Ok(())
    }
}

/// Format a duration in milliseconds with two decimals.
pub fn ms(d: Duration) -> String {
    format!("{:.2}", d.as_secs_f64() * 1e3)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(rows: &[&[&str]]) -> Table {
        let mut t = Table::new("case", &["link", "p50 ms", "n"]);
        for r in rows {
            t.row(r.iter().map(|c| c.to_string()).collect());
        }
        t
    }

    #[test]
    fn ascii_tables_are_right_aligned_two_spaces_apart() {
        let t = table(&[&["usb", "1.25", "100"], &["bluetooth", "30.10", "7"]]);
        assert_eq!(
            t.to_string(),
            "## case\n     link  p50 ms    n\n      usb    1.25  100\nbluetooth   30.10    7\n"
        );
        // A row wider than the headers keeps its extra cells, unpadded.
        let t = table(&[&["usb", "1", "2", "extra"]]);
        assert_eq!(
            t.to_string(),
            "## case\nlink  p50 ms  n\n usb       1  2  extra\n"
        );
    }

    #[test]
    fn columns_line_up_by_what_a_terminal_shows() {
        let t = table(&[&["µs ± σ", "≤ 2", "—"], &["ascii!", "12345", "1"]]);
        assert_eq!(
            t.to_string(),
            "## case\n  link  p50 ms  n\nµs ± σ     ≤ 2  —\nascii!   12345  1\n"
        );
    }
}
