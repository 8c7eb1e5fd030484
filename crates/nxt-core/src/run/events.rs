//! What a run reports while it runs: the [`RunEvent`]s the step machine emits, in order, for
//! the run's subscribers, and the [`StepReport`] of each step that every output is made from.

use std::time::Duration;

use super::types::ExitReason;
use nxt_common::observation::Observation;

/// One completed step, as recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// Step index.
    pub step: u64,
    /// Total steps of the run.
    pub total: u64,
    /// Clock time the step's drive command was sent.
    pub started: Duration,
    /// Clock time the step closed (its boundary, or later after an overrun).
    pub ended: Duration,
    /// State before the action.
    pub state: usize,
    /// Action taken.
    pub action: usize,
    /// State observed at the boundary.
    pub next_state: usize,
    /// Reward received.
    pub reward: f64,
    /// Moving-average reward (last 100 steps).
    pub avg_reward: f64,
    /// What the observation saw.
    pub obs: Observation,
    /// Left wheel tacho change over the step, degrees.
    pub left_delta: i32,
    /// Right wheel tacho change over the step, degrees.
    pub right_delta: i32,
    /// Time since the previous step closed.
    pub period: Duration,
    /// True when the agent learned from the step (false in exploit mode).
    pub learning: bool,
    /// Config version in force.
    pub config_version: u32,
    /// Overruns so far.
    pub overruns: u64,
    /// The greedy policy after the step, 0-based.
    pub policy: Vec<usize>,
    /// The robot's true pose `[x_cm, y_cm, heading_rad]` at the close, when the link's
    /// back-end knows it, as the driver said it
    /// ([`crate::run::step::StepMachine::see_true_pose`]).
    pub pose: Option<[f64; 3]>,
    /// The battery's last reading at the close, mV (`None` before the first one).
    pub battery_mv: Option<u16>,
    /// That reading is under the low-battery threshold.
    pub battery_low: bool,
    /// Sense-to-act gap of the step's drive: from the earliest sensor read of the
    /// observation that chose the action to the drive reaching the brick (the virtual
    /// brick's own clock; on hardware estimated from the send times). `None` before any
    /// observation was timed.
    pub gap: Option<Duration>,
}

/// Something that happened in the run, in the order it happened.
#[derive(Debug, Clone)]
pub enum RunEvent {
    /// A step is done: write it down. (Boxed: it is by far the largest event.)
    Step(Box<StepReport>),
    /// The greedy policy differs from the last one seen (`first`: the first one of this run
    /// or segment, which is recorded but is no change).
    Policy {
        /// Step it was seen at.
        step: u64,
        /// The policy, 0-based.
        policy: Vec<usize>,
        /// The first policy of the segment.
        first: bool,
    },
    /// The step ended too late (reported before its [`RunEvent::Step`]).
    Overrun {
        /// The late step.
        step: u64,
        /// By how much the observation missed the boundary.
        late: Duration,
        /// How long the observation's exchanges took.
        observe: Duration,
        /// The step period.
        period: Duration,
        /// Overruns so far.
        overruns: u64,
        /// Worth a warning now (rate-limited: the first, then at most one per 40 steps).
        warn: bool,
    },
    /// The step is recorded and its tones are played: the boundary work begins. The driver
    /// runs its after-step hook here.
    Boundary {
        /// The step just completed.
        step: u64,
    },
    /// An edited config was applied at this boundary.
    ConfigApplied {
        /// Steps done.
        step: u64,
        /// The new version.
        version: u32,
        /// What changed, one entry per key.
        changes: Vec<String>,
        /// The new config text.
        text: String,
        /// The file was edited while the run was stopped, and this is the resume applying it.
        while_stopped: bool,
    },
    /// An edited config was rejected; the last good one stays.
    ConfigRejected {
        /// Steps done.
        step: u64,
        /// The version kept.
        version: u32,
        /// Why.
        why: String,
    },
    /// Paused: motors off until resumed.
    Paused {
        /// Steps done.
        step: u64,
    },
    /// Resumed after a pause (the state is read afresh next).
    Resumed {
        /// Steps done.
        step: u64,
    },
    /// Exploit-only switched on or off.
    Exploit {
        /// Steps done.
        step: u64,
        /// On (greedy actions, no learning) or off.
        on: bool,
    },
    /// The link was lost and is back.
    Reconnected {
        /// Steps done.
        step: u64,
        /// "attempt N after: `<error>`".
        detail: String,
    },
    /// The battery was read (at set-up and every [`crate::run::step::health`] period).
    Battery {
        /// Steps done.
        step: u64,
        /// The reading, mV.
        mv: u16,
        /// Under the low-battery threshold.
        low: bool,
        /// The first low reading after good ones: warn now.
        warn: bool,
        /// Under the floor.
        under_floor: bool,
        /// Under the floor often enough: the run stops at this boundary.
        stop: bool,
    },
    /// The wheels did not turn under power for the configured number of steps; the run stops
    /// at this boundary.
    Stuck {
        /// Steps done.
        step: u64,
        /// Which steps, the last action and its powers and deltas.
        detail: String,
    },
    /// Time for a checkpoint (every `checkpoint_every` steps).
    CheckpointDue {
        /// Steps done.
        step: u64,
    },
    /// The run is over and the motors were commanded off (or could not be).
    Exit {
        /// Steps done.
        step: u64,
        /// Why it ended.
        reason: ExitReason,
        /// The reason and what became of the motors-off command, for the trace.
        detail: String,
    },
}
