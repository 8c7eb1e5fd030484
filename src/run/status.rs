//! What a person (or a script) sees while a run goes: a one-line status redrawn in place on a
//! terminal (stderr), one JSON object per step (or every k steps) on stdout with `--json`, or
//! nothing with `--quiet`. Also the step-timing statistics (period, observation time, slack,
//! overruns) the summary and the benchmark report. Key types: [`StatusOutput`], [`Timing`].

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use serde::Serialize;

pub(crate) use nxt_core::run::timing::{MovingAverage, TimingSummary};

/// Where live status goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatusMode {
    /// Nothing.
    Quiet,
    /// The in-place line on stderr (only when stderr is a terminal; otherwise nothing).
    Line,
    /// One JSON object per `every` steps on stdout, plus the final summary object.
    Json {
        /// Emit every k-th step (1 = every step).
        every: u64,
    },
}

/// One step as shown in the live status.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct StepStatus {
    /// Step index.
    pub step: u64,
    /// Total steps of the run.
    pub total: u64,
    /// State before the action.
    pub state: usize,
    /// Action taken.
    pub action: usize,
    /// Reward received.
    pub reward: f64,
    /// Moving-average reward (last 100 steps).
    pub avg_reward: f64,
    /// The greedy policy, 1-based as in the thesis ("4 2 3 4").
    pub policy: String,
    /// This step's period, ms.
    pub period_ms: f64,
    /// This step's observation time, ms.
    pub observe_ms: f64,
    /// This step's sense-to-act gap, ms (see [`crate::run::StepReport::gap`]).
    pub gap_ms: Option<f64>,
    /// Overruns so far.
    pub overruns: u64,
    /// "learn", "exploit" or "paused".
    pub mode: &'static str,
    /// Config version in force.
    pub config_version: u32,
    /// The last battery reading, mV.
    pub battery_mv: Option<u16>,
    /// That reading is under the low-battery threshold.
    pub battery_low: bool,
}

/// Format a policy 1-based, space-separated, like the thesis's datalogs.
pub(crate) fn policy_string(policy: &[usize]) -> String {
    use std::fmt::Write as _;
    let mut s = String::with_capacity(policy.len() * 2);
    for (i, a) in policy.iter().enumerate() {
        let sep = if i == 0 { "" } else { " " };
        // Writing to a String cannot fail.
        let _ = write!(s, "{sep}{}", a + 1);
    }
    s
}

impl StepStatus {
    /// The human status line (no newline).
    pub(crate) fn line(&self) -> String {
        format!(
            "step {}/{} [{}] s{} a{} r{:+.2} avg{:+.3} policy [{}] {:.0}ms obs {:.1}ms gap {} overruns {} cfg v{}",
            self.step + 1,
            self.total,
            self.mode,
            self.state + 1,
            self.action + 1,
            self.reward,
            self.avg_reward,
            self.policy,
            self.period_ms,
            self.observe_ms,
            self.gap_ms.map_or("-".to_string(), |g| format!("{g:.0}ms")),
            self.overruns,
            self.config_version,
        ) + &self.battery()
    }

    /// " bat 8.39V", with " LOW" under the low-battery threshold; nothing before a reading.
    fn battery(&self) -> String {
        match self.battery_mv {
            Some(mv) => format!(
                " bat {:.2}V{}",
                f64::from(mv) / 1000.0,
                if self.battery_low { " LOW" } else { "" }
            ),
            None => String::new(),
        }
    }
}

/// Writes the live status in the chosen mode.
#[derive(Debug)]
pub(crate) struct StatusOutput {
    mode: StatusMode,
    terminal: bool,
    last_draw: Option<Instant>,
    drawn: bool,
}

impl StatusOutput {
    /// A status output; the line mode draws only when stderr is a terminal.
    pub(crate) fn new(mode: StatusMode) -> Self {
        Self {
            mode,
            terminal: std::io::stderr().is_terminal(),
            last_draw: None,
            drawn: false,
        }
    }

    /// Show one step. The line is redrawn at most ten times a second (wall time), so
    /// `--speed max` is not slowed down by the terminal.
    pub(crate) fn step(&mut self, st: &StepStatus) -> std::io::Result<()> {
        if !self.wants(st.step, st.total) {
            return Ok(());
        }
        match self.mode {
            StatusMode::Json { .. } => {
                let mut out = std::io::stdout().lock();
                let mut v = serde_json::to_value(st).map_err(std::io::Error::other)?;
                if let Some(o) = v.as_object_mut() {
                    o.insert("kind".into(), "step".into());
                }
                writeln!(out, "{v}")
            }
            StatusMode::Line => {
                self.last_draw = Some(Instant::now());
                self.drawn = true;
                let mut err = std::io::stderr().lock();
                write!(err, "\r\x1b[2K{}", st.line())?;
                err.flush()
            }
            StatusMode::Quiet => Ok(()),
        }
    }

    /// Whether [`Self::step`] would show this step: every k-th step and the last in JSON, the
    /// line at most every 100 ms on a terminal. The caller builds the status only then, since
    /// a max-speed run makes thousands of steps a second.
    pub(crate) fn wants(&self, step: u64, total: u64) -> bool {
        let last = step + 1 == total;
        match self.mode {
            StatusMode::Quiet => false,
            StatusMode::Json { every } => every <= 1 || step.is_multiple_of(every) || last,
            StatusMode::Line if self.terminal => {
                last || self
                    .last_draw
                    .is_none_or(|t| t.elapsed() >= Duration::from_millis(100))
            }
            StatusMode::Line => false,
        }
    }

    /// True for `--quiet`: no status line and no status messages.
    pub(crate) fn is_quiet(&self) -> bool {
        self.mode == StatusMode::Quiet
    }

    /// Print a message on its own line without garbling the status line.
    pub(crate) fn message(&mut self, text: &str) {
        if self.mode == StatusMode::Quiet {
            return;
        }
        let mut err = std::io::stderr().lock();
        if self.drawn {
            let _ = write!(err, "\r\x1b[2K");
        }
        // "\r\n": the terminal may be in raw mode (keyboard controls), where "\n" alone
        // does not return the carriage.
        let _ = write!(err, "{text}\r\n");
        self.last_draw = None;
    }

    /// Erase the status line so a log line written next starts at the left margin (the
    /// line is redrawn at the next step).
    pub(crate) fn clear_line(&mut self) {
        if self.drawn {
            let _ = write!(std::io::stderr().lock(), "\r\x1b[2K");
            self.last_draw = None;
        }
    }

    /// End the status line (newline after the last redraw).
    pub(crate) fn finish(&mut self) {
        if self.drawn {
            let _ = writeln!(std::io::stderr());
            self.drawn = false;
        }
    }

    /// Print the final summary object with `--json`.
    pub(crate) fn summary<T: Serialize>(&mut self, summary: &T) -> std::io::Result<()> {
        if let StatusMode::Json { .. } = self.mode {
            let mut v = serde_json::to_value(summary).map_err(std::io::Error::other)?;
            if let Some(o) = v.as_object_mut() {
                o.insert("kind".into(), "summary".into());
            }
            writeln!(std::io::stdout().lock(), "{v}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_line_is_one_based_like_the_thesis() {
        let st = StepStatus {
            step: 9,
            total: 2000,
            state: 0,
            action: 3,
            reward: 1.0,
            avg_reward: 0.5,
            policy: policy_string(&[3, 1, 2, 3]),
            period_ms: 250.0,
            observe_ms: 2.0,
            gap_ms: Some(41.7),
            overruns: 0,
            mode: "learn",
            config_version: 1,
            battery_mv: Some(8391),
            battery_low: false,
        };
        let line = st.line();
        assert!(
            line.starts_with("step 10/2000 [learn] s1 a4 r+1.00"),
            "{line}"
        );
        assert!(line.contains("policy [4 2 3 4]"), "{line}");
        assert!(line.contains("obs 2.0ms gap 42ms overruns 0"), "{line}");
        assert!(line.ends_with("cfg v1 bat 8.39V"), "{line}");
        let low = StepStatus {
            battery_mv: Some(6402),
            battery_low: true,
            ..st
        };
        assert!(low.line().ends_with("bat 6.40V LOW"), "{}", low.line());
    }
}
