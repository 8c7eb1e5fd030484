//! [`Observation`]: what one reading of the robot's sensors saw, the brick's answer and the
//! run's input, in the vocabulary both share.

use std::time::Duration;

/// What one observation saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Observation {
    /// Left bumper pressed.
    pub left_bumper: bool,
    /// Right bumper pressed.
    pub right_bumper: bool,
    /// Sonar distance in cm; 255 = no echo, or the read failed after retries (see `sonar_ok`).
    pub sonar_cm: u8,
    /// The sonar read succeeded (255 then means "no echo").
    pub sonar_ok: bool,
    /// Absolute TachoCount of the left wheel (deltas are computed by the caller).
    pub left_tacho: i32,
    /// Absolute TachoCount of the right wheel.
    pub right_tacho: i32,
    /// Telegrams sent for this observation (with or without reply).
    pub exchanges: u32,
    /// Reply waits for this observation (a pipelined batch counts once).
    pub round_trips: u32,
    /// Clock time of the observation's first telegram.
    pub started: Duration,
    /// Time spent in the observation's exchanges (not the idle time between begin and finish).
    pub elapsed: Duration,
    /// The first LSREAD found the sonar's transfer still running (`0x20` pending), which
    /// cost another reply wait. The pipelined plan pads its LSREAD further on this.
    pub sonar_late: bool,
}
