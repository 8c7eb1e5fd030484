//! Each output's record of a step, made from the machine's [`StepReport`]: the trace's step
//! record (the step's start time), the `steps.csv` row (its end time) and the status line.
//! The events themselves are the core's ([`nxt_core::run::events`]).

use std::time::Duration;

use super::outputs::StepRow;
use super::status::{policy_string, StepStatus};
use crate::trace::StepRecord;

pub use nxt_core::run::events::{RunEvent, StepReport};

/// Clock time in whole µs, as the trace writes it.
fn micros(d: Duration) -> u64 {
    d.as_micros() as u64
}

/// Clock time in ms, as `steps.csv` and the status line write it.
fn millis(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The trace's step record: the step's start time, the end sensors.
impl From<&StepReport> for StepRecord {
    fn from(r: &StepReport) -> Self {
        StepRecord {
            step: r.step,
            t_us: micros(r.started),
            left_bumper: r.obs.left_bumper,
            right_bumper: r.obs.right_bumper,
            sonar_cm: r.obs.sonar_cm,
            left_tacho: r.obs.left_tacho,
            right_tacho: r.obs.right_tacho,
            left_delta: r.left_delta,
            right_delta: r.right_delta,
            state: r.state,
            action: r.action,
            reward: r.reward,
            config_version: r.config_version,
            period_us: micros(r.period),
            observe_us: micros(r.obs.elapsed),
            gap_us: r.gap.map(micros),
            pose: r.pose,
        }
    }
}

/// The `steps.csv` row: the step's end time (`t_ms`), unlike the trace's start time.
impl From<&StepReport> for StepRow {
    fn from(r: &StepReport) -> Self {
        StepRow {
            step: r.step,
            t_ms: millis(r.ended),
            state: r.state,
            action: r.action,
            reward: r.reward,
            next_state: r.next_state,
            left_bumper: r.obs.left_bumper,
            right_bumper: r.obs.right_bumper,
            sonar_cm: r.obs.sonar_cm,
            left_delta: r.left_delta,
            right_delta: r.right_delta,
            period_ms: millis(r.period),
            observe_ms: millis(r.obs.elapsed),
            config_version: r.config_version,
            exploit: !r.learning,
            gap_ms: r.gap.map(millis),
        }
    }
}

/// The live status line's step.
impl From<&StepReport> for StepStatus {
    fn from(r: &StepReport) -> Self {
        StepStatus {
            step: r.step,
            total: r.total,
            state: r.state,
            action: r.action,
            reward: r.reward,
            avg_reward: r.avg_reward,
            policy: policy_string(&r.policy),
            period_ms: millis(r.period),
            observe_ms: millis(r.obs.elapsed),
            gap_ms: r.gap.map(millis),
            overruns: r.overruns,
            mode: if r.learning { "learn" } else { "exploit" },
            config_version: r.config_version,
            battery_mv: r.battery_mv,
            battery_low: r.battery_low,
        }
    }
}
