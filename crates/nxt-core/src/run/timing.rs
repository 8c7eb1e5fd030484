//! A run's timing statistics: the moving average of the reward and the step-timing series
//! (period, observation time, slack, sense-to-act gap) that the summary reports.

use std::collections::VecDeque;
use std::time::Duration;

use serde::Serialize;

use crate::stats::percentile;

/// A moving average over the last `n` values.
#[derive(Debug, Clone)]
pub struct MovingAverage {
    window: VecDeque<f64>,
    n: usize,
    sum: f64,
}

impl MovingAverage {
    /// An empty average over `n` values (at least 1).
    pub fn new(n: usize) -> Self {
        Self {
            window: VecDeque::with_capacity(n.max(1)),
            n: n.max(1),
            sum: 0.0,
        }
    }

    /// Add a value; returns the new average.
    pub fn push(&mut self, x: f64) -> f64 {
        if self.window.len() == self.n {
            if let Some(old) = self.window.pop_front() {
                self.sum -= old;
            }
        }
        self.window.push_back(x);
        self.sum += x;
        self.mean()
    }

    /// The current average (0 when empty). Recomputed from the window so rounding errors of
    /// the running sum never accumulate.
    pub fn mean(&self) -> f64 {
        if self.window.is_empty() {
            0.0
        } else {
            self.window.iter().sum::<f64>() / self.window.len() as f64
        }
    }
}

/// Step-timing statistics of a run.
#[derive(Debug, Clone, Default)]
pub struct Timing {
    periods: Vec<Duration>,
    observes: Vec<Duration>,
    slacks: Vec<Duration>,
    gaps: Vec<Duration>,
    /// Steps whose end came later than their deadline (plus a 10 % tolerance).
    pub overruns: u64,
}

/// Percentiles of one timing series, in milliseconds.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Percentiles {
    /// Median.
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
}

/// The timing part of the summary.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct TimingSummary {
    /// Period between step ends.
    pub period: Percentiles,
    /// Observation time.
    pub observe: Percentiles,
    /// Headroom per step: the period minus the time spent exchanging with the brick (median).
    pub slack_p50_ms: f64,
    /// The smallest slack seen.
    pub slack_min_ms: f64,
    /// Overruns counted.
    pub overruns: u64,
    /// Steps measured.
    pub steps: u64,
    /// Sense-to-act gap: from the earliest sensor read of the observation that chose an
    /// action to that action's drive reaching the brick.
    pub gap: Percentiles,
}

impl Timing {
    /// Record one step.
    pub fn push(&mut self, period: Duration, observe: Duration, slack: Duration, overrun: bool) {
        self.periods.push(period);
        self.observes.push(observe);
        self.slacks.push(slack);
        self.overruns += u64::from(overrun);
    }

    /// Record one step's sense-to-act gap (none before the first timed observation).
    pub fn push_gap(&mut self, gap: Option<Duration>) {
        self.gaps.extend(gap);
    }

    /// The median observation time of the last `n` steps (to schedule the next observation).
    pub fn recent_observe(&self, n: usize) -> Option<Duration> {
        let start = self.observes.len().saturating_sub(n);
        let mut v = self.observes[start..].to_vec();
        v.sort();
        v.get(v.len() / 2).copied()
    }

    /// Percentiles over everything recorded.
    pub fn summary(&self) -> TimingSummary {
        let pct = |v: &[Duration]| {
            let mut s = v.to_vec();
            s.sort();
            let ms = |d: Option<Duration>| d.map_or(0.0, |d| d.as_secs_f64() * 1e3);
            Percentiles {
                p50_ms: ms(percentile(&s, 50.0)),
                p99_ms: ms(percentile(&s, 99.0)),
                max_ms: ms(s.last().copied()),
            }
        };
        let mut slack = self.slacks.clone();
        slack.sort();
        TimingSummary {
            period: pct(&self.periods),
            observe: pct(&self.observes),
            slack_p50_ms: percentile(&slack, 50.0).map_or(0.0, |d| d.as_secs_f64() * 1e3),
            slack_min_ms: slack.first().map_or(0.0, |d| d.as_secs_f64() * 1e3),
            overruns: self.overruns,
            steps: self.periods.len() as u64,
            gap: pct(&self.gaps),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_forgets_old_values() {
        let mut m = MovingAverage::new(3);
        assert_eq!(m.push(1.0), 1.0);
        m.push(2.0);
        assert_eq!(m.push(3.0), 2.0);
        assert_eq!(m.push(6.0), 11.0 / 3.0);
    }

    #[test]
    fn timing_percentiles() {
        let mut t = Timing::default();
        for i in 1..=100u64 {
            let d = Duration::from_millis(i);
            t.push(d, d / 10, Duration::from_millis(100 - i), i > 98);
        }
        let s = t.summary();
        assert_eq!(s.period.p50_ms, 50.0);
        assert_eq!(s.period.p99_ms, 99.0);
        assert_eq!(s.overruns, 2);
        assert_eq!(s.slack_min_ms, 0.0);
        assert_eq!(t.recent_observe(10), Some(Duration::from_micros(9600)));
        t.push_gap(None);
        t.push_gap(Some(Duration::from_millis(40)));
        assert_eq!(t.summary().gap.p50_ms, 40.0, "unknown gaps are left out");
    }
}
