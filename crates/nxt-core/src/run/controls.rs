//! What a person can ask of a run going (the keys, the stop signals, a remote hook): the
//! library's `run::controls` reads them from the keyboard and the signal handlers.

/// What the person asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Toggle pause (motors off while paused).
    TogglePause,
    /// Toggle exploit-only (no learning, greedy actions).
    ToggleExploit,
    /// Save and stop (the run counts as finished).
    SaveAndStop,
    /// Stop (saved too; resumable).
    Stop,
}
