//! The learning run: the deadline-based 250 ms loop that drives the brick, asks the task for
//! state and reward, updates the agent, and records everything; with live tuning, keyboard
//! controls, safety on every way out, checkpoints and resume.
//!
//! This module owns the loop and the run directory. It leaves bytes to [`crate::link`], typed
//! brick operations (and the brick-side safety tacho limit) to [`crate::brick`], states, rewards
//! and learning to [`crate::task`] and [`crate::learn`], and the trace format to
//! [`crate::trace`]. Submodules: [`checkpoint`] (atomic `checkpoint.json`), [`outputs`]
//! (run-directory files), [`status`] (live status and timing statistics), [`watch`] (config
//! file watching), [`controls`] (keyboard and signals).

pub mod checkpoint;
pub mod controls;
mod driver;
pub mod lock;
pub mod outputs;
pub mod status;
pub mod watch;

pub use driver::{
    checkpoint_port, config_versions, learn, resume, ExitReason, Hooks, Mode, Reconnect, RunConfig,
    RunError, RunSummary, Speed, Watch, LOW_BATTERY_MV,
};
pub use status::StatusMode;
