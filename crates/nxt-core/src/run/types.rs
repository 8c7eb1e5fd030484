//! The run's pure vocabulary, shared by the step machine, the driver and the subscribers: how
//! fast time runs ([`Speed`]), learn or exploit ([`Mode`]), the lost-link policy
//! ([`Reconnect`]), the health checks ([`HealthSettings`], [`HealthSummary`]) and how a run
//! ended ([`ExitReason`]). What needs a link, a file or the clock (the run's config, its
//! summary, its errors) is in nxt-learn's `run`.

use std::time::Duration;

use serde::Serialize;

/// Battery level under which the start-up check and the run's periodic readings warn (thesis
/// robots ran on ~7.2–8.4 V); `nxt-learn doctor` warns under it too.
pub const LOW_BATTERY_MV: u16 = 6500;

/// The default battery floor: under it a run stops (resumably). 6100 mV is where the firmware
/// reports an alkaline pack empty (battery state 0); the motors then reach about 70 % of their
/// full-battery speed and the robot drifts more, so rewards no longer mean what they did.
pub const BATTERY_FLOOR_MV: u16 = 6100;

/// The default number of stalled steps in a row that make the robot stuck: 20 steps, 5 s at
/// the thesis's 250 ms step (long enough that no exploring series of steps into a wall with
/// slipping wheels gets there: those still turn their tachos).
pub const STUCK_STEPS: u32 = 20;

/// How often the battery is read while the run goes, in run time.
pub const BATTERY_EVERY: Duration = Duration::from_secs(60);

/// The run's health checks ([`crate::run::step::health`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HealthSettings {
    /// Read the battery this often (zero: only at set-up).
    pub battery_every: Duration,
    /// Warn under this, mV.
    pub battery_low_mv: u16,
    /// Stop under this, mV (0: never).
    pub battery_floor_mv: u16,
    /// Stop after this many stalled steps in a row (0: never).
    pub stuck_steps: u32,
}

impl Default for HealthSettings {
    fn default() -> Self {
        Self {
            battery_every: BATTERY_EVERY,
            battery_low_mv: LOW_BATTERY_MV,
            battery_floor_mv: BATTERY_FLOOR_MV,
            stuck_steps: STUCK_STEPS,
        }
    }
}

/// The health part of `summary.json` (per run segment: a resumed run starts it again).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct HealthSummary {
    /// The reading at set-up, mV.
    pub battery_mv_first: Option<u16>,
    /// The last reading, mV.
    pub battery_mv_last: Option<u16>,
    /// The lowest reading, mV.
    pub battery_mv_min: Option<u16>,
    /// Readings taken (set-up included).
    pub battery_reads: u32,
    /// Times the battery fell under the low-battery threshold.
    pub low_battery_warnings: u32,
    /// The low-battery threshold in force, mV.
    pub battery_low_mv: u16,
    /// The floor in force, mV (0: off).
    pub battery_floor_mv: u16,
    /// Times the robot was found stuck.
    pub stuck_events: u32,
    /// Stalled steps in a row that count as stuck (0: off).
    pub stuck_steps: u32,
    /// Why the health checks stopped the run, if they did.
    pub stop_reason: Option<String>,
}

/// How fast time runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Speed {
    /// Wall-clock time: one step every 250 ms.
    #[default]
    Realtime,
    /// Simulated time as fast as the machine goes (sim and replay links only).
    Max,
}

/// Learn, or only run a fixed policy.
#[derive(Debug, Clone, PartialEq)]
pub enum Mode {
    /// Learn (the default).
    Learn,
    /// Follow this policy (0-based action per state), no learning, no checkpoints.
    Exploit {
        /// The policy to follow.
        policy: Vec<usize>,
    },
}

/// Reconnection policy for a lost link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reconnect {
    /// Attempts before giving up (0 = give up at once).
    pub tries: u32,
    /// Wait before the first attempt; doubled after each failure.
    pub backoff: Duration,
}

/// Why a run ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "reason", content = "detail")]
pub enum ExitReason {
    /// All steps done.
    Completed,
    /// `s` pressed: saved, resumable (like `q`).
    SaveAndStop,
    /// `q`, Ctrl-C, SIGTERM or a hook: saved, resumable.
    Stopped,
    /// The link was lost and could not be reopened: saved, resumable.
    LinkLost(String),
    /// The brick answered with an error that retrying does not fix: saved, resumable.
    BrickFailed(String),
    /// An output file could not be written (disk full?): stopped, saved as far as possible.
    OutputFailed(String),
    /// The battery fell under the floor: stopped with the motors off, saved, resumable.
    BatteryLow(String),
    /// The wheels did not turn under power for too many steps: stopped, saved, resumable.
    Stuck(String),
}

impl std::fmt::Display for ExitReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ExitReason::Completed => f.write_str("completed"),
            ExitReason::SaveAndStop => f.write_str("saved and stopped"),
            ExitReason::Stopped => f.write_str("stopped"),
            ExitReason::LinkLost(d) => write!(f, "link lost: {d}"),
            ExitReason::BrickFailed(d) => write!(f, "brick failed: {d}"),
            ExitReason::OutputFailed(d) => write!(f, "output failed: {d}"),
            ExitReason::BatteryLow(d) => write!(f, "battery low: {d}"),
            ExitReason::Stuck(d) => write!(f, "robot stuck: {d}"),
        }
    }
}
